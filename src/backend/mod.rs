//! Solvers behind one trait: `cpu` (rayon, the reference) and `cuda` (NVRTC kernels).
//!
//! A backend owns the particle state and advances it by leapfrog steps; the run driver
//! (`crate::run`) chooses dt, samples probes, writes frames and timings.

pub mod cpu;
pub mod cuda;
pub mod halo;

use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};

use crate::scene::geometry::Region;
use crate::scene::{Probe, Scene};

/// Declares `PhaseTimes` from one list of phases: the struct, its names in order and every
/// per-phase operation, so that a phase is added in one place.
macro_rules! phase_times {
    ($($(#[doc = $doc:literal])* $name:ident,)*) => {
        /// Wall time of each phase of one step \[s\].
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, Pod, Zeroable)]
        #[serde(default)]
        pub struct PhaseTimes {
            $($(#[doc = $doc])* pub $name: f64,)*
        }

        impl PhaseTimes {
            /// The phase names, in order: the columns of `timings.csv` and of run records.
            pub const NAMES: &'static [&'static str] = &[$(stringify!($name)),*];

            /// The phase values, in `NAMES` order.
            pub fn values(&self) -> Vec<f64> {
                vec![$(self.$name),*]
            }

            /// Each phase from `value(name)`.
            pub fn from_fn(mut value: impl FnMut(&str) -> f64) -> Self {
                PhaseTimes { $($name: value(stringify!($name)),)* }
            }

            /// The median of each phase over `rows`.
            pub fn median(rows: &[PhaseTimes]) -> PhaseTimes {
                PhaseTimes { $($name: median(rows.iter().map(|t| t.$name).collect()),)* }
            }
        }

        impl std::ops::Add for PhaseTimes {
            type Output = PhaseTimes;

            /// Phase by phase (the halo phases a decomposition measures and the backend's own).
            fn add(self, other: PhaseTimes) -> PhaseTimes {
                PhaseTimes { $($name: self.$name + other.$name,)* }
            }
        }
    };
}

phase_times! {
    /// Block keys of every particle.
    hash,
    /// Sorting by key and reordering the particle arrays.
    sort,
    /// Block list and neighbour-block ranges.
    blocks,
    /// Density and pressure.
    density,
    /// Pressure, viscosity and body forces.
    force,
    /// Kick-drift-kick, reductions and the step guard.
    integrate,
    /// Decomposed runs (dynamic): new cuts from the measured cost (extent and histogram of the
    /// particles along the axis, two reductions over the ranks).
    rebalance,
    /// Decomposed runs: routing every particle held (ghosts and migrants selected, packed per
    /// partner, leavers and old ghosts dropped).
    pack,
    /// Decomposed runs: the packed records to host memory (pinned; CUDA backend).
    d2h,
    /// Decomposed runs: the message round with the partners (sizes, then records).
    mpi,
    /// Decomposed runs: the received records to the device (CUDA backend).
    h2d,
    /// Decomposed runs: the received records appended to the particles held.
    unpack,
}

impl PhaseTimes {
    /// Every phase: the step's time.
    pub fn total(&self) -> f64 {
        self.compute() + self.rebalance + self.exchange()
    }

    /// The solver's own work (no communication): the cost the dynamic decomposition balances.
    pub fn compute(&self) -> f64 {
        self.hash + self.sort + self.blocks + self.density + self.force + self.integrate
    }

    /// The halo exchange of a decomposed run (ghosts and migrants): pack to unpack.
    pub fn exchange(&self) -> f64 {
        self.pack + self.d2h + self.mpi + self.h2d + self.unpack
    }
}

/// The median (mean of the middle two for an even count; 0 for none).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// Measures one phase.
pub fn timed<T>(slot: &mut f64, f: impl FnOnce() -> T) -> T {
    let start = std::time::Instant::now();
    let out = f();
    *slot += start.elapsed().as_secs_f64();
    out
}

/// Reductions over the fluid after a step (or at the start).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StepReport {
    pub times: PhaseTimes,
    /// Largest speed \[m/s\].
    pub max_speed: f64,
    /// Largest acceleration \[m/s^2\].
    pub max_accel: f64,
    /// max (rho - rho0) / rho0 over fluid particles (compression) \[-\].
    pub max_density_error: f64,
    /// Mean number of fluid neighbours per fluid particle (self excluded).
    pub mean_neighbours: f64,
}

