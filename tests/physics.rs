//! Physics invariants of the CPU solver: pairwise forces equal and opposite, momentum and
//! particle count conserved for an isolated block, absent effects contributing nothing, density
//! diffusion smoothing density noise; a wave gauge blind to spray.

mod common;

use common::{all_finite, scene, steps, velocity_sum};
use sph::backend::cpu;

/// Two particles at distance 1.3 s along a skew direction, approaching each other.
fn pair_scene(pressure: &str, viscosity: &str, kernel: &str) -> String {
    format!(
        r#"
        fluid spacing=0.01 mass=0.001 kernel-radius=0.0174
        kernel "{kernel}"
        block {{
            min 0 0 0
            max 0.01 0.01 0.01
            velocity 1 0.2 0
        }}
        block {{
            min 0.012 0.004 -0.003
            max 0.022 0.014 0.007
            velocity -1 0 0.3
        }}
        effects {{
            {pressure}
            {viscosity}
        }}
        time steps=1
        "#
    )
}

#[test]
fn pairwise_forces_are_equal_and_opposite() {
    let pressures = ["pressure eos=\"linear\"", "pressure eos=\"tait\" sound-speed=10", ""];
    let viscosities = [
        "viscosity model=\"muller2003\"",
        "viscosity model=\"morris1997\" mu=0.5",
        "viscosity model=\"artificial\" alpha=0.1",
        "",
    ];
    for kernel in ["muller2003", "cubic-spline", "wendland-c2"] {
        for p in pressures {
            for v in viscosities {
                // Artificial viscosity scales with the sound speed: it needs a pressure model.
                if p.is_empty() && (v.is_empty() || v.contains("artificial")) {
                    continue;
                }
                let scene = scene(&pair_scene(p, v, kernel));
                let mut backend = cpu::build(&scene);
                let s = backend.snapshot();
                assert_eq!(s.position.len(), 2);
                let (a, b) = (s.acceleration[0], s.acceleration[1]);
                let mag = a.iter().map(|c| c * c).sum::<f32>().sqrt();
                assert!(mag > 0.0, "{kernel} / {p} / {v}: no force at all");
                for k in 0..3 {
                    // Equal masses: a_i = -a_j up to float32 rounding of the two sums (one term each).
                    assert!((a[k] + b[k]).abs() <= 1e-6 * mag, "{kernel} / {p} / {v}: a = {a:?}, b = {b:?}");
                }
            }
        }
    }
}

const ISOLATED: &str = r#"
    fluid spacing=0.01 mass=0.001 kernel-radius=0.02
    kernel "wendland-c2"
    block {
        min 0 0 0
        max 0.08 0.08 0.08
        velocity 1 0 0
    }
    block {
        min 0.1 0 0.02
        max 0.18 0.08 0.1
        velocity -0.5 0.1 0
    }
    effects {
        pressure eos="tait" sound-speed=20
        viscosity model="muller2003" mu=0.01
    }
    time steps=200 {
        cfl 0.25
    }
"#;

#[test]
fn momentum_and_particle_count_are_conserved_for_an_isolated_block() {
    let scene = scene(ISOLATED);
    let mut backend = cpu::build(&scene);
    let before = backend.snapshot();
    let p0 = velocity_sum(&before.velocity);
    let scale: f64 = before.velocity.iter().map(|v| (v[0].abs() + v[1].abs() + v[2].abs()) as f64).sum();
    steps(&scene, backend.as_mut(), 200);
    let after = backend.snapshot();
    assert!(all_finite(&after));
    let mut ids = after.id.clone();
    ids.sort_unstable();
    assert_eq!(ids, (0..before.id.len() as u32).collect::<Vec<_>>(), "particles lost or duplicated");
    let p1 = velocity_sum(&after.velocity);
    // The pair forces are antisymmetric term by term, so momentum changes only by float32
    // rounding of the per-particle sums: ~1e-7 relative per term, a random walk over steps.
    for k in 0..3 {
        assert!((p1[k] - p0[k]).abs() < 1e-5 * scale, "momentum[{k}]: {} -> {}", p0[k], p1[k]);
    }
    // The blocks did collide: the velocities changed.
    let moved: f64 = before
        .sorted_by_id()
        .velocity
        .iter()
        .zip(&after.sorted_by_id().velocity)
        .map(|(a, b)| (a[0] - b[0]).abs() as f64)
        .sum();
    assert!(moved > 1.0, "no interaction happened ({moved})");
}

