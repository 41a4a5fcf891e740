//! Whole-scene validation after the typed pass: box geometry (empty, thinner than a spacing,
//! outside the tank, overlapping), periodic axes, and the particle count against 31-bit
//! particle indices and the host memory every run needs (`crate::memory`), labelled at the
//! resolution.

use miette::SourceSpan;

use super::model::{Scene, Vec3};
use super::parse::{BoxSpans, SceneSpans};
use crate::lang::diagnostic::{ErrorKind, Problem};
use crate::lang::doc::{num, round_up};
use crate::memory;

/// Relative tolerance of geometric comparisons (in spacings) and of the period checks.
const TOLERANCE: f64 = 1e-6;
/// The finest float32 position step allowed, in spacings: coarser steps quantise the drift of
/// a step (a fraction of a spacing) and the kernel's distances.
const RESOLUTION: f64 = 0.01;

const AXIS: [&str; 3] = ["x", "y", "z"];

/// Validates the scene; returns every problem found. Size is checked only on valid geometry.
pub(crate) fn validate(scene: &Scene, spans: &SceneSpans) -> Vec<Problem> {
    let mut out = Vec::new();
    extents(scene, spans, &mut out);
    if out.is_empty() {
        containment(scene, spans, &mut out);
        overlaps(scene, spans, &mut out);
        periodic(scene, spans, &mut out);
    }
    if out.is_empty() {
        out.extend(size(scene, spans, memory::available()));
    }
    out
}

/// A box to check, with its name for messages (`block[1]`, `boundary.tank`).
struct Shape<'a> {
    name: String,
    min: Vec3,
    max: Vec3,
    spans: &'a BoxSpans,
}

fn blocks<'a>(scene: &Scene, spans: &'a SceneSpans) -> Vec<Shape<'a>> {
    let it = scene.blocks.iter().zip(&spans.blocks).enumerate();
    it.map(|(i, (b, s))| Shape { name: format!("block[{i}]"), min: b.min, max: b.max, spans: s }).collect()
}

fn solids<'a>(scene: &Scene, spans: &'a SceneSpans) -> Vec<Shape<'a>> {
    let it = scene.boundary.solids.iter().zip(&spans.solids).enumerate();
    it.map(|(i, (b, s))| Shape { name: format!("boundary.solid[{i}]"), min: b.min, max: b.max, spans: s }).collect()
}

fn tank<'a>(scene: &Scene, spans: &'a SceneSpans) -> Option<Shape<'a>> {
    let (t, s) = scene.boundary.tank.as_ref().zip(spans.tank.as_ref())?;
    Some(Shape { name: "boundary.tank".into(), min: t.min, max: t.max, spans: s })
}

fn extents(scene: &Scene, spans: &SceneSpans, out: &mut Vec<Problem>) {
    let s = scene.fluid.spacing;
    let shapes = blocks(scene, spans).into_iter().chain(tank(scene, spans)).chain(solids(scene, spans));
    for shape in shapes {
        out.extend(extent(&shape, s));
    }
}

/// min < max and at least one spacing on every axis.
fn extent(shape: &Shape, s: f64) -> Option<Problem> {
    let (min, max, spans, name) = (shape.min, shape.max, shape.spans, &shape.name);
    (0..3).find_map(|a| {
        let (lo, hi, axis) = (min[a], max[a], AXIS[a]);
        if lo >= hi {
            return Some(
                Problem::new(
                    ErrorKind::Geometry,
                    format!("`{name}`: max {axis} ({}) is not above min {axis} ({})", num(hi), num(lo)),
                )
                .label(spans.max.comps[a], format!("max {axis}"))
                .label(spans.min.comps[a], format!("min {axis}"))
                .help("`min` is the lower corner and `max` the upper corner; swap or fix the values"),
            );
        }
        if let Some((c, span)) = [(lo, spans.min.comps[a]), (hi, spans.max.comps[a])]
            .into_iter()
            .find(|&(c, _)| !c.is_finite() || c.abs() * f64::from(f32::EPSILON) > s * RESOLUTION)
        {
            return Some(precision(name, axis, c, span));
        }
        (hi - lo < s * (1.0 - TOLERANCE)).then(|| {
            Problem::new(
                ErrorKind::Geometry,
                format!("`{name}` is {} m wide along {axis}, less than one spacing ({} m)", num(hi - lo), num(s)),
            )
            .label(spans.max.comps[a], format!("only {} m above min {axis}", num(hi - lo)))
            .help(format!("make it at least {} m wide along {axis}, or use a smaller `fluid spacing`", num(s)))
        })
    })
}

