//! Body forces (gravity): a per-particle acceleration independent of neighbours.
//!
//! CUDA twin: `SPH_GRAVITY` / `SPH_GRAVITY_X/Y/Z` in kernels/common.cuh.

pub trait BodyForce: Copy + Send + Sync + 'static {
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

#[derive(Debug, Clone, Copy)]
pub struct Gravity(pub [f32; 3]);

impl BodyForce for Gravity {
    const ENABLED: bool = true;
    #[inline(always)]
    fn accel(&self) -> [f32; 3] {
        self.0
    }
}
