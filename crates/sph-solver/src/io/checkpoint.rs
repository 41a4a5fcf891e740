//! Checkpoints: what a run needs to go on where it stopped. `OUT/checkpoints/step-NNNNNNNNNN/`
//! holds one part per rank (`rank-RRRR.bin`: the particles the rank owns, in its backend's
//! order, with positions, velocities, the accelerations of the last force pass, the densities
//! of the last density pass (`backend::Particles`) and ids, then the
//! SHA-256 of all that) and rank 0's manifest (`checkpoint.json`: time, step, the run's counters,
//! the decomposition's cuts, each part's size and checksum). Every file is written whole
//! (`io::atomic`); the manifest is written last, after every rank's part, so a checkpoint without
//! one is partial and never read. A part whose size or checksum disagrees with the manifest is
//! refused, never loaded.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::backend::halo::DecompState;
use crate::backend::Particles;
use crate::io::{atomic, OutputError};

/// The folder of a run's checkpoints, inside its output folder.
pub const DIR: &str = "checkpoints";
/// The manifest of one checkpoint, written after all its parts.
pub const MANIFEST: &str = "checkpoint.json";
/// The version of the layout below; a checkpoint of another is refused.
pub const FORMAT: u32 = 2;
/// Complete checkpoints kept: older ones are removed once a newer one is whole.
const KEEP: usize = 2;
const MAGIC: &[u8; 8] = b"SPHCKPT2";
/// Bytes per particle: position, velocity, acceleration, density, id.
const PER_PARTICLE: usize = 44;
const DIGEST: usize = 32;

// The parts hold the host's f32 and u32 as they are in memory.
const _: () = assert!(cfg!(target_endian = "little"), "checkpoint parts are little-endian");

/// One rank's part, as the manifest names it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Part {
    pub file: String,
    pub particles: u64,
    pub sha256: String,
}

/// What the run driver needs to go on exactly as an uninterrupted run would.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct RunState {
    /// The last step's reductions, which choose the next dt \[m/s, m/s^2\].
    pub max_speed: f64,
    pub max_accel: f64,
    /// The running maximum of the density error.
    pub max_density_error: f64,
    /// Fluid particles at t = 0 (for the summary's lost particles).
    pub initial_particles: i64,
    /// When the next probe sample, frame and checkpoint are due \[s\].
    pub next_probe: f64,
    pub next_frame: f64,
    pub next_checkpoint: f64,
    /// The frames written so far (time, file), and the boundary file.
    pub frames: Vec<(f64, PathBuf)>,
    pub boundary: Option<PathBuf>,
    /// The image recorder's next time and images written.
    pub render: Option<(f64, usize)>,
    /// The lengths of timings.csv and probes.csv at the checkpoint \[bytes\]: a resume cuts them
    /// back to these, so that no row appears twice.
    pub timings_bytes: u64,
    pub probes_bytes: u64,
    /// Sums over the steps so far: step seconds, ghosts, rank-steps, migrations, bytes sent,
    /// steps whose ownership was checked.
    pub step_seconds: f64,
    pub ghosts: u64,
    pub rank_steps: u64,
    pub migrated: u64,
    pub bytes: u64,
    pub ownership_checks: u64,
}

/// A checkpoint's manifest.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    pub format: u32,
    pub scene: String,
    /// SHA-256 of the validated scene (its JSON, overrides applied): a resume must simulate
    /// the same scene.
    pub scene_sha256: String,
    /// The scene file and the `--set` overrides of the run.
    pub scene_file: String,
    pub overrides: Vec<String>,
    /// The run's `--steps` / `--until`, which a resume keeps unless it gives its own.
    pub stop_steps: Option<u64>,
    pub stop_until: Option<f64>,
    pub step: u64,
    pub time: f64,
    pub particles: u64,
    /// One per rank, in rank order.
    pub parts: Vec<Part>,
    /// The cuts and balancing state (several ranks).
    pub decomposition: Option<DecompState>,
    pub run: RunState,
}

