//! What a step cost and found: the phases' wall times (`PhaseTimes`, one list of phases), the
//! reductions after a step (`StepReport`) and each rank's figures (`RankStep`).

use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};

/// Declares `PhaseTimes` from one list of phases: the struct, its names in order and every
/// per-phase operation, so that a phase is added in one place.
macro_rules! phase_times {
    ($($(#[doc = $doc:literal])* $name:ident,)*) => {
        /// Wall time of each phase of one step \[s\].
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, Pod, Zeroable)]
        #[serde(default)]
        pub struct PhaseTimes {
            $($(#[doc = $doc])* pub $name: f64,)*
        }

        impl PhaseTimes {
            /// The phase names, in order: the columns of `timings.csv` and of run records.
            pub const NAMES: &'static [&'static str] = &[$(stringify!($name)),*];

            /// The phase values, in `NAMES` order.
            pub fn values(&self) -> Vec<f64> {
                vec![$(self.$name),*]
            }

            /// Each phase from `value(name)`.
            pub fn from_fn(mut value: impl FnMut(&str) -> f64) -> Self {
                PhaseTimes { $($name: value(stringify!($name)),)* }
            }

            /// The median of each phase over `rows`.
            pub fn median(rows: &[PhaseTimes]) -> PhaseTimes {
                PhaseTimes { $($name: median(rows.iter().map(|t| t.$name).collect()),)* }
            }
        }

        impl std::ops::Add for PhaseTimes {
            type Output = PhaseTimes;

            /// Phase by phase (the halo phases a decomposition measures and the backend's own).
            fn add(self, other: PhaseTimes) -> PhaseTimes {
                PhaseTimes { $($name: self.$name + other.$name,)* }
            }
        }
    };
}

phase_times! {
    /// Block keys of every particle.
    hash,
    /// Sorting by key and reordering the particle arrays.
    sort,
    /// Block list and neighbour-block ranges.
    blocks,
    /// Density and pressure.
    density,
    /// Pressure, viscosity and body forces.
    force,
    /// Kick-drift-kick, reductions and the step guard.
    integrate,
    /// Decomposed runs (dynamic): new cuts from the measured cost (extent and histogram of the
    /// particles along the axis, two reductions over the ranks).
    rebalance,
    /// Decomposed runs: routing every particle held (ghosts and migrants selected, packed per
    /// partner, leavers and old ghosts dropped).
    pack,
    /// Decomposed runs: the packed records to host memory (pinned; CUDA backend).
    d2h,
    /// Decomposed runs: the message round with the partners (sizes, then records).
    mpi,
    /// Decomposed runs: the received records to the device (CUDA backend).
    h2d,
    /// Decomposed runs: the received records appended to the particles held.
    unpack,
}

impl PhaseTimes {
    /// Every phase: the step's time.
    pub fn total(&self) -> f64 {
        self.compute() + self.rebalance + self.exchange()
    }

    /// The solver's own work (no communication): the cost the dynamic decomposition balances.
    pub fn compute(&self) -> f64 {
        self.hash + self.sort + self.blocks + self.density + self.force + self.integrate
    }

    /// The halo exchange of a decomposed run (ghosts and migrants): pack to unpack.
    pub fn exchange(&self) -> f64 {
        self.pack + self.d2h + self.mpi + self.h2d + self.unpack
    }
}

/// The median (mean of the middle two for an even count; 0 for none).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

/// Measures one phase.
pub fn timed<T>(slot: &mut f64, f: impl FnOnce() -> T) -> T {
    let start = std::time::Instant::now();
    let out = f();
    *slot += start.elapsed().as_secs_f64();
    out
}

/// Reductions over the fluid after a step (or at the start).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StepReport {
    pub times: PhaseTimes,
    /// Largest speed \[m/s\].
    pub max_speed: f64,
    /// Largest acceleration \[m/s^2\].
    pub max_accel: f64,
    /// max (rho - rho0) / rho0 over fluid particles (compression) \[-\].
    pub max_density_error: f64,
    /// Mean number of fluid neighbours per fluid particle (self excluded).
    pub mean_neighbours: f64,
}

/// One rank's figures of one step (a run without decomposition has one rank).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RankStep {
    pub rank: u32,
    /// Fluid particles the rank owns after the step's migration.
    pub owned: u64,
    /// Ghost particles it received for the step.
    pub ghosts: u64,
    /// Particles it handed to other ranks after the step.
    pub migrated: u64,
    /// Bytes it sent (ghosts and migration).
    pub bytes_sent: u64,
    pub times: PhaseTimes,
    /// Halo time the step did not wait for: the copies and the message round that ran beside
    /// the interior work of an overlapped step (not in `times`) \[s\].
    pub hidden: f64,
    /// Whether every particle id was checked to be on exactly one rank after the migration
    /// (`SPH_CHECK_OWNERSHIP=1`).
    pub ownership_checked: bool,
}
