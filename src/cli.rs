//! Command-line interface (clap derive): `sph check`, `sph run`, `sph render`, `sph view`,
//! `sph devices`, `sph exp run`, `sph report`, `sph completions`.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::backend::BackendChoice;
use crate::scene::Override;

#[derive(Debug, Parser)]
#[command(
    name = "sph",
    version = crate::provenance::LONG_VERSION,
    about = "Smoothed Particle Hydrodynamics on CPUs and GPUs, from KDL scene files"
)]
pub struct Cli {
    /// Print nothing but errors.
    #[arg(long, short, global = true)]
    pub quiet: bool,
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
        /// Print the summary, the warnings and the validated scene as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Simulate a scene, or go on with a run from its newest checkpoint (`--resume DIR`).
    Run {
        #[arg(required_unless_present = "resume")]
        scene: Option<PathBuf>,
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
        /// Replace the outputs of an earlier run in the output folder (only files sph writes are
        /// removed; a folder holding anything else is refused).
        #[arg(long)]
        force: bool,
        /// Go on with the run in DIR from its newest complete checkpoint, appending to its
        /// outputs: the scene is DIR/scene.kdl with the run's --set (or SCENE with yours, which
        /// must give the same scene); its --steps / --until unless you give them.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "force"])]
        resume: Option<PathBuf>,
    },
    /// List CUDA GPUs (name, memory, compute capability) and the NVRTC version; exits 1 when
    /// there is no usable GPU.
    Devices {
        /// Print the list as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print a shell completion script, e.g. `sph completions bash > ~/.local/share/bash-completion/completions/sph`.
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Render the saved frames of a run (`frames.pvd`): `render_NNNNN.png`, an animated PNG and,
    /// with ffmpeg on PATH, an MP4.
    Render {
        /// The run's output folder (with frames.pvd and summary.json).
        run_dir: PathBuf,
        /// The scene (default: the scene file named in RUN_DIR/summary.json).
        #[arg(long, value_name = "SCENE.kdl")]
        scene: Option<PathBuf>,
        /// Override a scene property, e.g. `--set render.mode=diffuse` or `--set render.size=640,360`
        /// (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        overrides: Vec<Override>,
        /// Output folder (default RUN_DIR/render).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Frames per second of the animation.
        #[arg(long, default_value_t = 25.0)]
        fps: f64,
        /// Where to render: on the GPU when one is usable (auto), or on the given one.
        #[arg(long, value_enum, default_value = "auto")]
        backend: BackendChoice,
    },
    /// Show a scene live in the web browser (`sph view SCENE.kdl`: simulated, with pause, step and
    /// parameter changes), or replay a finished run's frames (`sph view RUN_DIR`); serves
    /// http://127.0.0.1:PORT/.
    View(crate::view::ViewArgs),
    /// Run experiments (`experiments/*.kdl`): every point of every sweep, one row per run in
    /// OUT/<experiment>/results.parquet, then the report.
    Exp {
        #[command(subcommand)]
        command: ExpCommand,
    },
    /// Write OUT/<experiment>/report.md (tables, figures) from its results.parquet.
    Report {
        /// The report folder, e.g. reports/accuracy-cost.
        dir: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
pub enum ExpCommand {
    /// Run experiment files; points already done (same settings) are skipped.
    Run {
        #[arg(required = true, value_name = "EXP.kdl")]
        experiments: Vec<PathBuf>,
        /// Re-run points already done.
        #[arg(long)]
        force: bool,
        /// Run each experiment's `quick` profile (into OUT/<experiment>-quick): `--profile quick`.
        #[arg(long, conflicts_with = "profile")]
        quick: bool,
        /// Run each experiment's profile NAME (into OUT/<experiment>-NAME); experiments
        /// without it are skipped.
        #[arg(long, value_name = "NAME")]
        profile: Option<String>,
        /// MPI launcher for points with more than one rank (default: `mpiexec.mpich`, else
        /// `mpiexec`, on PATH).
        #[arg(long, value_name = "PATH")]
        mpiexec: Option<PathBuf>,
        /// Reports folder.
        #[arg(long, value_name = "DIR", default_value = "reports")]
        out: PathBuf,
        /// List the runs it would start (point, repeat, command line) and the runs already done,
        /// and run nothing, write nothing.
        #[arg(long)]
        dry_run: bool,
        /// Keep the folder of every run (OUT/<experiment>/runs/<point>-<repeat>: its timings.csv
        /// with a row per step and rank, probes.csv, summary.json, log), not only of the failed
        /// ones.
        #[arg(long)]
        keep_runs: bool,
    },
}