/// A checkpoint that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("no complete checkpoint in {dir}{}", partial_note(*.partial))]
    NotFound { dir: PathBuf, partial: usize },
    #[error("checkpoint {path} is corrupt: {why}; it is not loaded{}", older_note(.older))]
    Corrupt { path: PathBuf, why: String, older: Option<PathBuf> },
    #[error("checkpoint {path} is of {what}, but {this}; resume with the scene and settings of the checkpointed run")]
    Mismatch { path: PathBuf, what: String, this: String },
    #[error("cannot read checkpoint {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

fn partial_note(partial: usize) -> String {
    match partial {
        0 => {
            " (the run wrote none: give `output checkpoint-interval=...`, or stop it with SIGINT / SIGTERM)".to_string()
        }
        n => format!(" ({n} partial, without a manifest: the run stopped while writing them)"),
    }
}

fn older_note(older: &Option<PathBuf>) -> String {
    older.as_ref().map_or(String::new(), |p| format!(" (remove it to resume from the older {})", p.display()))
}

impl crate::ExitStatus for CheckpointError {
    fn exit_code(&self) -> i32 {
        match self {
            CheckpointError::Io { .. } => 1,
            _ => 2,
        }
    }
}

/// The SHA-256 of a validated scene, as the manifest keeps it.
pub fn scene_hash(scene: &crate::scene::Scene) -> String {
    let json = serde_json::to_vec(scene).expect("a scene is plain data");
    crate::provenance::sha256_hex(&json)
}

/// The folder of the checkpoint after `step` steps.
pub fn step_dir(out: &Path, step: u64) -> PathBuf {
    out.join(DIR).join(format!("step-{step:010}"))
}

fn part_name(rank: usize) -> String {
    format!("rank-{rank:04}.bin")
}

fn hex(digest: &[u8]) -> String {
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

/// Writes rank `rank`'s part of the checkpoint in `dir` (created), whole or not at all.
pub fn write_part(dir: &Path, rank: usize, p: &Particles) -> Result<Part, OutputError> {
    let path = dir.join(part_name(rank));
    let io = |source| OutputError::Io { path: path.clone(), source };
    std::fs::create_dir_all(dir).map_err(io)?;
    let mut bytes = Vec::with_capacity(16 + p.len() * PER_PARTICLE + DIGEST);
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&(p.len() as u64).to_le_bytes());
    for field in [&p.position, &p.velocity, &p.acceleration] {
        bytes.extend_from_slice(bytemuck::cast_slice(field));
    }
    bytes.extend_from_slice(bytemuck::cast_slice(&p.density));
    bytes.extend_from_slice(bytemuck::cast_slice(&p.id));
    let digest = Sha256::digest(&bytes);
    bytes.extend_from_slice(&digest);
    atomic::write(&path, &bytes).map_err(io)?;
    Ok(Part { file: part_name(rank), particles: p.len() as u64, sha256: hex(&digest) })
}

/// Reads a part the manifest names, refusing one whose size or checksum disagrees.
pub fn read_part(dir: &Path, part: &Part) -> Result<Particles, CheckpointError> {
    let path = dir.join(&part.file);
    let bytes = std::fs::read(&path).map_err(|source| CheckpointError::Io { path: path.clone(), source })?;
    let corrupt = |why: String| CheckpointError::Corrupt { path: path.clone(), why, older: None };
    let n = part.particles as usize;
    let expected = 16 + n * PER_PARTICLE + DIGEST;
    if bytes.len() != expected {
        return Err(corrupt(format!(
            "{} bytes where {n} particles take {expected} (the file was cut short or changed)",
            bytes.len()
        )));
    }
    let (body, digest) = bytes.split_at(expected - DIGEST);
    let computed = Sha256::digest(body);
    if digest != computed.as_slice() || hex(&computed) != part.sha256 {
        return Err(corrupt("its SHA-256 differs from the one recorded when it was written".to_string()));
    }
    if &body[..8] != MAGIC || u64::from_le_bytes(body[8..16].try_into().expect("8 bytes")) != part.particles {
        return Err(corrupt("its header is not that of an sph checkpoint part of this size".to_string()));
    }
    let mut at = 16;
    let mut take = |len: usize| {
        let slice = &body[at..at + len];
        at += len;
        slice
    };
    let position = bytemuck::pod_collect_to_vec(take(n * 12));
    let velocity = bytemuck::pod_collect_to_vec(take(n * 12));
    let acceleration = bytemuck::pod_collect_to_vec(take(n * 12));
    let density = bytemuck::pod_collect_to_vec(take(n * 4));
    let id = bytemuck::pod_collect_to_vec(take(n * 4));
    Ok(Particles { position, velocity, acceleration, density, id })
}

