//! `sph run` under a real `mpiexec` (feature `mpi`; CI installs MPICH): for 1-4 ranks and each
//! decomposition, the run reports the rank count it was started with (an MPICH binary launched
//! by another MPI's mpiexec runs as N separate single-rank processes), conserves particles,
//! checks after every migration that each id is on exactly one rank (`SPH_CHECK_OWNERSHIP=1`),
//! and ends where the single-rank run ends.
//!
//! Tolerance: tests/decomposition.rs compares whole states in-process (decomposed runs stay
//! within the float32 divergence of a one-ulp perturbation, about 1e-5 spacing and 1e-5 of the
//! kinetic energy over 40 steps); here the probes of the last step are compared with 100 times
//! that margin: the front within 1e-3 spacing, the kinetic energy within 1e-3 relative.
#![cfg(feature = "mpi")]

use std::path::{Path, PathBuf};
use std::process::Command;

const STEPS: u64 = 40;

fn mpiexec() -> String {
    std::env::var("SPH_MPIEXEC").unwrap_or_else(|_| "mpiexec.mpich".to_string())
}

/// A shipped scene with a decomposition node, written into `dir`.
fn scene_file(dir: &Path, shipped: &str, decomposition: &str) -> PathBuf {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(shipped)).expect("scene");
    let path = dir.join(format!("{}.kdl", decomposition.replace(|c: char| !c.is_alphanumeric(), "_")));
    std::fs::write(&path, format!("{text}\ndecomposition {decomposition}\n")).expect("writing the scene");
    path
}

struct Run {
    summary: serde_json::Value,
    probe_names: Vec<String>,
    last_probes: Vec<f64>,
}

