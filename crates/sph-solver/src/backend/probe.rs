//! What the probes of both backends share: the scene's frame for them (up axis, floor, spacing),
//! the point sampler's quantity and the wave gauges' lines and levels.

/// What the probes need to know of the scene (both backends).
#[derive(Debug, Clone, Copy)]
pub(crate) struct ProbeFrame {
    pub half_spacing: f32,
    /// The up axis (opposite gravity; z without gravity) and its sign.
    pub up: usize,
    pub up_sign: f32,
    /// The floor along the up axis (the tank bottom, else 0) \[m\].
    pub floor: f32,
    /// rho0 \[kg/m^3\].
    pub rest_density: f64,
}

/// What a point probe interpolates (`Probe::PressureAt`, `Probe::VelocityAt`): one sampler on
/// each backend (`cpu::CpuSolver::sample_at`, kernels/probes.cu `sample_at`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sampled {
    Pressure,
    /// The velocity component along this axis.
    Velocity(usize),
}

impl Sampled {
    /// The device sampler's `what`: -1 for the pressure, else the axis.
    pub fn code(self) -> i32 {
        match self {
            Sampled::Pressure => -1,
            Sampled::Velocity(axis) => axis as i32,
        }
    }
}

/// The points where a wave gauge (`Probe::WaveGauge`) samples the density: `count` points
/// `step` apart along axis `up` from `from`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaugeLine {
    pub from: [f32; 3],
    pub up: usize,
    /// Signed distance between points along `up` (half a spacing, up) \[m\].
    pub step: f32,
    pub count: usize,
}

impl GaugeLine {
    pub fn point(&self, k: usize) -> [f32; 3] {
        let mut x = self.from;
        x[self.up] += k as f32 * self.step;
        x
    }
}

impl ProbeFrame {
    /// A wall depth \[m\] in spacings (`Probe::WallPenetration`).
    pub fn in_spacings(&self, depth: f32) -> f64 {
        (depth.max(0.0) / (2.0 * self.half_spacing)) as f64
    }

    /// The points of the wave gauge from `at` up `length` (`Probe::WaveGauge`), half a spacing
    /// apart.
    pub fn gauge_line(&self, at: [f64; 3], length: f64) -> GaugeLine {
        let count = (length / self.half_spacing as f64).floor() as usize + 1;
        GaugeLine { from: at.map(|c| c as f32), up: self.up, step: self.up_sign * self.half_spacing, count }
    }

    /// The water level of a wave gauge from the density at its points
    /// (`Backend::density_along`): the height above the floor where the density first falls
    /// below `threshold` rho0 (linear between the two points around it; NaN counts as below), 0
    /// when it already is at the line's foot, the line's top when it never is \[m\].
    pub fn gauge_level(&self, line: &GaugeLine, density: &[f64], threshold: f64) -> f64 {
        let surface = threshold * self.rest_density;
        let height = |k: f64| (self.up_sign * line.from[self.up] - self.floor) as f64 + k * self.half_spacing as f64;
        match density.iter().position(|&d| d < surface || d.is_nan()) {
            Some(0) => 0.0,
            Some(k) => {
                let (a, b) = (density[k - 1], density[k]);
                let t = if b.is_nan() { 0.0 } else { (a - surface) / (a - b) };
                height((k - 1) as f64 + t)
            }
            None => height(density.len().saturating_sub(1) as f64),
        }
    }
}

pub(crate) fn probe_frame(scene: &crate::scene::Scene) -> ProbeFrame {
    let (up, up_sign) = crate::scene::geometry::up(scene.effects.gravity);
    let floor = match &scene.boundary.tank {
        Some(t) if up_sign > 0.0 => t.min[up],
        Some(t) => -t.max[up],
        None => 0.0,
    };
    ProbeFrame {
        half_spacing: 0.5 * scene.fluid.spacing as f32,
        up,
        up_sign: up_sign as f32,
        floor: floor as f32,
        rest_density: scene.fluid.rest_density,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A gauge from a floor at 0.1 m, spacing 0.02 (points 0.01 m apart), rho0 1000: the level
    /// lies between the last point at or above rho0 / 2 and the first below, linearly; a dry foot
    /// reads 0, a line never below reads its top, a NaN counts as below; gravity along +x puts
    /// the floor at the tank's upper x face and the line runs down.
    #[test]
    fn a_gauge_level_is_the_first_crossing_of_half_the_rest_density() {
        let frame = ProbeFrame { half_spacing: 0.01, up: 2, up_sign: 1.0, floor: 0.1, rest_density: 1000.0 };
        let line = frame.gauge_line([0.5, 0.5, 0.1], 0.05);
        assert_eq!((line.count, line.step), (6, 0.01));
        assert!((line.point(5)[2] - 0.15).abs() < 1e-6);
        let level = |d: &[f64]| frame.gauge_level(&line, d, 0.5);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-7;
        assert!(close(level(&[1000.0, 900.0, 600.0, 400.0, 0.0, 700.0]), 0.025), "crossing at 2.5 points");
        assert_eq!(level(&[100.0, 900.0, 900.0, 900.0, 0.0, 0.0]), 0.0, "dry at the foot");
        assert!(close(level(&[1000.0; 6]), 0.05), "full to the top");
        assert!(
            close(level(&[1000.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]), 0.0),
            "NaN is below: the crossing at the first point"
        );
        let down = ProbeFrame { up: 0, up_sign: -1.0, floor: -1.0, ..frame };
        let line = down.gauge_line([1.0, 0.5, 0.5], 0.05);
        assert_eq!(line.step, -0.01);
        assert!(close(down.gauge_level(&line, &[1000.0, 1000.0, 0.0, 0.0, 0.0, 0.0], 0.5), 0.015));
    }
}
