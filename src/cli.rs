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
    /// List CUDA GPUs (name, memory, compute capability) and the NVRTC version.
    Devices,
    /// Single-GPU scaling benchmark (the seed report's Table 1 setting: a dam break with the
    /// seed's water) at several sizes; writes OUT/results.json and OUT/README.md.
    Bench {
        /// Fluid particles, in millions, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "0.1,0.5,1,2,4,8,16,32")]
        sizes: Vec<f64>,
        /// Kernel support radius over the spacing (seed: 1.74; GPUSPH-like: 2.6).
        #[arg(long, default_value_t = 1.74)]
        radius: f64,
        /// Kernel family: muller2003, cubic-spline or wendland-c2.
        #[arg(long, default_value = "muller2003")]
        kernel: String,
        /// Measured steps per size (after 3 warm-up steps); the table quotes medians.
        #[arg(long, default_value_t = 20)]
        steps: usize,
        /// Also run each size with each effect removed and with none (effects cost).
        #[arg(long)]
        effects_cost: bool,
        /// Output folder.
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Provenance written into the report (commit, date, command).
        #[arg(long, default_value = "")]
        provenance: String,
    },
}
