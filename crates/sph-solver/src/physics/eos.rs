//! Equations of state p(rho): the pressure model of a scene, or none.
//!
//! CUDA twins: `eos_pressure` in kernels/effects/eos_*.cuh, emitted by each equation of state.

use super::device::{DeviceTwin, Emitted};
use super::pressure::PressureForce;

/// The pressure slot of a model: an equation of state with a force formulation, or none.
/// `ENABLED = false` removes the pressure force at compile time. Its `emit` is the
/// `Slot::Pressure` code, `emit_force` the `Slot::PressureForce` code.
pub trait EquationOfState: DeviceTwin + Copy + Send + Sync + 'static {
    const ENABLED: bool;
    /// Pressure \[Pa\] at density `rho` \[kg/m^3\].
    fn pressure(&self, rho: f32) -> f32;
    /// The pair coefficient C of a_i += -m_j C grad W_ij (see `physics::pressure`).
    fn pair(&self, p_i: f32, rho_i: f32, p_j: f32, rho_j: f32) -> f32;
    /// (pressure, density) of a boundary particle whose extrapolated pressure is `p`
    /// (`physics::wall`): `p` clamped as `pressure` clamps, and the density at which `pressure`
    /// gives it, floored at rho0 / 2 (an extrapolation from few neighbours can ask for less).
    fn state_at(&self, p: f32) -> (f32, f32);
    /// The device code of the force formulation.
    fn emit_force(&self, out: &mut Emitted);
}

/// An equation of state p(rho) alone.
pub trait StateEquation: DeviceTwin + Copy + Send + Sync + 'static {
    fn pressure(&self, rho: f32) -> f32;
    /// See `EquationOfState::state_at`.
    fn state_at(&self, p: f32) -> (f32, f32);
}

/// The wall density floor of `state_at`, in rest densities.
const WALL_DENSITY_FLOOR: f32 = 0.5;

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
    /// Never asked: `physics::dispatch` gives a scene without pressure mirrored walls.
    fn state_at(&self, _p: f32) -> (f32, f32) {
        (0.0, 1.0)
    }
    fn emit_force(&self, _out: &mut Emitted) {}
}

impl DeviceTwin for NoPressure {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_PRESSURE", false, "physics::eos::NoPressure");
        out.code(effect_source!("no_pressure.cuh"));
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
    #[inline(always)]
    fn state_at(&self, p: f32) -> (f32, f32) {
        self.eos.state_at(p)
    }
    fn emit_force(&self, out: &mut Emitted) {
        self.form.emit(out);
    }
}

impl<E: StateEquation, F> DeviceTwin for Pressure<E, F> {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_PRESSURE", true, "pressure forces (rho0: SPH_REST_DENSITY of Slot::Material)");
        self.eos.emit(out);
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
    /// rho = rho0 + p / k.
    #[inline(always)]
    fn state_at(&self, p: f32) -> (f32, f32) {
        let p = if self.clamp_negative { p.max(0.0) } else { p };
        (p, (self.rest_density + p / self.stiffness).max(WALL_DENSITY_FLOOR * self.rest_density))
    }
}

impl DeviceTwin for Linear {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_EOS_LINEAR", true, "physics::eos::Linear");
        out.float("SPH_EOS_STIFFNESS", self.stiffness, "Linear::stiffness [m^2/s^2]");
        out.flag("SPH_EOS_CLAMP_NEGATIVE", self.clamp_negative, "Linear::clamp_negative");
        out.code(effect_source!("eos_linear.cuh"));
    }
}

/// Tait (Monaghan 1994; Becker & Teschner 2007): p = B ((rho / rho0)^gamma - 1),
/// B = rho0 c0^2 / gamma, optionally clamped at 0.
#[derive(Debug, Clone, Copy)]
pub struct Tait {
    b: f32,
    gamma: f32,
    inv_rest_density: f32,
    clamp_negative: bool,
    rest_density: f32,
    inv_b: f32,
    inv_gamma: f32,
}

impl Tait {
    pub fn new(rest_density: f32, sound_speed: f32, gamma: f32, clamp_negative: bool) -> Self {
        Self {
            b: rest_density * sound_speed * sound_speed / gamma,
            gamma,
            inv_rest_density: 1.0 / rest_density,
            clamp_negative,
            rest_density,
            inv_b: gamma / (rest_density * sound_speed * sound_speed),
            inv_gamma: 1.0 / gamma,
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
    /// rho = rho0 (p / B + 1)^(1 / gamma).
    #[inline(always)]
    fn state_at(&self, p: f32) -> (f32, f32) {
        let p = if self.clamp_negative { p.max(0.0) } else { p };
        let ratio = (p * self.inv_b + 1.0).max(0.0).powf(self.inv_gamma);
        (p, self.rest_density * ratio.max(WALL_DENSITY_FLOOR))
    }
}

impl DeviceTwin for Tait {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_EOS_TAIT", true, "physics::eos::Tait");
        out.float("SPH_EOS_TAIT_B", self.b, "Tait::b [Pa]");
        out.float("SPH_EOS_TAIT_GAMMA", self.gamma, "Tait::gamma");
        out.float("SPH_EOS_TAIT_INV_REST_DENSITY", self.inv_rest_density, "Tait::inv_rest_density");
        out.float("SPH_EOS_TAIT_INV_B", self.inv_b, "Tait::inv_b [1/Pa]");
        out.float("SPH_EOS_TAIT_INV_GAMMA", self.inv_gamma, "Tait::inv_gamma");
        out.flag("SPH_EOS_CLAMP_NEGATIVE", self.clamp_negative, "Tait::clamp_negative");
        out.code(effect_source!("eos_tait.cuh"));
    }
}