/// What the probes need to know of the scene (both backends).
#[derive(Debug, Clone, Copy)]
pub(crate) struct ProbeFrame {
    pub half_spacing: f32,
    /// The up axis (opposite gravity; z without gravity) and its sign.
    pub up: usize,
    pub up_sign: f32,
    /// The floor along the up axis (the tank bottom, else 0) \[m\].
    pub floor: f32,
    /// rho0 \[kg/m^3\].
    pub rest_density: f64,
}

/// What a point probe interpolates (`Probe::PressureAt`, `Probe::VelocityAt`): one sampler on
/// each backend (`cpu::CpuSolver::sample_at`, kernels/probes.cu `sample_at`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sampled {
    Pressure,
    /// The velocity component along this axis.
    Velocity(usize),
}

impl Sampled {
    /// The device sampler's `what`: -1 for the pressure, else the axis.
    pub fn code(self) -> i32 {
        match self {
            Sampled::Pressure => -1,
            Sampled::Velocity(axis) => axis as i32,
        }
    }
}

/// The points where a wave gauge (`Probe::WaveGauge`) samples the density: `count` points
/// `step` apart along axis `up` from `from`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaugeLine {
    pub from: [f32; 3],
    pub up: usize,
    /// Signed distance between points along `up` (half a spacing, up) \[m\].
    pub step: f32,
    pub count: usize,
}

impl GaugeLine {
    pub fn point(&self, k: usize) -> [f32; 3] {
        let mut x = self.from;
        x[self.up] += k as f32 * self.step;
        x
    }
}

impl ProbeFrame {
    /// A wall depth \[m\] in spacings (`Probe::WallPenetration`).
    pub fn in_spacings(&self, depth: f32) -> f64 {
        (depth.max(0.0) / (2.0 * self.half_spacing)) as f64
    }

    /// The points of the wave gauge from `at` up `length` (`Probe::WaveGauge`), half a spacing
    /// apart.
    pub fn gauge_line(&self, at: [f64; 3], length: f64) -> GaugeLine {
        let count = (length / self.half_spacing as f64).floor() as usize + 1;
        GaugeLine { from: at.map(|c| c as f32), up: self.up, step: self.up_sign * self.half_spacing, count }
    }

    /// The water level of a wave gauge from the density at its points
    /// (`Backend::density_along`): the height above the floor where the density first falls
    /// below `threshold` rho0 (linear between the two points around it; NaN counts as below), 0
    /// when it already is at the line's foot, the line's top when it never is \[m\].
    pub fn gauge_level(&self, line: &GaugeLine, density: &[f64], threshold: f64) -> f64 {
        let surface = threshold * self.rest_density;
        let height = |k: f64| (self.up_sign * line.from[self.up] - self.floor) as f64 + k * self.half_spacing as f64;
        match density.iter().position(|&d| d < surface || d.is_nan()) {
            Some(0) => 0.0,
            Some(k) => {
                let (a, b) = (density[k - 1], density[k]);
                let t = if b.is_nan() { 0.0 } else { (a - surface) / (a - b) };
                height((k - 1) as f64 + t)
            }
            None => height(density.len().saturating_sub(1) as f64),
        }
    }
}

pub(crate) fn probe_frame(scene: &crate::scene::Scene) -> ProbeFrame {
    let (up, up_sign) = crate::scene::geometry::up(scene.effects.gravity);
    let floor = match &scene.boundary.tank {
        Some(t) if up_sign > 0.0 => t.min[up],
        Some(t) => -t.max[up],
        None => 0.0,
    };
    ProbeFrame {
        half_spacing: 0.5 * scene.fluid.spacing as f32,
        up,
        up_sign: up_sign as f32,
        floor: floor as f32,
        rest_density: scene.fluid.rest_density,
    }
}

/// A quantity the step guard watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quantity {
    Position,
    Velocity,
    Acceleration,
    Density,
    Speed,
}

