//! sph: Smoothed Particle Hydrodynamics from KDL scene files, on CPUs (rayon) and GPUs. This crate
//! is the experiment runner, the reports and the command line; the solver library it re-exports
//! (`sph_solver`: scenes, backends, decomposition, `sph run`) is crates/sph-solver.

pub use sph_solver::*;

/// Command-line interface definitions.
pub mod cli;
/// Experiments: the experiment language, sweeps, launching runs, run records.
pub mod experiment;
/// Reports: polars tables, plotters figures, markdown.
pub mod report;
