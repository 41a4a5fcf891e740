//! Body forces (gravity): a per-particle acceleration independent of neighbours.
//!
//! CUDA twins: `body_accel` in kernels/effects/gravity.cuh and no_gravity.cuh.

use super::device::{DeviceTwin, Emitted};

pub trait BodyForce: DeviceTwin + Copy + Send + Sync + 'static {
    const ENABLED: bool;
    /// Acceleration \[m/s^2\].
    fn accel(&self) -> [f32; 3];
}

#[derive(Debug, Clone, Copy)]
pub struct NoGravity;

impl BodyForce for NoGravity {
    const ENABLED: bool = false;
    #[inline(always)]
    fn accel(&self) -> [f32; 3] {
        [0.0; 3]
    }
}

impl DeviceTwin for NoGravity {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_GRAVITY", false, "physics::body_force::NoGravity");
        out.code(effect_source!("no_gravity.cuh"));
    }
}

#[derive(Debug, Clone, Copy)]
pub struct Gravity(pub [f32; 3]);

impl BodyForce for Gravity {
    const ENABLED: bool = true;
    #[inline(always)]
    fn accel(&self) -> [f32; 3] {
        self.0
    }
}

impl DeviceTwin for Gravity {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_GRAVITY", true, "physics::body_force::Gravity");
        for (axis, g) in ["X", "Y", "Z"].iter().zip(self.0) {
            out.float(&format!("SPH_GRAVITY_{axis}"), g, "[m/s^2]");
        }
        out.code(effect_source!("gravity.cuh"));
    }
}