impl Quantity {
    pub const ALL: [Quantity; 5] =
        [Quantity::Position, Quantity::Velocity, Quantity::Acceleration, Quantity::Density, Quantity::Speed];

    pub fn name(self) -> &'static str {
        match self {
            Quantity::Position => "position",
            Quantity::Velocity => "velocity",
            Quantity::Acceleration => "acceleration",
            Quantity::Density => "density",
            Quantity::Speed => "speed",
        }
    }
}

/// What the step guard found; the backend has rolled back to the last good state.
#[derive(Debug, Clone, Serialize)]
pub struct GuardViolation {
    /// Particle id (its index in the initial particle order).
    pub particle: u32,
    pub quantity: Quantity,
    pub value: f64,
    /// The bound it broke (NaN for a non-finite value).
    pub limit: f64,
}

/// Why a step did not complete.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// The step guard found a bad value; the backend rolled back to the last good state.
    #[error("the step guard stopped particle {}: {} = {}", .0.particle, .0.quantity.name(), .0.value)]
    Guard(GuardViolation),
    /// The device failed; the backend's state is lost.
    #[error(transparent)]
    Backend(#[from] BackendError),
}

/// Host copy of the fluid state (for frames and tests), in the backend's current order.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    pub position: Vec<[f32; 3]>,
    pub velocity: Vec<[f32; 3]>,
    pub acceleration: Vec<[f32; 3]>,
    pub density: Vec<f32>,
    pub pressure: Vec<f32>,
    pub id: Vec<u32>,
    pub neighbours: Vec<u32>,
}

impl Snapshot {
    /// The snapshot reordered by particle id (for comparing backends or rank counts).
    pub fn sorted_by_id(&self) -> Snapshot {
        let mut order: Vec<usize> = (0..self.id.len()).collect();
        order.sort_unstable_by_key(|&i| self.id[i]);
        self.pick(&order)
    }

    /// The particles that are not ghosts.
    pub fn without_ghosts(&self) -> Snapshot {
        let keep: Vec<usize> = (0..self.id.len()).filter(|&i| !is_ghost(self.id[i])).collect();
        self.pick(&keep)
    }

    /// The particles at `order`, in that order.
    fn pick(&self, order: &[usize]) -> Snapshot {
        let pick3 = |v: &Vec<[f32; 3]>| order.iter().map(|&i| v[i]).collect();
        let pick = |v: &Vec<f32>| order.iter().map(|&i| v[i]).collect();
        Snapshot {
            position: pick3(&self.position),
            velocity: pick3(&self.velocity),
            acceleration: pick3(&self.acceleration),
            density: pick(&self.density),
            pressure: pick(&self.pressure),
            id: order.iter().map(|&i| self.id[i]).collect(),
            neighbours: order.iter().map(|&i| self.neighbours[i]).collect(),
        }
    }
}

/// The step guard's bounds in the f32 the particle state is checked in (CUDA twins:
/// `SPH_MAX_DENSITY`, `SPH_MAX_SPEED2`): a step that exceeds one is rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardBounds {
    /// Largest density \[kg/m^3\].
    pub max_density: f32,
    /// Largest squared speed \[m^2/s^2\].
    pub max_speed2: f32,
}

impl GuardBounds {
    pub fn of(scene: &Scene) -> Self {
        let guard = &scene.guard;
        Self {
            max_density: (guard.max_density_ratio * scene.fluid.rest_density) as f32,
            max_speed2: (guard.max_speed * guard.max_speed) as f32,
        }
    }
}

/// What a CUDA backend's device name says after the GPU when NVIDIA's Multi-Process Service
/// shares it ("NVIDIA H100 80GB HBM3 (GPU 0, MPS)"): ranks on that GPU run their kernels side by
/// side instead of taking turns.
pub const MPS: &str = ", MPS";

/// Bit 31 of a particle id marks a ghost: a copy of a particle another rank owns (`decomp`). A
/// ghost takes part in the density and force sums of the particles near it, and is left out of
/// the reductions, the probes (except `pressure-at`, an interpolation) and the step guard.
pub const GHOST_BIT: u32 = crate::scene::MAX_PARTICLES + 1;

