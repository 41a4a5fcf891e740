//! Command-line interface (clap derive): `sph check`, `sph run`.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::backend::BackendChoice;
use crate::scene::Override;

#[derive(Debug, Parser)]
#[command(name = "sph", version, about = "Smoothed Particle Hydrodynamics on CPUs and GPUs, from KDL scene files")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Validate a scene and print a summary (particles, spacing, radius, neighbours, effects...).
    Check {
        scene: PathBuf,
        /// Override a scene property, e.g. `--set fluid.spacing=0.01` (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        overrides: Vec<Override>,
    },
    /// Simulate a scene.
    Run {
        scene: PathBuf,
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
        /// Stop after N steps (replaces the scene's stop conditions).
        #[arg(long, value_name = "N")]
        steps: Option<u64>,
        /// Stop at simulated time T seconds (replaces the scene's stop conditions).
        #[arg(long, value_name = "T")]
        until: Option<f64>,
        /// Output folder (default runs/<scene name>/).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Override a scene property, e.g. `--set fluid.spacing=0.01` (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        overrides: Vec<Override>,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
    },
}
