//! The decomposition harness shared by tests/decomposition.rs (CPU ranks) and
//! tests/cuda_parity.rs (ranks sharing one GPU): in-process ranks (`comm::threads`) against the
//! single-rank CPU run.
//!
//! Tolerance: a decomposed run sums the same pairs in another order, a float32 rounding-level
//! change that the flow then amplifies. The harness measures that amplification on the same
//! scene (the single-rank run against itself with every coordinate moved by one ulp) and allows
//! 16 times it, plus one ulp of the coordinates (1e-5 spacing), densities and accelerations.

use sph::backend::{cpu, Backend, BackendChoice, Particles, Snapshot};
use sph::comm::threads;
use sph::decomp::Distributed;
use sph::physics::timestep::StepRule;
use sph::scene::Scene;

use super::{diff, one_ulp, repo_text, scene};

/// The dam break with a decomposition node.
pub fn dam_break(decomposition: &str) -> Scene {
    let text = repo_text("experiments/scenes/dam-break.kdl");
    scene(&format!("{text}\ndecomposition {decomposition}\n"))
}

/// `scene` with extrapolated wall pressures (Adami et al. 2012): a halo of 3 r instead of 2 r.
pub fn with_wall_pressure(mut scene: Scene) -> Scene {
    scene.name.push_str("-adami2012");
    scene.boundary.pressure = sph::scene::BoundaryPressure::Adami2012;
    scene
}

/// `scene` with a continuity density and delta-SPH diffusion (`physics::density`): the
/// density is state, so the halo records carry it (`halo::RecordLayout`).
pub fn with_density_diffusion(mut scene: Scene) -> Scene {
    scene.name.push_str("-delta-sph");
    scene.effects.density_diffusion = Some(sph::scene::DensityDiffusion { delta: 0.1 });
    scene
}

pub fn collision(decomposition: &str) -> Scene {
    let text = repo_text("experiments/scenes/collision.kdl");
    scene(&format!("{text}\ndecomposition {decomposition}\n"))
}

/// What one decomposed run showed.
pub struct Outcome {
    pub snapshot: Snapshot,
    pub migrated: u64,
    pub empty_rank_steps: u64,
    pub ownership_checks: u64,
    pub cuts_moved: bool,
}

/// `steps` steps on `ranks` in-process ranks with the scene's CFL rule.
pub fn decomposed(scene: &Scene, ranks: usize, steps: usize, choice: BackendChoice) -> Outcome {
    let mut outcomes = threads::run(ranks, |comm| {
        let (mut d, _) = Distributed::new(comm, scene, choice).unwrap_or_else(|e| panic!("{e}"));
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
    // Each rank's snapshot holds its own particles: the whole fluid is all of them.
    let parts: Vec<Snapshot> = outcomes.iter_mut().map(|o| std::mem::take(&mut o.snapshot)).collect();
    let mut outcome = outcomes.swap_remove(0);
    for part in parts {
        let s = &mut outcome.snapshot;
        s.position.extend(part.position);
        s.velocity.extend(part.velocity);
        s.acceleration.extend(part.acceleration);
        s.density.extend(part.density);
        s.pressure.extend(part.pressure);
        s.id.extend(part.id);
        s.neighbours.extend(part.neighbours);
    }
    outcome
}

/// The single-rank run and its one-ulp twin after `steps` steps.
pub fn reference(scene: &Scene, steps: usize) -> (Snapshot, Snapshot) {
    let run = |particles: Particles| {
        let mut b = cpu::build_from(scene, particles);
        super::steps(scene, b.as_mut(), steps);
        b.snapshot().sorted_by_id()
    };
    let particles = Particles::of_scene(scene);
    (run(particles.clone()), run(one_ulp(&particles)))
}

/// Checks `ranks` ranks against one; returns the decomposed outcome.
pub fn matches_single_rank(scene: &Scene, ranks: usize, steps: usize, choice: BackendChoice) -> Outcome {
    let (single, twin) = reference(scene, steps);
    let outcome = decomposed(scene, ranks, steps, choice);
    let snapshot = outcome.snapshot.sorted_by_id();
    let got = diff(scene, &single, &snapshot);
    let chaos = diff(scene, &single, &twin);
    let what =
        format!("{} on {ranks} {choice:?} ranks after {steps} steps: {got:?}; one-ulp twin {chaos:?}", scene.name);
    assert!(got.position <= 16.0 * chaos.position + 1e-5, "positions differ: {what}");
    assert!(got.density <= 16.0 * chaos.density + 1e-6, "densities differ: {what}");
    assert!(got.acceleration <= 16.0 * chaos.acceleration + 1e-5, "accelerations differ: {what}");
    assert_eq!(outcome.ownership_checks, steps as u64, "{what}");
    eprintln!("{what}; migrated {}", outcome.migrated);
    outcome
}
