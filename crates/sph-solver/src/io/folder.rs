//! The output folder of a run: one writer at a time, and never a mix of two runs' files.
//!
//! `claim` takes an exclusive advisory lock (flock) on `DIR/.sph.lock`, which names its holder
//! (pid, host, start time) so a second run can say who holds it; the OS drops the lock when the
//! holder exits, however it exits, so a lock file left by a dead process is simply taken over.
//! The lock file is never removed (removing it would let two runs lock two different files of
//! the same name). A folder that holds outputs of an earlier run is refused unless `force`,
//! which removes exactly the files sph writes; anything else in the folder is never touched,
//! and `force` refuses a folder that holds it (so `--out ~ --force` cannot wipe a home folder).

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The lock file's name inside the output folder.
pub const LOCK_FILE: &str = ".sph.lock";

/// Entries named in an error before "and N more".
const NAMED: usize = 5;

#[derive(Debug, thiserror::Error)]
pub enum FolderError {
    #[error(
        "output folder {dir} is in use by another sph run ({holder}); wait for it to finish or choose another --out"
    )]
    Busy { dir: PathBuf, holder: String },
    #[error(
        "output folder {dir} holds the outputs of an earlier run ({entries}); give --force to replace them, or \
         choose another --out"
    )]
    Earlier { dir: PathBuf, entries: String },
    #[error(
        "output folder {dir} holds files that sph does not write ({entries}); --force removes only sph's own \
         outputs: move those away or choose another --out"
    )]
    Foreign { dir: PathBuf, entries: String },
    #[error("cannot prepare the output folder: {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("rank 0 could not take the output folder {dir} (its own error says why); every rank stops")]
    OtherRank { dir: PathBuf },
}

impl crate::ExitStatus for FolderError {
    /// 2 when the folder is refused (nothing of this run is written), 1 when it cannot be written.
    fn exit_code(&self) -> i32 {
        match self {
            FolderError::Io { .. } => 1,
            FolderError::Busy { .. }
            | FolderError::Earlier { .. }
            | FolderError::Foreign { .. }
            | FolderError::OtherRank { .. } => 2,
        }
    }
}

/// The lock on an output folder, held until dropped.
#[derive(Debug)]
pub struct FolderLock {
    _file: File,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FolderError {
    let path = path.to_path_buf();
    move |source| FolderError::Io { path, source }
}

/// Creates `dir` and locks it for this process (`sph exp run` locks its experiment folder so;
/// `claim` does for a run's).
pub fn lock(dir: &Path, host: &str) -> Result<FolderLock, FolderError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let lock_path = dir.join(LOCK_FILE);
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&lock_path)
        .map_err(io(&lock_path))?;
    match file.try_lock() {
        Ok(()) => {}
        Err(TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.split_whitespace().collect::<Vec<_>>().join(" ");
            let holder = if holder.is_empty() { "its lock file names no holder yet".to_string() } else { holder };
            return Err(FolderError::Busy { dir: dir.to_path_buf(), holder });
        }
        Err(TryLockError::Error(e)) => return Err(FolderError::Io { path: lock_path, source: e }),
    }
    let owner = format!("pid {} on {host} since {}\n", std::process::id(), crate::provenance::now_utc());
    file.set_len(0)
        .and_then(|_| file.rewind())
        .and_then(|_| file.write_all(owner.as_bytes()))
        .and_then(|_| file.sync_all())
        .map_err(io(&lock_path))?;
    Ok(FolderLock { _file: file })
}

/// Creates `dir`, locks it for this process and checks that it holds no earlier outputs
/// (removing them when `force`). `keep` are files of this run already in the folder (the scene
/// being run, when it lies there): they count as neither.
pub fn claim(dir: &Path, force: bool, keep: &[PathBuf], host: &str) -> Result<FolderLock, FolderError> {
    let lock = lock(dir, host)?;
    let keep: Vec<&std::ffi::OsStr> =
        keep.iter().filter(|k| same_dir(k.parent(), dir)).filter_map(|k| k.file_name()).collect();
    let (mut ours, mut foreign) = (Vec::new(), Vec::new());
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let entry = entry.map_err(io(dir))?;
        let name = entry.file_name();
        if name == LOCK_FILE || keep.contains(&name.as_os_str()) {
            continue;
        }
        if is_output(&entry.path()) {
            ours.push(entry.path());
        } else {
            foreign.push(entry.path());
        }
    }
    ours.sort();
    foreign.sort();
    if !foreign.is_empty() {
        return Err(FolderError::Foreign { dir: dir.to_path_buf(), entries: list(&foreign) });
    }
    if !ours.is_empty() && !force {
        return Err(FolderError::Earlier { dir: dir.to_path_buf(), entries: list(&ours) });
    }
    for path in &ours {
        super::remove_entry(path).map_err(io(path))?;
    }
    Ok(lock)
}

/// Removes the temporary files (`atomic::TEMP_PREFIX`) that a killed process left in `dir` and
/// its subfolders: a resumed run, which holds the lock, goes on in the folder.
pub fn remove_temporaries(dir: &Path) -> Result<(), FolderError> {
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let entry = entry.map_err(io(dir))?;
        let path = entry.path();
        let kind = entry.file_type().map_err(io(&path))?;
        if kind.is_dir() {
            remove_temporaries(&path)?;
        } else if is_temporary(&entry.file_name().to_string_lossy()) {
            std::fs::remove_file(&path).map_err(io(&path))?;
        }
    }
    Ok(())
}

