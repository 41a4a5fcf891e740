//! sph-solver: the solver library of sph: KDL scenes, CPU (rayon) and CUDA (NVRTC) solvers, the
//! MPI decomposition, the run driver and its outputs, images and the live view. The experiment
//! runner and reports (polars, plotters) and the `sph` binary are the `sph` crate, which
//! re-exports this one.

/// Solvers behind one trait: CPU (reference) and CUDA.
pub mod backend;
/// The communicator seam: one rank, or MPI (feature `mpi`).
pub mod comm;
/// Domain decomposition: slabs, grids, dynamic balancing, ghosts and migration.
pub mod decomp;
/// SIGINT / SIGTERM: a run stops between steps with its state and summary written.
pub mod interrupt;
/// Run outputs: VTU frames, timings and probes CSV, summary JSON, written whole or not at all.
pub mod io;
/// What the scene and experiment languages share: limits, diagnostics, tables, the structural check.
pub mod lang;
/// Host memory: what the machine gives this process, what a run takes per particle.
pub mod memory;
/// Block hashing, sorting and neighbour-block ranges.
pub mod neighbour;
/// Kernels, equations of state, viscosity, body forces, time-step control.
pub mod physics;
/// Version, build commit and features, scene hashes.
pub mod provenance;
/// Images of the fluid: density volume, ray marching, shading, compositing across ranks.
pub mod render;
/// The run driver.
pub mod run;
/// KDL scenes: parse, validate, typed model, initial lattices.
pub mod scene;
/// `sph view`: the fluid live (or a run replayed) in the web browser, over a local server.
pub mod view;

/// An error that knows its exit status: 2 when the input (command line, scene, experiment,
/// output folder) was refused and nothing ran, 1 when the work itself failed.
pub trait ExitStatus: std::fmt::Display {
    fn exit_code(&self) -> i32;
}
