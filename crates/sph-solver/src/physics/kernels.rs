//! Smoothing kernels W(r) with support radius H (W = 0 for r >= H), and their gradients.
//!
//! Each kernel gives `w(r2)` and `grad_factor(r2)`, the scalar F with grad_i W(x_ij) = F x_ij,
//! so the caller never divides by r. Constants are precomputed from H once. The CUDA twins are
//! `kernel_w` / `kernel_grad_factor` in kernels/effects/kernel_*.cuh, which each kernel emits
//! with its constants (`DeviceTwin`).

use std::f32::consts::PI;

use super::device::{DeviceTwin, Emitted};

/// A smoothing kernel with compact support.
pub trait SmoothingKernel: DeviceTwin + Copy + Send + Sync + 'static {
    /// W at squared distance `r2` \[1/m^3\]; 0 for r2 >= H^2.
    fn w(&self, r2: f32) -> f32;
    /// F such that grad_i W(x_i - x_j) = F (x_i - x_j) \[1/m^5\]; finite at r = 0 (where the
    /// direction is undefined and F x_ij = 0).
    fn grad_factor(&self, r2: f32) -> f32;
    /// Support radius H \[m\].
    fn support(&self) -> f32;
}

/// Müller et al. 2003: poly6 for W, spiky for grad W. (CUDA twin: kernel_muller2003.cuh.)
#[derive(Debug, Clone, Copy)]
pub struct Muller2003 {
    h: f32,
    h2: f32,
    poly6: f32,
    spiky: f32,
}

impl Muller2003 {
    pub fn new(support: f32) -> Self {
        let h = support;
        Self { h, h2: h * h, poly6: 315.0 / (64.0 * PI * h.powi(9)), spiky: -45.0 / (PI * h.powi(6)) }
    }
}

impl SmoothingKernel for Muller2003 {
    #[inline(always)]
    fn w(&self, r2: f32) -> f32 {
        let d = (self.h2 - r2).max(0.0);
        self.poly6 * d * d * d
    }

    #[inline(always)]
    fn grad_factor(&self, r2: f32) -> f32 {
        let r = r2.sqrt();
        let d = (self.h - r).max(0.0);
        self.spiky * d * d / r.max(self.r_min())
    }

    fn support(&self) -> f32 {
        self.h
    }
}

impl Muller2003 {
    /// The smallest r the gradient divides by (its direction is undefined at r = 0).
    #[inline(always)]
    fn r_min(&self) -> f32 {
        1e-12 * self.h
    }
}

impl DeviceTwin for Muller2003 {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_KERNEL_MULLER2003", true, "physics::kernels::Muller2003");
        out.float("SPH_KERNEL_H", self.h, "Muller2003::h");
        out.float("SPH_KERNEL_H2", self.h2, "Muller2003::h2");
        out.float("SPH_KERNEL_POLY6", self.poly6, "Muller2003::poly6");
        out.float("SPH_KERNEL_SPIKY", self.spiky, "Muller2003::spiky");
        out.float("SPH_KERNEL_R_MIN", self.r_min(), "Muller2003::r_min");
        out.code(effect_source!("kernel_muller2003.cuh"));
    }
}

/// Cubic spline (Monaghan 1992) on the support radius, q = r / H.
/// (CUDA twin: kernel_cubic_spline.cuh.)
#[derive(Debug, Clone, Copy)]
pub struct CubicSpline {
    h: f32,
    inv_h: f32,
    sigma: f32,
}

impl CubicSpline {
    pub fn new(support: f32) -> Self {
        Self { h: support, inv_h: 1.0 / support, sigma: 8.0 / (PI * support.powi(3)) }
    }
}

impl SmoothingKernel for CubicSpline {
    #[inline(always)]
    fn w(&self, r2: f32) -> f32 {
        let q = r2.sqrt() * self.inv_h;
        if q <= 0.5 {
            self.sigma * (6.0 * q * q * (q - 1.0) + 1.0)
        } else if q < 1.0 {
            let d = 1.0 - q;
            self.sigma * 2.0 * d * d * d
        } else {
            0.0
        }
    }

