//! Run outputs: ParaView frames (VTU), per-step timings and probes (CSV), the run summary (JSON),
//! the output folder's lock. Files are written whole or not at all (`atomic`); the CSV streams
//! end in a whole row whatever happens.

pub mod atomic;
pub mod checkpoint;
pub mod folder;
pub mod summary;
pub mod vtu;

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// An output file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("cannot write {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("cannot write frame {path}: {message}")]
    Vtk { path: PathBuf, message: String },
    #[error("cannot write {path}: {source}")]
    Csv { path: PathBuf, source: csv::Error },
    #[error("cannot write {path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("another rank could not write its part of a frame in {dir} (its own error says why); every rank stops")]
    OtherRank { dir: PathBuf },
}

/// Removes a file, or a folder with what it holds (a link itself, never its target).
pub(crate) fn remove_entry(path: &Path) -> std::io::Result<()> {
    if path.symlink_metadata()?.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    }
}

/// Creates the output folder (and parents).
pub fn create_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::Io { path: dir.to_path_buf(), source })
}

/// A CSV file written row by row, each row in one write straight to the file, so that a crash
/// keeps every row written before it. A row that cannot be written whole (a full disk, a file
/// size limit) is cut off again: the file always ends with its last whole row.
pub struct CsvLog {
    path: PathBuf,
    file: File,
    /// The length of the file up to its last whole row.
    whole: u64,
}

impl CsvLog {
    pub fn create(path: PathBuf, header: &[String]) -> Result<Self, OutputError> {
        let file = File::create(&path).map_err(|source| OutputError::Io { path: path.clone(), source })?;
        let mut log = Self { path, file, whole: 0 };
        log.record(header)?;
        Ok(log)
    }

    /// Goes on with the log at `path` from its first `len` bytes (a checkpoint's length of it):
    /// the rows after are cut off, so that a resumed run writes none twice.
    pub fn resume(path: PathBuf, len: u64) -> Result<Self, OutputError> {
        let io = |source| OutputError::Io { path: path.clone(), source };
        let mut file = std::fs::OpenOptions::new().write(true).open(&path).map_err(io)?;
        let found = file.metadata().map_err(io)?.len();
        if found < len {
            return Err(io(std::io::Error::other(format!(
                "it has {found} bytes, fewer than the {len} it had at the checkpoint"
            ))));
        }
        file.set_len(len).and_then(|()| file.seek(SeekFrom::Start(len))).map_err(io)?;
        Ok(Self { path, file, whole: len })
    }

    /// The length of the file up to its last whole row \[bytes\].
    pub fn bytes(&self) -> u64 {
        self.whole
    }

    pub fn row(&mut self, values: &[f64]) -> Result<(), OutputError> {
        self.write(values.iter().map(|v| v.to_string()))
    }

    pub fn record(&mut self, values: &[String]) -> Result<(), OutputError> {
        self.write(values)
    }

    fn write<I: IntoIterator<Item = T>, T: AsRef<[u8]>>(&mut self, values: I) -> Result<(), OutputError> {
        let csv = |source| OutputError::Csv { path: self.path.clone(), source };
        let mut encoder = csv::Writer::from_writer(Vec::new());
        encoder.write_record(values).map_err(csv)?;
        let line = encoder.into_inner().map_err(|e| csv(e.into_error().into()))?;
        match self.file.write_all(&line) {
            Ok(()) => {
                self.whole += line.len() as u64;
                Ok(())
            }
            Err(source) => {
                // Best effort: the error is the write's, whether or not the cut succeeds.
                let _ = self.file.set_len(self.whole).and_then(|()| self.file.seek(SeekFrom::Start(self.whole)));
                Err(OutputError::Io { path: self.path.clone(), source })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    /// The cut itself (a row half written when the file reaches its size limit) is exercised by
    /// tests/faults.rs under RLIMIT_FSIZE, where writes really stop part way.
    fn a_failed_row_names_the_file_and_keeps_the_rows_before() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("probes.csv");
        let mut log = CsvLog::create(path.clone(), &["t".to_string(), "h".to_string()]).unwrap();
        log.row(&[0.5, 1.25]).unwrap();
        // A write that fails: the file is read-only underneath the log.
        let whole = std::fs::read_to_string(&path).unwrap();
        log.file = File::open(&path).unwrap();
        let err = log.row(&[1.0, 2.0]).unwrap_err();
        assert!(err.to_string().contains("probes.csv"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), whole);
        assert_eq!(whole, "t,h\n0.5,1.25\n");
    }
}
