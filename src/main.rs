//! `sph`: parse the command line, call the library, map errors to exit codes
//! (2: usage and scene errors, 1: runtime failures).

use std::process::ExitCode;

use clap::Parser;
use sph::cli::{Cli, Command};
use sph::run::{run, RunOptions};
use sph::scene;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Check { scene: path, overrides } => match scene::load(&path, &overrides) {
            Ok(scene) => {
                println!("{}", scene::summary(&scene));
                ExitCode::SUCCESS
            }
            Err(report) => {
                eprintln!("{report:?}");
                ExitCode::from(2)
            }
        },
        Command::Devices => {
            match sph::backend::cuda::probe() {
                Ok(devices) => devices.iter().for_each(|d| println!("{d}")),
                Err(e) => println!("no CUDA GPU: {e}"),
            }
            if let Ok((major, minor)) = sph::backend::cuda::nvrtc::version() {
                println!("NVRTC {major}.{minor}");
            }
            ExitCode::SUCCESS
        }
        Command::Bench { sizes, radius, kernel, steps, effects_cost, out, provenance } => {
            let kernel = match kernel.as_str() {
                "muller2003" => scene::KernelKind::Muller2003,
                "cubic-spline" => scene::KernelKind::CubicSpline,
                "wendland-c2" => scene::KernelKind::WendlandC2,
                other => {
                    eprintln!("sph: error: unknown kernel `{other}` (muller2003, cubic-spline, wendland-c2)");
                    return ExitCode::from(2);
                }
            };
            let opts = sph::bench::BenchOptions { sizes, kernel, radius, steps, effects_cost, provenance };
            match sph::bench::run(&opts, &out) {
                Ok(rows) => {
                    println!("sph bench: {} runs; results in {}", rows.len(), out.display());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("sph: error: {e}");
                    ExitCode::from(1)
                }
            }
        }
        Command::Run { scene: path, backend, steps, until, out, overrides, quiet } => {
            let scene = match scene::load(&path, &overrides) {
                Ok(scene) => scene,
                Err(report) => {
                    eprintln!("{report:?}");
                    return ExitCode::from(2);
                }
            };
            let out = out.unwrap_or_else(|| std::path::Path::new("runs").join(&scene.name));
            let opts =
                RunOptions { backend, steps, until, out, scene_file: path.display().to_string(), progress: !quiet };
            match run(&scene, &opts) {
                Ok(summary) => {
                    println!(
                        "sph: {} on {} ({}): {} particles, {} steps to t = {:.6e} s in {:.2} s: {:.3e} particle-updates/s; results in {}",
                        summary.scene,
                        summary.backend,
                        summary.device,
                        summary.particles,
                        summary.steps,
                        summary.sim_time,
                        summary.wall_seconds,
                        summary.particle_updates_per_second,
                        opts.out.display()
                    );
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("sph: error: {e}");
                    ExitCode::from(e.exit_code() as u8)
                }
            }
        }
    }
}