fn run(ranks: usize, scene: &Path, out: &Path) -> Run {
    let output = Command::new(mpiexec())
        .args(["-n", &ranks.to_string(), env!("CARGO_BIN_EXE_sph"), "run"])
        .arg(scene)
        .args(["--backend", "cpu", "--quiet", "--steps", &STEPS.to_string(), "--out"])
        .arg(out)
        .env("SPH_CHECK_OWNERSHIP", "1")
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap_or_else(|e| panic!("cannot start {}: {e} (install MPICH, or set SPH_MPIEXEC)", mpiexec()));
    assert!(
        output.status.success(),
        "{ranks} ranks, {}: {}\n{}",
        scene.display(),
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("json");
    let probes = std::fs::read_to_string(out.join("probes.csv")).expect("probes.csv");
    let probe_names = probes.lines().next().expect("a header").split(',').map(str::to_string).collect();
    let last = probes.lines().last().expect("a probe row");
    Run { summary, probe_names, last_probes: last.split(',').map(|v| v.parse().expect("a number")).collect() }
}

/// Runs `scene` on 1 and on each of `ranks`, checking conservation, ownership and the end state.
fn check(shipped: &str, decomposition: &str, ranks: &[usize]) -> Vec<serde_json::Value> {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = scene_file(dir.path(), shipped, decomposition);
    let single = run(1, &scene, &dir.path().join("r1"));
    let spacing = single.summary["spacing"].as_f64().unwrap();
    let mut summaries = Vec::new();
    for &r in ranks {
        let what = format!("{shipped} on {r} ranks, decomposition {decomposition}");
        let got = run(r, &scene, &dir.path().join(format!("r{r}")));
        let s = &got.summary;
        assert_eq!(s["ranks"].as_u64(), Some(r as u64), "{what}: the run saw another rank count");
        assert_eq!(s["particles"], single.summary["particles"], "{what}");
        assert_eq!(s["lost_particles"].as_i64(), Some(0), "{what}");
        assert_eq!(s["ownership_checks"].as_u64(), Some(if r > 1 { STEPS } else { 0 }), "{what}");
        assert_eq!(s["steps"].as_u64(), Some(STEPS), "{what}");
        for ((name, a), b) in single.probe_names.iter().zip(&got.last_probes).zip(&single.last_probes) {
            let bound = match name.as_str() {
                // dt follows max |a|, itself a sum in another order.
                "t" => 1e-5 * b.abs(),
                length if length.contains("front") || length.contains("height") => 1e-3 * spacing,
                _ => 1e-3 * b.abs(),
            };
            assert!((a - b).abs() <= bound, "{what}: probe {name}: {a} vs {b} on one rank");
        }
        summaries.push(got.summary);
    }
    summaries
}

#[test]
fn slabs_on_one_to_four_ranks() {
    check("experiments/scenes/dam-break.kdl", r#""slab" axis="x""#, &[2, 3, 4]);
}

#[test]
fn grids_on_two_to_four_ranks() {
    check("experiments/scenes/dam-break.kdl", r#""grid" { ranks 1 1 2 }"#, &[2]);
    check("experiments/scenes/dam-break.kdl", r#""grid" { ranks 3 1 1 }"#, &[3]);
    check("experiments/scenes/dam-break.kdl", r#""grid" { ranks 2 1 2 }"#, &[4]);
    // Chosen by rank count (least cut area; y is periodic): 3 x 1 x 1 on 3, 2 x 1 x 2 on 4.
    for s in check("experiments/scenes/dam-break.kdl", r#""grid""#, &[3, 4]) {
        let placement = s["placement"].as_str().unwrap_or_default();
        assert!(placement.starts_with("ranks 3 x 1 x 1;") || placement.starts_with("ranks 2 x 1 x 2;"), "{placement}");
    }
}

#[test]
fn dynamic_slabs_on_two_to_four_ranks() {
    // A tolerance of 0.1 % makes the cuts move at every interval whatever the machine's load (at
    // the default 10 % a quiet machine measures ~4 % imbalance and keeps them, and nothing migrates).
    let summaries =
        check("experiments/scenes/dam-break.kdl", r#""dynamic" axis="x" interval=5 tolerance=0.001"#, &[2, 3, 4]);
    assert!(summaries.iter().all(|s| s["migrated"].as_u64().unwrap() > 0), "dynamic cuts migrate particles");
}

#[test]
fn colliding_blocks_cross_ranks() {
    let summaries = check("experiments/scenes/collision.kdl", r#""slab" axis="x""#, &[3]);
    assert!(summaries[0]["migrated"].as_u64().unwrap() > 0, "particles cross the cuts");
}

#[test]
fn empty_ranks_finish_under_mpiexec() {
    // Two lattice planes along z over four slabs: two ranks own nothing (their messages are empty).
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = dir.path().join("thin.kdl");
    std::fs::write(
        &scene,
        r#"
        scene "thin"
        fluid spacing=0.01
        block { min 0 0 0; max 0.2 0.2 0.02; }
        boundary { tank { min 0 0 0; max 0.2 0.2 0.2; open "z+"; }; }
        effects { gravity 0 0 -9.81; pressure eos="tait" sound-speed=20 clamp-negative=#true; }
        time steps=40 { cfl 0.25; }
        probes { kinetic-energy "kinetic_energy"; }
        decomposition "slab" axis="z"
        "#,
    )
    .expect("writing the scene");
    let single = run(1, &scene, &dir.path().join("r1"));
    let four = run(4, &scene, &dir.path().join("r4"));
    assert_eq!(four.summary["ranks"].as_u64(), Some(4));
    assert_eq!(four.summary["lost_particles"].as_i64(), Some(0));
    assert_eq!(four.summary["ownership_checks"].as_u64(), Some(STEPS));
    let (a, b) = (four.last_probes[1], single.last_probes[1]);
    assert!((a - b).abs() <= 1e-3 * b.abs(), "kinetic energy {a} on 4 ranks, {b} on one");
    let timings = std::fs::read_to_string(dir.path().join("r4/timings.csv")).expect("timings.csv");
    let header: Vec<&str> = timings.lines().next().unwrap().split(',').collect();
    let owned = header.iter().position(|h| *h == "owned").expect("an owned column");
    let empty = timings.lines().skip(1).filter(|l| l.split(',').nth(owned) == Some("0")).count();
    assert!(empty >= STEPS as usize, "expected empty ranks in timings.csv, found {empty} rows");
}

#[test]
fn the_experiment_runner_launches_ranks_with_mpiexec() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(
        dir.path().join("ranks.kdl"),
        "experiment \"ranks\"\nbox particles=8000 {\n    aspect 2 1 1\n}\nrun backend=\"cpu\" steps=4\nsweep \"ranks\" 1 2 3\n",
    )
    .expect("writing the experiment");
    let output = Command::new(env!("CARGO_BIN_EXE_sph"))
        .args(["exp", "run", "ranks.kdl", "--out", "r", "--mpiexec", &mpiexec()])
        .current_dir(dir.path())
        .output()
        .expect("sph exp run");
    assert!(
        output.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    let rows: Vec<sph::experiment::RunRecord> =
        sph::experiment::results::read(&dir.path().join("r/ranks/results.parquet")).expect("results.parquet");
    let ranks: Vec<u64> = rows.iter().map(|r| r.ranks).collect();
    assert_eq!(ranks, vec![1, 2, 3], "the records hold the rank counts the runs saw");
    assert!(rows.iter().all(|r| r.status == "ok" && r.particles == rows[0].particles));
    assert!(rows[1..].iter().all(|r| r.ghosts.is_some_and(|g| g > 0.0)), "multi-rank runs have ghosts");
}

/// `sph run` under mpiexec with `args` (after the program), one thread per rank.
fn mpi_sph(ranks: usize, args: &[&str]) {
    let output = Command::new(mpiexec())
        .args(["-n", &ranks.to_string(), env!("CARGO_BIN_EXE_sph")])
        .args(args)
        .args(["--backend", "cpu", "--quiet"])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", mpiexec()));
    assert!(output.status.success(), "{ranks} ranks, {args:?}: {}", String::from_utf8_lossy(&output.stderr));
}

/// A checkpoint of 4 ranks (each its part, rank 0 the manifest) resumed under mpiexec on 4
/// ranks ends as the run never stopped, probes byte for byte; resumed on 2 (spread anew), it
/// ends within this file's tolerance of it, with no particle lost.
#[test]
fn a_four_rank_checkpoint_resumes_on_four_exactly_and_on_two() {
    let dir = tempfile::tempdir().expect("tempdir");
    let scene = scene_file(dir.path(), "experiments/scenes/dam-break.kdl", r#""slab" axis="x""#);
    let text = std::fs::read_to_string(&scene)
        .unwrap()
        .replace("probe-interval=", "checkpoint-interval=0.003 probe-interval=");
    std::fs::write(&scene, text).unwrap();
    let path = |name: &str| dir.path().join(name).display().to_string();
    let s = scene.display().to_string();
    mpi_sph(4, &["run", &s, "--steps", "80", "--out", &path("want")]);
    mpi_sph(4, &["run", &s, "--steps", "50", "--out", &path("got")]);
    let copy = Command::new("cp").args(["-r", &path("got"), &path("got2")]).status().unwrap();
    assert!(copy.success());
    std::fs::remove_file(dir.path().join("got2/.sph.lock")).ok();
    mpi_sph(4, &["run", "--resume", &path("got"), "--steps", "80"]);
    let read = |name: &str, file: &str| std::fs::read_to_string(dir.path().join(name).join(file)).unwrap();
    assert_eq!(read("got", "probes.csv"), read("want", "probes.csv"), "resumed on 4 ranks");
    mpi_sph(2, &["run", "--resume", &path("got2"), "--steps", "80"]);
    let summary: serde_json::Value = serde_json::from_str(&read("got2", "summary.json")).unwrap();
    assert_eq!((summary["steps"].as_u64(), summary["lost_particles"].as_i64()), (Some(80), Some(0)));
    assert_eq!(summary["ranks"].as_u64(), Some(2));
    let last = |name: &str| -> Vec<f64> {
        read(name, "probes.csv").lines().last().unwrap().split(',').map(|v| v.parse().unwrap()).collect()
    };
    let (got, want) = (last("got2"), last("want"));
    let ke = read("want", "probes.csv").lines().next().unwrap().split(',').position(|n| n == "kinetic_energy").unwrap();
    assert!((got[ke] - want[ke]).abs() <= 1e-3 * want[ke].abs(), "kinetic energy {} vs {}", got[ke], want[ke]);
}
