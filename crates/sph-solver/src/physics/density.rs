//! Density: a sum over the neighbours (the default) or the continuity equation with density
//! diffusion (`effects.density-diffusion`).
//!
//! - `Summation` (seed report eq. 2 with A = rho; Akinci et al. 2012 at walls):
//!   rho_i = sum_j m W_ij + sum_b Psi_b W_ib, from the positions alone, every step.
//! - `Continuity`: rho_i is part of the particle's state and evolves with
//!
//!   ```text
//!   drho_i/dt = sum_j m v_ij . grad_i W_ij + sum_b Psi_b v_i . grad_i W_ib        (Monaghan 1992)
//!             + 2 delta h c0 sum_j psi_ij (x_ji . grad_i W_ij) / (r_ij^2 + eta^2) m / rho_j,
//!   ```
//!
//!   the diffusive term of delta-SPH (Molteni & Colagrossi 2009; Antuono et al. 2010) with the
//!   hydrostatic correction of Fourtakas et al. (2019): psi_ij = (rho_j - rho_i) - rho_ji^H, where
//!   rho_ji^H = rho0 g . x_ji / c0^2 is the density difference a resting column has between the
//!   two particles (linearised: exact for the linear equation of state, first order in the about
//!   1 % density variation the Tait equation allows). Without it the diffusion would flatten the
//!   hydrostatic density profile and the column would sink. h = H / 2 (H the kernel support, the
//!   support of DualSPHysics' Wendland kernel being 2 h), eta^2 = 0.01 h^2, walls static (v_b = 0)
//!   and, as in Fourtakas et al., no diffusion across the wall.
//!
//!   Integrated like the positions (leapfrog): the density pass, after the drift, computes the
//!   rate at the new positions and half-step velocities from every particle's rho_n and sets
//!   rho_{n+1} = rho_n + dt drho/dt. With the velocity kicks around it this is the symplectic
//!   leapfrog of the acoustic oscillator; a half kick of rho at each end of the step with the
//!   rates of x_n and x_{n+1} (as velocities are kicked) amplifies acoustic modes by about
//!   1 + (omega dt)^2 / 4 per step, which a resting tank shows as growing kinetic energy.
//!   Particles start at rho0; the rate is not state (a checkpoint holds the densities alone).
//!   The sum over i of (m / rho_i) times the diffusive term vanishes (each pair's two terms
//!   cancel), so the diffusion moves density between particles and creates none.
//!
//! A runtime choice on the CPU (one branch per density pass, outside the particle loops), as for
//! the wall pressure (`physics::wall`): a type parameter would double the monomorphised CPU
//! solvers; on the GPU a compile-time one (`SPH_CONTINUITY`; CUDA twins in
//! kernels/effects/density_continuity.cuh). In a decomposed run the halo records carry the
//! densities (`backend::halo::RecordLayout`): a ghost arrives with its owner's density and is
//! advanced like its owner advances it.

use super::device::{DeviceTwin, Emitted};

/// How the density of a fluid particle is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DensityModel {
    /// A sum over the neighbours every step.
    Summation,
    /// The continuity equation with density diffusion.
    Continuity(Continuity),
}

/// The constants of the continuity density with delta-SPH diffusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Continuity {
    /// 2 delta h c0 \[m^2/s\] (0: the continuity equation alone).
    pub diffusion: f32,
    /// eta^2 = 0.01 h^2 \[m^2\].
    pub eta2: f32,
    /// rho0 g / c0^2 \[kg/m^4\]: rho_ji^H = hydrostatic . x_ji.
    pub hydrostatic: [f32; 3],
}

/// What the density rate of fluid particle i reads of one fluid neighbour j.
#[derive(Debug, Clone, Copy)]
pub struct DensityPair {
    /// x_i - x_j \[m\] and its square.
    pub xij: [f32; 3],
    pub r2: f32,
    /// v_i - v_j \[m/s\].
    pub vij: [f32; 3],
    pub rho_i: f32,
    pub rho_j: f32,
    /// F with grad_i W_ij = F x_ij (`SmoothingKernel::grad_factor`).
    pub grad_factor: f32,
}

#[inline(always)]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl Continuity {
    /// delta (dimensionless, >= 0), the kernel support H \[m\], the sound speed c0 \[m/s\], rho0
    /// \[kg/m^3\] and the body force g \[m/s^2\].
    pub fn new(delta: f32, support: f32, sound_speed: f32, rest_density: f32, gravity: [f32; 3]) -> Self {
        let h = 0.5 * support;
        let c2 = sound_speed * sound_speed;
        Self {
            diffusion: 2.0 * delta * h * sound_speed,
            eta2: 0.01 * h * h,
            hydrostatic: gravity.map(|g| rest_density * g / c2),
        }
    }

    /// Fluid neighbour j's part of drho_i/dt, `mass` its mass (the module's formula).
    #[inline(always)]
    pub fn fluid_rate(&self, mass: f32, p: &DensityPair) -> f32 {
        let convective = mass * p.grad_factor * dot(p.vij, p.xij);
        // rho_ji^H = rho0 g . (x_j - x_i) / c0^2.
        let psi = (p.rho_j - p.rho_i) + dot(self.hydrostatic, p.xij);
        // x_ji . grad_i W_ij = -F r^2.
        let diffusive = self.diffusion * psi * (-p.grad_factor * p.r2) / (p.r2 + self.eta2) * mass / p.rho_j;
        convective + diffusive
    }

    /// Static boundary particle b's part of drho_i/dt: Psi_b v_i . grad_i W_ib, with `xib` =
    /// x_i - x_b, `psi` = Psi_b, `grad_factor` at r_ib.
    #[inline(always)]
    pub fn boundary_rate(psi: f32, vi: [f32; 3], xib: [f32; 3], grad_factor: f32) -> f32 {
        psi * grad_factor * dot(vi, xib)
    }
}