#[test]
fn absent_effects_contribute_nothing() {
    // No viscosity node vs viscosity with mu = 0, no gravity vs gravity 0: identical bits.
    let base = ISOLATED.replace("viscosity model=\"muller2003\" mu=0.01", "");
    let zero_mu = ISOLATED.replace("mu=0.01", "mu=0");
    let zero_g = base.replace("effects {", "effects {\n gravity 0 0 0");
    let run = |text: &str| {
        let scene = scene(text);
        let mut backend = cpu::build(&scene);
        steps(&scene, backend.as_mut(), 20);
        backend.snapshot().sorted_by_id()
    };
    let reference = run(&base);
    for (name, text) in [("mu = 0", &zero_mu), ("gravity 0", &zero_g)] {
        let other = run(text);
        assert_eq!(reference.position, other.position, "{name}");
        assert_eq!(reference.velocity, other.velocity, "{name}");
    }
    let with_mu = run(ISOLATED);
    assert_ne!(reference.velocity, with_mu.velocity, "viscosity had no effect at all");
}

#[test]
fn a_cpu_run_is_bit_identical_for_any_thread_count() {
    // Every sum of the CPU backend runs in a fixed order (per-particle loops, fixed-size chunks
    // for the kinetic energy, integer counts), so neither the thread count nor work stealing on
    // a loaded machine changes a bit.
    let scene = common::shipped("experiments/scenes/dam-break.kdl", &[]);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a rayon pool");
        pool.install(|| {
            let mut b = cpu::build(&scene);
            let mut probes = Vec::new();
            for _ in 0..10 {
                steps(&scene, b.as_mut(), 20);
                probes.push(b.probe(&scene.probes));
            }
            (probes, b.snapshot().sorted_by_id())
        })
    };
    let (p1, s1) = run(1);
    for threads in [2, 3] {
        let (p, s) = run(threads);
        let bits = |p: &Vec<Vec<f64>>| p.iter().flatten().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&p), bits(&p1), "probes on {threads} threads against 1");
        assert_eq!(s.position, s1.position, "positions on {threads} threads against 1");
        assert_eq!(s.velocity, s1.velocity, "velocities on {threads} threads against 1");
    }
}

