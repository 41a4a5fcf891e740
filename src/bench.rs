//! `sph bench`: the single-GPU scaling and effects-cost tables (seed report Table 1 setting),
//! written as `results.json` (one `BenchRow` per run) and `README.md` beside it. A stopgap until
//! the experiment runner (`sph exp run`) drives the same runs from experiment files.

use std::path::Path;

use crate::backend::cuda::bench::{self, BenchConfig, BenchRow, EffectSet};
use crate::backend::cuda::CudaError;
use crate::scene::KernelKind;

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub sizes: Vec<f64>,
    pub kernel: KernelKind,
    pub radius: f64,
    pub steps: usize,
    pub effects_cost: bool,
    pub provenance: String,
}

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Cuda(#[from] CudaError),
    #[error("cannot write {path}: {source}")]
    Io { path: String, source: std::io::Error },
}

/// Seed report Table 1 (GTX 680, ms per step, million particles/s), for the side-by-side view.
const SEED_TABLE_1: [(f64, f64, f64); 6] = [
    (0.1, 37.83, 2.644),
    (0.5, 207.06, 2.415),
    (1.0, 413.43, 2.419),
    (2.0, 793.22, 2.521),
    (3.0, 1260.19, 2.381),
    (4.0, 1656.91, 2.414),
];

/// Runs every size (and effect variant), printing each row as it completes, and writes the
/// results after every run so an out-of-memory at the largest size keeps the rest.
pub fn run(opts: &BenchOptions, out: &Path) -> Result<Vec<BenchRow>, BenchError> {
    std::fs::create_dir_all(out).map_err(|source| BenchError::Io { path: out.display().to_string(), source })?;
    let variants: Vec<EffectSet> =
        if opts.effects_cost { EffectSet::variants().to_vec() } else { vec![EffectSet::ALL] };
    let mut rows = Vec::new();
    for &size in &opts.sizes {
        for &effects in &variants {
            let cfg = BenchConfig {
                particles: (size * 1e6).round() as usize,
                kernel: opts.kernel,
                radius_over_spacing: opts.radius,
                warmup: 3,
                steps: opts.steps,
                effects,
            };
            match bench::run(&cfg) {
                Ok(row) => {
                    eprint!("{}", bench::markdown(std::slice::from_ref(&row)));
                    rows.push(row);
                    write(opts, out, &rows)?;
                }
                Err(CudaError::OutOfMemory { .. }) if !rows.is_empty() => {
                    eprintln!("sph bench: {size}M particles do not fit; stopping there");
                    return Ok(rows);
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
    Ok(rows)
}

fn write(opts: &BenchOptions, out: &Path, rows: &[BenchRow]) -> Result<(), BenchError> {
    let io = |path: &Path, text: String| {
        std::fs::write(path, text).map_err(|source| BenchError::Io { path: path.display().to_string(), source })
    };
    io(&out.join("results.json"), serde_json::to_string_pretty(rows).expect("rows serialise") + "\n")?;
    let mut md = String::from("# Single-GPU scaling (sph bench)\n\n");
    md.push_str(&format!("Device: {}. {}\n\n", rows[0].device, opts.provenance));
    md.push_str("Scene: the seed report's Table 1 setting, a dam break of 4:2:1 lattice sites with the seed's water (rho0 = 1000, k = 2, mu = 0.35, Müller et al. 2003 kernels, linear EOS with the seed's eq. 6 force, viscosity, gravity, 2 wall layers), ");
    md.push_str(&format!("support {} spacings, fixed dt = 1e-4 s; medians of {} steps after 3 warm-up steps; phase times from CUDA events.\n\n", opts.radius, opts.steps));
    md.push_str(&bench::markdown(rows));
    md.push_str("\n## The seed report's Table 1 beside ours (all effects)\n\n| particles (M) | seed ms/step (GTX 680) | seed updates/s | sph ms/step | sph updates/s | speed-up |\n|---|---|---|---|---|---|\n");
    for (m, ms, mps) in SEED_TABLE_1 {
        let ours = rows.iter().filter(|r| r.effects == EffectSet::ALL.label()).min_by(|a, b| {
            let d = |r: &BenchRow| (r.particles as f64 / 1e6 - m).abs();
            d(a).total_cmp(&d(b))
        });
        if let Some(r) = ours.filter(|r| (r.particles as f64 / 1e6 - m).abs() < 0.2 * m) {
            md.push_str(&format!(
                "| {m} | {ms} | {:.3e} | {:.3} | {:.3e} | {:.0}x |\n",
                mps * 1e6,
                r.step_seconds * 1e3,
                r.particle_updates_per_second,
                ms / (r.step_seconds * 1e3) * (r.particles as f64 / (m * 1e6))
            ));
        }
    }
    io(&out.join("README.md"), md)
}