/// A coordinate that float32 positions (both backends store them so) cannot resolve to
/// [`RESOLUTION`] spacings, or that is not a number at all.
fn precision(name: &str, axis: &str, c: f64, span: SourceSpan) -> Problem {
    if !c.is_finite() {
        return Problem::new(ErrorKind::OutOfRange, format!("`{name}`: a {axis} coordinate is not finite"))
            .label(span, "not a finite number")
            .help("coordinates are in metres and must be finite");
    }
    let ulp = c.abs() * f64::from(f32::EPSILON);
    Problem::new(
        ErrorKind::OutOfRange,
        format!("`{name}`: at {axis} = {} m float32 positions are {} m apart, more than {RESOLUTION} of a spacing", num(c), num(ulp)),
    )
    .label(span, "too far from the origin for the spacing")
    .help(format!(
        "move the scene nearer the origin (subtract the same amount from every {axis} coordinate), or use a spacing of at least {} m",
        num(ulp / RESOLUTION)
    ))
}

fn containment(scene: &Scene, spans: &SceneSpans, out: &mut Vec<Problem>) {
    let Some(tank) = tank(scene, spans) else { return };
    let tol = TOLERANCE * scene.fluid.spacing;
    for shape in blocks(scene, spans).iter().chain(&solids(scene, spans)) {
        out.extend(outside(shape, &tank, tol));
    }
}

/// The first corner component of `shape` outside the tank's fluid region.
fn outside(shape: &Shape, tank: &Shape, tol: f64) -> Option<Problem> {
    (0..3).find_map(|a| {
        let axis = AXIS[a];
        let (value, bound, own, theirs, side) = if shape.min[a] < tank.min[a] - tol {
            (shape.min[a], tank.min[a], shape.spans.min.comps[a], tank.spans.min.comps[a], "below")
        } else if shape.max[a] > tank.max[a] + tol {
            (shape.max[a], tank.max[a], shape.spans.max.comps[a], tank.spans.max.comps[a], "above")
        } else {
            return None;
        };
        let corner = if side == "below" { "min" } else { "max" };
        Some(
            Problem::new(ErrorKind::Geometry, format!("`{}` reaches outside the tank along {axis}", shape.name))
                .label(own, format!("{corner} {axis} = {} is {side} the tank's {}", num(value), num(bound)))
                .label(theirs, format!("tank {corner} {axis}"))
                .help("everything inside the tank must lie within its `min`/`max` (the walls are outside it)"),
        )
    })
}

/// The intersection of two boxes when it has a positive volume.
fn intersection(a: &Shape, b: &Shape, tol: f64) -> Option<[(f64, f64); 3]> {
    let range: [(f64, f64); 3] = std::array::from_fn(|k| (a.min[k].max(b.min[k]), a.max[k].min(b.max[k])));
    range.iter().all(|(lo, hi)| hi - lo > tol).then_some(range)
}

fn overlaps(scene: &Scene, spans: &SceneSpans, out: &mut Vec<Problem>) {
    let tol = TOLERANCE * scene.fluid.spacing;
    let mut all = blocks(scene, spans);
    let n_blocks = all.len();
    all.extend(solids(scene, spans));
    // Sweep and prune along x (Baraff 1992): only shapes whose x ranges meet are compared, so
    // thousands of blocks side by side cost n log n, not n^2.
    let mut order: Vec<usize> = (0..all.len()).collect();
    order.sort_by(|&a, &b| all[a].min[0].total_cmp(&all[b].min[0]));
    let mut pairs = Vec::new();
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            if all[b].min[0] >= all[a].max[0] - tol {
                break;
            }
            // Each block against the blocks before it and against every solid.
            let (block, other) = match (a < n_blocks, b < n_blocks) {
                (true, true) => (a.max(b), a.min(b)),
                (true, false) => (a, b),
                (false, true) => (b, a),
                (false, false) => continue,
            };
            if let Some(range) = intersection(&all[block], &all[other], tol) {
                pairs.push((block, other, range));
            }
        }
    }
    pairs.sort_by_key(|&(block, other, _)| (block, other));
    out.extend(pairs.into_iter().map(|(block, other, range)| overlap(&all[block], &all[other], range)));
}

fn overlap(block: &Shape, other: &Shape, range: [(f64, f64); 3]) -> Problem {
    let region: Vec<String> =
        (0..3).map(|k| format!("{} in [{}, {}]", AXIS[k], num(range[k].0), num(range[k].1))).collect();
    let what = if other.name.starts_with("block") {
        "fluid blocks may touch but not overlap"
    } else {
        "fluid cannot start inside a solid"
    };
    Problem::new(ErrorKind::Geometry, format!("`{}` overlaps `{}`", block.name, other.name))
        .label(block.spans.node, "this block")
        .label(other.spans.node, format!("overlaps `{}`", other.name))
        .help(format!("{what}; the common region is {}", region.join(", ")))
}