/// Writes the manifest, which completes the checkpoint in `dir`, and removes all but the
/// newest complete checkpoints (and partial ones older than this).
pub fn commit(out: &Path, dir: &Path, manifest: &Manifest) -> Result<(), OutputError> {
    let path = dir.join(MANIFEST);
    let json =
        serde_json::to_string_pretty(manifest).map_err(|source| OutputError::Json { path: path.clone(), source })?;
    atomic::write(&path, json + "\n").map_err(|source| OutputError::Io { path, source })?;
    let (complete, partial) = list(out).map_err(|source| OutputError::Io { path: out.join(DIR), source })?;
    let stale = complete.iter().skip(KEEP).chain(partial.iter().filter(|(step, _)| *step < manifest.step));
    for (_, old) in stale {
        std::fs::remove_dir_all(old).map_err(|source| OutputError::Io { path: old.clone(), source })?;
    }
    Ok(())
}

/// Checkpoint folders with their steps.
type Folders = Vec<(u64, PathBuf)>;

/// The checkpoints in `out`, newest first: the complete ones and the partial ones (by step).
fn list(out: &Path) -> std::io::Result<(Folders, Folders)> {
    let (mut complete, mut partial) = (Vec::new(), Vec::new());
    let dir = out.join(DIR);
    if !dir.exists() {
        return Ok((complete, partial));
    }
    for entry in std::fs::read_dir(&dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let Some(step) = name.to_str().and_then(|n| n.strip_prefix("step-")).and_then(|s| s.parse::<u64>().ok()) else {
            continue;
        };
        if entry.path().join(MANIFEST).is_file() {
            complete.push((step, entry.path()));
        } else {
            partial.push((step, entry.path()));
        }
    }
    complete.sort_by_key(|c| std::cmp::Reverse(c.0));
    partial.sort_by_key(|c| std::cmp::Reverse(c.0));
    Ok((complete, partial))
}

/// The newest complete checkpoint in `out`: its folder and manifest. A manifest that cannot be
/// read is an error, not a reason to fall back silently to an older checkpoint.
pub fn newest(out: &Path) -> Result<(PathBuf, Manifest), CheckpointError> {
    let (complete, partial) = list(out).map_err(|source| CheckpointError::Io { path: out.join(DIR), source })?;
    let Some((_, dir)) = complete.first() else {
        return Err(CheckpointError::NotFound { dir: out.join(DIR), partial: partial.len() });
    };
    let path = dir.join(MANIFEST);
    let corrupt = |why: String| CheckpointError::Corrupt {
        path: path.clone(),
        why,
        older: complete.get(1).map(|(_, d)| d.clone()),
    };
    let text = std::fs::read_to_string(&path).map_err(|e| corrupt(e.to_string()))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| corrupt(e.to_string()))?;
    if manifest.format != FORMAT {
        return Err(corrupt(format!("it has format {} (this sph reads {FORMAT})", manifest.format)));
    }
    Ok((dir.clone(), manifest))
}

/// Reads every part of a checkpoint, in rank order, into one set.
pub fn read_all(dir: &Path, manifest: &Manifest) -> Result<Particles, CheckpointError> {
    let mut all = Particles::default();
    for part in &manifest.parts {
        let p = read_part(dir, part)?;
        all.position.extend(p.position);
        all.velocity.extend(p.velocity);
        all.acceleration.extend(p.acceleration);
        all.density.extend(p.density);
        all.id.extend(p.id);
    }
    Ok(all)
}