    #[inline(always)]
    fn grad_factor(&self, r2: f32) -> f32 {
        // dW/dr / r, written so that r = 0 needs no division: for q <= 1/2,
        // dW/dr / r = sigma / H^2 (18 q - 12).
        let r = r2.sqrt();
        let q = r * self.inv_h;
        let s = self.sigma * self.inv_h;
        if q <= 0.5 {
            s * self.inv_h * (18.0 * q - 12.0)
        } else if q < 1.0 {
            let d = 1.0 - q;
            -6.0 * s * d * d / r
        } else {
            0.0
        }
    }

    fn support(&self) -> f32 {
        self.h
    }
}

impl DeviceTwin for CubicSpline {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_KERNEL_CUBIC_SPLINE", true, "physics::kernels::CubicSpline");
        out.float("SPH_KERNEL_INV_H", self.inv_h, "CubicSpline::inv_h");
        out.float("SPH_KERNEL_SIGMA", self.sigma, "CubicSpline::sigma");
        out.code(effect_source!("kernel_cubic_spline.cuh"));
    }
}

/// Wendland C2 (Wendland 1995), smoothing length h = H / 2, q = r / h.
/// (CUDA twin: kernel_wendland_c2.cuh.)
#[derive(Debug, Clone, Copy)]
pub struct WendlandC2 {
    support: f32,
    inv_hs: f32,
    sigma: f32,
    grad: f32,
}

impl WendlandC2 {
    pub fn new(support: f32) -> Self {
        let hs = 0.5 * support;
        Self {
            support,
            inv_hs: 1.0 / hs,
            sigma: 21.0 / (16.0 * PI * hs.powi(3)),
            grad: -105.0 / (16.0 * PI * hs.powi(5)),
        }
    }
}

impl SmoothingKernel for WendlandC2 {
    #[inline(always)]
    fn w(&self, r2: f32) -> f32 {
        let q = r2.sqrt() * self.inv_hs;
        let d = (1.0 - 0.5 * q).max(0.0);
        let d2 = d * d;
        self.sigma * d2 * d2 * (2.0 * q + 1.0)
    }

    #[inline(always)]
    fn grad_factor(&self, r2: f32) -> f32 {
        // dW/dr / r = -105 / (16 pi h^5) (1 - q/2)^3
        let q = r2.sqrt() * self.inv_hs;
        let d = (1.0 - 0.5 * q).max(0.0);
        self.grad * d * d * d
    }

    fn support(&self) -> f32 {
        self.support
    }
}

impl DeviceTwin for WendlandC2 {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_KERNEL_WENDLAND_C2", true, "physics::kernels::WendlandC2");
        out.float("SPH_KERNEL_INV_HS", self.inv_hs, "WendlandC2::inv_hs");
        out.float("SPH_KERNEL_SIGMA", self.sigma, "WendlandC2::sigma");
        out.float("SPH_KERNEL_GRAD", self.grad, "WendlandC2::grad");
        out.code(effect_source!("kernel_wendland_c2.cuh"));
    }
}

/// Müller et al. 2003 viscosity kernel Laplacian, lap W = 45 / (pi H^6) (H - r), used by the
/// seed's viscosity (eq. 8) whatever the density kernel. (CUDA twin: `viscosity_laplacian` in
/// viscosity_muller2003.cuh, whose constants `viscosity::Muller2003` emits.)
#[derive(Debug, Clone, Copy)]
pub struct ViscosityLaplacian {
    h: f32,
    c: f32,
}

impl ViscosityLaplacian {
    pub fn new(support: f32) -> Self {
        Self { h: support, c: 45.0 / (PI * support.powi(6)) }
    }

    #[inline(always)]
    pub fn lap(&self, r2: f32) -> f32 {
        self.c * (self.h - r2.sqrt()).max(0.0)
    }

    /// Its constants as defines.
    pub fn emit(&self, out: &mut Emitted) {
        out.float("SPH_VISCOSITY_LAP_H", self.h, "ViscosityLaplacian::h [m]");
        out.float("SPH_VISCOSITY_LAP_C", self.c, "ViscosityLaplacian::c");
    }
}