/// Whether a particle id marks a ghost.
pub fn is_ghost(id: u32) -> bool {
    id & GHOST_BIT != 0
}

/// Fluid particles to start from or to load between steps (any order; ids unique; every field
/// one entry per particle, which the backends' constructors assert).
#[derive(Debug, Clone, Default)]
pub struct Particles {
    pub position: Vec<[f32; 3]>,
    pub velocity: Vec<[f32; 3]>,
    /// The accelerations of the last force pass: `Backend::load` uses them for the first half
    /// kick; the constructors compute their own.
    pub acceleration: Vec<[f32; 3]>,
    /// Densities \[kg/m^3\]: with a continuity density (`physics::density`) part of the
    /// state, which the constructors take as given; a summed density is recomputed from the
    /// positions.
    pub density: Vec<f32>,
    pub id: Vec<u32>,
}

impl Particles {
    /// The scene's initial lattice, ids 0..n in lattice order.
    pub fn of_scene(scene: &crate::scene::Scene) -> Self {
        let (position, velocity) = crate::scene::geometry::fluid_particles(scene);
        let id = (0..position.len() as u32).collect();
        Self::at_rest(scene, position, velocity, id)
    }

    /// Particles at the given positions, velocities and ids, without acceleration, at rho0.
    pub fn at_rest(
        scene: &crate::scene::Scene,
        position: Vec<[f32; 3]>,
        velocity: Vec<[f32; 3]>,
        id: Vec<u32>,
    ) -> Self {
        let n = position.len();
        Self {
            position,
            velocity,
            acceleration: vec![[0.0; 3]; n],
            density: vec![scene.fluid.rest_density as f32; n],
            id,
        }
    }

    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Appends particle `i` of `other`.
    pub fn push_from(&mut self, other: &Particles, i: usize) {
        self.position.push(other.position[i]);
        self.velocity.push(other.velocity[i]);
        self.acceleration.push(other.acceleration[i]);
        self.density.push(other.density[i]);
        self.id.push(other.id[i]);
    }

    /// The particles of a snapshot (their positions, velocities, accelerations, densities and
    /// ids).
    pub fn of_snapshot(s: &Snapshot) -> Self {
        Self {
            position: s.position.clone(),
            velocity: s.velocity.clone(),
            acceleration: s.acceleration.clone(),
            density: s.density.clone(),
            id: s.id.clone(),
        }
    }
}

/// One rank's figures of one step (a run without decomposition has one rank).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RankStep {
    pub rank: u32,
    /// Fluid particles the rank owns after the step's migration.
    pub owned: u64,
    /// Ghost particles it received for the step.
    pub ghosts: u64,
    /// Particles it handed to other ranks after the step.
    pub migrated: u64,
    /// Bytes it sent (ghosts and migration).
    pub bytes_sent: u64,
    pub times: PhaseTimes,
    /// Halo time the step did not wait for: the copies and the message round that ran beside
    /// the interior work of an overlapped step (not in `times`) \[s\].
    pub hidden: f64,
    /// Whether every particle id was checked to be on exactly one rank after the migration
    /// (`SPH_CHECK_OWNERSHIP=1`).
    pub ownership_checked: bool,
}

