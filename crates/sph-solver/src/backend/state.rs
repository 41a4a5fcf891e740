//! The particle state a backend holds and hands out: initial or resumed particles, host
//! snapshots, ghost ids, and the step guard's bounds and findings.

use serde::Serialize;

use super::BackendError;
use crate::scene::Scene;

/// A quantity the step guard watches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Quantity {
    Position,
    Velocity,
    Acceleration,
    Density,
    Speed,
}

impl Quantity {
    pub const ALL: [Quantity; 5] =
        [Quantity::Position, Quantity::Velocity, Quantity::Acceleration, Quantity::Density, Quantity::Speed];

    pub fn name(self) -> &'static str {
        match self {
            Quantity::Position => "position",
            Quantity::Velocity => "velocity",
            Quantity::Acceleration => "acceleration",
            Quantity::Density => "density",
            Quantity::Speed => "speed",
        }
    }
}

/// What the step guard found; the backend has rolled back to the last good state.
#[derive(Debug, Clone, Serialize)]
pub struct GuardViolation {
    /// Particle id (its index in the initial particle order).
    pub particle: u32,
    pub quantity: Quantity,
    pub value: f64,
    /// The bound it broke (NaN for a non-finite value).
    pub limit: f64,
}

/// Host copy of the fluid state (for frames and tests), in the backend's current order.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    pub position: Vec<[f32; 3]>,
    pub velocity: Vec<[f32; 3]>,
    pub acceleration: Vec<[f32; 3]>,
    pub density: Vec<f32>,
    pub pressure: Vec<f32>,
    pub id: Vec<u32>,
    pub neighbours: Vec<u32>,
}

impl Snapshot {
    /// The snapshot reordered by particle id (for comparing backends or rank counts).
    pub fn sorted_by_id(&self) -> Snapshot {
        let mut order: Vec<usize> = (0..self.id.len()).collect();
        order.sort_unstable_by_key(|&i| self.id[i]);
        self.pick(&order)
    }

    /// The particles that are not ghosts.
    pub fn without_ghosts(&self) -> Snapshot {
        let keep: Vec<usize> = (0..self.id.len()).filter(|&i| !is_ghost(self.id[i])).collect();
        self.pick(&keep)
    }

    /// The particles at `order`, in that order.
    fn pick(&self, order: &[usize]) -> Snapshot {
        let pick3 = |v: &Vec<[f32; 3]>| order.iter().map(|&i| v[i]).collect();
        let pick = |v: &Vec<f32>| order.iter().map(|&i| v[i]).collect();
        Snapshot {
            position: pick3(&self.position),
            velocity: pick3(&self.velocity),
            acceleration: pick3(&self.acceleration),
            density: pick(&self.density),
            pressure: pick(&self.pressure),
            id: order.iter().map(|&i| self.id[i]).collect(),
            neighbours: order.iter().map(|&i| self.neighbours[i]).collect(),
        }
    }
}

/// The step guard's bounds in the f32 the particle state is checked in (CUDA twins:
/// `SPH_MAX_DENSITY`, `SPH_MAX_SPEED2`): a step that exceeds one is rejected.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardBounds {
    /// Largest density \[kg/m^3\].
    pub max_density: f32,
    /// Largest squared speed \[m^2/s^2\].
    pub max_speed2: f32,
}

impl GuardBounds {
    pub fn of(scene: &Scene) -> Self {
        let guard = &scene.guard;
        Self {
            max_density: (guard.max_density_ratio * scene.fluid.rest_density) as f32,
            max_speed2: (guard.max_speed * guard.max_speed) as f32,
        }
    }
}

/// Bit 31 of a particle id marks a ghost: a copy of a particle another rank owns (`decomp`). A
/// ghost takes part in the density and force sums of the particles near it, and is left out of
/// the reductions, the probes (except `pressure-at`, an interpolation) and the step guard.
pub const GHOST_BIT: u32 = crate::scene::MAX_PARTICLES + 1;

/// Whether a particle id marks a ghost.
pub fn is_ghost(id: u32) -> bool {
    id & GHOST_BIT != 0
}

/// Fluid particles to start from or to load between steps (any order; ids unique; every field
/// one entry per particle, which the backends' constructors assert).
#[derive(Debug, Clone, Default)]
pub struct Particles {
    pub position: Vec<[f32; 3]>,
    pub velocity: Vec<[f32; 3]>,
    /// The accelerations of the last force pass: `Backend::load` uses them for the first half
    /// kick; the constructors compute their own.
    pub acceleration: Vec<[f32; 3]>,
    /// Densities \[kg/m^3\]: with a continuity density (`physics::density`) part of the
    /// state, which the constructors take as given; a summed density is recomputed from the
    /// positions.
    pub density: Vec<f32>,
    pub id: Vec<u32>,
}

impl Particles {
    /// The scene's initial lattice, ids 0..n in lattice order.
    pub fn of_scene(scene: &crate::scene::Scene) -> Self {
        let (position, velocity) = crate::scene::geometry::fluid_particles(scene);
        let id = (0..position.len() as u32).collect();
        Self::at_rest(scene, position, velocity, id)
    }

    /// Particles at the given positions, velocities and ids, without acceleration, at rho0.
    pub fn at_rest(
        scene: &crate::scene::Scene,
        position: Vec<[f32; 3]>,
        velocity: Vec<[f32; 3]>,
        id: Vec<u32>,
    ) -> Self {
        let n = position.len();
        Self {
            position,
            velocity,
            acceleration: vec![[0.0; 3]; n],
            density: vec![scene.fluid.rest_density as f32; n],
            id,
        }
    }

    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Appends particle `i` of `other`.
    pub fn push_from(&mut self, other: &Particles, i: usize) {
        self.position.push(other.position[i]);
        self.velocity.push(other.velocity[i]);
        self.acceleration.push(other.acceleration[i]);
        self.density.push(other.density[i]);
        self.id.push(other.id[i]);
    }

    /// The particles of a snapshot (their positions, velocities, accelerations, densities and
    /// ids).
    pub fn of_snapshot(s: &Snapshot) -> Self {
        Self {
            position: s.position.clone(),
            velocity: s.velocity.clone(),
            acceleration: s.acceleration.clone(),
            density: s.density.clone(),
            id: s.id.clone(),
        }
    }
}

/// The accelerations of `from_id` / `from` in the order of `ids` (ghost bits ignored on both),
/// for `LocalBackend::restore_accelerations`.
pub(crate) fn accelerations_for(
    ids: impl Iterator<Item = u32>,
    from_id: &[u32],
    from: &[[f32; 3]],
) -> Result<Vec<[f32; 3]>, BackendError> {
    let index: std::collections::HashMap<u32, usize> =
        from_id.iter().enumerate().map(|(i, &id)| (id & !GHOST_BIT, i)).collect();
    ids.map(|id| {
        index.get(&(id & !GHOST_BIT)).map(|&i| from[i]).ok_or_else(|| {
            BackendError::Resume(format!("particle {} has no acceleration in the checkpoint", id & !GHOST_BIT))
        })
    })
    .collect()
}
