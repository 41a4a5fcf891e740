//! Experiments end to end: diagnostics of bad experiment files, sweep expansion, the runner on
//! the real binary (skip-done and `--force`, a failed point recorded while the rest go on, the
//! multi-rank path through a stand-in `mpiexec`), and every shipped experiment's quick profile
//! on the CPU with its report, tables and figures checked against `results.parquet`.
//!
//! Every `tests/experiments/bad/*.kdl` starts with `// expect: LINE:COL TEXT`, as the bad scenes.

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::Command;

mod common;

use common::diagnostics::{check_all_expected, check_generated_reference, render};
use sph::experiment::results as frame;
use sph::experiment::{self, spec, sweep, RunRecord};
use sph::report::table;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn bad_experiments_fail_with_the_expected_diagnostic() {
    check_all_expected(&root().join("tests/experiments/bad"), 15, experiment::load);
}

#[test]
fn shipped_experiments_load() {
    let mut n = 0;
    for entry in std::fs::read_dir(root().join("experiments")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "kdl") {
            let exp = experiment::load(&path).unwrap_or_else(|e| panic!("{}: {}", path.display(), render(&e)));
            assert!(exp.profile("quick").is_some(), "{} has no quick profile", path.display());
            n += 1;
        }
    }
    assert!(n >= 8, "the eight experiments of issue 5, found {n}");
}

const TINY: &str = r#"
experiment "tiny"
box particles=1000 {
    aspect 1 1 1
}
run backend="cpu" steps=2 warmup=1 repeats=2
sweep "particles" 1000 8000
sweep "effects" {
    point "all"
    point "no viscosity" without="effects.viscosity" effects.pressure.stiffness=3
}
table "t" columns="particles step_seconds"
plot "p" x="particles" y="step_seconds" series="sweep.effects" log-x=#true
profile "quick" {
    run steps=1
    sweep "particles" 512
}
profile "cpu" {
    description "One thread per run."
    run threads=1 repeats=1
    sweep "particles" 1000
}
"#;

/// A problem in a full sweep that profiles keep is one diagnostic, not one per profile.
#[test]
fn a_bad_setting_is_reported_once() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = TINY.replace("effects.pressure.stiffness=3", "effects.pressure.stifness=3");
    let bad = format!("{bad}profile \"other\" {{\n    run steps=1\n}}\n");
    std::fs::write(tmp.path().join("bad.kdl"), bad).unwrap();
    let rendered = render(&experiment::load(&tmp.path().join("bad.kdl")).expect_err("a misspelt path"));
    assert_eq!(rendered.matches("this setting").count(), 1, "{rendered}");
}

#[test]
fn sweeps_expand_to_the_product_in_order() {
    let exp = spec::parse(Path::new("tiny.kdl"), TINY).unwrap_or_else(|e| panic!("{}", render(&e)));
    let points = sweep::points(&exp, None);
    let labels: Vec<&str> = points.iter().map(|p| p.label.as_str()).collect();
    assert_eq!(
        labels,
        [
            "particles=1000, effects=all",
            "particles=1000, effects=no viscosity",
            "particles=8000, effects=all",
            "particles=8000, effects=no viscosity",
        ]
    );
    assert_eq!(points[3].particles, Some(8000));
    assert_eq!(points[3].without, ["effects.viscosity"]);
    assert_eq!(points[3].overrides.len(), 1);
    assert_eq!(points[3].overrides[0].to_string(), "effects.pressure.stiffness=3");
    assert!(points[2].overrides.is_empty());
    assert_eq!(points.iter().map(|p| p.index).collect::<Vec<_>>(), [0, 1, 2, 3]);
    let quick = sweep::points(&exp, Some("quick"));
    assert_eq!(quick.len(), 2, "quick replaces the particles sweep, keeps the effects sweep");
    assert!(quick.iter().all(|p| p.particles == Some(512) && p.run.steps == Some(1) && p.run.warmup == 1));
    assert_ne!(points[0].settings(), points[2].settings());
}

