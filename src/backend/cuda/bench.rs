//! Single-GPU scaling benchmark: a dam break (the seed report's setup: a fluid block of 4:2:1
//! lattice sites, as its 400 x 200 x 100 run, in an open-topped tank twice as long and 1.5 times
//! as high; the seed's water: rho0 = 1000, k = 2, mu = 0.35, Müller et al. 2003 kernels, the
//! scene language's default Monaghan 1992 pressure force) at a chosen particle count, timed over
//! a number of steps after a warm-up. Until the experiment runner lands, this is what
//! `experiments/single-gpu-scaling.kdl` would run.

use std::time::Instant;

use serde::Serialize;

use super::{CudaError, CudaSolver};
use crate::backend::{median, Backend, PhaseTimes};
use crate::scene::{
    Boundary, Decomposition, Effects, EquationOfState, Fluid, FluidBlock, Guard, KernelKind, Output, Pressure,
    PressureForm, Scene, StepControl, Tank, TimeStepping, Viscosity,
};

/// One benchmark configuration.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BenchConfig {
    /// Fluid particles wanted (the lattice rounds it).
    pub particles: usize,
    pub kernel: KernelKind,
    /// Kernel support radius over the lattice spacing (seed: 1.74; GPUSPH: 2.6).
    pub radius_over_spacing: f64,
    pub warmup: usize,
    pub steps: usize,
    /// Which effects of the benchmark scene to keep.
    pub effects: EffectSet,
}

/// The effects kept in a benchmark scene (for the effects-cost table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct EffectSet {
    pub gravity: bool,
    pub viscosity: bool,
    pub pressure: bool,
}

impl EffectSet {
    pub const ALL: EffectSet = EffectSet { gravity: true, viscosity: true, pressure: true };

    /// The variants of the effects-cost table: all, each one removed, none.
    pub fn variants() -> [EffectSet; 5] {
        let all = Self::ALL;
        [
            all,
            EffectSet { gravity: false, ..all },
            EffectSet { viscosity: false, ..all },
            EffectSet { pressure: false, ..all },
            EffectSet { gravity: false, viscosity: false, pressure: false },
        ]
    }

    pub fn label(&self) -> String {
        let on: Vec<&str> = [(self.gravity, "gravity"), (self.viscosity, "viscosity"), (self.pressure, "pressure")]
            .iter()
            .filter(|(b, _)| *b)
            .map(|(_, n)| *n)
            .collect();
        if on.is_empty() {
            "none".into()
        } else {
            on.join("+")
        }
    }
}

/// One row of the scaling table.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub device: String,
    /// The enabled effects.
    pub effects: String,
    pub kernel: &'static str,
    pub radius_over_spacing: f64,
    pub particles: usize,
    pub boundary_particles: usize,
    pub steps: usize,
    /// Median wall time of a step, host included \[s\].
    pub step_seconds: f64,
    /// particles / step_seconds.
    pub particle_updates_per_second: f64,
    pub mean_neighbours: f64,
    /// Neighbour pairs evaluated per second: 2 passes (density, force) x particles x neighbours.
    pub interactions_per_second: f64,
    /// Every solver buffer over the fluid particles.
    pub bytes_per_particle: f64,
    /// Fluid buffers and the fluid cell table only, over the fluid particles.
    pub fluid_bytes_per_particle: f64,
    /// Median of each phase (CUDA events) \[s\].
    pub phases: PhaseTimes,
}

/// The benchmark's dam break with about `particles` fluid particles.
pub fn dam_break(particles: usize, kernel: KernelKind, radius_over_spacing: f64) -> Scene {
    let s = 0.01;
    let m = ((particles as f64 / 8.0).cbrt().round() as usize).max(1);
    let lattice = [4 * m, 2 * m, m];
    let extent = lattice.map(|k| k as f64 * s);
    let rest_density = 1000.0;
    let g = 9.81;
    let v_ref = (2.0 * g * extent[2]).sqrt();
    Scene {
        name: format!("dam-break-{}", lattice.iter().product::<usize>()),
        fluid: Fluid {
            rest_density,
            mass: rest_density * (s / 0.9f64).powi(3),
            spacing: s,
            kernel_radius: radius_over_spacing * s,
            stiffness: 2.0,
            viscosity: 0.35,
        },
        kernel,
        blocks: vec![FluidBlock { min: [0.0; 3], max: extent, velocity: [0.0; 3] }],
        boundary: Boundary {
            tank: Some(Tank {
                min: [0.0; 3],
                max: [2.0 * extent[0], extent[1], 1.5 * extent[2]],
                open: [false, false, false, false, false, true],
            }),
            solids: Vec::new(),
            periodic: [false; 3],
            layers: 2,
            wall_friction: 1.0,
        },
        effects: Effects {
            gravity: Some([0.0, 0.0, -g]),
            viscosity: Some(Viscosity::Muller2003 { mu: 0.35 }),
            pressure: Some(Pressure {
                eos: EquationOfState::Linear { stiffness: 2.0 },
                clamp_negative: false,
                form: PressureForm::SeedSymmetric,
            }),
        },
        time: TimeStepping { step: StepControl::Fixed { dt: 1e-4 }, end_time: None, steps: Some(100) },
        decomposition: Decomposition::Slab { axis: 0 },
        output: Output { interval: None, fields: Vec::new(), probe_interval: None },
        probes: Vec::new(),
        guard: Guard { max_density_ratio: 2.0, max_speed: 50.0 * v_ref.max(2f64.sqrt()) },
    }
}

