//! Viscosity models: the acceleration on particle i from neighbour j.
//!
//! CUDA twins: `viscosity_accel` in kernels/common.cuh (`SPH_VISCOSITY_MULLER2003`,
//! `SPH_VISCOSITY_ARTIFICIAL`).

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
pub trait ViscosityModel: Copy + Send + Sync + 'static {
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

/// Artificial viscosity (Monaghan 1992): for approaching pairs (v_ij . x_ij < 0),
/// Pi_ij = -alpha c h mu_ij / rho_bar, mu_ij = v_ij . x_ij / (r^2 + 0.01 h^2),
/// a_i = -m_j Pi_ij grad W_ij. h is the smoothing length, half the support radius.
#[derive(Debug, Clone, Copy)]
pub struct Artificial {
    /// alpha c h \[m^2/s\].
    pub alpha_c_h: f32,
    /// 0.01 h^2 \[m^2\].
    pub eps_h2: f32,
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
