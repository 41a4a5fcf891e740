//! The decomposition in-process (ranks as threads, `comm::threads`): for 1-4 ranks and each
//! decomposition, particles are conserved, every id is on exactly one rank after every
//! migration (checked by the decomposition itself), and the state matches the single-rank run.
//!
//! Tolerance: a decomposed run sums the same pairs in another order, a float32 rounding-level
//! change that the flow then amplifies. The test measures that amplification on the same scene
//! (the single-rank run against itself with every coordinate moved by one ulp) and allows 16
//! times it, plus one ulp of the coordinates (1e-5 spacing), densities and accelerations.

mod common;

use common::{diff, one_ulp, scene};
use sph::backend::{cpu, Backend, BackendChoice, Particles, Snapshot};
use sph::comm::threads;
use sph::decomp::Distributed;
use sph::physics::timestep::StepRule;
use sph::scene::Scene;

/// The dam break with a decomposition node.
fn dam_break(decomposition: &str) -> Scene {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/experiments/scenes/dam-break.kdl"))
        .expect("dam-break.kdl");
    scene(&format!("{text}\ndecomposition {decomposition}\n"))
}

fn collision(decomposition: &str) -> Scene {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/experiments/scenes/collision.kdl"))
        .expect("collision.kdl");
    scene(&format!("{text}\ndecomposition {decomposition}\n"))
}

/// What one decomposed run showed.
struct Outcome {
    snapshot: Snapshot,
    migrated: u64,
    empty_rank_steps: u64,
    ownership_checks: u64,
    cuts_moved: bool,
}

/// `steps` steps on `ranks` in-process ranks with the scene's CFL rule.
fn decomposed(scene: &Scene, ranks: usize, steps: usize) -> Outcome {
    let mut outcomes = threads::run(ranks, |comm| {
        let (mut d, _) = Distributed::new(comm, scene, BackendChoice::Cpu).unwrap_or_else(|e| panic!("{e}"));
        d.set_ownership_checks(true);
        let total = d.fluid_particles();
        let initial = d.layout().clone();
        let rule = StepRule::new(scene);
        let mut report = d.report();
        let (mut migrated, mut empty, mut checks) = (0, 0, 0);
        for k in 0..steps {
            let dt = rule.dt(report.max_speed, report.max_accel);
            report = d.step(dt).unwrap_or_else(|v| panic!("{} on {ranks} ranks, step {k}: {v:?}", scene.name));
            assert_eq!(d.fluid_particles(), total, "particles lost or duplicated at step {k}");
            let per_rank = d.ranks();
            assert_eq!(per_rank.iter().map(|r| r.owned).sum::<u64>(), total as u64);
            migrated += per_rank.iter().map(|r| r.migrated).sum::<u64>();
            empty += per_rank.iter().filter(|r| r.owned == 0).count() as u64;
            checks += per_rank.iter().all(|r| r.ownership_checked) as u64;
        }
        let cuts_moved = d.layout() != &initial;
        Outcome { snapshot: d.snapshot(), migrated, empty_rank_steps: empty, ownership_checks: checks, cuts_moved }
    });
    outcomes.swap_remove(0)
}

/// The single-rank run and its one-ulp twin after `steps` steps.
fn reference(scene: &Scene, steps: usize) -> (Snapshot, Snapshot) {
    let run = |particles: Particles| {
        let mut b = cpu::build_from(scene, particles);
        common::steps(scene, b.as_mut(), steps);
        b.snapshot().sorted_by_id()
    };
    let particles = Particles::of_scene(scene);
    (run(particles.clone()), run(one_ulp(&particles)))
}

/// Checks `ranks` ranks against one; returns the decomposed outcome.
fn matches_single_rank(scene: &Scene, ranks: usize, steps: usize) -> Outcome {
    let (single, twin) = reference(scene, steps);
    let outcome = decomposed(scene, ranks, steps);
    let snapshot = outcome.snapshot.sorted_by_id();
    let got = diff(scene, &single, &snapshot);
    let chaos = diff(scene, &single, &twin);
    let what = format!("{} on {ranks} ranks after {steps} steps: {got:?}; one-ulp twin {chaos:?}", scene.name);
    assert!(got.position <= 16.0 * chaos.position + 1e-5, "positions differ: {what}");
    assert!(got.density <= 16.0 * chaos.density + 1e-6, "densities differ: {what}");
    assert!(got.acceleration <= 16.0 * chaos.acceleration + 1e-5, "accelerations differ: {what}");
    assert_eq!(outcome.ownership_checks, steps as u64, "{what}");
    eprintln!("{what}; migrated {}", outcome.migrated);
    outcome
}

