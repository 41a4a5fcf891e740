//! Faults during a run: SIGTERM and SIGINT (a run stops between steps with the state reached
//! and its summary written, every rank at the same step), and a file size limit (RLIMIT_FSIZE:
//! the full disk of one file, without root) under which the run fails naming the file, with
//! every output either whole or absent.

mod common;

#[cfg(unix)]
mod unix {
    use std::os::unix::process::CommandExt;
    use std::path::{Path, PathBuf};
    use std::process::{Child, Command, Stdio};
    use std::time::{Duration, Instant};

    use super::common::decomposed::dam_break;
    use super::common::no_temporaries;
    use sph::backend::BackendChoice;
    use sph::comm::threads;
    use sph::run::{RunError, RunOptions};

    const DAM_BREAK: &str = "experiments/scenes/dam-break.kdl";

    fn sph(args: &[&str]) -> Command {
        let mut command = Command::new(env!("CARGO_BIN_EXE_sph"));
        command.args(args).current_dir(env!("CARGO_MANIFEST_DIR")).stdout(Stdio::piped()).stderr(Stdio::piped());
        command
    }

    fn lines(path: &Path) -> usize {
        std::fs::read_to_string(path).map_or(0, |t| t.lines().count())
    }

    /// Waits until `path` has `n` lines (the run is under way), or panics after a minute.
    fn wait_for_lines(path: &Path, n: usize, child: &mut Child) {
        let start = Instant::now();
        while lines(path) < n {
            assert!(child.try_wait().unwrap().is_none(), "the run ended before it was signalled");
            assert!(start.elapsed() < Duration::from_secs(60), "{} never reached {n} lines", path.display());
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn summary(dir: &Path) -> serde_json::Value {
        let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
        serde_json::from_str(&text).expect("whole JSON")
    }

    /// The files frames.pvd lists, each checked to be a whole VTK XML file.
    fn whole_frames(dir: &Path) -> Vec<(f64, PathBuf)> {
        let pvd = std::fs::read_to_string(dir.join("frames.pvd")).expect("frames.pvd");
        assert!(pvd.ends_with("</VTKFile>\n"), "frames.pvd is cut off:\n{pvd}");
        let mut frames = Vec::new();
        for line in pvd.lines().filter(|l| l.contains("part=\"0\"")) {
            let attr = |name: &str| line.split(&format!("{name}=\"")).nth(1).and_then(|r| r.split('"').next()).unwrap();
            let path = dir.join(attr("file"));
            let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{} is listed: {e}", path.display()));
            assert!(bytes.trim_ascii_end().ends_with(b"</VTKFile>"), "{} is not whole", path.display());
            frames.push((attr("timestep").parse().unwrap(), path));
        }
        frames
    }

    /// Every line of a CSV log has the header's number of fields, and the file ends in a newline.
    fn whole_rows(path: &Path) -> usize {
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(text.ends_with('\n'), "{} ends mid-row", path.display());
        let mut rows = text.lines();
        let fields = rows.next().expect("a header").split(',').count();
        for (i, row) in rows.clone().enumerate() {
            assert_eq!(row.split(',').count(), fields, "{} row {}: {row}", path.display(), i + 2);
        }
        rows.count()
    }

    #[test]
    fn a_signal_stops_the_run_with_its_state_and_summary() {
        for (signal, name, code) in [(libc::SIGTERM, "SIGTERM", 143), (libc::SIGINT, "SIGINT", 130)] {
            let tmp = tempfile::tempdir().unwrap();
            let out = tmp.path().join("run");
            let mut child =
                sph(&["run", DAM_BREAK, "--backend", "cpu", "--steps", "100000000", "--out", out.to_str().unwrap()])
                    .spawn()
                    .unwrap();
            wait_for_lines(&out.join("timings.csv"), 20, &mut child);
            // The same request twice at once (as Slurm and `sph exp run` may both deliver it):
            // one stop, with the state written, not the signal's default action.
            for _ in 0..2 {
                // SAFETY: a plain kill(2) of our own child.
                assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
            }
            let done = child.wait_with_output().unwrap();
            let stderr = String::from_utf8_lossy(&done.stderr);
            assert_eq!(done.status.code(), Some(code), "{name}: {stderr}");
            assert!(stderr.contains(&format!("interrupted by {name} after step")), "{stderr}");

            let s = summary(&out);
            assert_eq!(s["status"], "interrupted", "{s:#}");
            let steps = s["steps"].as_u64().unwrap();
            assert!(steps >= 19, "{name} after {steps} steps");
            assert_eq!(whole_rows(&out.join("timings.csv")) as u64, steps, "one timing row per step");
            whole_rows(&out.join("probes.csv"));
            let frames = whole_frames(&out);
            assert_eq!(frames.len() as u64, s["frames"].as_u64().unwrap());
            let (t, last) = frames.last().unwrap();
            assert_eq!(*t, s["sim_time"].as_f64().unwrap(), "the last frame is the state reached");
            assert!(stderr.contains(&last.display().to_string()), "the message names the last frame: {stderr}");
            no_temporaries(&out);
        }
    }

    /// Ranks as threads: one SIGTERM to the process, which the ranks may see at different steps,
    /// stops them all after the same step, with the state written by every rank.
    #[test]
    fn every_rank_stops_at_the_same_step_on_a_signal() {
        sph::interrupt::install().unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let scene = dam_break(r#""slab" axis="x""#);
        let opts = RunOptions { steps: Some(100_000_000), ..RunOptions::new(BackendChoice::Cpu, tmp.path().into()) };
        let timings = tmp.path().join("timings.csv");
        let signal = std::thread::spawn(move || {
            let start = Instant::now();
            while lines(&timings) < 2 * 10 && start.elapsed() < Duration::from_secs(60) {
                std::thread::sleep(Duration::from_millis(10));
            }
            // SAFETY: raise(3) of a signal whose handler only sets atomics.
            assert_eq!(unsafe { libc::raise(libc::SIGTERM) }, 0);
        });
        let ended = threads::run(2, |comm| match sph::run::run(&scene, &opts, comm) {
            Err(RunError::Interrupted { signal, step, .. }) => (signal.0, step),
            other => panic!("rank {}: {other:?}", sph::comm::Communicator::rank(comm)),
        });
        signal.join().unwrap();
        assert_eq!(ended[0], ended[1], "both ranks stop after the same step");
        assert_eq!(ended[0].0, libc::SIGTERM);
        let s = summary(tmp.path());
        assert_eq!((s["status"].as_str(), s["steps"].as_u64()), (Some("interrupted"), Some(ended[0].1)));
        let (_, last) = whole_frames(tmp.path()).pop().unwrap();
        let index = std::fs::read_to_string(&last).unwrap();
        assert_eq!(index.matches("<Piece Source=").count(), 2, "a piece per rank: {index}");
        no_temporaries(tmp.path());
    }

    /// Ctrl-C on `sph exp run` (SIGINT to its process group) and a SIGINT to the runner alone both
    /// stop the run it started (in a process group of its own, it gets the signal from the runner
    /// once), which writes its state, and then the experiment, which records the run as
    /// interrupted (to be run again) and exits 130.
    #[test]
    fn ctrl_c_stops_an_experiment_after_the_run_it_interrupts() {
        for to_group in [true, false] {
            let tmp = tempfile::tempdir().unwrap();
            let exp =
                "experiment \"long\"\nbox particles=1000 {\n    aspect 1 1 1\n}\nrun backend=\"cpu\" steps=100000000\n\
                       sweep \"particles\" 1000 2000\n";
            std::fs::write(tmp.path().join("long.kdl"), exp).unwrap();
            let mut child = Command::new(env!("CARGO_BIN_EXE_sph"))
                .args(["exp", "run", "long.kdl", "--out", "r"])
                .current_dir(tmp.path())
                .process_group(0)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let dir = tmp.path().join("r/long");
            wait_for_lines(&dir.join("runs/0-0/timings.csv"), 10, &mut child);
            let pid = child.id() as i32;
            // SAFETY: kill(2) of the process group the test made, or of its leader alone.
            assert_eq!(unsafe { libc::kill(if to_group { -pid } else { pid }, libc::SIGINT) }, 0);
            let done = child.wait_with_output().unwrap();
            let stderr = String::from_utf8_lossy(&done.stderr);
            assert_eq!(done.status.code(), Some(130), "to the group: {to_group}: {stderr}");
            assert!(stderr.contains("interrupted by SIGINT after 1 runs"), "{stderr}");
            let records =
                sph::experiment::results::read::<sph::experiment::RunRecord>(&dir.join("results.parquet")).unwrap();
            assert_eq!(records.len(), 1, "the second point never started");
            assert_eq!(records[0].status, "interrupted");
            assert_eq!(summary(&dir.join("runs/0-0"))["status"], "interrupted", "the run's own summary");
        }
    }

    /// Runs `args` with writes past `bytes` failing in every file (EFBIG, as a full disk fails
    /// them), and SIGXFSZ ignored so that the write returns the error instead of killing the run.
    fn limited(args: &[&str], bytes: u64) -> std::process::Output {
        let mut command = sph(args);
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            command.pre_exec(move || {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                let limit = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        command.output().unwrap()
    }

    /// Frames larger than the limit fail the run at its first (the boundary's or frame 0), which
    /// is not left half written under its name.
    #[test]
    fn a_frame_that_cannot_be_written_is_absent_and_the_run_says_so() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let done =
            limited(&["run", DAM_BREAK, "--backend", "cpu", "--steps", "5", "--out", out.to_str().unwrap()], 20_000);
        let stderr = String::from_utf8_lossy(&done.stderr);
        assert_eq!(done.status.code(), Some(1), "{stderr}");
        let named = stderr.split("cannot write frame ").nth(1).and_then(|r| r.split(": ").next());
        let file = PathBuf::from(named.unwrap_or_else(|| panic!("the error names the file: {stderr}")));
        assert!(file.starts_with(&out) && file.extension().is_some_and(|e| e == "vtu"), "{stderr}");
        assert!(!file.exists(), "no part of {} under its name", file.display());
        let s = summary(&out);
        let status = s["status"].as_str().unwrap();
        assert!(
            status.starts_with("output failed after step 0") && status.contains(&*file.to_string_lossy()),
            "{status}"
        );
        no_temporaries(&out);
    }

    /// A small scene whose frames fit and whose CSV logs grow past the limit: the log that
    /// reaches it ends in its last whole row, and the run stops there, saying which file.
    #[test]
    fn a_log_that_reaches_the_limit_ends_in_a_whole_row() {
        let tmp = tempfile::tempdir().unwrap();
        let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(DAM_BREAK)).unwrap();
        let small = text
            .replace("max 0.05715 0.0228600 0.05715", "max 0.0143 0.0228600 0.0143")
            .replace("max 0.3429 0.0228600 0.1143", "max 0.04 0.0228600 0.04");
        assert_eq!(
            small.matches("0.04 0.0228600 0.04").count(),
            1,
            "the test's excerpt of the dam break is out of date"
        );
        assert!(small.contains("0.0143 0.0228600 0.0143"), "the test's excerpt of the dam break is out of date");
        let scene = tmp.path().join("small.kdl");
        std::fs::write(&scene, small).unwrap();
        let out = tmp.path().join("run");
        let limit = 65_536;
        let done = limited(
            &["run", scene.to_str().unwrap(), "--backend", "cpu", "--steps", "100000", "--out", out.to_str().unwrap()],
            limit,
        );
        let stderr = String::from_utf8_lossy(&done.stderr);
        assert_eq!(done.status.code(), Some(1), "{stderr}");
        let full: Vec<&str> = ["timings.csv", "probes.csv"].into_iter().filter(|f| stderr.contains(f)).collect();
        assert_eq!(full.len(), 1, "the error names one log: {stderr}");
        let log = out.join(full[0]);
        let rows = whole_rows(&log);
        let size = std::fs::metadata(&log).unwrap().len();
        assert!(size <= limit && size + 400 > limit, "{}: {size} bytes, {rows} rows", log.display());
        let s = summary(&out);
        let status = s["status"].as_str().unwrap();
        assert!(status.starts_with("output failed after step") && status.contains(full[0]), "{status}");
        whole_rows(&out.join("timings.csv"));
        whole_rows(&out.join("probes.csv"));
        whole_frames(&out);
        no_temporaries(&out);
        println!("{}: {rows} whole rows, {size} of {limit} bytes", full[0]);
    }
}
