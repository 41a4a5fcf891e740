//! Time-step control: fixed, or CFL-adaptive (Monaghan 1992; Morris et al. 1997).
//!
//! dt = min(cfl H / (c + v_max), 0.125 H^2 / nu, 0.25 sqrt(H / a_max)), capped by `max_dt`,
//! with H the kernel support radius, c the sound speed and nu = mu / rho0 the kinematic viscosity
//! of the Müller 2003 viscosity (the viscous limit is skipped for other models). When no limit
//! applies (nothing moves, no forces, no `max_dt`), dt = cfl H (as for a 1 m/s signal).

use crate::scene::{Scene, StepControl, Viscosity};

/// The inputs of the step-size rule that do not change during a run.
#[derive(Debug, Clone, Copy)]
pub struct StepRule {
    control: Control,
    support: f64,
    sound_speed: f64,
    kinematic_viscosity: f64,
}

#[derive(Debug, Clone, Copy)]
enum Control {
    Fixed(f64),
    Cfl { cfl: f64, max_dt: f64 },
}

impl StepRule {
    pub fn new(scene: &Scene) -> Self {
        let control = match scene.time.step {
            StepControl::Fixed { dt } => Control::Fixed(dt),
            StepControl::Cfl { cfl, max_dt } => Control::Cfl { cfl, max_dt },
        };
        let kinematic_viscosity = match scene.effects.viscosity {
            Some(Viscosity::Muller2003 { mu } | Viscosity::Morris1997 { mu }) => mu / scene.fluid.rest_density,
            _ => 0.0,
        };
        Self { control, support: scene.fluid.kernel_radius, sound_speed: scene.sound_speed(), kinematic_viscosity }
    }

    /// The step \[s\] the CFL rule at factor `cfl` allows for the scene at rest (no flow speed
    /// yet, gravity the only acceleration): what a fixed dt is checked against. Infinite when no
    /// criterion applies.
    pub fn bound_at_rest(scene: &Scene, cfl: f64) -> f64 {
        let rule = Self { control: Control::Cfl { cfl, max_dt: f64::INFINITY }, ..Self::new(scene) };
        let gravity = scene.effects.gravity.map_or(0.0, |g| g.iter().map(|c| c * c).sum::<f64>().sqrt());
        if rule.sound_speed <= 0.0 && rule.kinematic_viscosity <= 0.0 && gravity <= 0.0 {
            // Nothing limits the step (`dt`'s stand-in, cfl H, is no bound).
            return f64::INFINITY;
        }
        rule.dt(0.0, gravity)
    }

    /// The step \[s\] for the current largest speed \[m/s\] and acceleration \[m/s^2\].
    pub fn dt(&self, max_speed: f64, max_accel: f64) -> f64 {
        match self.control {
            Control::Fixed(dt) => dt,
            Control::Cfl { cfl, max_dt } => {
                let h = self.support;
                let mut dt = max_dt;
                let signal = self.sound_speed + max_speed;
                if signal > 0.0 {
                    dt = dt.min(cfl * h / signal);
                }
                if self.kinematic_viscosity > 0.0 {
                    dt = dt.min(0.125 * h * h / self.kinematic_viscosity);
                }
                if max_accel > 0.0 {
                    dt = dt.min(0.25 * (h / max_accel).sqrt());
                }
                if dt.is_finite() {
                    dt
                } else {
                    // Nothing moves and nothing acts: advance as if signals travelled at 1 m/s.
                    cfl * h
                }
            }
        }
    }
}
