//! Run outputs: ParaView frames (VTU), per-step timings and probes (CSV), the run summary (JSON),
//! the output folder's lock.

pub mod folder;
pub mod summary;
pub mod vtu;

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

/// Creates the output folder (and parents).
pub fn create_dir(dir: &Path) -> Result<(), OutputError> {
    std::fs::create_dir_all(dir).map_err(|source| OutputError::Io { path: dir.to_path_buf(), source })
}

/// A CSV file written row by row and flushed after each, so a crash keeps what was written.
pub struct CsvLog {
    path: PathBuf,
    writer: csv::Writer<std::fs::File>,
}

impl CsvLog {
    pub fn create(path: PathBuf, header: &[String]) -> Result<Self, OutputError> {
        let mut writer =
            csv::Writer::from_path(&path).map_err(|source| OutputError::Csv { path: path.clone(), source })?;
        writer.write_record(header).map_err(|source| OutputError::Csv { path: path.clone(), source })?;
        Ok(Self { path, writer })
    }

    pub fn row(&mut self, values: &[f64]) -> Result<(), OutputError> {
        let result = self.writer.write_record(values.iter().map(|v| v.to_string()));
        self.finish(result)
    }

    pub fn record(&mut self, values: &[String]) -> Result<(), OutputError> {
        let result = self.writer.write_record(values);
        self.finish(result)
    }

    fn finish(&mut self, result: Result<(), csv::Error>) -> Result<(), OutputError> {
        result
            .and_then(|_| self.writer.flush().map_err(csv::Error::from))
            .map_err(|source| OutputError::Csv { path: self.path.clone(), source })
    }
}
