//! Checkpoint and restart: a run stopped (SIGTERM, kill -9 at random moments, or its own stop)
//! and resumed with `sph run --resume` ends exactly as the run that was never stopped, on the
//! same rank count and thread count (probes, frames, step count: byte for byte); a checkpoint
//! spread anew over another rank count ends within the measured float32 chaos of the
//! decomposition; a corrupt or foreign checkpoint is refused with exit 2.

mod common;

#[cfg(unix)]
mod unix {
    use std::path::{Path, PathBuf};
    use std::process::{Command, Output, Stdio};
    use std::time::{Duration, Instant};

    use super::common::no_temporaries;
    use sph::backend::BackendChoice;
    use sph::comm::threads;
    use sph::io::checkpoint;
    use sph::run::{Resume, RunOptions};
    use sph::scene::Scene;

    const DAM_BREAK: &str = "experiments/scenes/dam-break.kdl";
    /// Simulated seconds between checkpoints: about every 12 steps of the dam break.
    const EVERY: &str = "output.checkpoint-interval=0.002";

    /// `sph` with a fixed thread count: a CPU run is bit-reproducible for a given thread count.
    fn sph(args: &[&str]) -> Command {
        let mut command = Command::new(env!("CARGO_BIN_EXE_sph"));
        command
            .args(args)
            .env("RAYON_NUM_THREADS", "2")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        command
    }

    fn run(args: &[&str]) -> Output {
        sph(args).output().unwrap()
    }

    fn read(path: &Path) -> Vec<u8> {
        std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    fn summary(dir: &Path) -> serde_json::Value {
        serde_json::from_slice(&read(&dir.join("summary.json"))).expect("whole JSON")
    }

    /// The frame files frames.pvd lists.
    fn frames(dir: &Path) -> Vec<PathBuf> {
        let pvd = String::from_utf8(read(&dir.join("frames.pvd"))).unwrap();
        pvd.lines()
            .filter(|l| l.contains("part=\"0\""))
            .map(|l| dir.join(l.split("file=\"").nth(1).and_then(|r| r.split('"').next()).unwrap()))
            .collect()
    }

    /// The step column of timings.csv: every step once, in order.
    fn steps_logged(dir: &Path) -> Vec<u64> {
        let text = String::from_utf8(read(&dir.join("timings.csv"))).unwrap();
        text.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect()
    }

    /// The run in `got` ended exactly as the one in `want`: same probes (bytes), same frames
    /// (bytes), same steps, and the timing rows of the same steps, none twice.
    fn same_run(got: &Path, want: &Path) {
        assert_eq!(read(&got.join("probes.csv")), read(&want.join("probes.csv")), "probes.csv differs");
        let (a, b) = (frames(got), frames(want));
        assert_eq!(a.len(), b.len(), "frames");
        for (x, y) in a.iter().zip(&b) {
            assert!(read(x) == read(y), "{} differs from {}", x.display(), y.display());
        }
        let (s, r) = (summary(got), summary(want));
        for key in ["steps", "sim_time", "particles", "lost_particles", "frames", "max_density_error"] {
            assert_eq!(s[key], r[key], "summary {key}");
        }
        // A row per rank and step, each once.
        let steps = steps_logged(got);
        assert_eq!(steps, steps_logged(want), "timings.csv: each step once per rank");
        assert_eq!(steps.last().copied(), r["steps"].as_u64());
        no_temporaries(got);
    }

    /// The step of the newest complete checkpoint in `out` (0 without one).
    fn newest_step(out: &Path) -> u64 {
        checkpoint::newest(out).map_or(0, |(_, m)| m.step)
    }

    /// One rank, the CLI: SIGTERM once, then kill -9 at random moments (20 times, each after a
    /// newer checkpoint than the last kill's), each followed by `sph run --resume`; the run
    /// that was killed 20 times ends as the one never stopped.
    #[test]
    fn a_run_stopped_by_sigterm_and_twenty_kill_9_ends_as_the_uninterrupted_run() {
        let tmp = tempfile::tempdir().unwrap();
        let (want, got) = (tmp.path().join("want"), tmp.path().join("got"));
        let (want_s, got_s) = (want.display().to_string(), got.display().to_string());
        fn args(out: &str) -> [&str; 10] {
            ["run", DAM_BREAK, "--backend", "cpu", "--steps", "700", "--set", EVERY, "--out", out]
        }
        let reference = run(&args(&want_s));
        assert!(reference.status.success(), "{}", String::from_utf8_lossy(&reference.stderr));

        let mut child = sph(&args(&got_s)).spawn().unwrap();
        let resume = ["run", "--resume", got_s.as_str()];
        // A seed from the clock, printed, so that a failing sequence can be replayed.
        let mut seed = std::env::var("SPH_KILL_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or_else(|| {
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64 | 1
        });
        eprintln!("kill -9 seed {seed} (SPH_KILL_SEED replays it)");
        let (mut kills, mut sigterm, mut after) = (0, false, 0);
        while kills < 20 {
            let start = Instant::now();
            while newest_step(&got) <= after && child.try_wait().unwrap().is_none() {
                assert!(start.elapsed() < Duration::from_secs(60), "no new checkpoint after step {after}");
                std::thread::sleep(Duration::from_millis(5));
            }
            if child.try_wait().unwrap().is_some() {
                break;
            }
            // xorshift64: 0-40 ms more, so that kills land mid-step and mid-write too.
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            std::thread::sleep(Duration::from_millis(seed % 41));
            after = newest_step(&got);
            if sigterm {
                child.kill().unwrap();
                kills += 1;
            } else {
                // SAFETY: a plain kill(2) of our own child.
                assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
                sigterm = true;
            }
            let ended = child.wait_with_output().unwrap();
            let code = ended.status.code();
            assert!(
                code.is_none() || code == Some(143) || code == Some(0),
                "{code:?}: {}",
                String::from_utf8_lossy(&ended.stderr)
            );
            if code == Some(143) {
                assert_eq!(summary(&got)["status"], "interrupted");
                assert!(String::from_utf8_lossy(&ended.stderr).contains("--resume"), "says how to go on");
            }
            child = sph(&resume).spawn().unwrap();
        }
        let last = child.wait_with_output().unwrap();
        assert!(last.status.success(), "{}", String::from_utf8_lossy(&last.stderr));
        eprintln!("SIGTERM once, kill -9 {kills} times, at checkpoints up to step {after}");
        assert!(kills >= 10, "the run ended before 10 kills ({kills}): too fast for this test's steps");
        same_run(&got, &want);
        assert!(summary(&got)["resumed_from"].as_u64().is_some());
    }

