//! Sweep expansion: the points of an experiment are the product of its sweeps (the first
//! sweep varies slowest), each point the run parameters with its settings applied in order.

use std::collections::BTreeMap;

use super::spec::{Axis, Experiment, RunParams, SettingKind};
use crate::scene::Override;

/// One point of an experiment: what one run (of each repeat) does.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// Position in the expansion order.
    pub index: usize,
    /// `axis=label, axis=label` ("default" without sweeps).
    pub label: String,
    /// The label of this point on each sweep.
    pub params: BTreeMap<String, String>,
    pub run: RunParams,
    /// Fluid particles and lattice-site ratio of a generated box (`None` for a scene file).
    pub particles: Option<u64>,
    pub aspect: Option<[f64; 3]>,
    pub without: Vec<String>,
    pub overrides: Vec<Override>,
}

impl Point {
    /// Everything that determines the run, as one line: a point whose settings are unchanged
    /// is the same point on a re-run, whatever its label.
    pub fn settings(&self) -> String {
        let r = &self.run;
        let mut s = format!("backend={} ranks={} warmup={}", r.backend, r.ranks, r.warmup);
        if let Some(n) = r.threads {
            s.push_str(&format!(" threads={n}"));
        }
        if let Some(n) = r.steps {
            s.push_str(&format!(" steps={n}"));
        }
        if let Some(t) = r.until {
            s.push_str(&format!(" until={t}"));
        }
        if let Some(n) = self.particles {
            s.push_str(&format!(" particles={n}"));
        }
        if let Some([x, y, z]) = self.aspect {
            s.push_str(&format!(" aspect={x}:{y}:{z}"));
        }
        for w in &self.without {
            s.push_str(&format!(" without={w}"));
        }
        for o in &self.overrides {
            s.push_str(&format!(" --set {o}"));
        }
        s
    }
}

/// The points of the full experiment (`None`) or of a profile.
pub fn points(exp: &Experiment, profile: Option<&str>) -> Vec<Point> {
    let (run, axes) = exp.plan(profile);
    let base = Point {
        index: 0,
        label: String::new(),
        params: BTreeMap::new(),
        run: run.clone(),
        particles: exp.box_scene().map(|b| b.particles),
        aspect: exp.box_scene().map(|b| b.aspect),
        without: Vec::new(),
        overrides: Vec::new(),
    };
    let mut out = vec![base];
    for axis in axes {
        out = out.iter().flat_map(|p| extend(p, axis)).collect();
    }
    for (i, p) in out.iter_mut().enumerate() {
        p.index = i;
        p.label = if axes.is_empty() {
            "default".into()
        } else {
            axes.iter().map(|a| format!("{}={}", a.name, p.params[&a.name])).collect::<Vec<_>>().join(", ")
        };
    }
    out
}

fn extend(point: &Point, axis: &Axis) -> Vec<Point> {
    axis.points
        .iter()
        .map(|ap| {
            let mut p = point.clone();
            p.params.insert(axis.name.clone(), ap.label.clone());
            for s in &ap.settings {
                match &s.what {
                    SettingKind::Backend(b) => p.run.backend = b.clone(),
                    SettingKind::Ranks(r) => p.run.ranks = *r,
                    SettingKind::Particles(n) => p.particles = Some(*n),
                    SettingKind::Aspect(a) => p.aspect = Some(*a),
                    SettingKind::Group(g) => {
                        p.params.insert("group".into(), g.clone());
                    }
                    SettingKind::Without(paths) => p.without.extend(paths.iter().cloned()),
                    SettingKind::Scene(o) => p.overrides.push(o.clone()),
                }
            }
            p
        })
        .collect()
}