/// Builds the scene on GPU 0, runs `warmup` then `steps` steps with the scene's fixed dt, and
/// reports the median step.
pub fn run(cfg: &BenchConfig) -> Result<BenchRow, CudaError> {
    let mut scene = dam_break(cfg.particles, cfg.kernel, cfg.radius_over_spacing);
    let keep = cfg.effects;
    scene.effects.gravity = scene.effects.gravity.filter(|_| keep.gravity);
    scene.effects.viscosity = scene.effects.viscosity.take().filter(|_| keep.viscosity);
    scene.effects.pressure = scene.effects.pressure.take().filter(|_| keep.pressure);
    let dt = match scene.time.step {
        StepControl::Fixed { dt } => dt,
        StepControl::Cfl { max_dt, .. } => max_dt,
    };
    let mut solver = CudaSolver::new(&scene, 0)?;
    let mut walls = Vec::new();
    let mut phases = Vec::new();
    let mut neighbours = solver.report().mean_neighbours;
    for k in 0..cfg.warmup + cfg.steps {
        let start = Instant::now();
        let report = match solver.try_step(dt)? {
            Ok(r) => r,
            Err(v) => panic!("benchmark scene broke the step guard at step {k}: {v:?}"),
        };
        let wall = start.elapsed().as_secs_f64();
        if k >= cfg.warmup {
            walls.push(wall);
            phases.push(report.times);
            neighbours = report.mean_neighbours;
        }
    }
    let step_seconds = median(walls);
    let n = solver.fluid_particles();
    let fluid_bytes: usize = solver
        .memory()
        .iter()
        .filter(|a| !a.name.starts_with("boundary") && !a.name.starts_with("scan") && a.name != "step scalars")
        .map(|a| a.bytes)
        .sum();
    Ok(BenchRow {
        device: solver.device(),
        effects: keep.label(),
        kernel: cfg.kernel.name(),
        radius_over_spacing: cfg.radius_over_spacing,
        particles: n,
        boundary_particles: solver.boundary_particles(),
        steps: cfg.steps,
        step_seconds,
        particle_updates_per_second: n as f64 / step_seconds,
        mean_neighbours: neighbours,
        interactions_per_second: 2.0 * n as f64 * neighbours / step_seconds,
        bytes_per_particle: solver.bytes_per_particle(),
        fluid_bytes_per_particle: fluid_bytes as f64 / n as f64,
        phases: PhaseTimes::median(&phases),
    })
}

/// The rows as a markdown table.
pub fn markdown(rows: &[BenchRow]) -> String {
    let mut out = String::from(
        "| effects | kernel | r/s | particles | boundary | ms/step | updates/s | neighbours | G interactions/s | B/particle (all) | B/particle (fluid) | hash | blocks | sort | density | force | integrate (ms) |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let ms = |s: f64| format!("{:.3}", s * 1e3);
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.3e} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} | {} | {} | {} |\n",
            r.effects,
            r.kernel,
            r.radius_over_spacing,
            r.particles,
            r.boundary_particles,
            ms(r.step_seconds),
            r.particle_updates_per_second,
            r.mean_neighbours,
            r.interactions_per_second * 1e-9,
            r.bytes_per_particle,
            r.fluid_bytes_per_particle,
            ms(r.phases.hash),
            ms(r.phases.blocks),
            ms(r.phases.sort),
            ms(r.phases.density),
            ms(r.phases.force),
            ms(r.phases.integrate),
        ));
    }
    out
}