#[test]
fn point_scene_removes_nodes_and_frames() {
    let exp = experiment::load(&root().join("experiments/accuracy-cost.kdl")).unwrap();
    let point = &sweep::points(&exp, Some("quick"))[0];
    let text = experiment::runner::scene_text(&exp, point).unwrap();
    assert!(!text.contains("interval=0.01"), "frames are off:\n{text}");
    assert!(text.contains("probe-interval"), "probes stay:\n{text}");
    let exp = spec::parse(Path::new("tiny.kdl"), TINY).unwrap();
    let point = &sweep::points(&exp, None)[1];
    let text = experiment::runner::scene_text(&exp, point).unwrap();
    assert!(!text.contains("viscosity"), "{text}");
    let scene = sph::scene::parse_str("p", "p.kdl", &text, &point.overrides).unwrap();
    assert_eq!(sph::backend::Particles::of_scene(&scene).position.len(), 1000, "10 x 10 x 10 lattice sites");
    assert!(scene.effects.viscosity.is_none() && scene.effects.gravity.is_some());
}

fn sph(args: &[&str], dir: &Path) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sph")).args(args).current_dir(dir).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn records(dir: &Path) -> Vec<RunRecord> {
    frame::read(&dir.join("results.parquet")).unwrap()
}

/// TINY's quick profile run into `r/` of a new folder: the folder and the report's.
fn tiny_quick() -> (tempfile::TempDir, std::path::PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("tiny.kdl"), TINY).unwrap();
    let (ok, out, err) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r"], tmp.path());
    assert!(ok && out.contains("4 runs, 0 skipped"), "{out}\n{err}");
    let dir = tmp.path().join("r/tiny-quick");
    (tmp, dir)
}

#[test]
fn reruns_skip_points_done_and_force_reruns_them() {
    let (tmp, dir) = tiny_quick();
    let first = records(&dir);
    assert_eq!(first.len(), 4);
    assert!(
        first.iter().all(|r| r.status == "ok" && r.particles == 512 && r.measured == 1 && r.steps == 2),
        "{first:#?}"
    );
    assert!(!dir.join("runs").join("0-0").exists(), "successful run folders are removed");
    let (ok, out, _) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r"], tmp.path());
    assert!(ok && out.contains("0 runs, 4 skipped"), "{out}");
    assert_eq!(records(&dir), first, "a re-run changes nothing");
    let (ok, out, _) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r", "--force"], tmp.path());
    assert!(ok && out.contains("4 runs, 0 skipped"), "{out}");
    let again = records(&dir);
    assert_eq!(again.len(), 4, "forced runs replace their records");
    assert_ne!(again, first);
}

/// `--dry-run` lists each run it would start with its command and writes nothing: on a fresh
/// folder all four quick runs, after they ran none (four done), and with `--force` all four again.
#[test]
fn a_dry_run_lists_the_runs_and_their_commands_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("tiny.kdl"), TINY).unwrap();
    let (ok, out, err) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r", "--dry-run"], tmp.path());
    assert!(ok && out.contains("4 runs to start, 0 done (skipped)"), "{out}\n{err}");
    let commands: Vec<&str> = out.lines().filter(|l| l.contains("] tiny ")).collect();
    assert_eq!(commands.len(), 4, "{out}");
    for (k, line) in commands.iter().enumerate() {
        assert!(line.starts_with(&format!("sph exp: [{}/4] tiny ", k + 1)), "{line}");
        assert!(
            line.contains(" run ") && line.contains("scene.kdl --backend cpu --out ") && line.contains("--steps 2"),
            "{line}"
        );
    }
    assert!(!tmp.path().join("r").exists(), "a dry run wrote {:?}", std::fs::read_dir(tmp.path().join("r")).ok());
    let (ok, out, err) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r"], tmp.path());
    assert!(ok && out.contains("4 runs, 0 skipped"), "{out}\n{err}");
    let dir = tmp.path().join("r/tiny-quick");
    let before = records(&dir);
    let (ok, out, _) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r", "--dry-run"], tmp.path());
    assert!(ok && out.contains("0 runs to start, 4 done (skipped)"), "{out}");
    let (ok, out, _) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r", "--dry-run", "--force"], tmp.path());
    assert!(ok && out.contains("4 runs to start, 0 done (skipped)"), "{out}");
    assert_eq!(records(&dir), before, "a dry run changes no record");
}