/// A solver.
pub trait Backend {
    /// "cpu" or "cuda".
    fn name(&self) -> &'static str;
    /// The device it runs on, in words.
    fn device(&self) -> String;
    /// Fluid particles simulated.
    fn fluid_particles(&self) -> usize;
    /// Boundary particles.
    fn boundary_particles(&self) -> usize;
    /// The reductions of the current state (after construction: of the initial state, with its
    /// accelerations computed).
    fn report(&self) -> StepReport;
    /// Advances one leapfrog step of `dt` \[s\]. On a guard violation the state is rolled back
    /// to the last good one and the violation returned; a device failure is returned as such.
    fn step(&mut self, dt: f64) -> Result<StepReport, StepError>;
    /// The step guard on the current state (the initial one before the first step: a scene
    /// whose state at rest is already not finite or beyond the bounds never starts).
    fn check_state(&mut self) -> Result<Option<GuardViolation>, BackendError>;
    /// Samples the probes, in order.
    fn probe(&mut self, probes: &[Probe]) -> Vec<f64>;
    /// The SPH density at each point of `line` as the summation density pass computes it: the
    /// fluid particles (m W) and the boundary particles (Psi_b W) around it \[kg/m^3\].
    fn density_along(&mut self, line: &GaugeLine) -> Vec<f64>;
    /// Host copy of the fluid state.
    fn snapshot(&mut self) -> Snapshot;
    /// Host copy of the fluid positions alone (what an image needs), in `snapshot`'s order.
    fn positions(&mut self) -> Vec<[f32; 3]> {
        self.snapshot().position
    }
    /// The fluid positions on the GPU the backend runs on one rank, for a renderer on that GPU
    /// (`None`: on the CPU, or spread over ranks).
    fn device_positions(&mut self) -> Option<Result<cuda::DevicePositions<'_>, cuda::CudaError>> {
        None
    }
    /// Device bytes per fluid particle, every buffer counted (GPU backends).
    fn bytes_per_particle(&self) -> Option<f64> {
        None
    }
    /// The cuts between the ranks' subdomains (`None` on one rank).
    fn layout(&self) -> Option<&halo::Layout> {
        None
    }
    /// What a checkpoint keeps of the decomposition (`None` on one rank).
    fn decomposition(&self) -> Option<crate::decomp::DecompState> {
        None
    }
    /// Each rank's figures of the last step.
    fn ranks(&self) -> Vec<RankStep> {
        let owned = self.fluid_particles() as u64;
        vec![RankStep { owned, times: self.report().times, ..RankStep::default() }]
    }
}

/// A solver of one rank's particles (CPU or CUDA): what a decomposition (`decomp`) drives
/// between steps, on the backend's own memory.
pub trait LocalBackend: Backend {
    /// Between steps: routes every particle held by `route` (see
    /// `halo`): ghosts of the last step and leavers outside this rank's halo are dropped, the
    /// records of every partner packed into the outbox. Until `unpack` the state is valid for
    /// `staging` and `unpack` only.
    fn route(&mut self, route: &halo::Route) -> Result<halo::Routed, BackendError>;
    /// Starts the step of `dt` that follows `route`: with an `interior`, the particles no halo
    /// record reaches are computed while the records travel (the CUDA backend queues them when
    /// `staging` has sized its buffers); without one, everything waits for `end_step`.
    fn begin_step(&mut self, dt: f64, interior: Option<halo::Interior>);
    /// Ends the step `begin_step` started, after `unpack` (as `Backend::step`).
    fn end_step(&mut self) -> Result<StepReport, StepError>;
    /// The records of the last `route`, partner after partner, in host memory (the CUDA
    /// backend copies them to pinned memory: phase `d2h`), and host memory for `incoming`
    /// records to receive, in the layout of the scene's effects.
    fn staging(&mut self, incoming: usize) -> Result<halo::Staging<'_>, BackendError>;
    /// Appends the first `len` inbox records after the particles `route` kept: owned ones, and
    /// ghosts (`GHOST_BIT`). The next step starts with their accelerations; densities and
    /// neighbour counts are those of that step.
    fn unpack(&mut self, len: usize) -> Result<(), BackendError>;
    /// The halo phases the backend measured since the last call (`pack`, `d2h`, `h2d`, `unpack`).
    fn take_halo_times(&mut self) -> halo::HaloTimes;
    /// Replaces the boundary particles (positions and lattice cell volumes,
    /// `geometry::boundary_samples_in`): a rank holds those within its reach.
    fn set_boundary(&mut self, position: Vec<[f32; 3]>, volume: Vec<f32>) -> Result<(), BackendError>;
    /// The smallest and largest finite coordinate along `axis` of the owned particles
    /// (+infinity, -infinity without any): the dynamic decomposition's range.
    fn extent(&mut self, axis: usize) -> Result<(f64, f64), BackendError>;
    /// Owned particles per bin of `bins` equal bins over [lo, hi] along `axis` (coordinates
    /// outside fall into the end bins; non-finite ones are left out).
    fn histogram(&mut self, axis: usize, lo: f64, hi: f64, bins: usize) -> Result<Vec<f64>, BackendError>;
    /// Replaces the accelerations the constructor computed with those of a checkpoint (`id`:
    /// the particles' ids, `acceleration`: theirs, any order; ghost bits ignored): the first
    /// half kick of a resumed run is that of the run it continues, whose last force pass saw
    /// the half-step velocities.
    fn restore_accelerations(&mut self, id: &[u32], acceleration: &[[f32; 3]]) -> Result<(), BackendError>;
}

