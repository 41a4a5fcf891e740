//! `summary.json` (one per run) and the per-step timing rows (`timings.csv`); both are
//! `Serialize` records, so their schemas are derived, never listed by hand.

use serde::Serialize;

use crate::backend::PhaseTimes;

/// The result of one run.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scene: String,
    pub scene_file: String,
    pub backend: String,
    pub device: String,
    pub ranks: u32,
    /// Fluid particles.
    pub particles: u64,
    pub boundary_particles: u64,
    pub steps: u64,
    /// Simulated time reached \[s\].
    pub sim_time: f64,
    /// Wall time of the whole run, set-up and outputs included \[s\].
    pub wall_seconds: f64,
    /// Wall time spent in steps (sum of the phase times) \[s\].
    pub step_seconds: f64,
    /// Fluid particles x steps / step_seconds.
    pub particle_updates_per_second: f64,
    /// Median time per step of each phase \[s\].
    pub phase_median: PhaseTimes,
    pub mean_neighbours: f64,
    pub effects: Vec<String>,
    pub kernel: String,
    pub spacing: f64,
    pub kernel_radius: f64,
    /// Particles at the end minus at the start (0 unless particles were lost).
    pub lost_particles: i64,
    /// Largest (rho - rho0) / rho0 over the run.
    pub max_density_error: f64,
    /// "ok", or the reason the run stopped.
    pub status: String,
    pub frames: u64,
}

/// One row of `timings.csv`.
#[derive(Debug, Clone, Serialize)]
pub struct TimingRow {
    pub step: u64,
    /// Simulated time after the step \[s\].
    pub time: f64,
    pub dt: f64,
    pub hash: f64,
    pub sort: f64,
    pub blocks: f64,
    pub density: f64,
    pub force: f64,
    pub integrate: f64,
    pub total: f64,
    pub max_speed: f64,
    pub max_density_error: f64,
}

impl TimingRow {
    pub fn new(step: u64, time: f64, dt: f64, t: &PhaseTimes, max_speed: f64, max_density_error: f64) -> Self {
        Self {
            step,
            time,
            dt,
            hash: t.hash,
            sort: t.sort,
            blocks: t.blocks,
            density: t.density,
            force: t.force,
            integrate: t.integrate,
            total: t.total(),
            max_speed,
            max_density_error,
        }
    }
}