/// Successful runs leave no folder behind; with `--keep-runs` each keeps its own, with the
/// per-step, per-rank timings.csv and the summary its record was read from.
#[test]
fn keep_runs_keeps_every_run_folder_and_only_then() {
    let (tmp, dir) = tiny_quick();
    let folders = |dir: &std::path::Path| -> Vec<std::path::PathBuf> {
        std::fs::read_dir(dir.join("runs")).map_or(Vec::new(), |d| d.map(|e| e.unwrap().path()).collect())
    };
    assert!(folders(&dir).is_empty(), "successful runs left {:?}", folders(&dir));
    let (ok, out, err) =
        sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r", "--force", "--keep-runs"], tmp.path());
    assert!(ok && out.contains("4 runs, 0 skipped"), "{out}\n{err}");
    let kept = folders(&dir);
    assert_eq!(kept.len(), 4, "{kept:?}");
    for run in &kept {
        let timings = std::fs::read_to_string(run.join("timings.csv")).unwrap();
        assert!(timings.starts_with("step,rank,") && timings.lines().count() > 1, "{}: {timings}", run.display());
        assert!(run.join("summary.json").is_file() && run.join("scene.kdl").is_file(), "{}", run.display());
    }
}

/// Records of points the experiment file no longer has leave results.parquet (and so the
/// report) for results-stale.parquet, kept whole.
#[test]
fn points_dropped_from_the_file_move_to_the_stale_results() {
    let (tmp, dir) = tiny_quick();
    let first = records(&dir);
    let narrower =
        TINY.replace("    point \"no viscosity\" without=\"effects.viscosity\" effects.pressure.stiffness=3\n", "");
    assert_ne!(narrower, TINY);
    std::fs::write(tmp.path().join("tiny.kdl"), narrower).unwrap();
    let (ok, out, err) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r"], tmp.path());
    assert!(ok && out.contains("0 runs, 2 skipped"), "{out}\n{err}");
    assert!(err.contains("2 records of points the experiment no longer has"), "{err}");
    let kept = records(&dir);
    let stale: Vec<RunRecord> = frame::read(&dir.join(experiment::runner::STALE_RESULTS)).unwrap();
    assert_eq!(kept.len() + stale.len(), first.len(), "no record is lost");
    assert!(kept.iter().all(|r| !r.settings.contains("without")), "{kept:#?}");
    assert!(stale.iter().all(|r| r.settings.contains("without")), "{stale:#?}");
    let (ok, _, _) = sph(&["report", "r/tiny-quick"], tmp.path());
    assert!(ok);
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("Runs: 2 ok"), "{report}");
}

/// One `sph exp run` per experiment folder: while another process holds it (here the test
/// itself), a second is refused with exit 2, naming the holder, and touches nothing.
#[test]
fn a_second_run_of_one_experiment_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("tiny.kdl"), TINY).unwrap();
    let dir = tmp.path().join("r/tiny-quick");
    let held = sph::io::folder::lock(&dir, "the-test-host").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sph"))
        .args(["exp", "run", "tiny.kdl", "--quick", "--out", "r"])
        .current_dir(tmp.path())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let holder = format!("pid {} on the-test-host", std::process::id());
    assert!(stderr.contains("is in use by another sph run") && stderr.contains(&holder), "{stderr}");
    let left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(left, [sph::io::folder::LOCK_FILE], "nothing written beside the lock");
    drop(held);
    let (ok, out, err) = sph(&["exp", "run", "tiny.kdl", "--quick", "--out", "r"], tmp.path());
    assert!(ok && out.contains("4 runs, 0 skipped"), "once it is free:\n{out}\n{err}");
}

/// `--profile NAME` runs that profile into `OUT/<experiment>-NAME`, its `threads` reach every
/// run (the CPU backend reports its pool), experiments without it are skipped and a profile
/// that no experiment has is an error before anything runs.
#[test]
fn named_profiles_run_into_their_own_folders() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("tiny.kdl"), TINY).unwrap();
    let other = "experiment \"other\"\nbox particles=1000 {\n    aspect 1 1 1\n}\nrun backend=\"cpu\" steps=1\n";
    std::fs::write(tmp.path().join("other.kdl"), other).unwrap();
    let (ok, out, err) = sph(&["exp", "run", "tiny.kdl", "other.kdl", "--profile", "cpu", "--out", "r"], tmp.path());
    assert!(ok, "{out}\n{err}");
    assert!(out.contains("other: no profile `cpu` (has: none), skipped"), "{out}");
    assert!(!tmp.path().join("r/other").exists() && !tmp.path().join("r/other-cpu").exists());
    assert!(!tmp.path().join("r/tiny").exists(), "the full experiment did not run");
    let dir = tmp.path().join("r/tiny-cpu");
    let rows = records(&dir);
    assert_eq!(rows.len(), 2, "particles 1000 x two effects points, one repeat: {rows:#?}");
    for r in &rows {
        assert!(r.status == "ok" && r.profile == "cpu" && r.particles == 1000, "{r:#?}");
        assert_eq!(r.device, "1 rayon threads", "threads=1 reaches the run");
        assert!(r.settings.contains("threads=1") && r.command.contains("RAYON_NUM_THREADS=1"), "{r:#?}");
    }
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        report.starts_with("# tiny (cpu profile)") && report.contains("sph exp run tiny.kdl --profile cpu"),
        "{report}"
    );
    assert!(report.contains("**The `cpu` profile:** One thread per run."), "{report}");
    let (ok, _, err) = sph(&["exp", "run", "tiny.kdl", "other.kdl", "--profile", "cpus", "--out", "r"], tmp.path());
    assert!(!ok && err.contains("no experiment given has a profile `cpus` (profiles: cpu, quick)"), "{err}");
}