/// The accelerations of `from_id` / `from` in the order of `ids` (ghost bits ignored on both),
/// for `LocalBackend::restore_accelerations`.
pub(crate) fn accelerations_for(
    ids: impl Iterator<Item = u32>,
    from_id: &[u32],
    from: &[[f32; 3]],
) -> Result<Vec<[f32; 3]>, BackendError> {
    let index: std::collections::HashMap<u32, usize> =
        from_id.iter().enumerate().map(|(i, &id)| (id & !GHOST_BIT, i)).collect();
    ids.map(|id| {
        index.get(&(id & !GHOST_BIT)).map(|&i| from[i]).ok_or_else(|| {
            BackendError::Resume(format!("particle {} has no acceleration in the checkpoint", id & !GHOST_BIT))
        })
    })
    .collect()
}

/// Which backend the user asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendChoice {
    /// CUDA when a GPU is usable, else the CPU (and say so).
    Auto,
    Cpu,
    Cuda,
}

/// A backend could not be created.
#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("--backend cuda: no usable GPU: {0}")]
    NoGpu(String),
    #[error("the CUDA backend failed: {0}")]
    Cuda(#[from] cuda::CudaError),
    #[error("rank {0}'s backend failed (its own error says why); every rank stops")]
    RankFailed(usize),
    #[error("decomposition: {0}")]
    Decomposition(String),
    #[error("resuming: {0}")]
    Resume(String),
    #[error(
        "the CPU backend needs {particles} particles x {} B = {} of memory, but only {} is available; \
         use a larger spacing, or a GPU (--backend cuda keeps the particles on the device)",
        crate::scene::BYTES_PER_PARTICLE,
        crate::scene::bytes(*needed as f64),
        crate::scene::bytes(*available as f64)
    )]
    HostMemory { particles: u64, needed: u64, available: u64 },
}

/// The CPU backend's working set (`scene::BYTES_PER_PARTICLE` per fluid and boundary particle)
/// against `available` bytes of host memory (no check when unknown).
fn cpu_fits(particles: u64, available: Option<u64>) -> Result<(), BackendError> {
    let needed = particles * crate::scene::BYTES_PER_PARTICLE;
    match available {
        Some(available) if needed > available => Err(BackendError::HostMemory { particles, needed, available }),
        _ => Ok(()),
    }
}

/// Whether a CUDA GPU is usable (driver and NVRTC load, at least one device), and if not, why.
pub fn cuda_driver() -> Result<(), String> {
    cuda::require_libraries().and_then(|()| cuda::probe().map(|_| ())).map_err(|e| e.to_string())
}

/// Creates the backend with the scene's initial particles on GPU 0 (see `create_from`).
pub fn create(
    scene: &crate::scene::Scene,
    choice: BackendChoice,
) -> Result<(Box<dyn LocalBackend>, Option<String>), BackendError> {
    create_from(scene, choice, Particles::of_scene(scene), Region::ALL, 0)
}

/// `create_from` with the particles of a checkpoint, whose accelerations (those of the run's
/// last force pass) replace the ones the constructor computes.
pub fn resume_from(
    scene: &crate::scene::Scene,
    choice: BackendChoice,
    particles: Particles,
    boundary: Region,
    gpu: usize,
) -> Result<(Box<dyn LocalBackend>, Option<String>), BackendError> {
    let (id, acceleration) = (particles.id.clone(), particles.acceleration.clone());
    let (mut backend, note) = create_from(scene, choice, particles, boundary, gpu)?;
    backend.restore_accelerations(&id, &acceleration)?;
    Ok((backend, note))
}