/// The Morris et al. 1997 viscosity is an estimate of nu lap v: summed over the neighbours of a
/// particle inside a uniform lattice (rho = rho0, m = rho0 s^3), it gives 0 for a linear shear
/// v = (z, 0, 0) (by symmetry, to rounding) and nu lap v = (2 nu, 0, 0) for v = (z^2, 0, 0). The
/// lattice sum falls short of it through the 0.01 h^2 that regularises the denominator and the
/// quadrature error of the lattice; with Wendland C2 on a support of 4 spacings it is 1.14 % low
/// (measured), so 3 % leaves room for rounding yet catches a wrong factor, sign or length scale.
#[test]
fn morris_viscosity_is_the_laplacian_of_the_velocity() {
    use sph::physics::kernels::{SmoothingKernel, WendlandC2};
    use sph::physics::viscosity::{Morris1997, Pair, ViscosityModel};
    let (s, rho0, mu) = (0.01f32, 1000.0f32, 0.1f32);
    let support = 4.0 * s;
    let kernel = WendlandC2::new(support);
    let viscosity = Morris1997::new(mu, support);
    let mass = rho0 * s * s * s;
    let accel = |field: &dyn Fn([f32; 3]) -> f32| {
        let xi = [0.0f32; 3];
        let mut a = [0.0f64; 3];
        for i in -5..=5 {
            for j in -5..=5 {
                for k in -5..=5 {
                    let xj = [i as f32 * s, j as f32 * s, k as f32 * s];
                    let xij = [xi[0] - xj[0], xi[1] - xj[1], xi[2] - xj[2]];
                    let r2 = xij[0] * xij[0] + xij[1] * xij[1] + xij[2] * xij[2];
                    if (i, j, k) == (0, 0, 0) || r2 >= support * support {
                        continue;
                    }
                    let pair = Pair {
                        xij,
                        r2,
                        vij: [field(xi) - field(xj), 0.0, 0.0],
                        rho_i: rho0,
                        rho_j: rho0,
                        mass_j: mass,
                        grad_factor: kernel.grad_factor(r2),
                    };
                    let d = viscosity.accel(&pair);
                    (0..3).for_each(|c| a[c] += d[c] as f64);
                }
            }
        }
        a
    };
    let nu = (mu / rho0) as f64;
    let shear = accel(&|x| x[2]);
    assert!(shear.iter().all(|c| c.abs() < 1e-6 * nu), "linear shear: {shear:?}");
    let parabola = accel(&|x| x[2] * x[2]);
    let expected = 2.0 * nu;
    let error = (parabola[0] - expected).abs() / expected;
    println!("Morris 1997 on a lattice, H = 4 s: a_x = {:e}, nu lap v = {expected:e}, error {error:.2e}", parabola[0]);
    assert!(error < 0.03 && parabola[1].abs() < 1e-6 * nu && parabola[2].abs() < 1e-6 * nu, "{parabola:?}");
}

/// `hard_cases::a_block_thrown_through_the_floor` on one CPU rank and summed over 2 and 3 slabs
/// cut across the fall.
#[test]
fn a_block_thrown_through_the_floor_is_counted_as_leaked() {
    use common::hard_cases;
    use sph::backend::{Backend, BackendChoice};
    let scene = hard_cases::a_block_thrown_through_the_floor(&cpu::build_from);
    for ranks in [2, 3] {
        let all = sph::comm::threads::run(ranks, |comm| {
            let (mut d, _) = sph::decomp::Distributed::new(comm, &scene, BackendChoice::Cpu).expect("decomposed");
            steps(&scene, &mut d, 52);
            d.probe(&sph::scene::Probe::WALLS)
        });
        for got in all {
            hard_cases::thrown_block_leaks(&format!("{ranks} slabs"), &got);
        }
    }
}

/// Fluid at rest filling a box periodic on every axis, Tait pressure, no viscosity.
const PERIODIC_BOX: &str = r#"
    scene "periodic-box"
    fluid spacing=0.01 lattice-factor=1 kernel-spacings=2.6
    kernel "wendland-c2"
    block {
        min 0 0 0
        max 0.1 0.1 0.1
    }
    boundary {
        tank {
            min 0 0 0
            max 0.1 0.1 0.1
            open "x-" "x+" "y-" "y+" "z-" "z+"
        }
        periodic "x" "y" "z"
    }
    effects {
        pressure eos="tait" sound-speed=10
    }
    time steps=1 {
        cfl 0.25
    }
"#;