/// A scene written inside the experiment runs as a file would, and a setting that names nothing
/// in it is an error against the experiment's own lines.
#[test]
fn inline_scenes_run_and_check_their_settings() {
    let text = r#"
experiment "inline"
scene "inline-box" {
    fluid spacing=0.01 kernel-radius=0.0174
    block {
        min 0 0 0
        max 0.1 0.1 0.1
    }
    boundary layers=2 {
        tank {
            min 0 0 0
            max 0.2 0.1 0.2
            open "z+"
        }
    }
    effects {
        gravity 0 0 -9.81
        pressure eos="linear"
    }
    time {
        fixed dt=1e-4
    }
}
run backend="cpu" steps=1
sweep "stiffness" {
    point "default"
    point "stiff" fluid.stiffness=3
}
"#;
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("inline.kdl"), text).unwrap();
    let (ok, out, err) = sph(&["exp", "run", "inline.kdl", "--out", "r"], tmp.path());
    assert!(ok, "{out}\n{err}");
    let rows = records(&tmp.path().join("r/inline"));
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|r| r.status == "ok" && r.particles == 1000), "10 x 10 x 10 sites: {rows:#?}");
    // One line, after a multi-byte character: the opening brace must end the `scene` node.
    let one_line = "// Müller — one line\nexperiment \"one\"\nscene \"s\" { fluid spacing=0.01 kernel-radius=0.0174; block { min 0 0 0; max 0.1 0.1 0.1; }; boundary layers=2 { tank { min 0 0 0; max 0.2 0.1 0.2; open \"z+\"; }; }; effects { gravity 0 0 -9.81; pressure eos=\"linear\"; }; }\nrun backend=\"cpu\" steps=1\n";
    std::fs::write(tmp.path().join("one.kdl"), one_line).unwrap();
    let exp = experiment::load(&tmp.path().join("one.kdl")).unwrap_or_else(|e| panic!("{}", render(&e)));
    let scene_text = experiment::runner::scene_text(&exp, &sweep::points(&exp, None)[0]).unwrap();
    let scene = sph::scene::parse_str("s", "s.kdl", &scene_text, &[]).unwrap_or_else(|e| panic!("{}", render(&e)));
    assert_eq!(sph::backend::Particles::of_scene(&scene).position.len(), 1000);
    let bad = text.replace("fluid.stiffness=3", "fluid.stifness=3");
    let report = spec::parse(Path::new("inline.kdl"), &bad).map(|_| ()).and_then(|()| {
        std::fs::write(tmp.path().join("bad.kdl"), &bad).unwrap();
        experiment::load(&tmp.path().join("bad.kdl")).map(|_| ())
    });
    let rendered = render(&report.expect_err("a misspelt path is an error"));
    assert!(rendered.contains("stifness") && rendered.contains("bad.kdl:27"), "{rendered}");
}

#[test]
fn a_failed_point_is_recorded_and_the_rest_go_on() {
    let tmp = tempfile::tempdir().unwrap();
    let text = r#"
experiment "failing"
box particles=1000 {
    aspect 1 1 1
}
run backend="cpu" steps=2
sweep "stiffness" {
    point "fine"
    point "broken" fluid.spacing=-1
    point "also fine" fluid.stiffness=3
}
table "t" columns="particles step_seconds"
"#;
    std::fs::write(tmp.path().join("failing.kdl"), text).unwrap();
    let (ok, out, err) = sph(&["exp", "run", "failing.kdl", "--out", "r"], tmp.path());
    assert!(!ok, "a failed point makes the exit status 1");
    assert!(out.contains("3 runs, 0 skipped (done), 1 failed"), "{out}\n{err}");
    let rows = records(&tmp.path().join("r/failing"));
    let status: Vec<(&str, &str)> = rows.iter().map(|r| (r.point.as_str(), r.status.as_str())).collect();
    assert_eq!(status, [("stiffness=fine", "ok"), ("stiffness=broken", "failed"), ("stiffness=also fine", "ok")]);
    let error = rows[1].error.as_deref().unwrap();
    assert!(
        error.contains("out_of_range") && error.contains("spacing"),
        "the scene's diagnostic is the error: {error}"
    );
    let report = std::fs::read_to_string(tmp.path().join("r/failing/report.md")).unwrap();
    assert!(report.contains("## Failed runs") && report.contains("stiffness=broken"), "{report}");
}

