//! Viscosity models: the acceleration on particle i from neighbour j.
//!
//! CUDA twins: `viscosity_accel` in kernels/effects/viscosity_*.cuh, emitted by each model
//! (`Pair` is mirrored by `struct Pair` in kernels/common.cuh).

use super::device::{DeviceTwin, Emitted};
use super::kernels::ViscosityLaplacian;

/// What a viscosity model may read of one interacting pair.
#[derive(Debug, Clone, Copy)]
pub struct Pair {
    /// x_i - x_j \[m\].
    pub xij: [f32; 3],
    /// |x_ij|^2 \[m^2\].
    pub r2: f32,
    /// v_i - v_j \[m/s\].
    pub vij: [f32; 3],
    pub rho_i: f32,
    pub rho_j: f32,
    /// Mass of j \[kg\] (the pseudo-mass Psi_b for a boundary particle).
    pub mass_j: f32,
    /// grad W factor F (grad W = F x_ij); only meaningful when the model sets `USES_GRAD`.
    pub grad_factor: f32,
}

/// A viscosity model. `ENABLED = false` removes it at compile time.
pub trait ViscosityModel: DeviceTwin + Copy + Send + Sync + 'static {
    const ENABLED: bool;
    /// Whether `accel` reads `Pair::grad_factor` (so the caller computes it).
    const USES_GRAD: bool;
    /// Acceleration of i due to j \[m/s^2\].
    fn accel(&self, pair: &Pair) -> [f32; 3];
}

#[derive(Debug, Clone, Copy)]
pub struct NoViscosity;

impl ViscosityModel for NoViscosity {
    const ENABLED: bool = false;
    const USES_GRAD: bool = false;
    #[inline(always)]
    fn accel(&self, _pair: &Pair) -> [f32; 3] {
        [0.0; 3]
    }
}

impl DeviceTwin for NoViscosity {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_VISCOSITY", false, "physics::viscosity::NoViscosity");
        out.flag("SPH_VISCOSITY_USES_GRAD", Self::USES_GRAD, "NoViscosity::USES_GRAD");
    }
}

/// Seed eq. 8 (Müller et al. 2003) with the physical sign:
/// a_i = mu / rho_i sum_j m_j (v_j - v_i) / rho_j lap W_ij.
#[derive(Debug, Clone, Copy)]
pub struct Muller2003 {
    pub mu: f32,
    pub laplacian: ViscosityLaplacian,
}

impl ViscosityModel for Muller2003 {
    const ENABLED: bool = true;
    const USES_GRAD: bool = false;
    #[inline(always)]
    fn accel(&self, p: &Pair) -> [f32; 3] {
        let c = -self.mu * p.mass_j * self.laplacian.lap(p.r2) / (p.rho_i * p.rho_j);
        [c * p.vij[0], c * p.vij[1], c * p.vij[2]]
    }
}

impl DeviceTwin for Muller2003 {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_VISCOSITY", true, "viscous forces");
        out.flag("SPH_VISCOSITY_MULLER2003", true, "physics::viscosity::Muller2003");
        out.flag("SPH_VISCOSITY_USES_GRAD", Self::USES_GRAD, "Muller2003::USES_GRAD");
        out.float("SPH_VISCOSITY_MU", self.mu, "Muller2003::mu [Pa s]");
        self.laplacian.emit(out);
        out.code(effect_source!("viscosity_muller2003.cuh"));
    }
}

/// Artificial viscosity (Monaghan 1992): for approaching pairs (v_ij . x_ij < 0),
/// Pi_ij = -alpha c h mu_ij / rho_bar, mu_ij = v_ij . x_ij / (r^2 + 0.01 h^2),
/// a_i = -m_j Pi_ij grad W_ij. h is the smoothing length, half the support radius.
#[derive(Debug, Clone, Copy)]
pub struct Artificial {
    /// alpha c h \[m^2/s\].
    alpha_c_h: f32,
    /// 0.01 h^2 \[m^2\].
    eps_h2: f32,
}

impl Artificial {
    pub fn new(alpha: f32, sound_speed: f32, support: f32) -> Self {
        let h = 0.5 * support;
        Self { alpha_c_h: alpha * sound_speed * h, eps_h2: 0.01 * h * h }
    }
}

impl ViscosityModel for Artificial {
    const ENABLED: bool = true;
    const USES_GRAD: bool = true;
    #[inline(always)]
    fn accel(&self, p: &Pair) -> [f32; 3] {
        let vx = p.vij[0] * p.xij[0] + p.vij[1] * p.xij[1] + p.vij[2] * p.xij[2];
        if vx >= 0.0 {
            return [0.0; 3];
        }
        let mu_ij = vx / (p.r2 + self.eps_h2);
        let pi_ij = -self.alpha_c_h * mu_ij / (0.5 * (p.rho_i + p.rho_j));
        let c = -p.mass_j * pi_ij * p.grad_factor;
        [c * p.xij[0], c * p.xij[1], c * p.xij[2]]
    }
}

impl DeviceTwin for Artificial {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_VISCOSITY", true, "viscous forces");
        out.flag("SPH_VISCOSITY_ARTIFICIAL", true, "physics::viscosity::Artificial");
        out.flag("SPH_VISCOSITY_USES_GRAD", Self::USES_GRAD, "Artificial::USES_GRAD");
        out.float("SPH_VISCOSITY_ALPHA_C_H", self.alpha_c_h, "Artificial::alpha_c_h [m^2/s]");
        out.float("SPH_VISCOSITY_EPS_H2", self.eps_h2, "Artificial::eps_h2 [m^2]");
        out.code(effect_source!("viscosity_artificial.cuh"));
    }
}

/// Laminar viscosity of Morris et al. 1997 (their eq. 8 with mu_i = mu_j = mu), the physical
/// viscous term that converges for low-Reynolds flows (Poiseuille, Couette):
/// a_i = sum_j m_j 2 mu / (rho_i rho_j) (x_ij . grad W_ij) / (r^2 + 0.01 h^2) v_ij, h = H / 2.
/// With grad W = F x_ij the dot product is F r^2 (F < 0: i is pulled towards v_j).
#[derive(Debug, Clone, Copy)]
pub struct Morris1997 {
    /// 2 mu \[Pa s\].
    two_mu: f32,
    /// 0.01 h^2 \[m^2\].
    eps_h2: f32,
}

impl Morris1997 {
    pub fn new(mu: f32, support: f32) -> Self {
        let h = 0.5 * support;
        Self { two_mu: 2.0 * mu, eps_h2: 0.01 * h * h }
    }
}

impl ViscosityModel for Morris1997 {
    const ENABLED: bool = true;
    const USES_GRAD: bool = true;
    #[inline(always)]
    fn accel(&self, p: &Pair) -> [f32; 3] {
        let c = p.mass_j * self.two_mu * p.grad_factor * p.r2 / (p.rho_i * p.rho_j * (p.r2 + self.eps_h2));
        [c * p.vij[0], c * p.vij[1], c * p.vij[2]]
    }
}

impl DeviceTwin for Morris1997 {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_VISCOSITY", true, "viscous forces");
        out.flag("SPH_VISCOSITY_USES_GRAD", Self::USES_GRAD, "Morris1997::USES_GRAD");
        out.float("SPH_VISCOSITY_TWO_MU", self.two_mu, "Morris1997::two_mu [Pa s]");
        out.float("SPH_VISCOSITY_EPS_H2", self.eps_h2, "Morris1997::eps_h2 [m^2]");
        out.code(effect_source!("viscosity_morris1997.cuh"));
    }
}
