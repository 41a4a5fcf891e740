//! `sph`: parse the command line, call the library, map errors to exit codes
//! (2: usage and scene errors, 1: runtime failures).

use std::process::ExitCode;

use clap::{CommandFactory, Parser};
use sph::cli::{Cli, Command, ExpCommand};
use sph::comm::Communicator;
use sph::experiment;
use sph::render;
use sph::run::{run, RunError, RunOptions};
use sph::scene;

fn main() -> ExitCode {
    let cli = Cli::parse();
    let quiet = cli.quiet;
    match cli.command {
        Command::Check { scene: path, overrides, json } => match scene::load(&path, &overrides) {
            Ok(scene) => {
                if json && !quiet {
                    println!("{}", serde_json::to_string_pretty(&scene::check_report(&scene)).expect("plain data"));
                } else if !quiet {
                    println!("{}", scene::summary(&scene));
                    scene::warnings(&scene).iter().for_each(|w| eprintln!("sph: warning: {w}"));
                }
                ExitCode::SUCCESS
            }
            Err(report) => {
                eprintln!("{report:?}");
                ExitCode::from(2)
            }
        },
        Command::Render { run_dir, scene: scene_path, overrides, out, fps } => {
            let path = match scene_path.map_or_else(|| render::replay::scene_file(&run_dir), Ok) {
                Ok(path) => path,
                Err(e) => return fail(&e, e.exit_code()),
            };
            let scene = match scene::load(&path, &overrides) {
                Ok(scene) => scene,
                Err(report) => {
                    eprintln!("{report:?}");
                    return ExitCode::from(2);
                }
            };
            let out = out.unwrap_or_else(|| run_dir.join("render"));
            match render::replay::replay(&scene, &run_dir, &out, fps) {
                Ok(done) => {
                    let video =
                        done.video.map_or("no MP4 (ffmpeg is not on PATH)".to_string(), |v| v.display().to_string());
                    if !quiet {
                        println!(
                            "sph render: {} frames in {}; {}; {video}",
                            done.frames,
                            out.display(),
                            done.animation.display()
                        );
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => fail(&e, e.exit_code()),
            }
        }
        Command::View(args) => match communicator() {
            Ok(comm) => {
                share_cores(comm.as_ref());
                ExitCode::from(sph::view::main(&args, comm.as_ref(), quiet) as u8)
            }
            Err(e) => fail(e, 1),
        },
        Command::Devices { json } => devices(json, quiet),
        Command::Completions { shell } => {
            clap_complete::generate(shell, &mut Cli::command(), "sph", &mut std::io::stdout());
            ExitCode::SUCCESS
        }
        Command::Exp { command: ExpCommand::Run { experiments, force, quick, profile, mpiexec, out } } => {
            let exe = match std::env::current_exe() {
                Ok(exe) => exe,
                Err(e) => return fail(format!("cannot find this binary to run the points: {e}"), 1),
            };
            let profile = if quick { Some(experiment::spec::QUICK.to_string()) } else { profile };
            let opts = experiment::RunnerOptions { force, profile, mpiexec, out, exe, quiet };
            exp_run(&experiments, &opts)
        }
        Command::Report { dir } => match sph::report::write(&dir) {
            Ok(path) => {
                if !quiet {
                    println!("sph report: {}", path.display());
                }
                ExitCode::SUCCESS
            }
            Err(e) => fail(e, 1),
        },
        Command::Run { scene: path, backend, steps, until, out, overrides, force } => {
            let comm = match communicator() {
                Ok(comm) => comm,
                Err(e) => return fail(e, 1),
            };
            let root = comm.rank() == 0;
            share_cores(comm.as_ref());
            let (scene, scene_text) = match scene::load_with_text(&path, &overrides) {
                Ok(loaded) => loaded,
                Err(report) => {
                    if root {
                        eprintln!("{report:?}");
                    }
                    return ExitCode::from(2);
                }
            };
            let out = out.unwrap_or_else(|| std::path::Path::new("runs").join(&scene.name));
            let opts = RunOptions {
                backend,
                steps,
                until,
                out,
                scene_file: path.display().to_string(),
                scene_text: Some(scene_text),
                command_line: std::env::args().collect(),
                force,
                progress: !quiet,
            };
            match run(&scene, &opts, comm.as_ref()) {
                Ok(summary) => {
                    if root && !quiet {
                        println!(
                            "sph: {} on {} ({}, {} ranks): {} particles, {} steps to t = {:.6e} s in {:.2} s: {:.3e} particle-updates/s; results in {}",
                            summary.scene,
                            summary.backend,
                            summary.device,
                            summary.ranks,
                            summary.particles,
                            summary.steps,
                            summary.sim_time,
                            summary.wall_seconds,
                            summary.particle_updates_per_second,
                            opts.out.display()
                        );
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    if root || matches!(e, RunError::Backend(_)) {
                        eprintln!(
                            "sph: error{}: {e}",
                            if root { String::new() } else { format!(" (rank {})", comm.rank()) }
                        );
                    }
                    ExitCode::from(e.exit_code() as u8)
                }
            }
        }
    }
}

/// Prints `error` as sph's error line and returns exit status `code`.
fn fail(error: impl std::fmt::Display, code: i32) -> ExitCode {
    eprintln!("sph: error: {error}");
    ExitCode::from(code as u8)
}

/// `sph devices`: the GPUs and NVRTC, as lines or JSON; exit 1 when there is no usable GPU (none
/// listed, or NVRTC missing to compile the kernels), saying why.
fn devices(json: bool, quiet: bool) -> ExitCode {
    let devices = sph::backend::cuda::probe();
    let nvrtc = sph::backend::cuda::nvrtc::version();
    let unusable = match (&devices, &nvrtc) {
        (Err(e), _) => Some(format!("no CUDA GPU: {e}")),
        (Ok(d), _) if d.is_empty() => Some("no CUDA GPU: the driver lists none".to_string()),
        (Ok(_), Err(e)) => Some(format!("no usable GPU: NVRTC, which compiles the kernels, is missing: {e}")),
        (Ok(_), Ok(_)) => None,
    };
    let nvrtc = nvrtc.ok().map(|(major, minor)| format!("{major}.{minor}"));
    let devices = devices.unwrap_or_default();
    if json && !quiet {
        let report = serde_json::json!({
            "usable": unusable.is_none(),
            "devices": devices,
            "nvrtc": nvrtc,
            "reason": unusable,
        });
        println!("{}", serde_json::to_string_pretty(&report).expect("plain data"));
    } else if !quiet {
        devices.iter().for_each(|d| println!("{d}"));
        if let Some(v) = &nvrtc {
            println!("NVRTC {v}");
        }
    }
    match unusable {
        None => ExitCode::SUCCESS,
        Some(why) => {
            if !json {
                eprintln!("sph: {why}");
            }
            ExitCode::from(1)
        }
    }
}

/// MPI's world when built with the `mpi` feature (one rank when started without mpiexec),
/// else the single-rank communicator.
fn communicator() -> Result<Box<dyn Communicator>, String> {
    #[cfg(feature = "mpi")]
    {
        sph::comm::mpi::World::init()
            .map(|w| Box::new(w) as Box<dyn Communicator>)
            .ok_or_else(|| "MPI could not be initialised".to_string())
    }
    #[cfg(not(feature = "mpi"))]
    {
        Ok(Box::new(sph::comm::Single))
    }
}

/// Ranks on one host split its cores (unless RAYON_NUM_THREADS says otherwise).
fn share_cores(comm: &dyn Communicator) {
    let node_size = comm.placement().node_size;
    if node_size > 1 && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        // Fails only when the pool exists already (nothing ran on it yet here).
        let _ = rayon::ThreadPoolBuilder::new().num_threads((cores / node_size).max(1)).build_global();
    }
}

/// Loads every experiment first (a bad file, or a profile that none has, stops before anything
/// runs), then runs each (those without the profile are skipped, said so) and writes its report.
/// Exit 2 for a bad experiment or profile, 1 when a run failed or a report could not be written.
fn exp_run(files: &[std::path::PathBuf], opts: &experiment::RunnerOptions) -> ExitCode {
    let mut experiments = Vec::new();
    for f in files {
        match experiment::load(f) {
            Ok(e) => experiments.push(e),
            Err(report) => {
                eprintln!("{report:?}");
                return ExitCode::from(2);
            }
        }
    }
    if let Some(name) = &opts.profile {
        let (with, without): (Vec<_>, Vec<_>) = experiments.into_iter().partition(|e| e.profile(name).is_some());
        let names = |e: &[experiment::Experiment]| {
            let set: std::collections::BTreeSet<&str> =
                e.iter().flat_map(|e| e.profiles.iter().map(|p| p.name.as_str())).collect();
            if set.is_empty() {
                "none".to_string()
            } else {
                set.into_iter().collect::<Vec<_>>().join(", ")
            }
        };
        if with.is_empty() {
            eprintln!("sph: error: no experiment given has a profile `{name}` (profiles: {})", names(&without));
            return ExitCode::from(2);
        }
        for e in without.iter().filter(|_| !opts.quiet) {
            println!("sph exp: {}: no profile `{name}` (has: {}), skipped", e.name, names(std::slice::from_ref(e)));
        }
        experiments = with;
    }
    let mut code = ExitCode::SUCCESS;
    for exp in &experiments {
        let outcome = match experiment::run(exp, opts) {
            Ok(o) => o,
            Err(e) => {
                eprintln!("sph: error: {e}");
                return ExitCode::from(1);
            }
        };
        if !opts.quiet {
            println!(
                "sph exp: {}: {} runs, {} skipped (done), {} failed; results in {}",
                exp.name,
                outcome.ran,
                outcome.skipped,
                outcome.failed,
                outcome.dir.join("results.parquet").display()
            );
        }
        match sph::report::write(&outcome.dir) {
            Ok(path) if !opts.quiet => println!("sph exp: report {}", path.display()),
            Ok(_) => {}
            Err(e) => {
                eprintln!("sph: error: report of {}: {e}", exp.name);
                code = ExitCode::from(1);
            }
        }
        if outcome.failed > 0 {
            code = ExitCode::from(1);
        }
    }
    code
}