/// The periodic box with its densities perturbed by up to 1 % at random (a fixed sequence), run
/// `n` steps with `density-diffusion delta=DELTA`: the spread (standard deviation) of the
/// densities before and after \[kg/m^3\], and how far their mean moved.
fn perturbed_box(delta: &str, n: usize) -> (f64, f64, f64) {
    let scene = common::scene_with(PERIODIC_BOX, &[&format!("effects.density-diffusion.delta={delta}")]);
    let mut particles = sph::backend::Particles::of_scene(&scene);
    let mut state = 0x9e37_79b9_u32;
    for rho in &mut particles.density {
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        *rho *= 1.0 + 0.01 * ((state >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 2.0;
    }
    let spread = |rho: &[f32]| {
        let mean = rho.iter().map(|&r| r as f64).sum::<f64>() / rho.len() as f64;
        let var = rho.iter().map(|&r| (r as f64 - mean).powi(2)).sum::<f64>() / rho.len() as f64;
        (var.sqrt(), mean)
    };
    let (before, mean_before) = spread(&particles.density);
    let mut backend = cpu::build_from(&scene, particles);
    steps(&scene, backend.as_mut(), n);
    let after = backend.snapshot();
    assert!(all_finite(&after));
    let (spread_after, mean) = spread(&after.density);
    (before, spread_after, mean - mean_before)
}

/// The delta-SPH term (Molteni & Colagrossi 2009) diffuses density noise; the continuity
/// equation alone (delta = 0) turns it into sound. Measured after 40 steps: the spread falls from
/// 5.6 to 4.1 kg/m^3 with delta = 0 and to 0.25 with delta = 0.1. The diffusion itself keeps
/// sum_i ln rho_i (each pair's terms cancel); the mean moves only with the discrete divergence of
/// the motion the noise starts: +1.0 kg/m^3 with delta = 0, +0.10 with delta = 0.1 (the CPU run
/// is the same bits on any thread count: the bounds are twice the measured values).
#[test]
fn density_diffusion_smooths_density_noise() {
    let (before, plain, moved_plain) = perturbed_box("0", 40);
    let (_, diffused, moved_diffused) = perturbed_box("0.1", 40);
    println!(
        "density spread: initial {before:.4}, after 40 steps delta 0: {plain:.4}, delta 0.1: {diffused:.4}; mean \
         moved {moved_plain:e}, {moved_diffused:e} kg/m^3"
    );
    assert!(diffused < 0.1 * before, "delta-SPH left {diffused} of an initial spread of {before} kg/m^3");
    assert!(diffused < 0.15 * plain, "delta 0.1 spread {diffused}, delta 0 spread {plain}");
    assert!(moved_diffused.abs() < 0.2, "delta 0.1: the mean density moved by {moved_diffused} kg/m^3");
    assert!(moved_plain.abs() < 2.0, "delta 0: the mean density moved by {moved_plain} kg/m^3");
}

/// tests/scenes/good/spray-over-water.kdl, as built: a wave gauge (`Probe::WaveGauge`) reads
/// the water's depth, 0.06 m (its top particles at 0.0575 m and half a spacing more), though a
/// sheet of spray crosses its line 6 cm higher, which the highest-particle `water-height` reads
/// (0.13 m). The tolerance is a tenth of a spacing: on this lattice the density's half-rest
/// crossing lies 0.005 spacings below 0.06 m (0.059976 m measured). A gauge whose foot is in the air between
/// water and spray reads 0: the sheet, two particles thick, stays below half the rest density.
#[test]
fn a_wave_gauge_reads_the_water_under_the_spray() {
    use sph::backend::Particles;
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scenes/good/spray-over-water.kdl");
    let scene = sph::scene::load(std::path::Path::new(path), &[]).unwrap_or_else(|e| panic!("{e:?}"));
    let mut backend = cpu::build_from(&scene, Particles::of_scene(&scene));
    let [highest, gauge, above] = backend.probe(&scene.probes)[..] else { panic!("three probes") };
    let spacing = scene.fluid.spacing;
    assert!((highest - 0.13).abs() < 1e-6, "the highest particle reads the spray: {highest}");
    assert!((gauge - 0.06).abs() < 0.1 * spacing, "the gauge reads {gauge} m over 0.06 m of water");
    assert_eq!(above, 0.0, "a gauge with its foot in the air reads dry");
}
