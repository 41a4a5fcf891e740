//! Equations of state p(rho): the pressure model of a scene, or none.
//!
//! CUDA twin: `eos_pressure` in kernels/common.cuh (`SPH_EOS_LINEAR` / `SPH_EOS_TAIT`).

use super::pressure::PressureForce;

/// The pressure slot of a model: an equation of state with a force formulation, or none.
/// `ENABLED = false` removes the pressure force at compile time.
pub trait EquationOfState: Copy + Send + Sync + 'static {
    const ENABLED: bool;
    /// Pressure \[Pa\] at density `rho` \[kg/m^3\].
    fn pressure(&self, rho: f32) -> f32;
    /// The pair coefficient C of a_i += -m_j C grad W_ij (see `physics::pressure`).
    fn pair(&self, p_i: f32, rho_i: f32, p_j: f32, rho_j: f32) -> f32;
}

/// An equation of state p(rho) alone.
pub trait StateEquation: Copy + Send + Sync + 'static {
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
    #[inline(always)]
    fn pair(&self, _p_i: f32, _rho_i: f32, _p_j: f32, _rho_j: f32) -> f32 {
        0.0
    }
}

/// An equation of state `eos` with the force formulation `form`.
#[derive(Debug, Clone, Copy)]
pub struct Pressure<E, F> {
    pub eos: E,
    pub form: F,
}

impl<E: StateEquation, F: PressureForce> EquationOfState for Pressure<E, F> {
    const ENABLED: bool = true;
    #[inline(always)]
    fn pressure(&self, rho: f32) -> f32 {
        self.eos.pressure(rho)
    }
    #[inline(always)]
    fn pair(&self, p_i: f32, rho_i: f32, p_j: f32, rho_j: f32) -> f32 {
        self.form.pair(p_i, rho_i, p_j, rho_j)
    }
}

/// The seed's eq. 7: p = k (rho - rho0), optionally clamped at 0.
#[derive(Debug, Clone, Copy)]
pub struct Linear {
    pub stiffness: f32,
    pub rest_density: f32,
    pub clamp_negative: bool,
}

impl StateEquation for Linear {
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

impl StateEquation for Tait {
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