    /// A continuity density (`effects.density-diffusion`) is state: stopped by SIGTERM after a
    /// checkpoint and resumed, the run ends byte for byte as the one never stopped (the
    /// densities come back from the checkpoint; a resumed run that summed them or restarted
    /// them at rho0 would differ in the first probe row after the checkpoint).
    #[test]
    fn a_continuity_density_resumes_exactly() {
        let tmp = tempfile::tempdir().unwrap();
        let (want, got) = (tmp.path().join("want"), tmp.path().join("got"));
        let (want_s, got_s) = (want.display().to_string(), got.display().to_string());
        fn args(out: &str) -> [&str; 12] {
            [
                "run",
                DAM_BREAK,
                "--backend",
                "cpu",
                "--steps",
                "300",
                "--set",
                EVERY,
                "--set",
                "effects.density-diffusion.delta=0.1",
                "--out",
                out,
            ]
        }
        let reference = run(&args(&want_s));
        assert!(reference.status.success(), "{}", String::from_utf8_lossy(&reference.stderr));
        assert!(summary(&want)["effects"].to_string().contains("density-diffusion"), "{}", summary(&want));
        let mut child = sph(&args(&got_s)).spawn().unwrap();
        let start = Instant::now();
        while newest_step(&got) < 100 && child.try_wait().unwrap().is_none() {
            assert!(start.elapsed() < Duration::from_secs(60), "no checkpoint after step 100");
            std::thread::sleep(Duration::from_millis(5));
        }
        // SAFETY: a plain kill(2) of our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
        let stopped = child.wait_with_output().unwrap();
        assert_eq!(stopped.status.code(), Some(143), "{}", String::from_utf8_lossy(&stopped.stderr));
        let resumed = run(&["run", "--resume", got_s.as_str()]);
        assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
        same_run(&got, &want);
    }

    fn options(out: &Path, steps: u64) -> RunOptions {
        RunOptions { steps: Some(steps), ..RunOptions::new(BackendChoice::Cpu, out.to_path_buf()) }
    }

    fn on_ranks(ranks: usize, scene: &Scene, opts: &RunOptions) {
        threads::run(ranks, |comm| sph::run::run(scene, opts, comm).unwrap_or_else(|e| panic!("{ranks} ranks: {e}")));
    }

