//! Solvers behind one trait: `cpu` (rayon, the reference) and `cuda` (NVRTC kernels).
//!
//! A backend owns the particle state and advances it by leapfrog steps; the run driver
//! (`crate::run`) chooses dt, samples probes, writes frames and timings.

pub mod cpu;
mod create;
pub mod cuda;
pub mod halo;
mod probe;
mod state;
mod timing;

pub use create::{create, create_from, cuda_driver, resume_from, BackendChoice, BackendError};
pub(crate) use probe::{probe_frame, ProbeFrame};
pub use probe::{GaugeLine, Sampled};
pub(crate) use state::accelerations_for;
pub use state::{is_ghost, GuardBounds, GuardViolation, Particles, Quantity, Snapshot, GHOST_BIT};
pub use timing::{median, timed, PhaseTimes, RankStep, StepReport};

use crate::scene::Probe;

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

/// What a CUDA backend's device name says after the GPU when NVIDIA's Multi-Process Service
/// shares it ("NVIDIA H100 80GB HBM3 (GPU 0, MPS)"): ranks on that GPU run their kernels side by
/// side instead of taking turns.
pub const MPS: &str = ", MPS";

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
    fn decomposition(&self) -> Option<halo::DecompState> {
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