#[test]
fn multi_rank_points_launch_mpiexec_and_check_the_rank_count() {
    let tmp = tempfile::tempdir().unwrap();
    // A stand-in launcher: drops `-n R` and runs one process, as another MPI's mpiexec would with
    // an MPICH binary; the runner must notice (real MPI runs: tests/mpi.rs, feature `mpi`).
    let fake = tmp.path().join("fake-mpiexec");
    std::fs::write(&fake, "#!/bin/sh\nprintf '%s ' \"$@\" > \"$(dirname \"$0\")/launched\"\n[ \"$1\" = \"-n\" ] && shift 2\nexec \"$@\"\n").unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let text = r#"
experiment "ranks"
box particles=1000 {
    aspect 1 1 1
}
run backend="cpu" steps=1
sweep "ranks" 1 3
"#;
    std::fs::write(tmp.path().join("ranks.kdl"), text).unwrap();
    let (ok, out, err) =
        sph(&["exp", "run", "ranks.kdl", "--out", "r", "--mpiexec", fake.to_str().unwrap()], tmp.path());
    assert!(!ok, "a 3-rank point that ran as one process must fail: {out}\n{err}");
    let rows = records(&tmp.path().join("r/ranks"));
    assert_eq!(rows[0].status, "ok");
    let error = rows[1].error.clone().unwrap_or_default();
    assert!(rows[1].status == "failed" && error.contains("asked for 3 ranks, the run saw 1"), "{error}");
    assert!(!rows[0].command.contains("fake-mpiexec"), "one rank runs without mpiexec: {}", rows[0].command);
    assert!(rows[1].command.contains("fake-mpiexec -n 3 "), "{}", rows[1].command);
    let launched = std::fs::read_to_string(tmp.path().join("launched")).unwrap();
    assert!(launched.starts_with("-n 3 ") && launched.contains(" run "), "{launched}");
}