const STEPS: usize = 40;

#[test]
fn slabs_match_one_rank_on_the_dam_break() {
    for ranks in 1..=4 {
        matches_single_rank(&dam_break(r#""slab" axis="x""#), ranks, STEPS);
    }
}

#[test]
fn grids_match_one_rank_on_the_dam_break() {
    for (ranks, grid) in [(2, "1 1 2"), (3, "3 1 1"), (4, "2 1 2")] {
        matches_single_rank(&dam_break(&format!(r#""grid" {{ ranks {grid} }}"#)), ranks, STEPS);
    }
}

#[test]
fn a_grid_chosen_by_rank_count_matches_one_rank_on_the_dam_break() {
    // The column is a x 0.4a x a with y periodic: on 4 ranks, 2 x 1 x 2 cuts 2 a x 0.4a, a slab 3.
    let scene = dam_break(r#""grid""#);
    let grids =
        threads::run(4, |comm| Distributed::new(comm, &scene, BackendChoice::Cpu).map(|(d, _)| d.layout().ranks));
    assert!(grids.iter().all(|g| g.as_ref().is_ok_and(|r| *r == [2, 1, 2])), "{grids:?}");
    matches_single_rank(&scene, 4, STEPS);
}

#[test]
fn dynamic_slabs_move_and_match_one_rank_on_the_dam_break() {
    for ranks in 2..=4 {
        let o = matches_single_rank(&dam_break(r#""dynamic" axis="x" interval=5 tolerance=0.01"#), ranks, STEPS);
        assert!(o.cuts_moved, "{ranks} ranks: the dynamic cuts never moved");
    }
}

#[test]
fn colliding_blocks_migrate_across_ranks() {
    for (ranks, decomposition) in
        [(3, r#""slab" axis="x""#), (3, r#""grid" { ranks 3 1 1 }"#), (4, r#""dynamic" interval=10"#)]
    {
        let o = matches_single_rank(&collision(decomposition), ranks, STEPS);
        assert!(o.migrated > 0, "{ranks} ranks, {decomposition}: nothing migrated");
    }
}

#[test]
fn empty_ranks_neither_hang_nor_change_the_result() {
    // Two lattice planes along z over four slabs: the quantile cuts leave two ranks empty.
    let s = scene(
        r#"
        fluid spacing=0.01
        block { min 0 0 0; max 0.2 0.2 0.02; }
        boundary { tank { min 0 0 0; max 0.2 0.2 0.2; open "z+"; }; }
        effects { gravity 0 0 -9.81; pressure eos="tait" sound-speed=20 clamp-negative=#true; viscosity model="artificial" alpha=0.1; }
        time steps=20 { cfl 0.25; }
        decomposition "slab" axis="z"
        "#,
    );
    let o = matches_single_rank(&s, 4, 20);
    assert!(o.empty_rank_steps >= 20, "expected empty ranks, saw {} rank-steps", o.empty_rank_steps);
}

#[test]
fn a_grid_that_does_not_match_the_rank_count_is_an_error() {
    let s = dam_break(r#""grid" { ranks 2 1 2 }"#);
    let errors = threads::run(3, |comm| Distributed::new(comm, &s, BackendChoice::Cpu).err().map(|e| e.to_string()));
    for e in errors {
        let e = e.expect("3 ranks for a 2 x 1 x 2 grid must be refused");
        assert!(e.contains("2 x 1 x 2 = 4 ranks, but the run has 3"), "{e}");
    }
}

#[test]
fn splitting_a_periodic_axis_is_an_error() {
    let s = dam_break(r#""slab" axis="y""#);
    let errors = threads::run(2, |comm| Distributed::new(comm, &s, BackendChoice::Cpu).err().map(|e| e.to_string()));
    for e in errors {
        assert!(e.expect("refused").contains("periodic axis y"));
    }
}