/// Whether `parent` (of a kept file) is the folder `dir`.
fn same_dir(parent: Option<&Path>, dir: &Path) -> bool {
    let parent = match parent {
        Some(p) if p.as_os_str().is_empty() => Path::new("."),
        Some(p) => p,
        None => return false,
    };
    match (parent.canonicalize(), dir.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Whether `path` is something a run writes: the summary, the CSV logs, the scene copy, the
/// collection, the frames and boundary (files, or folders of `piece_RRRR.vtu`).
fn is_output(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else { return false };
    let meta = match path.symlink_metadata() {
        Ok(m) => m,
        Err(_) => return false,
    };
    if meta.is_dir() {
        let pieces_only = |dir: &Path| {
            std::fs::read_dir(dir).is_ok_and(|entries| {
                entries.filter_map(Result::ok).all(|e| {
                    let n = e.file_name();
                    let n = n.to_string_lossy();
                    e.file_type().is_ok_and(|t| t.is_file())
                        && (is_numbered(&n, "piece_", 4, ".vtu") || is_temporary(&n))
                })
            })
        };
        let checkpoints_only = |dir: &Path| {
            std::fs::read_dir(dir).is_ok_and(|entries| {
                entries.filter_map(Result::ok).all(|e| super::checkpoint::is_checkpoint_entry(&e.path()))
            })
        };
        return ((name == "boundary" || is_numbered(name, "frame_", 5, "")) && pieces_only(path))
            || (name == super::checkpoint::DIR && checkpoints_only(path));
    }
    matches!(
        name,
        "summary.json"
            | "timings.csv"
            | "probes.csv"
            | "frames.pvd"
            | "scene.kdl"
            | super::vtu::BOUNDARY_FILE
            | super::vtu::BOUNDARY_INDEX
    ) || is_numbered(name, "frame_", 5, ".vtu")
        || is_numbered(name, "frame_", 5, ".pvtu")
        || (meta.is_file() && is_temporary(name))
}

/// A file an atomic write of sph's had not yet renamed into place when its process died.
fn is_temporary(name: &str) -> bool {
    name.starts_with(super::atomic::TEMP_PREFIX)
}

/// `name` is `prefix`, at least `digits` decimal digits, `suffix`.
fn is_numbered(name: &str, prefix: &str, digits: usize, suffix: &str) -> bool {
    name.strip_prefix(prefix)
        .and_then(|rest| rest.strip_suffix(suffix))
        .is_some_and(|n| n.len() >= digits && n.bytes().all(|b| b.is_ascii_digit()))
}

/// "a, b, c, d, e and 3 more" (file names).
fn list(paths: &[PathBuf]) -> String {
    let names: Vec<String> =
        paths.iter().take(NAMED).map(|p| p.file_name().unwrap_or_default().to_string_lossy().into_owned()).collect();
    let mut text = names.join(", ");
    if paths.len() > NAMED {
        text.push_str(&format!(" and {} more", paths.len() - NAMED));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_names() {
        for name in ["frame_00000", "frame_123456"] {
            assert!(is_numbered(name, "frame_", 5, ""), "{name}");
        }
        for name in ["frame_0000", "frame_0000a", "frame_", "xframe_00000"] {
            assert!(!is_numbered(name, "frame_", 5, ""), "{name}");
        }
        assert!(is_numbered("frame_00012.pvtu", "frame_", 5, ".pvtu"));
        assert!(!is_numbered("frame_00012.vtu.bak", "frame_", 5, ".vtu"));
    }

    #[test]
    fn force_removes_only_outputs_and_a_held_lock_is_busy() {
        let dir = tempfile::tempdir().expect("tempdir");
        let d = dir.path();
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        std::fs::create_dir(d.join("frame_00000")).unwrap();
        std::fs::write(d.join("frame_00000/piece_0000.vtu"), "").unwrap();
        std::fs::write(d.join("frame_00000.pvtu"), "").unwrap();
        // What a killed process left of its atomic writes.
        std::fs::write(d.join(".sph-tmp.Ab12Cd"), "half").unwrap();
        std::fs::write(d.join("frame_00000/.sph-tmp.Ef34Gh"), "half").unwrap();
        // A checkpoint, and one a killed run left partial.
        for (step, file) in [(12, "checkpoint.json"), (24, "rank-0001.bin")] {
            let dir = d.join(format!("checkpoints/step-{step:010}"));
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(dir.join(file), "").unwrap();
        }
        let err = claim(d, false, &[], "here").expect_err("earlier outputs");
        assert!(matches!(err, FolderError::Earlier { .. }), "{err}");
        assert!(err.to_string().contains("frame_00000.pvtu"), "{err}");
        let lock = claim(d, true, &[], "here").expect("force");
        let left: Vec<_> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, vec![std::ffi::OsString::from(LOCK_FILE)]);
        let busy = claim(d, true, &[], "there").expect_err("held");
        assert!(busy.to_string().contains(&format!("pid {} on here", std::process::id())), "{busy}");
        drop(lock);
        std::fs::write(d.join("notes.txt"), "mine").unwrap();
        let foreign = claim(d, true, &[], "here").expect_err("foreign file");
        assert!(matches!(foreign, FolderError::Foreign { .. }) && foreign.to_string().contains("notes.txt"));
        assert!(d.join("notes.txt").exists(), "never removed");
        let kept = claim(d, false, &[d.join("notes.txt")], "here");
        assert!(kept.is_ok(), "the run's own scene counts as neither: {kept:?}");
    }
}