/// Creates the backend with the given fluid particles and the boundary particles in `boundary`;
/// a CUDA backend runs on GPU `gpu` modulo the number of GPUs. The note says what `auto` chose
/// and why. On a machine with a usable GPU, a CUDA failure (compile, out of memory) is an error,
/// never a silent CPU fallback.
pub fn create_from(
    scene: &crate::scene::Scene,
    choice: BackendChoice,
    particles: Particles,
    boundary: Region,
    gpu: usize,
) -> Result<(Box<dyn LocalBackend>, Option<String>), BackendError> {
    let on_gpu = |particles| -> Result<Box<dyn LocalBackend>, BackendError> {
        let count = cuda::probe().map_err(|e| BackendError::NoGpu(e.to_string()))?.len();
        Ok(cuda::build_in(scene, particles, boundary, gpu % count.max(1))?)
    };
    let on_cpu = |particles: Particles| -> Result<Box<dyn LocalBackend>, BackendError> {
        let count = particles.len() as u64 + crate::scene::geometry::count_boundary_in(scene, &boundary);
        cpu_fits(count, crate::scene::mem_available())?;
        Ok(cpu::build_in(scene, particles, boundary))
    };
    match choice {
        BackendChoice::Cpu => Ok((on_cpu(particles)?, None)),
        BackendChoice::Cuda => match cuda_driver() {
            Err(why) => Err(BackendError::NoGpu(why)),
            Ok(()) => Ok((on_gpu(particles)?, None)),
        },
        BackendChoice::Auto => match cuda_driver() {
            Err(why) => Ok((on_cpu(particles)?, Some(format!("backend auto: using the CPU ({why})")))),
            Ok(()) => Ok((on_gpu(particles)?, Some("backend auto: using the GPU".to_string()))),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A gauge from a floor at 0.1 m, spacing 0.02 (points 0.01 m apart), rho0 1000: the level
    /// lies between the last point at or above rho0 / 2 and the first below, linearly; a dry foot
    /// reads 0, a line never below reads its top, a NaN counts as below; gravity along +x puts
    /// the floor at the tank's upper x face and the line runs down.
    #[test]
    fn a_gauge_level_is_the_first_crossing_of_half_the_rest_density() {
        let frame = ProbeFrame { half_spacing: 0.01, up: 2, up_sign: 1.0, floor: 0.1, rest_density: 1000.0 };
        let line = frame.gauge_line([0.5, 0.5, 0.1], 0.05);
        assert_eq!((line.count, line.step), (6, 0.01));
        assert!((line.point(5)[2] - 0.15).abs() < 1e-6);
        let level = |d: &[f64]| frame.gauge_level(&line, d, 0.5);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-7;
        assert!(close(level(&[1000.0, 900.0, 600.0, 400.0, 0.0, 700.0]), 0.025), "crossing at 2.5 points");
        assert_eq!(level(&[100.0, 900.0, 900.0, 900.0, 0.0, 0.0]), 0.0, "dry at the foot");
        assert!(close(level(&[1000.0; 6]), 0.05), "full to the top");
        assert!(
            close(level(&[1000.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]), 0.0),
            "NaN is below: the crossing at the first point"
        );
        let down = ProbeFrame { up: 0, up_sign: -1.0, floor: -1.0, ..frame };
        let line = down.gauge_line([1.0, 0.5, 0.5], 0.05);
        assert_eq!(line.step, -0.01);
        assert!(close(down.gauge_level(&line, &[1000.0, 1000.0, 0.0, 0.0, 0.0, 0.0], 0.5), 0.015));
    }

    #[test]
    fn the_cpu_backend_refuses_what_the_host_cannot_hold() {
        let per = crate::scene::BYTES_PER_PARTICLE;
        assert!(cpu_fits(1000, Some(1000 * per)).is_ok());
        assert!(cpu_fits(1000, None).is_ok());
        let e = cpu_fits(1001, Some(1000 * per)).expect_err("one particle too many");
        let text = e.to_string();
        assert!(text.contains("1001 particles x 256 B = 250.2 KiB"), "{text}");
        assert!(text.contains("only 250.0 KiB is available") && text.contains("--backend cuda"), "{text}");
    }
}
