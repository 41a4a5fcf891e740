//! Shared helpers for the integration tests: scenes from KDL text and a small step loop.
#![allow(dead_code)]

use sph::backend::{Backend, Particles, Snapshot, StepReport};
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

/// A file of the repository: under the checkout the test was built in, or, where that is absent
/// (a test binary carried to the GPU machine, run from the repository root of a copy), under the
/// working directory.
pub fn repo_file(path: &str) -> std::path::PathBuf {
    let built_in = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    if built_in.is_dir() {
        built_in.join(path)
    } else {
        std::path::PathBuf::from(path)
    }
}

/// The text of a repository file (`repo_file`).
pub fn repo_text(path: &str) -> String {
    let full = repo_file(path);
    std::fs::read_to_string(&full).unwrap_or_else(|e| panic!("{}: {e}", full.display()))
}

/// Loads a shipped scene file with overrides.
pub fn shipped(path: &str, overrides: &[&str]) -> Scene {
    let overrides: Vec<Override> = overrides.iter().map(|o| o.parse().expect("override syntax")).collect();
    scene::load(&repo_file(path), &overrides).unwrap_or_else(|e| panic!("{e:?}"))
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

/// Every coordinate moved to the next float: a rounding-level perturbation.
pub fn one_ulp(p: &Particles) -> Particles {
    let up = |c: f32| f32::from_bits(if c >= 0.0 { c.to_bits() + 1 } else { c.to_bits() - 1 });
    Particles { position: p.position.iter().map(|x| x.map(up)).collect(), ..p.clone() }
}

/// Largest differences between two snapshots sorted by id, in the units of the tolerances.
#[derive(Debug, Clone, Copy, Default)]
pub struct Diff {
    /// max |dx| / spacing (minimum image on periodic axes).
    pub position: f64,
    /// max |drho| / rho0.
    pub density: f64,
    /// max |da| / max |a_reference| (at least |g|, or 1 m/s^2).
    pub acceleration: f64,
    /// Particles whose neighbour counts differ.
    pub neighbour_mismatches: usize,
}

pub fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

pub fn diff(scene: &Scene, reference: &Snapshot, other: &Snapshot) -> Diff {
    assert_eq!(reference.id, other.id, "both snapshots hold the same particles");
    let period: [Option<f64>; 3] = std::array::from_fn(|a| {
        scene.boundary.tank.as_ref().filter(|_| scene.boundary.periodic[a]).map(|t| t.max[a] - t.min[a])
    });
    let a_scale = reference
        .acceleration
        .iter()
        .map(|a| norm(a.map(|c| c as f64)))
        .fold(scene.effects.gravity.map(norm).unwrap_or(1.0), f64::max);
    let mut d = Diff::default();
    for i in 0..reference.id.len() {
        let dx: [f64; 3] = std::array::from_fn(|a| {
            let v = other.position[i][a] as f64 - reference.position[i][a] as f64;
            match period[a] {
                Some(p) => v - p * (v / p).round(),
                None => v,
            }
        });
        d.position = d.position.max(norm(dx) / scene.fluid.spacing);
        let drho = (other.density[i] as f64 - reference.density[i] as f64).abs();
        d.density = d.density.max(drho / scene.fluid.rest_density);
        let da: [f64; 3] =
            std::array::from_fn(|a| other.acceleration[i][a] as f64 - reference.acceleration[i][a] as f64);
        d.acceleration = d.acceleration.max(norm(da) / a_scale);
        d.neighbour_mismatches += (other.neighbours[i] != reference.neighbours[i]) as usize;
    }
    d
}
/// Every file and folder below `dir`.
pub fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            out.extend(walk(&path));
        }
        out.push(path);
    }
    out
}

/// No temporary file of an atomic write (`io::atomic`) is left below `dir`.
pub fn no_temporaries(dir: &std::path::Path) {
    for entry in walk(dir) {
        let name = entry.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!name.starts_with(sph::io::atomic::TEMP_PREFIX), "{} was left behind", entry.display());
    }
}

pub mod decomposed;
pub mod diagnostics;
pub mod hard_cases;
pub mod render;