impl DensityModel {
    /// The density is part of the particle's state (it is integrated, not summed).
    pub fn evolved(&self) -> bool {
        matches!(self, DensityModel::Continuity(_))
    }
}

impl DeviceTwin for DensityModel {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_CONTINUITY", self.evolved(), "physics::density::DensityModel::evolved");
        if let DensityModel::Continuity(c) = self {
            out.float("SPH_DIFFUSION", c.diffusion, "Continuity::diffusion = 2 delta h c0 [m^2/s]");
            out.float("SPH_DIFFUSION_ETA2", c.eta2, "Continuity::eta2 [m^2]");
            for (axis, g) in ["X", "Y", "Z"].iter().zip(c.hydrostatic) {
                out.float(&format!("SPH_HYDROSTATIC_{axis}"), g, "Continuity::hydrostatic [kg/m^4]");
            }
            out.code(effect_source!("density_continuity.cuh"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small random cloud: the diffusive terms, weighted by the particle volumes, sum to zero
    /// (each pair's two terms cancel; f32 rounding of about 1e-6 of the largest term is left).
    #[test]
    fn diffusion_moves_density_without_creating_it() {
        let c = Continuity::new(0.1, 0.02, 30.0, 1000.0, [0.0, 0.0, -9.81]);
        let mass = 1e-3f32;
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        let points: Vec<([f32; 3], f32)> =
            (0..40).map(|_| ([0.02 * next(), 0.02 * next(), 0.02 * next()], 990.0 + 20.0 * next())).collect();
        let still = [0.0; 3];
        let (mut total, mut largest) = (0.0f64, 0.0f64);
        for (i, &(xi, rho_i)) in points.iter().enumerate() {
            for (j, &(xj, rho_j)) in points.iter().enumerate() {
                let xij = [xi[0] - xj[0], xi[1] - xj[1], xi[2] - xj[2]];
                let r2 = dot(xij, xij);
                if i == j || r2 >= 0.02 * 0.02 {
                    continue;
                }
                // A smooth stand-in for the kernel: the cancellation holds for any F(r).
                let grad_factor = -(0.0004 - r2);
                let pair = DensityPair { xij, r2, vij: still, rho_i, rho_j, grad_factor };
                let term = (mass / rho_i * c.fluid_rate(mass, &pair)) as f64;
                total += term;
                largest = largest.max(term.abs());
            }
        }
        assert!(largest > 0.0, "the cloud has pairs");
        assert!(total.abs() < 1e-5 * largest * points.len() as f64, "sum {total}, largest term {largest}");
    }

    /// A resting column with rho0 g h / c0^2 densities: the corrected diffusion is zero between
    /// two particles one above the other, the uncorrected one is not.
    #[test]
    fn the_hydrostatic_profile_does_not_diffuse() {
        let (rho0, g, c0) = (1000.0f32, 9.81f32, 20.0f32);
        let c = Continuity::new(0.1, 0.02, c0, rho0, [0.0, 0.0, -g]);
        let (zi, zj) = (0.10f32, 0.11f32);
        let depth = |z: f32| 0.5 - z;
        let rho = |z: f32| rho0 + rho0 * g * depth(z) / (c0 * c0);
        let xij = [0.0, 0.0, zi - zj];
        let pair =
            DensityPair { xij, r2: dot(xij, xij), vij: [0.0; 3], rho_i: rho(zi), rho_j: rho(zj), grad_factor: -1e6 };
        let rate = c.fluid_rate(1e-3, &pair);
        let plain = Continuity { hydrostatic: [0.0; 3], ..c }.fluid_rate(1e-3, &pair);
        assert!(rate.abs() < 1e-4 * plain.abs(), "corrected {rate}, uncorrected {plain}");
    }

    #[test]
    fn approaching_particles_compress() {
        let c = Continuity::new(0.0, 0.02, 20.0, 1000.0, [0.0; 3]);
        // i at +x of j, moving towards it: v_ij . x_ij < 0, and F < 0, so drho_i/dt > 0.
        let pair = DensityPair {
            xij: [0.01, 0.0, 0.0],
            r2: 1e-4,
            vij: [-1.0, 0.0, 0.0],
            rho_i: 1000.0,
            rho_j: 1000.0,
            grad_factor: -1e6,
        };
        assert!(c.fluid_rate(1e-3, &pair) > 0.0);
        assert!(Continuity::boundary_rate(1e-3, [-1.0, 0.0, 0.0], [0.01, 0.0, 0.0], -1e6) > 0.0);
    }
}
