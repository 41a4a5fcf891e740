//! Pressure-force formulations: the pair coefficient C with a_i += -m_j C grad W_ij.
//!
//! Boundary particles use the same formula with the pressure and density of i mirrored
//! (p_b = p_i, rho_b = rho_i) and the pseudo-mass Psi_b (Akinci et al. 2012).
//! CUDA twins: `pressure_pair` in kernels/effects/pressure_*.cuh, emitted by each formulation.

use super::device::{DeviceTwin, Emitted};

/// A pressure-force formulation.
pub trait PressureForce: DeviceTwin + Copy + Send + Sync + 'static {
    /// C(p_i, rho_i, p_j, rho_j) \[m^5 / (kg s^2)\].
    fn pair(&self, p_i: f32, rho_i: f32, p_j: f32, rho_j: f32) -> f32;
}

/// The seed's eq. 6 (Müller et al. 2003): C = (p_i + p_j) / (2 rho_i rho_j). Its bulk limit is
/// half the pressure gradient (it is sum_j V_j (p_i + p_j)/2 grad W ~ grad p / 2), so a
/// hydrostatic column settles at twice rho0 g h.
#[derive(Debug, Clone, Copy)]
pub struct SeedSymmetric;

impl PressureForce for SeedSymmetric {
    #[inline(always)]
    fn pair(&self, p_i: f32, rho_i: f32, p_j: f32, rho_j: f32) -> f32 {
        (p_i + p_j) / (2.0 * rho_i * rho_j)
    }
}

impl DeviceTwin for SeedSymmetric {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_PRESSURE_FORM_SEED_SYMMETRIC", true, "physics::pressure::SeedSymmetric");
        out.code(effect_source!("pressure_seed_symmetric.cuh"));
    }
}

/// Monaghan 1992, momentum-conserving: C = p_i / rho_i^2 + p_j / rho_j^2, whose bulk limit is
/// grad p / rho.
#[derive(Debug, Clone, Copy)]
pub struct Monaghan1992;

impl PressureForce for Monaghan1992 {
    #[inline(always)]
    fn pair(&self, p_i: f32, rho_i: f32, p_j: f32, rho_j: f32) -> f32 {
        p_i / (rho_i * rho_i) + p_j / (rho_j * rho_j)
    }
}

impl DeviceTwin for Monaghan1992 {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_PRESSURE_FORM_MONAGHAN1992", true, "physics::pressure::Monaghan1992");
        out.code(effect_source!("pressure_monaghan1992.cuh"));
    }
}