/// Every shipped experiment's quick profile on the CPU: the report, its tables and figures
/// exist, and the table's numbers are the medians of `results.parquet`.
#[test]
fn quick_profiles_run_end_to_end_on_the_cpu() {
    let tmp = tempfile::tempdir().unwrap();
    let mut files: Vec<String> = std::fs::read_dir(root().join("experiments"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "kdl"))
        .map(|p| p.display().to_string())
        .collect();
    files.sort();
    let out = tmp.path().join("reports");
    let mut args = vec!["exp", "run", "--quick", "--out", out.to_str().unwrap()];
    args.extend(files.iter().map(String::as_str));
    let (ok, stdout, stderr) = sph(&args, root());
    assert!(ok, "{stdout}\n{stderr}");
    for f in &files {
        let exp = experiment::load(Path::new(f)).unwrap();
        let dir = out.join(format!("{}-quick", exp.name));
        let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(report.contains(&format!("sph exp run {f} --quick")), "{report}");
        let figures = exp.plots.iter().map(|p| p.name.clone()).chain(exp.pareto.iter().map(|p| p.name.clone()));
        let efficiency = exp.plots.iter().filter(|p| p.ideal.is_some()).map(|p| format!("{}-efficiency", p.name));
        let curves = exp.metrics.iter().map(|m| format!("{}-vs-measured", m.key()));
        for p in figures.chain(efficiency).chain(curves) {
            for ext in ["svg", "png"] {
                let fig = dir.join(format!("{p}.{ext}"));
                assert!(std::fs::metadata(&fig).is_ok_and(|m| m.len() > 1000), "{} missing or empty", fig.display());
                assert!(report.contains(&format!("{p}.{ext}")), "report does not link {p}.{ext}");
            }
        }
        for t in &exp.tables {
            assert!(report.contains(&format!("## Table: {}", t.name)), "{report}");
        }
        let rows = records(&dir);
        assert!(!rows.is_empty() && rows.iter().all(|r| r.status == "ok"), "{f}: {rows:#?}");
        // The first table's first data row holds the medians over the repeats of point 0.
        let Some(t) = exp.tables.first() else { continue };
        let point0: Vec<&RunRecord> = rows.iter().filter(|r| r.point_index == 0).collect();
        let mut steps: Vec<f64> = point0.iter().map(|r| r.step_seconds).collect();
        steps.sort_by(f64::total_cmp);
        let m = steps.len() / 2;
        let median = if steps.len() % 2 == 1 { steps[m] } else { 0.5 * (steps[m - 1] + steps[m]) };
        let section = &report[report.find(&format!("## Table: {}", t.name)).unwrap()..];
        let first_row = section.lines().nth(4).unwrap();
        let wanted = if t.columns.iter().any(|c| c == "step_seconds") {
            table::fmt_num(median * 1e3)
        } else {
            table::fmt_num(point0[0].particles as f64)
        };
        assert!(first_row.contains(&wanted), "{f}: table row `{first_row}` lacks the parquet median {wanted}");
    }
    let png = out.join("single-gpu-scaling-quick/time-per-step.png");
    assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
    let seed = std::fs::read_to_string(out.join("single-gpu-scaling-quick/report.md")).unwrap();
    assert!(seed.contains("Table 1 beside ours") && seed.contains("| 0.1 | 37.83 |"), "{seed}");
    let accuracy = records(&out.join("accuracy-cost-quick"));
    assert!(accuracy.iter().all(|r| r.front_rms.is_some_and(|e| e > 0.0 && e < 1.0)), "{accuracy:#?}");
    // Each run's normalised curves are kept beside the measured ones they were compared with.
    let validation = out.join("dam-break-validation-quick");
    let exp = experiment::load(&root().join("experiments/dam-break-validation.kdl")).unwrap();
    let metric = &exp.metrics[0];
    let t_end = exp.plan(Some("quick")).0.until.unwrap() * (metric.gravity / metric.length).sqrt();
    for r in records(&validation) {
        assert!(
            r.front_rms.is_some_and(|e| e > 0.0 && e < 1.0) && r.height_rms.is_some_and(|e| e > 0.0 && e < 1.0),
            "{r:#?}"
        );
        for curve in ["surge-front", "column-height"] {
            let kept = validation.join(format!("curves/{}-{}-{curve}.csv", r.point_index, r.repeat));
            let samples = sph::experiment::metrics::read_curve(&kept).unwrap();
            let last = samples.last().unwrap().0;
            assert!(
                samples.len() > 20 && (last - t_end).abs() < 0.01,
                "{}: {} samples to T = {last}, not {t_end}",
                kept.display(),
                samples.len()
            );
        }
    }
    let figure = std::fs::read_to_string(validation.join("surge-front-vs-measured.svg")).unwrap();
    assert!(figure.contains("Moyce (1952)") && figure.contains("adami2012"), "the legend names the data and the runs");
    // Named water-level metrics: H1, in the reservoir, is scored (its level falls from 1 to 0.9 H
    // by t* = 0.29; the run follows it within 10 %); H2-H4 are still dry, so no measured level
    // above 0 scores them and their columns stay empty.
    let lobovsky = out.join("lobovsky-quick");
    for r in records(&lobovsky) {
        let score = |c: &str| match r.named.get(c) {
            Some(sph::experiment::record::Cell::Number(v)) => Some(*v),
            _ => None,
        };
        assert!(score("H1").is_some_and(|e| e > 0.0 && e < 0.1), "{r:#?}");
        assert!(score("H2_s1").is_none() && score("H4_s2").is_none(), "{r:#?}");
        assert!(lobovsky.join(format!("curves/{}-{}-H1.csv", r.point_index, r.repeat)).exists());
    }
    let report = std::fs::read_to_string(lobovsky.join("report.md")).unwrap();
    assert!(report.contains("H1-vs-measured.svg") && report.contains("| H1 |"), "{report}");
}

/// The language reference in experiments/README.md is `EXPERIMENT.reference_markdown()`. Run
/// with `SPH_UPDATE_EXPERIMENT_DOCS=1` to rewrite it after changing the table.
#[test]
fn readme_reference_matches_the_table() {
    let generated = sph::experiment::schema::EXPERIMENT.reference_markdown();
    check_generated_reference("experiments/README.md", &generated, "SPH_UPDATE_EXPERIMENT_DOCS");
}
