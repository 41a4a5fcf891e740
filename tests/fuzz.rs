//! A seeded, structure-aware mutation fuzzer for the scene and experiment languages, on the
//! stable toolchain: the shipped scenes and experiments are the corpus; each mutant applies 1-4
//! edits (byte flips, deletions, duplicated ranges, swapped lines, KDL tokens and extreme
//! numbers inserted) and is parsed and validated as `sph check` / `sph exp run` would. Every
//! mutant must end in a scene or a diagnostic, never a panic, within 2 s, and every diagnostic
//! must be located (a label in the text) or be about the whole file.
//!
//! `SPH_FUZZ_MUTANTS` (default 100000) and `SPH_FUZZ_SECONDS` (default 150, the CI budget on two
//! cores) bound the campaign; `SPH_FUZZ_SEED` picks another sequence; with `SPH_FUZZ_TRACE=DIR`
//! each thread writes the mutant it is on to DIR (what an abort leaves). The counts are printed.
//! The results files (results.parquet) get their own mutants (`SPH_FUZZ_RESULTS`, default 4000).

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use miette::Diagnostic;
use rayon::prelude::*;
use sph::experiment::{results, RunRecord};
use sph::lang::LangError;

/// Tokens that exercise the lexer and the schema: block and string delimiters, comments,
/// KDL v2 keywords, numbers at and past the float and integer limits, node names.
const TOKENS: &[&str] = &[
    "{",
    "}",
    "\"",
    "#",
    "/*",
    "*/",
    "//",
    "/-",
    "=",
    "(",
    ")",
    ";",
    "\\",
    "\n",
    " ",
    "#\"",
    "\"#",
    "\"\"\"",
    "-",
    "0",
    "-1",
    "1e308",
    "1e309",
    "-1e308",
    "1e-320",
    "#nan",
    "#inf",
    "-#inf",
    "#true",
    "#false",
    "#null",
    "18446744073709551616",
    "9999999999",
    "0x7fffffff",
    "0b2",
    "1_0",
    ".5",
    "5.",
    "(f32)",
    "x=",
    "scene",
    "fluid",
    "block",
    "tank",
    "solid",
    "time",
    "output",
    "decomposition",
    "probe",
    "sweep",
    "point",
    "profile",
    "table",
    "plot",
    "run",
    "box",
    "min",
    "max",
    "spacing",
    "ranks",
    "axis",
    "\u{feff}",
    "\u{0}",
    "é",
];