/// Whether `path` (an entry of `OUT/checkpoints`) is a checkpoint folder sph wrote.
pub fn is_checkpoint_entry(path: &Path) -> bool {
    let named = |n: &str| {
        n == MANIFEST
            || n.starts_with(atomic::TEMP_PREFIX)
            || n.strip_prefix("rank-").and_then(|r| r.strip_suffix(".bin")).is_some_and(|r| r.parse::<u32>().is_ok())
    };
    let step = path.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_prefix("step-"));
    step.is_some_and(|s| s.parse::<u64>().is_ok())
        && std::fs::read_dir(path).is_ok_and(|entries| {
            entries
                .filter_map(Result::ok)
                .all(|e| e.file_type().is_ok_and(|t| t.is_file()) && e.file_name().to_str().is_some_and(named))
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn particles(n: usize) -> Particles {
        Particles {
            position: (0..n).map(|i| [i as f32, 0.5, -1.0]).collect(),
            velocity: (0..n).map(|i| [0.0, i as f32 * 1e-3, 2.0]).collect(),
            acceleration: (0..n).map(|i| [-9.81, 0.0, i as f32]).collect(),
            density: (0..n).map(|i| 1000.0 + i as f32).collect(),
            id: (0..n as u32).rev().collect(),
        }
    }

    #[test]
    fn a_part_reads_back_bit_for_bit_and_a_changed_byte_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = particles(7);
        let part = write_part(dir.path(), 3, &p).unwrap();
        assert_eq!(part.file, "rank-0003.bin");
        let back = read_part(dir.path(), &part).unwrap();
        assert_eq!(
            (back.position, back.velocity, back.acceleration, back.id),
            (p.position, p.velocity, p.acceleration, p.id)
        );
        assert_eq!(back.density, p.density);
        let path = dir.path().join(&part.file);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[40] ^= 0x10;
        std::fs::write(&path, &bytes).unwrap();
        let err = read_part(dir.path(), &part).unwrap_err();
        assert!(err.to_string().contains("SHA-256") && err.to_string().contains("rank-0003.bin"), "{err}");
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let err = read_part(dir.path(), &part).unwrap_err();
        assert!(err.to_string().contains("cut short"), "{err}");
    }

    #[test]
    fn only_complete_checkpoints_are_found_and_the_oldest_are_removed() {
        let out = tempfile::tempdir().unwrap();
        let out = out.path();
        assert!(matches!(newest(out), Err(CheckpointError::NotFound { partial: 0, .. })));
        let manifest = |step| Manifest {
            format: FORMAT,
            scene: "s".into(),
            scene_sha256: String::new(),
            scene_file: String::new(),
            overrides: Vec::new(),
            stop_steps: None,
            stop_until: None,
            step,
            time: step as f64 * 1e-3,
            particles: 2,
            parts: Vec::new(),
            decomposition: None,
            run: RunState::default(),
        };
        for step in [10, 20, 30] {
            let dir = step_dir(out, step);
            write_part(&dir, 0, &particles(2)).unwrap();
            commit(out, &dir, &manifest(step)).unwrap();
        }
        // A checkpoint whose manifest was never written: the run was killed while writing it.
        write_part(&step_dir(out, 40), 0, &particles(2)).unwrap();
        let (dir, m) = newest(out).unwrap();
        assert_eq!((dir, m.step), (step_dir(out, 30), 30));
        assert!(!step_dir(out, 10).exists() && step_dir(out, 20).exists(), "two complete ones are kept");
        assert!(step_dir(out, 40).exists(), "a newer partial one is left for the run writing it");
        assert!(is_checkpoint_entry(&step_dir(out, 40)) && is_checkpoint_entry(&step_dir(out, 30)));
        std::fs::write(step_dir(out, 30).join(MANIFEST), "{ not json").unwrap();
        let err = newest(out).unwrap_err();
        assert!(matches!(err, CheckpointError::Corrupt { older: Some(_), .. }), "{err}");
        assert!(err.to_string().contains("step-0000000020"), "names the older one: {err}");
    }
}
