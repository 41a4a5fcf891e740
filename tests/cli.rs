//! CLI tests on the real `sph` binary: check, run outputs, exit codes, overrides, the guard,
//! the output folder's lock and refusals, provenance, completions, quiet and JSON output.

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
        "leaked_particles",
        "wall_penetration",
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
    let vtu = std::fs::read(frames[0].path()).expect("a frame");
    let vtu = String::from_utf8_lossy(&vtu);
    assert!(
        vtu.contains("UnstructuredGrid") && vtu.contains("<AppendedData encoding=\"raw\">"),
        "not a raw binary VTU"
    );
    assert!(vtu.contains("compressor=\"vtkZLibDataCompressor\""), "not compressed");
    let frame = sph::io::vtu::read(&frames[0].path()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(frame.points.len(), 16000, "every particle in the frame");
    assert!(read(&dir.join("frames.pvd")).contains("frame_00000.vtu"));
    assert!(!dir.join("boundary.vtu").exists(), "the collision has no walls");

    // Provenance: what built the binary, the command, the scene (hashed and copied).
    let scene_text = read(Path::new("experiments/scenes/collision.kdl"));
    assert_eq!(read(&dir.join("scene.kdl")), scene_text, "the scene's copy");
    assert_eq!(summary["scene_sha256"], sph::provenance::sha256_hex(scene_text.as_bytes()));
    assert_eq!(summary["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(summary["commit"], sph::provenance::commit());
    assert!(summary["host"].as_str().is_some_and(|h| !h.is_empty()), "{}", summary["host"]);
    assert_eq!(summary["features"], serde_json::json!(sph::provenance::features()));
    let command: Vec<&str> = summary["command_line"].as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
    assert_eq!(&command[1..4], ["run", "experiments/scenes/collision.kdl", "--backend"], "{command:?}");
    assert!(command.contains(&"output.interval=1e-4"), "{command:?}");
}

/// The `file="..."` entries of a `.pvd` collection.
fn collection_files(pvd: &str) -> Vec<String> {
    pvd.split("file=\"").skip(1).map(|rest| rest.split('"').next().unwrap().to_string()).collect()
}

#[test]
fn frames_show_the_walls_and_the_collection_lists_exactly_the_files_present() {
    let dir = tmp("walls");
    let out = sph(&[
        "run",
        "experiments/scenes/dam-break.kdl",
        "--backend",
        "cpu",
        "--until",
        "0.011",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let pvd = read(&dir.join("frames.pvd"));
    let listed = collection_files(&pvd);
    assert_eq!(listed, ["frame_00000.vtu", "boundary.vtu", "frame_00001.vtu", "boundary.vtu"], "{pvd}");
    let mut present: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".vtu"))
        .collect();
    present.sort();
    let mut unique = listed.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(present, unique, "files present vs listed");
    let scene = sph::scene::load(Path::new("experiments/scenes/dam-break.kdl"), &[]).unwrap();
    let points = |file: &str| {
        let frame = sph::io::vtu::read(&dir.join(file)).unwrap_or_else(|e| panic!("{e}"));
        (frame.points.len() as u64, frame.names().iter().map(|n| n.to_string()).collect::<Vec<_>>())
    };
    assert_eq!(points("boundary.vtu").0, sph::scene::geometry::count_boundary(&scene));
    let (fluid, fields) = points("frame_00001.vtu");
    assert_eq!(fluid, sph::scene::geometry::count_fluid(&scene));
    assert_eq!(fields, ["velocity", "density", "pressure", "id"]);
}

/// `sph run collision --steps N --out dir` with extra arguments.
fn run_collision(dir: &Path, steps: &str, extra: &[&str]) -> Output {
    let mut args = vec!["run", "experiments/scenes/collision.kdl", "--backend", "cpu", "--steps", steps, "--quiet"];
    args.extend(["--out", dir.to_str().unwrap()]);
    args.extend(extra);
    sph(&args)
}

#[test]
fn a_second_run_into_the_same_folder_is_refused_unless_force() {
    let dir = tmp("again");
    let first = run_collision(&dir, "2", &[]);
    assert!(first.status.success(), "{}", text(&first.stderr));
    let before = read(&dir.join("summary.json"));
    let again = run_collision(&dir, "3", &[]);
    assert_eq!(again.status.code(), Some(2), "{}", text(&again.stderr));
    let stderr = text(&again.stderr);
    assert!(
        stderr.contains("earlier run") && stderr.contains("--force") && stderr.contains("summary.json"),
        "{stderr}"
    );
    assert_eq!(read(&dir.join("summary.json")), before, "the refused run wrote nothing");
    std::fs::create_dir_all(dir.join("frame_00007")).unwrap();
    std::fs::write(dir.join("frame_00007/piece_0000.vtu"), "stale").unwrap();
    std::fs::write(dir.join("frame_00007.pvtu"), "stale").unwrap();
    let forced = run_collision(&dir, "3", &["--force"]);
    assert!(forced.status.success(), "{}", text(&forced.stderr));
    let summary: serde_json::Value = serde_json::from_str(&read(&dir.join("summary.json"))).unwrap();
    assert_eq!(summary["steps"], 3);
    assert!(!dir.join("frame_00007").exists() && !dir.join("frame_00007.pvtu").exists(), "stale frames stay");

    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    let foreign = run_collision(&dir, "1", &["--force"]);
    assert_eq!(foreign.status.code(), Some(2));
    assert!(text(&foreign.stderr).contains("notes.txt"), "{}", text(&foreign.stderr));
    assert_eq!(read(&dir.join("notes.txt")), "mine", "--force never removes what sph did not write");
}

#[test]
fn a_concurrent_run_is_refused_naming_the_holder_and_a_dead_holders_lock_is_taken_over() {
    let dir = tmp("concurrent");
    let mut holder = Command::new(env!("CARGO_BIN_EXE_sph"))
        .args(["run", "experiments/scenes/collision.kdl", "--backend", "cpu", "--steps", "1000000", "--quiet"])
        .args(["--out", dir.to_str().unwrap()])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start sph");
    let owner = format!("pid {} on ", holder.id());
    let lock = dir.join(".sph.lock");
    let start = std::time::Instant::now();
    while !std::fs::read_to_string(&lock).is_ok_and(|t| t.contains(&owner)) {
        assert!(start.elapsed().as_secs() < 120, "the first run never took the lock");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let second = run_collision(&dir, "1", &["--force"]);
    holder.kill().expect("stop the first run");
    holder.wait().expect("reap it");
    assert_eq!(second.status.code(), Some(2), "{}", text(&second.stderr));
    let stderr = text(&second.stderr);
    assert!(stderr.contains("in use by another sph run") && stderr.contains(&owner), "{stderr}");

    // The holder died (kill -9) with its lock file in place: the next run takes it over.
    assert!(read(&lock).contains(&owner), "the dead holder's lock file is still there");
    let after = run_collision(&dir, "1", &["--force"]);
    assert!(after.status.success(), "{}", text(&after.stderr));
    assert!(!read(&lock).contains(&owner), "the lock file names the new holder: {}", read(&lock));
}

#[test]
fn version_says_version_commit_and_features() {
    let out = sph(&["--version"]);
    assert!(out.status.success());
    let stdout = text(&out.stdout);
    let features = sph::provenance::features();
    let features = if features.is_empty() { "none".to_string() } else { features.join(",") };
    let expected =
        format!("sph {} (commit {}, features: {features})", env!("CARGO_PKG_VERSION"), sph::provenance::commit());
    assert_eq!(stdout.trim(), expected);
}

#[test]
fn completions_cover_the_subcommands() {
    for shell in ["bash", "zsh", "fish"] {
        let out = sph(&["completions", shell]);
        assert!(out.status.success(), "{shell}: {}", text(&out.stderr));
        let script = text(&out.stdout);
        for word in ["check", "devices", "completions", "force"] {
            assert!(script.contains(word), "{shell} completions lack {word}");
        }
    }
    assert_eq!(sph(&["completions", "tcsh"]).status.code(), Some(2), "an unknown shell is a usage error");
}

#[test]
fn check_json_has_the_summary_figures_and_the_scene() {
    let out = sph(&["check", "experiments/scenes/dam-break.kdl", "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report: serde_json::Value = serde_json::from_str(&text(&out.stdout)).expect("JSON");
    assert_eq!(report["fluid_particles"], 3200);
    assert_eq!(report["neighbours"], sph::scene::expected_neighbours(0.0028575, 0.0074295));
    assert_eq!(report["scene"]["name"], "dam-break");
    assert_eq!(report["warnings"], serde_json::json!([]));
    assert!(report["cfl_bound_dt"].as_f64().is_some_and(|dt| dt > 0.0), "{}", report["cfl_bound_dt"]);
}

#[test]
fn check_warns_when_a_fixed_step_exceeds_the_cfl_bound() {
    let dir = tmp("fixed");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = |dt: &str| {
        let path = dir.join(format!("fixed-{dt}.kdl"));
        let text = read(Path::new("experiments/scenes/dam-break.kdl"))
            .replace("time end=0.25 {\n    cfl 0.25\n}", &format!("time end=0.25 {{\n    fixed dt={dt}\n}}"));
        assert!(text.contains("fixed dt="), "the scene's time node changed");
        std::fs::write(&path, text).unwrap();
        path
    };
    let bound = {
        let out = sph(&["check", "experiments/scenes/dam-break.kdl", "--json"]);
        let report: serde_json::Value = serde_json::from_str(&text(&out.stdout)).unwrap();
        report["cfl_bound_dt"].as_f64().unwrap()
    };
    let above = scene(&format!("{}", bound * 2.0));
    let out = sph(&["check", above.to_str().unwrap()]);
    assert!(out.status.success(), "a warning is no error: {}", text(&out.stderr));
    assert!(text(&out.stderr).contains("warning: the fixed time step"), "{}", text(&out.stderr));
    let out = sph(&["check", above.to_str().unwrap(), "--json"]);
    let report: serde_json::Value = serde_json::from_str(&text(&out.stdout)).unwrap();
    assert!(report["warnings"][0].as_str().unwrap().contains("exceeds the CFL bound"), "{report}");
    let below = scene(&format!("{}", bound / 2.0));
    let out = sph(&["check", below.to_str().unwrap()]);
    assert!(out.status.success());
    assert!(!text(&out.stderr).contains("warning"), "{}", text(&out.stderr));
}

#[test]
fn quiet_prints_nothing_but_errors() {
    let out = sph(&["-q", "check", "experiments/scenes/dam-break.kdl"]);
    assert!(out.status.success());
    assert_eq!((text(&out.stdout), text(&out.stderr)), (String::new(), String::new()));
    let dir = tmp("quiet");
    let out = sph(&["run", "experiments/scenes/collision.kdl", "--steps", "1", "-q", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert_eq!((text(&out.stdout), text(&out.stderr)), (String::new(), String::new()));
    let out = sph(&["run", "experiments/scenes/collision.kdl", "--steps", "1", "-q", "--out", dir.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("earlier run"), "errors still show");
}

#[test]
fn devices_exits_non_zero_without_a_usable_gpu() {
    let out = sph(&["devices", "--json"]);
    let report: serde_json::Value = serde_json::from_str(&text(&out.stdout)).expect("JSON");
    let usable = report["usable"].as_bool().expect("usable");
    assert_eq!(out.status.success(), usable, "{report}");
    let plain = sph(&["devices"]);
    if usable {
        assert!(plain.status.success() && text(&plain.stdout).contains("GPU 0"), "{}", text(&plain.stdout));
    } else {
        assert_eq!(plain.status.code(), Some(1));
        assert!(report["reason"].as_str().is_some_and(|r| !r.is_empty()), "{report}");
        assert!(text(&plain.stderr).contains(report["reason"].as_str().unwrap()), "{}", text(&plain.stderr));
    }
}

#[test]
fn set_overrides_change_the_scene() {
    let out = sph(&["check", "experiments/scenes/collision.kdl", "--set", "fluid.spacing=0.02"]);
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

/// The block of tests/physics.rs `a_block_thrown_through_the_floor_is_counted_as_leaked`, run by
/// `sph run`: summary.json counts the 125 leaked particles, a declared probe samples them into
/// probes.csv, and the run warns.
#[test]
fn summary_and_probes_count_particles_leaked_through_a_wall() {
    let dir = tmp("leaks");
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("s.kdl");
    std::fs::write(
        &scene,
        "fluid spacing=0.01\nblock {\n    min 0 0 0\n    max 0.05 0.05 0.1\n    velocity 0 0 -1\n}\n\
         boundary layers=2 {\n    tank {\n        min 0 0 0\n        max 0.05 0.05 0.2\n        open \"z+\"\n    }\n}\n\
         time steps=52 {\n    fixed dt=0.001\n}\nguard max-density-ratio=100\noutput probe-interval=0.01\n\
         probes {\n    leaked-particles\n}\n",
    )
    .unwrap();
    let out = sph(&["run", scene.to_str().unwrap(), "--backend", "cpu", "--out", dir.join("o").to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("warning: 125 fluid particles ended past the first wall layer"));
    let summary: serde_json::Value = serde_json::from_str(&read(&dir.join("o/summary.json"))).unwrap();
    assert_eq!(summary["leaked_particles"], 125, "{summary}");
    assert!((summary["wall_penetration"].as_f64().unwrap() - 4.7).abs() < 1e-4, "{summary}");
    let probes = read(&dir.join("o/probes.csv"));
    assert_eq!(probes.lines().next(), Some("t,leaked-particles"));
    let counts: Vec<&str> = probes.lines().skip(1).map(|l| l.split(',').nth(1).unwrap()).collect();
    assert_eq!(counts.first(), Some(&"0"), "{probes}");
    assert!(counts.windows(2).all(|w| w[0].parse::<f64>().unwrap() <= w[1].parse::<f64>().unwrap()), "{probes}");
}
