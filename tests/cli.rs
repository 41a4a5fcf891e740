//! CLI tests on the real `sph` binary: check, run outputs, exit codes, overrides, the guard.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sph(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sph"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run sph")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sph-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn check_prints_a_summary() {
    let out = sph(&["check", "experiments/scenes/dam-break.kdl"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    for word in ["3200 fluid", "wendland-c2", "neighbours", "pressure:tait", "slab"] {
        assert!(stdout.contains(word), "summary lacks `{word}`:\n{stdout}");
    }
}

#[test]
fn a_bad_scene_exits_2_with_file_line_and_column() {
    let dir = tmp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("bad.kdl");
    std::fs::write(&scene, "fluid spacing=0.01\nblock {\n    min 0 0 0\n    max 1 1 1\n}\nefects {\n}\n").unwrap();
    let out = sph(&["check", scene.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("bad.kdl:6:1"), "no file:line:col in\n{stderr}");
    assert!(stderr.contains("effects"), "no did-you-mean in\n{stderr}");
    let run_dir = dir.join("out");
    let out = sph(&["run", scene.to_str().unwrap(), "--out", run_dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(!run_dir.exists(), "a bad scene wrote output");
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn run_writes_summary_timings_probes_and_frames() {
    let dir = tmp("run");
    let out = sph(&[
        "run",
        "experiments/scenes/collision.kdl",
        "--backend",
        "cpu",
        "--steps",
        "6",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "output.interval=1e-4",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let summary: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))).unwrap();
    for key in [
        "scene",
        "backend",
        "device",
        "ranks",
        "particles",
        "steps",
        "sim_time",
        "wall_seconds",
        "particle_updates_per_second",
        "effects",
        "lost_particles",
        "max_density_error",
        "status",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["status"], "ok");
    assert_eq!(summary["steps"], 6);
    assert_eq!(summary["particles"], 16000);
    assert_eq!(summary["lost_particles"], 0);
    let timings = read(&dir.join("timings.csv"));
    let mut lines = timings.lines();
    let header = lines.next().unwrap();
    for phase in ["hash", "sort", "blocks", "density", "force", "integrate"] {
        assert!(header.split(',').any(|h| h == phase), "timings.csv lacks {phase}: {header}");
    }
    assert_eq!(lines.count(), 6);
    let probes = read(&dir.join("probes.csv"));
    assert_eq!(probes.lines().next().unwrap(), "t,kinetic_energy,density_error");
    assert_eq!(probes.lines().count(), 1 + 1 + 6, "t = 0 and every step");
    let frames: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "vtu"))
        .collect();
    assert!(frames.len() >= 2, "frames: {}", frames.len());
    let vtu = read(&frames[0].path());
    assert!(vtu.contains("UnstructuredGrid") && vtu.contains("format=\"binary\""), "not a binary VTU");
    assert!(read(&dir.join("frames.pvd")).contains("frame_00000.vtu"));
}

#[test]
fn set_overrides_change_the_scene() {
    let out = sph(&[
        "check",
        "experiments/scenes/collision.kdl",
        "--set",
        "fluid.spacing=0.02",
        "--set",
        "fluid.mass=0.008",
        "--set",
        "fluid.kernel-radius=0.04",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("2000 fluid"), "{}", text(&out.stdout));
    let out = sph(&["check", "experiments/scenes/collision.kdl", "--set", "fluid.spacingg=0.02"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--set"), "{}", text(&out.stderr));
}

#[test]
fn a_scene_without_stop_condition_needs_steps_or_until() {
    let dir = tmp("nostop");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("s.kdl");
    std::fs::write(&scene, "fluid spacing=0.01\nblock {\n    min 0 0 0\n    max 0.05 0.05 0.05\n}\n").unwrap();
    let out = sph(&["run", scene.to_str().unwrap(), "--out", dir.join("o").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("--steps"), "{}", text(&out.stderr));
    let out = sph(&["run", scene.to_str().unwrap(), "--until", "0.001", "--out", dir.join("o").to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

#[test]
fn the_step_guard_stops_with_step_particle_and_quantity_and_writes_the_last_good_state() {
    let dir = tmp("guard");
    // A guard bound the impact must break: density may not exceed 1.001 rho0.
    let out = sph(&[
        "run",
        "experiments/scenes/collision.kdl",
        "--set",
        "guard.max-density-ratio=1.001",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("step guard: step ") && stderr.contains("particle ") && stderr.contains("density"),
        "{stderr}"
    );
    let summary: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))).unwrap();
    assert!(summary["status"].as_str().unwrap().contains("density"));
    let last = summary["frames"].as_u64().unwrap();
    assert!(dir.join(format!("frame_{:05}.vtu", last - 1)).exists(), "last good state not written");
}

#[test]
fn cuda_backend_without_a_gpu_is_a_clear_error() {
    let dir = tmp("cuda");
    let out = sph(&[
        "run",
        "experiments/scenes/collision.kdl",
        "--backend",
        "cuda",
        "--steps",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    if out.status.success() {
        // This machine has a GPU: the run must say it used it.
        assert!(text(&out.stdout).contains("cuda"), "{}", text(&out.stdout));
        return;
    }
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("GPU"), "{}", text(&out.stderr));
    let out = sph(&[
        "run",
        "experiments/scenes/collision.kdl",
        "--backend",
        "auto",
        "--steps",
        "1",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    assert!(text(&out.stderr).contains("backend auto: using the CPU"), "{}", text(&out.stderr));
}

#[test]
fn a_scene_whose_initial_state_is_not_finite_never_starts() {
    // Tait with c0 = 1e30: B = rho0 c0^2 / gamma overflows float32, so the pressure at rest (and
    // the initial accelerations) are not finite.
    let dir = tmp("initial");
    let out = sph(&[
        "run",
        "experiments/scenes/dam-break.kdl",
        "--backend",
        "cpu",
        "--steps",
        "3",
        "--set",
        "effects.pressure.sound-speed=1e30",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(stderr.contains("initial state fails the step guard") && stderr.contains("is not finite"), "{stderr}");
    assert!(!dir.exists(), "nothing is written for a state that never starts");
}
