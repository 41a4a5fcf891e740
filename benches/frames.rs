//! What a frame costs to write and to read, and its size: sph's VTU writer (raw appended arrays,
//! zlib blocks compressed in parallel) against vtkio's (inline base64 of serial zlib blocks, what
//! sph wrote before), on a synthetic fluid of N particles (a jittered lattice with flowing
//! velocities and noisy densities, so that the float fields compress as a simulation's do) and on
//! the dam break after 300 CPU steps. Medians of REPEATS (default 5) writes each.
//!
//! `cargo bench --bench frames [-- N...]` (default 1000000 4000000); RAYON_NUM_THREADS sets the
//! threads. reports/vtu-frames records a run.

use std::path::Path;
use std::time::Instant;

use sph::backend::{BackendChoice, Snapshot};
use sph::physics::timestep::StepRule;
use sph::{backend, scene};

#[path = "../crates/sph-solver/src/io/vtu/vtkio_frame.rs"]
mod vtkio_frame;

/// A deterministic value in [0, 1) from `i` and `salt` (a hash, not a generator).
fn noise(i: usize, salt: u64) -> f32 {
    let mut x = (i as u64 ^ salt.rotate_left(17)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    x ^= x >> 29;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 32;
    (x >> 40) as f32 / (1u64 << 24) as f32
}

/// `n` particles on a cubic lattice of spacing 0.01 m, jittered by a tenth of it, moving in a
/// swirl, with densities and pressures near rest.
fn synthetic(n: usize) -> Snapshot {
    let side = (n as f64).cbrt().ceil() as usize;
    let s = 0.01f32;
    let position: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let c = [i % side, (i / side) % side, i / (side * side)];
            std::array::from_fn(|a| (c[a] as f32 + 0.1 * noise(i, a as u64)) * s)
        })
        .collect();
    let velocity = position.iter().map(|p| [p[2] - 0.5, 0.1 * p[0], 0.5 - p[0]]).collect();
    let density: Vec<f32> = (0..n).map(|i| 1000.0 + 5.0 * noise(i, 7)).collect();
    let pressure = density.iter().map(|d| 2.0 * (d - 1000.0)).collect();
    Snapshot {
        position,
        velocity,
        acceleration: vec![[0.0; 3]; n],
        density,
        pressure,
        id: (0..n as u32).collect(),
        neighbours: vec![0; n],
    }
}

/// The dam break after 300 CPU steps and the fields its scene writes.
fn dam_break() -> (Snapshot, Vec<scene::Field>) {
    let scene = scene::load(Path::new("experiments/scenes/dam-break.kdl"), &[]).expect("scene");
    let (mut backend, _) = backend::create(&scene, BackendChoice::Cpu).expect("CPU backend");
    let rule = StepRule::new(&scene);
    let mut report = backend.report();
    for _ in 0..300 {
        report = backend.step(rule.dt(report.max_speed, report.max_accel)).expect("a step");
    }
    (backend.snapshot(), scene.output.fields.clone())
}

/// The median of `repeats` timings of `f` \[ms\].
fn median_ms(repeats: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..repeats)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[repeats / 2]
}

fn measure(label: &str, snapshot: &Snapshot, fields: &[scene::Field], repeats: usize) {
    let dir = tempfile::tempdir().expect("tempdir");
    let n = snapshot.position.len();
    let ours = sph::io::vtu::frame_path(dir.path(), 0);
    let theirs = dir.path().join("vtkio.vtu");
    let write = median_ms(repeats, || {
        sph::io::vtu::write_frame(dir.path(), 0, snapshot, fields).expect("write");
    });
    let read = median_ms(repeats, || {
        sph::io::vtu::read(&ours).expect("read");
    });
    let before = median_ms(repeats, || vtkio_frame::write(&theirs, snapshot, fields, 1));
    let read_before = median_ms(repeats, || {
        sph::io::vtu::read(&theirs).expect("read vtkio's");
    });
    let size = |p: &Path| std::fs::metadata(p).expect("written").len() as f64 / n as f64;
    println!(
        "| {label} | {n} | {write:.1} | {read:.1} | {:.2} | {before:.1} | {read_before:.1} | {:.2} |",
        size(&ours),
        size(&theirs)
    );
}

fn main() {
    let mut sizes: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    if sizes.is_empty() {
        sizes = vec![1_000_000, 4_000_000];
    }
    let repeats = std::env::var("REPEATS").ok().and_then(|r| r.parse().ok()).unwrap_or(5);
    println!("threads: {}, repeats: {repeats}, zlib level 1 both", rayon::current_num_threads());
    println!("| frame | particles | sph write ms | sph read ms | sph B/particle | vtkio write ms | read of vtkio's ms | vtkio B/particle |");
    println!("|---|---|---|---|---|---|---|---|");
    let (dam, fields) = dam_break();
    measure("dam break, 300 steps", &dam, &fields, repeats);
    for n in sizes {
        measure("synthetic", &synthetic(n), &fields, repeats);
    }
}
