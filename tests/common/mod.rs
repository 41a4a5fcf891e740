//! Shared helpers for the integration tests: scenes from KDL text and a small step loop.
#![allow(dead_code)]

use sph::backend::{Backend, StepReport};
use sph::physics::timestep::StepRule;
use sph::scene::{self, Override, Scene};

/// Parses a scene from KDL text (panics with the rendered diagnostic).
pub fn scene(text: &str) -> Scene {
    scene_with(text, &[])
}

/// Parses a scene with `--set` overrides.
pub fn scene_with(text: &str, overrides: &[&str]) -> Scene {
    let overrides: Vec<Override> = overrides.iter().map(|o| o.parse().expect("override syntax")).collect();
    scene::parse_str("test", "test.kdl", text, &overrides).unwrap_or_else(|e| panic!("{e:?}"))
}

/// Loads a shipped scene file with overrides.
pub fn shipped(path: &str, overrides: &[&str]) -> Scene {
    let overrides: Vec<Override> = overrides.iter().map(|o| o.parse().expect("override syntax")).collect();
    let full = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    scene::load(&full, &overrides).unwrap_or_else(|e| panic!("{e:?}"))
}

/// Advances until `t_end` with the scene's step rule, calling `each` after every step with the
/// time. Panics on a guard violation.
pub fn advance(scene: &Scene, backend: &mut dyn Backend, t_end: f64, mut each: impl FnMut(f64, &mut dyn Backend)) {
    let rule = StepRule::new(scene);
    let mut report: StepReport = backend.report();
    let mut t = 0.0;
    while t < t_end {
        let dt = rule.dt(report.max_speed, report.max_accel).min(t_end - t);
        report = backend.step(dt).unwrap_or_else(|v| panic!("guard at t = {t}: {v:?}"));
        t += dt;
        each(t, backend);
    }
}

/// Advances a fixed number of steps.
pub fn steps(scene: &Scene, backend: &mut dyn Backend, n: usize) -> StepReport {
    let rule = StepRule::new(scene);
    let mut report = backend.report();
    for i in 0..n {
        let dt = rule.dt(report.max_speed, report.max_accel);
        report = backend.step(dt).unwrap_or_else(|v| panic!("guard at step {i}: {v:?}"));
    }
    report
}

/// Total momentum / mass (sum of velocities) in f64.
pub fn velocity_sum(v: &[[f32; 3]]) -> [f64; 3] {
    v.iter().fold([0.0; 3], |s, v| [s[0] + v[0] as f64, s[1] + v[1] as f64, s[2] + v[2] as f64])
}

pub fn all_finite(s: &sph::backend::Snapshot) -> bool {
    s.position.iter().chain(&s.velocity).chain(&s.acceleration).flatten().all(|c| c.is_finite())
        && s.density.iter().all(|c| c.is_finite())
}