fn periodic(scene: &Scene, spans: &SceneSpans, out: &mut Vec<Problem>) {
    for a in (0..3).filter(|&a| scene.boundary.periodic[a]) {
        let span = spans.periodic[a].unwrap_or(SourceSpan::from((0, 0)));
        out.extend(periodic_axis(scene, spans, a, span));
    }
}

fn periodic_axis(scene: &Scene, spans: &SceneSpans, a: usize, span: SourceSpan) -> Option<Problem> {
    let axis = AXIS[a];
    let (Some(tank), Some(tank_spans)) = (&scene.boundary.tank, &spans.tank) else {
        return Some(
            Problem::new(ErrorKind::Geometry, format!("periodic axis `{axis}` needs a tank"))
                .label(span, "no tank gives the period")
                .help(format!(
                    "add `tank {{ min ..; max ..; open \"{axis}-\" \"{axis}+\" }}` to `boundary`: the period is the \
                     tank's extent along {axis}"
                )),
        );
    };
    let closed: Vec<&str> = [2 * a, 2 * a + 1].iter().filter(|&&f| !tank.open[f]).map(|&f| FACE[f]).collect();
    if !closed.is_empty() {
        return Some(
            Problem::new(
                ErrorKind::Geometry,
                format!("periodic axis `{axis}` needs the tank's `{axis}-` and `{axis}+` faces open"),
            )
            .label(span, "periodic here")
            .label(tank_spans.node, format!("closed: {}", closed.join(", ")))
            .help(format!(
                "add `open {}` to the tank",
                closed.iter().map(|f| format!("\"{f}\"")).collect::<Vec<_>>().join(" ")
            )),
        );
    }
    period(tank.max[a] - tank.min[a], scene.fluid.spacing, scene.fluid.kernel_radius, axis, span)
}

const FACE: [&str; 6] = ["x-", "x+", "y-", "y+", "z-", "z+"];

/// The period must be at least 3 kernel radii and a whole number of spacings.
fn period(length: f64, s: f64, r: f64, axis: &str, span: SourceSpan) -> Option<Problem> {
    if length < 3.0 * r * (1.0 - TOLERANCE) {
        return Some(
            Problem::new(
                ErrorKind::Geometry,
                format!(
                    "the period along {axis} ({} m) is shorter than 3 kernel radii ({} m)",
                    num(length),
                    num(3.0 * r)
                ),
            )
            .label(span, "period too short")
            .help(format!("make the tank at least {} m long along {axis}", num(3.0 * r))),
        );
    }
    let n = length / s;
    if (n - n.round()).abs() <= TOLERANCE * n {
        return None;
    }
    let (lo, hi) = (n.floor(), n.ceil());
    Some(
        Problem::new(
            ErrorKind::Geometry,
            format!(
                "the period along {axis} ({} m) is not a whole number of spacings ({} / {} = {})",
                num(length),
                num(length),
                num(s),
                num(n)
            ),
        )
        .label(span, "period is not a multiple of the spacing")
        .help(format!(
            "make the tank's extent along {axis} {lo} spacings = {} m or {hi} spacings = {} m",
            num(lo * s),
            num(hi * s)
        )),
    )
}

/// The number of particles the scene creates, in closed form: the same per-axis counts as
/// `geometry::count_fluid` + `geometry::count_boundary` (a test keeps them equal), without
/// allocating or visiting anything, so absurd resolutions are rejected instantly.
fn particle_count(scene: &Scene) -> f64 {
    let s = scene.fluid.spacing;
    let layers = scene.boundary.layers as f64;
    let fluid: f64 = scene
        .blocks
        .iter()
        .map(|b| (0..3).map(|a| ((b.max[a] - b.min[a]) / s + 1e-6).floor().max(1.0)).product::<f64>())
        .sum();
    let lattice = |min: f64, max: f64| ((max - min) / s).round().max(1.0);
    let tank = scene.boundary.tank.as_ref().map_or(0.0, |t| {
        let closed = |face: usize| !t.open[face] && !scene.boundary.periodic[face / 2];
        let inner: [f64; 3] = std::array::from_fn(|a| lattice(t.min[a], t.max[a]));
        let outer: [f64; 3] = std::array::from_fn(|a| {
            inner[a] + [2 * a, 2 * a + 1].iter().filter(|&&f| closed(f)).count() as f64 * layers
        });
        outer.iter().product::<f64>() - inner.iter().product::<f64>()
    });
    let solids: f64 = scene
        .boundary
        .solids
        .iter()
        .map(|b| {
            let n: [f64; 3] = std::array::from_fn(|a| lattice(b.min[a], b.max[a]));
            n.iter().product::<f64>() - n.iter().map(|k| (k - 2.0 * layers).max(0.0)).product::<f64>()
        })
        .sum();
    fluid + tank + solids
}

