//! Files that are whole or absent. Each is written to a temporary file beside its final path,
//! flushed to the disk (fsync) and renamed over the path, so that a kill, a crash or a full disk
//! never leaves part of a file under its final name, and a reader (ParaView following
//! `frames.pvd`, `sph view` replaying a run that is still going) never sees one half written.
//! A failed write removes its temporary file; one left by a killed process is named
//! `.sph-tmp.*`, which `folder::claim` counts among sph's own outputs.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// How the temporary files begin.
pub const TEMP_PREFIX: &str = ".sph-tmp.";

/// A file being written that appears under its name only when committed, whole; dropped
/// uncommitted, it is removed. For a file written piece by piece by an encoder that owns the
/// `File` (an animation, frame after frame); `write_with` covers a file written in one go.
pub struct Pending {
    temp: tempfile::TempPath,
    /// A handle of the same file, to flush it to the disk at the commit.
    file: File,
    path: PathBuf,
}

/// Starts `path`: the file to write into, and what commits it.
pub fn begin(path: &Path) -> std::io::Result<(File, Pending)> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut builder = tempfile::Builder::new();
    builder.prefix(TEMP_PREFIX);
    // The mode `File::create` gives (rw for all, less the umask), not a temporary file's 0600.
    #[cfg(unix)]
    builder.permissions(std::os::unix::fs::PermissionsExt::from_mode(0o666));
    let (file, temp) = builder.tempfile_in(dir)?.into_parts();
    let handle = file.try_clone()?;
    Ok((file, Pending { temp, file: handle, path: path.to_path_buf() }))
}

impl Pending {
    /// Flushes the file to the disk and renames it over the path. Everything written into the
    /// file must have left its buffers first.
    pub fn commit(self) -> std::io::Result<()> {
        self.file.sync_all()?;
        self.temp.persist(&self.path).map_err(|e| e.error)
    }
}

/// Writes `path` whole through `write` (buffered), or leaves it as it was.
pub fn write_with(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<&mut File>) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let (mut file, pending) = begin(path)?;
    let mut out = BufWriter::new(&mut file);
    write(&mut out)?;
    out.flush()?;
    drop(out);
    pending.commit()
}

/// Writes `bytes` to `path` whole, or leaves it as it was.
pub fn write(path: &Path, bytes: impl AsRef<[u8]>) -> std::io::Result<()> {
    write_with(path, |out| out.write_all(bytes.as_ref()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> =
            std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.json");
        write(&path, "old").unwrap();
        let failed = write_with(&path, |out| {
            out.write_all(b"half of the new")?;
            Err(std::io::Error::other("disk full"))
        });
        assert_eq!(failed.unwrap_err().to_string(), "disk full");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert_eq!(names(dir.path()), ["summary.json"]);
        write(&path, "new").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        assert_eq!(names(dir.path()), ["summary.json"]);
    }

    #[test]
    fn a_pending_file_appears_only_when_committed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("animation.png");
        let (mut file, pending) = begin(&path).unwrap();
        file.write_all(b"frame 1").unwrap();
        drop((file, pending));
        assert!(names(dir.path()).is_empty(), "an abandoned file leaves nothing");
        let (mut file, pending) = begin(&path).unwrap();
        file.write_all(b"frame 1, frame 2").unwrap();
        assert!(!path.exists(), "not under its name before the commit");
        pending.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "frame 1, frame 2");
        assert_eq!(names(dir.path()), ["animation.png"]);
    }

    #[cfg(unix)]
    #[test]
    fn files_get_the_modes_of_file_create() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let (ours, plain) = (dir.path().join("a"), dir.path().join("b"));
        write(&ours, "x").unwrap();
        std::fs::write(&plain, "x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), mode(&plain));
    }
}