/// splitmix64 (Steele et al. 2014): a fixed sequence for a given seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(text: &str, rng: &mut Rng) -> String {
    let mut b = text.as_bytes().to_vec();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(b.len() + 1);
        match rng.below(6) {
            0 if at < b.len() => b[at] ^= 1 << rng.below(8),
            1 => {
                let end = (at + 1 + rng.below(32)).min(b.len());
                b.drain(at.min(end)..end);
            }
            2 => {
                let end = (at + 1 + rng.below(64)).min(b.len());
                let piece = b[at.min(end)..end].to_vec();
                let to = rng.below(b.len() + 1);
                b.splice(to..to, piece.iter().cycle().take(piece.len() * (1 + rng.below(3))).copied());
            }
            3 => {
                let lines: Vec<&[u8]> = b.split(|&c| c == b'\n').collect();
                let (i, j) = (rng.below(lines.len()), rng.below(lines.len()));
                let mut lines: Vec<Vec<u8>> = lines.iter().map(|l| l.to_vec()).collect();
                lines.swap(i, j);
                b = lines.join(&b'\n');
            }
            _ => {
                let token = TOKENS[rng.below(TOKENS.len())].as_bytes();
                let n = 1 + if rng.below(8) == 0 { rng.below(2000) } else { 0 };
                b.splice(at..at, token.iter().cycle().take(token.len() * n).copied());
            }
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

/// The problem with a diagnostic report, if any: a scene error none of whose diagnostics is
/// located or about the whole file.
fn unlocated(report: &miette::Report) -> Option<String> {
    let Some(e) = report.downcast_ref::<LangError>() else {
        return Some(format!("not a scene diagnostic: {report}"));
    };
    let located = e.labels().is_some_and(|mut l| l.next().is_some()) || e.source_code().is_none();
    (!located).then(|| format!("unlocated diagnostic: {}", e.message()))
}

fn corpus() -> Vec<(PathBuf, String, bool)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for (dir, experiment) in [("experiments/scenes", false), ("tests/scenes/good", false), ("experiments", true)] {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
            .expect("corpus folder")
            .map(|e| e.expect("entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "kdl"))
            .collect();
        paths.sort();
        files.extend(paths.into_iter().map(|p| {
            let text = std::fs::read_to_string(&p).expect("corpus file");
            (p, text, experiment)
        }));
    }
    files
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// What reading one mutant came to.
enum Outcome {
    /// A scene, an experiment, records.
    Accepted,
    /// A diagnostic, an error: as it should be.
    Refused,
    Failed(String),
}

/// Runs up to `mutants` mutants (`SPH_FUZZ_SEED`, within `SPH_FUZZ_SECONDS`) in parallel:
/// `make(i, rng)` makes mutant i and returns where it came from and its reading, which is timed
/// here with its panics caught; one over 2 s fails. Prints the counts (`words`: what the two
/// good outcomes are called) and asserts that at least `least` ran and that none failed.
fn campaign<R: FnOnce() -> Outcome>(
    name: &str,
    mutants: usize,
    least: usize,
    salt: u64,
    words: [&str; 2],
    make: impl Fn(usize, &mut Rng) -> (String, R) + Sync,
) {
    let budget = Duration::from_secs(env_or("SPH_FUZZ_SECONDS", 150));
    let seed: u64 = env_or("SPH_FUZZ_SEED", 2026);
    let start = Instant::now();
    let (ran, accepted, slowest_us) = (AtomicUsize::new(0), AtomicUsize::new(0), AtomicUsize::new(0));
    let failures = Mutex::new(Vec::new());
    (0..mutants).into_par_iter().for_each(|i| {
        if start.elapsed() > budget {
            return;
        }
        let mut rng = Rng(seed ^ (i as u64).wrapping_mul(salt));
        let (origin, read) = make(i, &mut rng);
        let t = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(read));
        let took = t.elapsed();
        slowest_us.fetch_max(took.as_micros() as usize, Ordering::Relaxed);
        ran.fetch_add(1, Ordering::Relaxed);
        let failure = match outcome {
            Err(_) => Some("panicked".to_string()),
            Ok(_) if took > Duration::from_secs(2) => Some(format!("took {took:?}")),
            Ok(Outcome::Failed(why)) => Some(why),
            Ok(Outcome::Accepted) => {
                accepted.fetch_add(1, Ordering::Relaxed);
                None
            }
            Ok(Outcome::Refused) => None,
        };
        if let Some(why) = failure {
            failures.lock().expect("failures").push(format!("mutant {i} of {origin}: {why}"));
        }
    });
    let failures = failures.into_inner().expect("failures");
    let (ran, accepted) = (ran.into_inner(), accepted.into_inner());
    println!(
        "fuzz{name}: {ran} mutants in {:.1} s (seed {seed}): {accepted} {}, {} {}, {} failures; slowest {:.1} ms",
        start.elapsed().as_secs_f64(),
        words[0],
        ran - accepted - failures.len(),
        words[1],
        failures.len(),
        slowest_us.into_inner() as f64 / 1e3
    );
    assert!(ran >= mutants.min(least), "only {ran} mutants ran in the budget");
    assert!(
        failures.is_empty(),
        "{} failures (rerun one with SPH_FUZZ_SEED={seed}):\n{}",
        failures.len(),
        failures[..failures.len().min(20)].join("\n")
    );
}

#[test]
fn mutants_end_in_a_scene_or_a_located_diagnostic() {
    let trace = std::env::var_os("SPH_FUZZ_TRACE").map(PathBuf::from);
    let corpus = corpus();
    assert!(corpus.len() >= 10, "the corpus has {} files", corpus.len());
    let mutants = env_or("SPH_FUZZ_MUTANTS", 100_000);
    campaign("", mutants, 1000, 0x2545_f491_4f6c_dd1d, ["accepted", "diagnosed"], |_, rng| {
        let (path, text, experiment) = &corpus[rng.below(corpus.len())];
        let mutant = mutate(text, rng);
        if let Some(dir) = &trace {
            // Where an abort (a stack overflow) leaves the mutant that caused it.
            std::fs::write(dir.join(format!("{:?}.kdl", std::thread::current().id())), &mutant).expect("trace file");
        }
        let read = move || {
            let result = if *experiment {
                sph::experiment::spec::parse(path, &mutant).map(drop)
            } else {
                sph::scene::parse_str("fuzz", &path.display().to_string(), &mutant, &[]).map(drop)
            };
            // What a user sees: the rendered report.
            match result {
                Ok(()) => Outcome::Accepted,
                Err(report) => {
                    std::hint::black_box(format!("{report:?}"));
                    unlocated(&report).map_or(Outcome::Refused, Outcome::Failed)
                }
            }
        };
        (path.display().to_string(), read)
    });
}

/// The records of the shipped reports' results.parquet files written as `sph exp run` writes
/// them now, with the checksums of their pages and of the whole file. (Files from before the
/// whole-file checksum are decoded trusting their footer: `results::read_frame`.)
fn results_corpus(tmp: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("reports");
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&root)
        .expect("reports folder")
        .map(|e| e.expect("entry").path().join("results.parquet"))
        .filter(|p| p.is_file())
        .collect();
    paths.sort();
    paths
        .into_iter()
        .enumerate()
        .map(|(k, p)| {
            let records: Vec<RunRecord> = results::read(&p).expect("a shipped results file reads");
            let now = tmp.join(format!("corpus-{k}.parquet"));
            results::write(&now, &records).expect("written again");
            (p, std::fs::read(&now).expect("corpus file"))
        })
        .collect()
}

/// results.parquet mutants (byte flips, deleted and duplicated ranges, truncations) read as `sph
/// report` and `sph exp run` read them: every one ends in its file's records unchanged or an error
/// naming the file, never a panic or an abort, within 2 s. (The campaign that wrote this test
/// found footer bytes that, flipped, read as other records under the pages' checksum alone, and
/// footers whose decoding overflowed the stack or asked for 2^61 bytes: hence the whole-file
/// checksum, checked before decoding.)
#[test]
fn results_mutants_end_in_records_or_an_error_naming_the_file() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let corpus = results_corpus(tmp.path());
    assert!(corpus.len() >= 10, "the corpus has {} files", corpus.len());
    let originals: Vec<Vec<RunRecord>> = corpus
        .iter()
        .map(|(_, bytes)| {
            let file = tmp.path().join("original.parquet");
            std::fs::write(&file, bytes).expect("original");
            results::read(&file).expect("an unchanged corpus file reads")
        })
        .collect();
    let mutants = env_or("SPH_FUZZ_RESULTS", 4000);
    let name = format!(" results.parquet ({} files)", corpus.len());
    campaign(&name, mutants, 500, 0x9e37_79b9_7f4a_7c15, ["read", "refused"], |i, rng| {
        let k = rng.below(corpus.len());
        let (origin, good) = &corpus[k];
        let mut b = good.clone();
        for _ in 0..1 + rng.below(3) {
            let at = rng.below(b.len());
            match rng.below(4) {
                0 => b[at] ^= 1 << rng.below(8),
                1 => drop(b.drain(at..(at + 1 + rng.below(64)).min(b.len()))),
                2 => {
                    let piece = b[at..(at + 1 + rng.below(64)).min(b.len())].to_vec();
                    let to = rng.below(b.len() + 1);
                    b.splice(to..to, piece);
                }
                _ => b.truncate(at),
            }
            if b.is_empty() {
                b.push(0);
            }
        }
        let path = tmp.path().join(format!("mutant-{i}.parquet"));
        std::fs::write(&path, &b).expect("mutant file");
        let original = &originals[k];
        let read = move || {
            let outcome = match results::read::<RunRecord>(&path) {
                Ok(records) if records == *original => Outcome::Accepted,
                Ok(_) => Outcome::Failed("a mutant read as other records".into()),
                Err(e) if e.to_string().contains(&path.display().to_string()) => Outcome::Refused,
                Err(e) => Outcome::Failed(format!("error without the file: {e}")),
            };
            let _ = std::fs::remove_file(&path);
            outcome
        };
        (origin.display().to_string(), read)
    });
}