    fn resumed(out: &Path, steps: u64) -> RunOptions {
        let (dir, manifest) = checkpoint::newest(out).unwrap();
        RunOptions { resume: Some(Resume { dir, manifest }), ..options(out, steps) }
    }

    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for entry in std::fs::read_dir(from).unwrap() {
            let entry = entry.unwrap();
            let target = to.join(entry.file_name());
            if entry.path().is_dir() {
                copy_dir(&entry.path(), &target);
            } else if entry.file_name() != sph::io::folder::LOCK_FILE {
                std::fs::copy(entry.path(), target).unwrap();
            }
        }
    }

    /// The last probe row (front, height, kinetic energy, density error).
    fn last_probes(dir: &Path) -> Vec<f64> {
        let text = String::from_utf8(read(&dir.join("probes.csv"))).unwrap();
        text.lines().last().unwrap().split(',').skip(1).map(|v| v.parse().unwrap()).collect()
    }

    /// In-process ranks (threads): checkpoints of 2 and of 4 ranks resumed on as many ranks end
    /// as the uninterrupted run, byte for byte; the 4-rank checkpoint resumed on 2 ranks and on
    /// 1 (its particles spread anew) ends as close to it as 1 rank's uninterrupted run is to
    /// 4 ranks' (16 times that measured float32 chaos, plus 1e-6 relative).
    #[test]
    fn checkpoints_of_several_ranks_resume_on_as_many_exactly_and_on_others_within_the_chaos() {
        several_ranks_resume(&decomposed_dam_break(""));
    }

    /// The same with a continuity density (delta-SPH): the ranks' parts carry the densities, and
    /// a resume on another rank count spreads them with their particles.
    #[test]
    fn continuity_densities_of_several_ranks_resume_like_the_summed_ones() {
        let scene = decomposed_dam_break("density-diffusion delta=0.1");
        assert!(scene.effects.density_diffusion.is_some());
        several_ranks_resume(&scene);
    }

    /// The dam break in x slabs, checkpointing every 0.003 s, with `effects` lines added.
    fn decomposed_dam_break(effects: &str) -> Scene {
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/experiments/scenes/dam-break.kdl"))
            .unwrap()
            .replace("output interval=0.01", "output interval=0.005 checkpoint-interval=0.003")
            .replace("effects {", &format!("effects {{\n{effects}"));
        super::common::scene(&format!("{text}\ndecomposition \"slab\" axis=\"x\"\n"))
    }

    fn several_ranks_resume(scene: &Scene) {
        let (steps, stop_at) = (110, 60);
        let tmp = tempfile::tempdir().unwrap();
        let dir = |name: &str| tmp.path().join(name);
        for ranks in [1, 2, 4] {
            on_ranks(ranks, scene, &options(&dir(&format!("want{ranks}")), steps));
        }
        for ranks in [2, 4] {
            let got = dir(&format!("got{ranks}"));
            on_ranks(ranks, scene, &options(&got, stop_at));
            assert!(newest_step(&got) > 0 && newest_step(&got) < stop_at, "a checkpoint before step {stop_at}");
            if ranks == 4 {
                copy_dir(&got, &dir("got4on2"));
                copy_dir(&got, &dir("got4on1"));
            }
            on_ranks(ranks, scene, &resumed(&got, steps));
            same_run(&got, &dir(&format!("want{ranks}")));
        }
        let (one, four) = (last_probes(&dir("want1")), last_probes(&dir("want4")));
        for (ranks, name) in [(2, "got4on2"), (1, "got4on1")] {
            on_ranks(ranks, scene, &resumed(&dir(name), steps));
            let got = last_probes(&dir(name));
            assert_eq!(summary(&dir(name))["steps"], steps);
            assert_eq!(summary(&dir(name))["lost_particles"], 0);
            for k in 0..got.len() {
                let chaos = (one[k] - four[k]).abs();
                let off = (got[k] - four[k]).abs();
                assert!(
                    off <= 16.0 * chaos + 1e-6 * four[k].abs(),
                    "4-rank checkpoint on {ranks} ranks, probe {k}: {} against {} (1 vs 4 ranks: {chaos:e})",
                    got[k],
                    four[k]
                );
            }
        }
    }

    /// A checkpoint with a changed byte, one cut short, one of another scene, or none at all:
    /// refused with exit 2 and the reason, nothing run.
    #[test]
    fn a_corrupt_or_foreign_checkpoint_is_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let o = out.display().to_string();
        let nothing = run(&["run", "--resume", &o]);
        assert_eq!(nothing.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&nothing.stderr).contains("no complete checkpoint"));
        let first = run(&["run", DAM_BREAK, "--backend", "cpu", "--steps", "30", "--set", EVERY, "--out", &o]);
        assert!(first.status.success(), "{}", String::from_utf8_lossy(&first.stderr));
        let (dir, manifest) = checkpoint::newest(&out).unwrap();
        let part = dir.join(&manifest.parts[0].file);
        let whole = read(&part);

        let foreign = run(&["run", DAM_BREAK, "--set", "effects.gravity=0,0,-1", "--resume", &o]);
        assert_eq!(foreign.status.code(), Some(2), "{}", String::from_utf8_lossy(&foreign.stderr));
        assert!(String::from_utf8_lossy(&foreign.stderr).contains("this scene differs"));

        let mut flipped = whole.clone();
        flipped[whole.len() / 2] ^= 1;
        for (bytes, why) in [(flipped, "SHA-256"), (whole[..whole.len() - 100].to_vec(), "cut short")] {
            std::fs::write(&part, &bytes).unwrap();
            let timings = read(&out.join("timings.csv"));
            let refused = run(&["run", "--resume", &o]);
            let stderr = String::from_utf8_lossy(&refused.stderr);
            assert_eq!(refused.status.code(), Some(2), "{why}: {stderr}");
            assert!(stderr.contains("corrupt") && stderr.contains(why) && stderr.contains("rank-0000.bin"), "{stderr}");
            assert_eq!(read(&out.join("timings.csv")), timings, "nothing ran");
        }
        std::fs::write(&part, &whole).unwrap();
        let resumed = run(&["run", "--resume", &o, "--steps", "40"]);
        assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
        assert_eq!(summary(&out)["steps"], 40);
    }
}