/// The most fluid particles a scene may have: ids are 31 bits, bit 31 marks the ghost copies of
/// a decomposed run (`backend::GHOST_BIT`).
pub const MAX_PARTICLES: u32 = (1 << 31) - 1;

/// The particle count against 31-bit ids and `available` bytes of memory.
fn size(scene: &Scene, spans: &SceneSpans, available: Option<u64>) -> Option<Problem> {
    size_problem(particle_count(scene), scene, spans, available)
}

fn size_problem(particles: f64, scene: &Scene, spans: &SceneSpans, available: Option<u64>) -> Option<Problem> {
    let s = scene.fluid.spacing;
    let needed = particles * memory::HOST_BYTES_PER_PARTICLE as f64;
    if particles > MAX_PARTICLES as f64 {
        let spacing = suggested_spacing(s, particles, MAX_PARTICLES as f64);
        return Some(
            Problem::new(
                ErrorKind::TooLarge,
                format!(
                    "the scene would have {particles:.0} particles, more than the {} that 31-bit particle ids allow",
                    MAX_PARTICLES
                ),
            )
            .label(spans.resolution, "this resolution")
            .help(format!(
                "it would also need {} of memory; use a larger spacing, about {} m or more",
                memory::bytes(needed),
                num(spacing)
            )),
        );
    }
    let available = available? as f64;
    (needed > available).then(|| {
        let spacing = suggested_spacing(s, particles, available / memory::HOST_BYTES_PER_PARTICLE as f64);
        Problem::new(
            ErrorKind::TooLarge,
            format!(
                "the scene needs {particles:.0} particles x {} B = {} of memory, but only {} is available",
                memory::HOST_BYTES_PER_PARTICLE,
                memory::bytes(needed),
                memory::bytes(available)
            ),
        )
        .label(spans.resolution, "this resolution")
        .help(format!("use a larger spacing, about {} m or more (particle count scales as 1/spacing^3)", num(spacing)))
    })
}

/// A spacing for which about `allowed` particles remain, with a 10 % margin.
fn suggested_spacing(s: f64, particles: f64, allowed: f64) -> f64 {
    round_up(s * (particles / allowed.max(1.0)).cbrt() * 1.1)
}

#[cfg(test)]
mod tests {
    use super::super::geometry;
    use super::*;

    #[test]
    fn periods() {
        let span = SourceSpan::from((0, 0));
        assert!(period(0.1, 0.01, 0.0174, "x", span).is_none());
        assert!(period(0.1 + 1e-12, 0.01, 0.0174, "x", span).is_none());
        assert!(period(0.105, 0.01, 0.0174, "x", span).is_some());
        assert!(period(0.04, 0.01, 0.0174, "x", span).is_some());
    }

    #[test]
    fn the_closed_form_count_is_the_geometry_count() {
        let text = "fluid spacing=0.01
block {
    min 0 0 0
    max 0.2 0.1 0.3
}
block {
    min 0.5 0 0
    max 0.605 0.1 0.1
}
boundary layers=3 {
    tank {
        min 0 0 0
        max 1 0.1 0.5
        open z+ y- y+
    }
    solid {
        min 0.3 0 0
        max 0.4 0.1 0.1
    }
    solid {
        min 0.7 0.02 0
        max 0.73 0.05 0.04
    }
    periodic y
}";
        let scene = crate::scene::parse_str("t", "t.kdl", text, &[]).expect("valid scene");
        let exact = geometry::count_fluid(&scene) + geometry::count_boundary(&scene);
        assert_eq!(particle_count(&scene), exact as f64);
    }

    #[test]
    fn size_limits() {
        let scene = crate::scene::parse_str("t", "t.kdl", "fluid spacing=0.1\nblock {\n min 0 0 0\n max 1 1 1\n}", &[])
            .expect("valid scene");
        let spans =
            SceneSpans { resolution: (0, 0).into(), blocks: vec![], tank: None, solids: vec![], periodic: [None; 3] };
        assert!(size_problem(1000.0, &scene, &spans, Some(1000 * memory::HOST_BYTES_PER_PARTICLE)).is_none());
        let p = size_problem(1001.0, &scene, &spans, Some(1000 * memory::HOST_BYTES_PER_PARTICLE)).expect("too large");
        assert!(p.message.contains("1001 particles"), "{}", p.message);
        assert!(size_problem(1e6, &scene, &spans, None).is_none());
        assert!(size_problem(5e9, &scene, &spans, None).is_some());
    }
}
