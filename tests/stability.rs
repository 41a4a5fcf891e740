//! Hard cases stay numerically stable (no NaN, bounded density error): a violent impact, two
//! particles at the same position, a particle flung far away, a very stiff fluid with CFL
//! stepping, zero viscosity.

mod common;

use common::{advance, all_finite, scene, shipped, steps, velocity_sum};
use sph::backend::{cpu, Particles};

#[test]
fn violent_impact_stays_bounded_and_conserves_momentum() {
    // Two blocks meeting head-on at 10 m/s relative speed with c0 = 100 m/s (water-hammer
    // density jump ~ v / c0 = 5 %).
    let scene = shipped("experiments/scenes/collision.kdl", &["time.end=0.01"]);
    let mut backend = cpu::build(&scene);
    let p0 = velocity_sum(&backend.snapshot().velocity);
    let mut worst: f64 = 0.0;
    advance(&scene, backend.as_mut(), 0.01, |_, b| worst = worst.max(b.report().max_density_error));
    let s = backend.snapshot();
    assert!(all_finite(&s));
    assert!(worst > 0.01, "the blocks never compressed (max density error {worst})");
    assert!(worst < 0.2, "density error {worst} beyond 20 %");
    let p1 = velocity_sum(&s.velocity);
    let n = s.velocity.len() as f64;
    for k in 0..3 {
        assert!((p1[k] - p0[k]).abs() < 1e-4 * n, "momentum[{k}] {} -> {}", p0[k], p1[k]);
    }
}

const BLOCK: &str = r#"
    fluid spacing=0.01 mass=0.001 kernel-radius=0.0174
    block {
        min 0 0 0
        max 0.1 0.1 0.1
    }
    effects {
        pressure eos="tait" sound-speed=20
        viscosity model="muller2003" mu=0.01
    }
    guard max-speed=1e6
    time steps=50 {
        fixed dt=1e-4
    }
"#;

#[test]
fn two_particles_at_the_same_position_stay_finite() {
    let scene = scene(BLOCK);
    let mut particles = Particles::of_scene(&scene);
    let n = particles.position.len() as u32;
    particles.position.push(particles.position[500]);
    particles.velocity.push([0.0; 3]);
    particles.id.push(n);
    let mut backend = cpu::build_from(&scene, particles);
    steps(&scene, backend.as_mut(), 50);
    let s = backend.snapshot();
    assert!(all_finite(&s));
    assert_eq!(s.position.len() as u32, n + 1);
    assert!(backend.report().max_density_error < 0.5);
}

#[test]
fn a_particle_flung_far_away_changes_nothing_else() {
    // One particle 1e5 m away (block index beyond the 2^21 wrap of the key) at 1000 m/s: it
    // must not perturb the block, whose sums see the same neighbours in the same order (fixed
    // dt: a CFL step would see the far particle's speed).
    let scene = scene(BLOCK);
    let base = Particles::of_scene(&scene);
    let n = base.position.len() as u32;
    let mut flung = base.clone();
    flung.position.push([1.0e5, 0.05, 0.05]);
    flung.velocity.push([1000.0, 0.0, 0.0]);
    flung.id.push(n);
    let mut reference = cpu::build_from(&scene, base);
    let mut with_far = cpu::build_from(&scene, flung);
    steps(&scene, reference.as_mut(), 30);
    steps(&scene, with_far.as_mut(), 30);
    let a = reference.snapshot().sorted_by_id();
    let b = with_far.snapshot().sorted_by_id();
    assert_eq!(b.position.len() as u32, n + 1);
    assert_eq!(&b.position[..n as usize], &a.position[..], "the far particle perturbed the block");
    let far = b.position[n as usize];
    assert!(far[0] > 1.0e5 && far.iter().all(|c| c.is_finite()), "far particle at {far:?}");
}

#[test]
fn a_very_stiff_fluid_with_cfl_stepping_stays_stable() {
    // c0 = 1500 m/s (real water) with gravity in a tank: CFL gives dt ~ 3e-6 s; density must
    // stay within 0.1 % (weakly compressible with Mach ~ 1e-3).
    let scene = shipped(
        "experiments/scenes/hydrostatic.kdl",
        &["effects.pressure.sound-speed=1500", "fluid.spacing=0.01", "fluid.mass=0.001", "fluid.kernel-radius=0.02"],
    );
    let mut backend = cpu::build(&scene);
    let report = steps(&scene, backend.as_mut(), 300);
    assert!(all_finite(&backend.snapshot()));
    assert!(report.max_density_error < 1e-3, "density error {}", report.max_density_error);
}

#[test]
fn zero_viscosity_dam_break_stays_finite() {
    // The shipped dam break with its viscosity line removed: nothing damps the splash.
    let inviscid = {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/experiments/scenes/dam-break.kdl")).unwrap();
        let text = text.lines().filter(|l| !l.trim_start().starts_with("viscosity")).collect::<Vec<_>>().join("\n");
        common::scene(&text)
    };
    assert!(inviscid.effects.viscosity.is_none());
    let mut backend = cpu::build(&inviscid);
    let mut worst: f64 = 0.0;
    advance(&inviscid, backend.as_mut(), 0.05, |_, b| worst = worst.max(b.report().max_density_error));
    assert!(all_finite(&backend.snapshot()));
    assert!(worst < 0.3, "density error {worst}");
}

#[test]
fn walls_hold_a_falling_block_without_leaks() {
    // The drop scene at a coarse resolution: a block falls 0.1 m into a pool and splashes; no
    // fluid particle may cross a wall (it could only by tunnelling through the boundary layers).
    let scene = shipped(
        "experiments/scenes/drop.kdl",
        &["fluid.spacing=0.0075", "fluid.mass=4.21875e-4", "fluid.kernel-radius=0.0195"],
    );
    let tank = scene.boundary.tank.clone().expect("the drop scene has a tank");
    let mut backend = cpu::build(&scene);
    let n = backend.fluid_particles();
    // Deepest penetration beyond a wall face, over the run.
    let mut depth = 0f32;
    advance(&scene, backend.as_mut(), 0.3, |_, b| {
        for p in &b.snapshot().position {
            for (a, &c) in p.iter().enumerate() {
                depth = depth.max(tank.min[a] as f32 - c);
                if a < 2 {
                    depth = depth.max(c - tank.max[a] as f32);
                }
            }
        }
    });
    let s = scene.fluid.spacing as f32;
    eprintln!("deepest penetration beyond a wall face: {depth} m ({} spacings)", depth / s);
    // Measured: 0.18 s at this resolution.
    assert!(depth < 0.5 * s, "a particle reached {depth} m beyond a wall face (the first layer is s/2 behind it)");
    assert_eq!(backend.fluid_particles(), n);
    assert!(all_finite(&backend.snapshot()));
}
