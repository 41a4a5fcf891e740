//! Equations of state p(rho): the pressure model of a scene, or none.
//!
//! CUDA twin: `eos_pressure` in kernels/common.cuh (`SPH_EOS_LINEAR` / `SPH_EOS_TAIT`).

/// An equation of state. `ENABLED = false` removes the pressure force at compile time.
pub trait EquationOfState: Copy + Send + Sync + 'static {
    const ENABLED: bool;
    /// Pressure \[Pa\] at density `rho` \[kg/m^3\].
    fn pressure(&self, rho: f32) -> f32;
}

/// No pressure force.
#[derive(Debug, Clone, Copy)]
pub struct NoPressure;

impl EquationOfState for NoPressure {
    const ENABLED: bool = false;
    #[inline(always)]
    fn pressure(&self, _rho: f32) -> f32 {
        0.0
    }
}

/// The seed's eq. 7: p = k (rho - rho0), optionally clamped at 0.
#[derive(Debug, Clone, Copy)]
pub struct Linear {
    pub stiffness: f32,
    pub rest_density: f32,
    pub clamp_negative: bool,
}

impl EquationOfState for Linear {
    const ENABLED: bool = true;
    #[inline(always)]
    fn pressure(&self, rho: f32) -> f32 {
        let p = self.stiffness * (rho - self.rest_density);
        if self.clamp_negative {
            p.max(0.0)
        } else {
            p
        }
    }
}

/// Tait (Monaghan 1994; Becker & Teschner 2007): p = B ((rho / rho0)^gamma - 1),
/// B = rho0 c0^2 / gamma, optionally clamped at 0.
#[derive(Debug, Clone, Copy)]
pub struct Tait {
    pub b: f32,
    pub gamma: f32,
    pub inv_rest_density: f32,
    pub clamp_negative: bool,
}

impl Tait {
    pub fn new(rest_density: f32, sound_speed: f32, gamma: f32, clamp_negative: bool) -> Self {
        Self {
            b: rest_density * sound_speed * sound_speed / gamma,
            gamma,
            inv_rest_density: 1.0 / rest_density,
            clamp_negative,
        }
    }
}

impl EquationOfState for Tait {
    const ENABLED: bool = true;
    #[inline(always)]
    fn pressure(&self, rho: f32) -> f32 {
        let p = self.b * ((rho * self.inv_rest_density).powf(self.gamma) - 1.0);
        if self.clamp_negative {
            p.max(0.0)
        } else {
            p
        }
    }
}
