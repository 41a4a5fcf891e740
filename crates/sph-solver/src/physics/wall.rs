//! Wall pressure: the pressure and density a boundary particle has in the pressure force.
//!
//! - `Mirror` (Akinci et al. 2012): boundary particle b, seen from fluid particle i, has i's
//!   pressure and density (p_b = p_i, rho_b = rho_i); nothing is stored per boundary particle.
//! - `Adami2012` (Adami, Hu & Adams 2012, eq. 27): each boundary particle carries a pressure
//!   extrapolated from its fluid neighbours f,
//!
//!     p_b = (sum_f p_f W_bf + (g - a_b) . sum_f rho_f (x_b - x_f) W_bf) / sum_f W_bf,
//!
//!   computed in a pass over the boundary particles between the density and the force pass. The
//!   walls are static (a_b = 0), so g - a_b is the body force. p_b is clamped like the fluid's
//!   pressure (`clamp-negative`), and rho_b is the equation of state's inverse at p_b
//!   (`EquationOfState::state_at`). A hydrostatic column then presses on the floor with rho g h,
//!   where the mirror gives the first fluid layer's own pressure, half a support too little.
//!
//! The density sum keeps Akinci's boundary term (Psi_b W_ib) in both cases, and the pseudo-mass
//! Psi_b is the boundary particle's mass in the force.
//!
//! The choice is a runtime value on the CPU, one predictable branch per boundary pair, and not
//! a type parameter of `Model`, which would double the monomorphised CPU solvers (216 to 432);
//! on the GPU it is a compile-time switch (`SPH_WALL_PRESSURE`), and the boundary pass is not
//! compiled without it. CUDA twin: `wall_state` in kernels/effects/wall_adami2012.cuh.

use super::device::{DeviceTwin, Emitted};
use super::eos::EquationOfState;

/// The fluid sums of one boundary particle b (CUDA twin: `struct WallSums`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WallSums {
    /// sum_f W_bf.
    pub w: f32,
    /// sum_f p_f W_bf \[Pa\].
    pub pressure_w: f32,
    /// sum_f rho_f (x_b - x_f) W_bf \[kg/m^2\].
    pub rho_r_w: [f32; 3],
}

impl WallSums {
    /// Adds fluid particle f with pressure `p`, density `rho`, at `r_bf` = x_b - x_f, W = `w`.
    #[inline(always)]
    pub fn add(&mut self, w: f32, p: f32, rho: f32, r_bf: [f32; 3]) {
        self.w += w;
        self.pressure_w += p * w;
        let rw = rho * w;
        for (s, r) in self.rho_r_w.iter_mut().zip(r_bf) {
            *s += rw * r;
        }
    }
}

/// How a boundary particle's pressure is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WallPressure {
    /// Akinci et al. 2012: the fluid particle's own pressure and density.
    Mirror,
    /// Adami et al. 2012: extrapolated from the fluid; `body` is g - a_b \[m/s^2\].
    Adami2012 { body: [f32; 3] },
}

impl WallPressure {
    /// Boundary particles carry a pressure of their own (the boundary pass runs).
    pub fn extrapolated(&self) -> bool {
        matches!(self, WallPressure::Adami2012 { .. })
    }

    /// (p_b, rho_b) of a boundary particle with fluid sums `s`: Adami et al. 2012 eq. 27, then
    /// `eos.state_at`. Without fluid in reach (sum W = 0) p_b = 0; no fluid particle reads it.
    #[inline(always)]
    pub fn state<P: EquationOfState>(&self, eos: &P, s: &WallSums) -> (f32, f32) {
        let body = match self {
            WallPressure::Adami2012 { body } => *body,
            WallPressure::Mirror => [0.0; 3],
        };
        if s.w <= 0.0 {
            return eos.state_at(0.0);
        }
        let hydrostatic = body[0] * s.rho_r_w[0] + body[1] * s.rho_r_w[1] + body[2] * s.rho_r_w[2];
        eos.state_at((s.pressure_w + hydrostatic) / s.w)
    }
}

impl DeviceTwin for WallPressure {
    fn emit(&self, out: &mut Emitted) {
        out.flag("SPH_WALL_PRESSURE", self.extrapolated(), "physics::wall::WallPressure::extrapolated");
        if let WallPressure::Adami2012 { body } = self {
            for (axis, g) in ["X", "Y", "Z"].iter().zip(body) {
                out.float(&format!("SPH_WALL_BODY_{axis}"), *g, "WallPressure::Adami2012::body [m/s^2]");
            }
            out.code(effect_source!("wall_adami2012.cuh"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::eos::{Linear, Pressure, Tait};
    use crate::physics::pressure::Monaghan1992;

    /// A floor particle under a resting column: fluid at heights 1..=3 spacings above it with
    /// rho g h pressures gets rho g h at its own depth.
    #[test]
    fn the_extrapolation_adds_the_hydrostatic_head_between_fluid_and_wall() {
        let (rho0, g, depth) = (1000.0f32, 9.81f32, 0.5f32);
        let eos =
            Pressure { eos: Linear { stiffness: 1e6, rest_density: rho0, clamp_negative: true }, form: Monaghan1992 };
        let wall = WallPressure::Adami2012 { body: [0.0, 0.0, -g] };
        let mut sums = WallSums::default();
        for (k, w) in [(1.0f32, 0.5f32), (2.0, 0.3), (3.0, 0.1)] {
            let h = 0.01 * k;
            sums.add(w, rho0 * g * (depth - h), rho0, [0.0, 0.0, -h]);
        }
        let (p, rho) = wall.state(&eos, &sums);
        let expect = rho0 * g * depth;
        assert!((p - expect).abs() < 1e-3 * expect, "p_b = {p} Pa, rho g h = {expect} Pa");
        assert!((rho - (rho0 + p / 1e6)).abs() < 1e-3, "rho_b = {rho}");
    }

    #[test]
    fn the_wall_density_inverts_the_equation_of_state() {
        let tait = Pressure { eos: Tait::new(1000.0, 20.0, 7.0, false), form: Monaghan1992 };
        for rho in [950.0f32, 1000.0, 1012.5, 1100.0] {
            let (p, back) = tait.state_at(tait.pressure(rho));
            assert!((back - rho).abs() < 1e-3 * rho, "rho {rho} -> p {p} -> rho {back}");
        }
        let clamped = Pressure { eos: Tait::new(1000.0, 20.0, 7.0, true), form: Monaghan1992 };
        assert_eq!(clamped.state_at(-50.0), (0.0, 1000.0), "a clamped EOS gives suction-free walls");
    }
}
