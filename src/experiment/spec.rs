//! The experiment language (KDL v2) to a typed [`Experiment`]. Problems are scene-style
//! diagnostics (`scene::error`): file, line, column, a label on the offending node or value, and
//! "did you mean" for misspelt names. The language is documented in `experiments/README.md`.
//!
//! ```kdl
//! experiment "accuracy-cost" { description "..." }
//! scene "scenes/dam-break.kdl"                 // or: box particles=1000000 { aspect 4 2 1 }
//!                                              // or: scene "NAME" { fluid ...; block { ... } ... }
//! run backend="cpu" until=0.25 warmup=0 repeats=1 ranks=1
//! sweep "time.cfl" 0.1 0.25                    // short form: one value per point
//! sweep "form" {                               // labelled points, each a set of settings
//!     point "monaghan1992"
//!     point "seed" effects.pressure.form="seed"
//! }
//! metrics {                                  // RMS against measured curves (T = t sqrt(g/a))
//!     surge-front probe="front" reference="../tests/data/front.csv" length=0.05715
//!     column-height probe="height_back" reference="../tests/data/height.csv" length=0.05715
//!     water-level probe="H2" reference="../tests/data/h2.csv" length=0.3 name="h2"  // MAE / max
//!     impact-onset probe="p2" reference="../tests/data/p2.csv" length=0.3 threshold=0.5
//!     pressure-mean probe="p2" reference="../tests/data/p2.csv" length=0.3 t-min=3 t-max=5
//! }
//! table "cost" columns="wall_seconds front_rms"
//! plot "pareto" x="wall_seconds" y="front_rms" series="sweep.form" log-x=#true
//! plot "time" x="ranks" y="step_seconds" log-x=#true log-y=#true ideal="strong"  // + "time-efficiency"
//! pareto "worth-it" cost="wall_seconds" error="front_rms"
//! seed table=3 by="sweep.decomposition"
//! profile "quick" { run backend="cpu" steps=3; sweep "time.cfl" 0.25 }
//! profile "cpu" { run backend="cpu" threads=2 }
//! ```

use std::path::{Path, PathBuf};

use kdl::{KdlDocument, KdlEntry, KdlNode, KdlValue};
use miette::SourceSpan;

use crate::scene::doc::{self, describe, name_span, value_span};
use crate::scene::error::{ErrorKind, Problem, Sources};
use crate::scene::schema::{self, closest, ticked_list, unknown_name_help};
use crate::scene::Override;

/// Sweep settings that are run parameters, not scene paths.
pub const RUN_SETTINGS: [&str; 6] = ["backend", "ranks", "particles", "aspect", "without", "group"];
/// The backends a point may name (as `sph run --backend`).
pub const BACKENDS: [&str; 3] = ["auto", "cpu", "cuda"];
/// The seed report's tables that an experiment can be compared with.
pub const SEED_TABLES: [u32; 4] = [1, 2, 3, 4];

/// An experiment file.
#[derive(Debug, Clone)]
pub struct Experiment {
    pub name: String,
    pub description: String,
    /// The experiment file as given on the command line.
    pub file: PathBuf,
    pub text: String,
    pub scene: SceneSource,
    pub run: RunParams,
    pub axes: Vec<Axis>,
    pub metrics: Vec<Metric>,
    pub tables: Vec<TableSpec>,
    pub plots: Vec<PlotSpec>,
    pub pareto: Vec<ParetoSpec>,
    pub seed: Option<SeedSpec>,
    /// Named profiles (`quick`, `cpu`, ...): run parameters and sweeps that replace the full ones.
    pub profiles: Vec<Profile>,
}

/// Where the scene of every point comes from.
#[derive(Debug, Clone)]
pub enum SceneSource {
    /// A scene file, relative to the experiment file; the span of its path.
    File { path: PathBuf, span: SourceSpan },
    /// A scene written in the experiment (`scene "NAME" { ...scene nodes... }`): the experiment
    /// text with everything but the scene blanked (newlines kept), so a scene diagnostic points
    /// at the experiment file's own lines and columns.
    Inline { text: String },
    /// A generated box (see `experiment::generate`).
    Box(BoxScene),
}

/// The seed report's Table 1 setting with about `particles` fluid particles.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxScene {
    pub particles: u64,
    /// Lattice sites along x, y, z in this ratio (seed: 4 2 1).
    pub aspect: [f64; 3],
    /// Lattice spacing \[m\].
    pub spacing: f64,
    /// Kernel support radius over the spacing (seed: 1.74).
    pub radius: f64,
    pub kernel: String,
}

/// How each point runs (`run` node; a profile's `run` replaces the properties it names).
#[derive(Debug, Clone, PartialEq)]
pub struct RunParams {
    pub backend: String,
    pub ranks: u32,
    /// Measured steps (after the warm-up).
    pub steps: Option<u64>,
    /// Simulated time to reach \[s\] (instead of steps).
    pub until: Option<f64>,
    /// Steps run first and not measured.
    pub warmup: u64,
    pub repeats: u32,
    /// CPU threads per rank (`RAYON_NUM_THREADS` of each run); `None`: ranks on one host
    /// split its cores.
    pub threads: Option<u32>,
}

/// One sweep: its points, crossed with every other sweep's.
#[derive(Debug, Clone)]
pub struct Axis {
    pub name: String,
    pub points: Vec<AxisPoint>,
    pub span: SourceSpan,
}

#[derive(Debug, Clone)]
pub struct AxisPoint {
    pub label: String,
    pub settings: Vec<Setting>,
}

/// One setting of a sweep point, with the span of its value.
#[derive(Debug, Clone)]
pub struct Setting {
    pub what: SettingKind,
    pub span: SourceSpan,
}

#[derive(Debug, Clone, PartialEq)]
pub enum SettingKind {
    Backend(String),
    Ranks(u32),
    /// Fluid particles of a generated box.
    Particles(u64),
    /// Lattice-site ratio of a generated box.
    Aspect([f64; 3]),
    /// A label for grouping points in tables and plots (column `sweep.group`); changes no run.
    Group(String),
    /// Scene nodes to remove (dotted paths, e.g. `effects.viscosity`).
    Without(Vec<String>),
    /// A `--set PATH=VALUE` scene override.
    Scene(Override),
}

/// A curve that a metric compares with measured (or analytic) data, in normalised units: lengths
/// over a length L of the scene, pressures over rho0 g L, velocities over sqrt(g L), time
/// T = t sqrt(g / L). Martin & Moyce (1952) take the column width a for L; Lobovsky et al.
/// (2014) the column height H; a channel flow its width and its driving acceleration for g.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Curve {
    /// The surge front Z = x / a.
    SurgeFront,
    /// The residual column height at the back wall H = eta / a.
    ColumnHeight,
    /// The water level at a gauge h / H (a `wave-gauge` or `water-height` probe).
    WaterLevel,
    /// A wall pressure sensor p / (rho0 g H) (a `pressure` probe), scored by when the impact
    /// comes.
    ImpactOnset,
    /// A wall pressure sensor p / (rho0 g H), scored by its mean over a window.
    PressureMean,
    /// A velocity u / sqrt(g L) (a `velocity` probe) against a measured or analytic curve.
    Velocity,
}

/// How a metric scores a simulated curve against the measured one, both sampled at the
/// measured times (`experiment::metrics`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Statistic {
    /// Root mean square of the difference.
    Rms,
    /// Mean absolute difference over the largest measured value (the water-level check of
    /// ../shared/validation/README.md).
    RelativeMae,
    /// |T sim - T measured| of the first T at which the value exceeds `threshold`.
    Onset { threshold: f64 },
    /// |mean sim - mean measured| / |mean measured| over T in [`from`, t-max].
    WindowMean { from: f64 },
}

impl Curve {
    pub const ALL: [Curve; 6] = [
        Curve::SurgeFront,
        Curve::ColumnHeight,
        Curve::WaterLevel,
        Curve::ImpactOnset,
        Curve::PressureMean,
        Curve::Velocity,
    ];

    /// The node in `metrics`.
    pub fn node(self) -> &'static str {
        match self {
            Curve::SurgeFront => "surge-front",
            Curve::ColumnHeight => "column-height",
            Curve::WaterLevel => "water-level",
            Curve::ImpactOnset => "impact-onset",
            Curve::PressureMean => "pressure-mean",
            Curve::Velocity => "velocity",
        }
    }

    /// The result column of a metric that gives no `name` (a record field for the first two).
    fn default_column(self, probe: &str) -> String {
        match self {
            Curve::SurgeFront => "front_rms".into(),
            Curve::ColumnHeight => "height_rms".into(),
            Curve::WaterLevel => format!("level_error_{probe}"),
            Curve::ImpactOnset => format!("onset_error_{probe}"),
            Curve::PressureMean => format!("mean_error_{probe}"),
            Curve::Velocity => format!("velocity_error_{probe}"),
        }
    }

    /// A pressure, normalised by rho0 g L (else a length, by L).
    pub fn is_pressure(self) -> bool {
        matches!(self, Curve::ImpactOnset | Curve::PressureMean)
    }

    /// The axis label of the normalised curve.
    pub fn label(self) -> &'static str {
        match self {
            Curve::SurgeFront => "surge front Z = x / a",
            Curve::ColumnHeight => "column height H = eta / a",
            Curve::WaterLevel => "water level h / H",
            Curve::ImpactOnset | Curve::PressureMean => "wall pressure p / (rho0 g H)",
            Curve::Velocity => "velocity u / sqrt(g L)",
        }
    }

    /// The axis label of normalised time.
    pub fn time_label(self) -> &'static str {
        match self {
            Curve::SurgeFront | Curve::ColumnHeight => "T = t sqrt(g / a)",
            Curve::WaterLevel | Curve::ImpactOnset | Curve::PressureMean => "T = t sqrt(g / H)",
            Curve::Velocity => "T = t sqrt(g / L)",
        }
    }
}

impl Statistic {
    /// Its name in a figure's legend.
    pub fn short(self) -> &'static str {
        match self {
            Statistic::Rms => "RMS",
            Statistic::RelativeMae => "MAE / max",
            Statistic::Onset { .. } => "onset error",
            Statistic::WindowMean { .. } => "mean error",
        }
    }
}

/// An error metric computed from each run's outputs: a probe's curve against measured data
/// scored by a statistic (see `experiment::metrics`).
#[derive(Debug, Clone, PartialEq)]
pub struct Metric {
    pub curve: Curve,
    pub statistic: Statistic,
    pub probe: String,
    /// The result column of its score: `front_rms`, `height_rms`, or the `name` of the other
    /// kinds (default `level_error_PROBE`, `onset_error_PROBE`, `mean_error_PROBE`).
    pub column: String,
    /// CSV of (T, value) in normalised units, relative to the experiment file.
    pub reference: PathBuf,
    /// The normalising length L \[m\].
    pub length: f64,
    /// |g| \[m/s^2\].
    pub gravity: f64,
    /// rho0 of pressures \[kg/m^3\] (`rest-density`, default 1000).
    pub rest_density: f64,
    /// Compare up to this T.
    pub t_max: f64,
}

impl Metric {
    /// What names its kept curves (`metrics::curve_path`): the kind for the two dam-break
    /// curves, which an experiment has once, the column for the others.
    pub fn key(&self) -> &str {
        match self.curve {
            Curve::SurgeFront | Curve::ColumnHeight => self.curve.node(),
            Curve::WaterLevel | Curve::ImpactOnset | Curve::PressureMean | Curve::Velocity => &self.column,
        }
    }

    /// What the probe's values are divided by: L, rho0 g L for a pressure, sqrt(g L) for a
    /// velocity.
    pub fn value_scale(&self) -> f64 {
        if self.curve.is_pressure() {
            self.rest_density * self.gravity * self.length
        } else if self.curve == Curve::Velocity {
            (self.gravity * self.length).sqrt()
        } else {
            self.length
        }
    }
}

#[derive(Debug, Clone)]
pub struct TableSpec {
    pub name: String,
    pub columns: Vec<String>,
}

#[derive(Debug, Clone)]
pub struct PlotSpec {
    pub name: String,
    pub x: String,
    pub y: String,
    pub series: Option<String>,
    pub log_x: bool,
    pub log_y: bool,
    /// Draw what ideal scaling would give, and an efficiency figure beside it.
    pub ideal: Option<Scaling>,
}

/// Ideal parallel scaling from a series' first point (its smallest x, e.g. one rank).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scaling {
    /// Fixed problem: y falls as 1 / x (efficiency y0 x0 / (x y)).
    Strong,
    /// Problem grows with x: y stays y0 (efficiency y0 / y).
    Weak,
}

/// Pareto front of `error` over `cost`: which settings are worth it.
#[derive(Debug, Clone)]
pub struct ParetoSpec {
    pub name: String,
    pub cost: String,
    pub error: String,
}

/// Which seed table to show beside ours; `by` splits it by a sweep (tables 3 and 4).
#[derive(Debug, Clone)]
pub struct SeedSpec {
    pub table: u32,
    pub by: Option<String>,
}

/// A named variant of the experiment (`profile "NAME" { run ...; sweep ... }`), e.g. `quick`
/// (small, CI runs it on the CPU) or `cpu` (multi-rank on CPU cores).
#[derive(Debug, Clone)]
pub struct Profile {
    pub name: String,
    /// What the profile changes, for its report (`description "..."`).
    pub description: String,
    pub run: RunParams,
    pub axes: Vec<Axis>,
    pub span: SourceSpan,
}

/// The profile `--quick` names.
pub const QUICK: &str = "quick";
/// What records of the full experiment (no profile) say in `profile`.
pub const FULL: &str = "full";

impl Experiment {
    /// The named profile.
    pub fn profile(&self, name: &str) -> Option<&Profile> {
        self.profiles.iter().find(|p| p.name == name)
    }

    /// The run parameters and sweeps of the full experiment (`None`) or of a profile it has.
    pub fn plan(&self, profile: Option<&str>) -> (&RunParams, &[Axis]) {
        match profile.and_then(|name| self.profile(name)) {
            Some(p) => (&p.run, &p.axes),
            None => (&self.run, &self.axes),
        }
    }

    /// Every sweep written in the file: the full experiment's and those the profiles replace
    /// them with (each once, so a problem in one is reported once).
    pub fn all_axes(&self) -> impl Iterator<Item = &Axis> {
        let replaced =
            self.profiles.iter().flat_map(|p| &p.axes).filter(|a| !self.axes.iter().any(|f| f.span == a.span));
        self.axes.iter().chain(replaced)
    }

    /// The generated box, when the scene is one.
    pub fn box_scene(&self) -> Option<&BoxScene> {
        match &self.scene {
            SceneSource::Box(b) => Some(b),
            SceneSource::File { .. } | SceneSource::Inline { .. } => None,
        }
    }
}

/// Parses an experiment; `file` is its path (for diagnostics and relative paths).
pub fn parse(file: &Path, text: &str) -> Result<Experiment, miette::Report> {
    let sources = Sources::new(&file.display().to_string(), text, &[]);
    let document = sources.document()?;
    let mut p = Parser { problems: Vec::new() };
    let experiment = p.experiment(&document, file, text);
    match experiment {
        Some(e) if p.problems.is_empty() => Ok(e),
        _ => Err(sources.report(p.problems)),
    }
}

/// Reports problems found after parsing (e.g. sweep paths checked against the scene).
pub(crate) fn report(file: &Path, text: &str, problems: Vec<Problem>) -> miette::Report {
    Sources::new(&file.display().to_string(), text, &[]).report(problems)
}

const TOP: [&str; 11] =
    ["experiment", "scene", "box", "run", "sweep", "metrics", "table", "plot", "pareto", "seed", "profile"];
const PROFILE_NODES: [&str; 3] = ["description", "run", "sweep"];
const RUN_PROPS: [&str; 7] = ["backend", "ranks", "steps", "until", "warmup", "repeats", "threads"];

struct Parser {
    problems: Vec<Problem>,
}

fn entry_name(e: &KdlEntry) -> Option<&str> {
    e.name().map(|n| n.value())
}

fn key_span(e: &KdlEntry) -> SourceSpan {
    e.name().map_or(e.span(), |n| n.span())
}

/// A KDL value as `--set` text: strings bare, numbers as written.
fn setting_text(v: &KdlValue) -> String {
    match v {
        KdlValue::String(s) => s.clone(),
        KdlValue::Integer(i) => i.to_string(),
        KdlValue::Float(f) => f.to_string(),
        KdlValue::Bool(b) => format!("#{b}"),
        KdlValue::Null => "#null".into(),
    }
}

impl Parser {
    fn push(&mut self, p: Problem) {
        self.problems.push(p);
    }

    fn unknown_node(&mut self, node: &KdlNode, allowed: &[&str], context: &str) {
        let name = node.name().value();
        self.push(
            Problem::new(ErrorKind::UnknownNode, format!("unknown node `{name}` in {context}"))
                .label(name_span(node), "unknown node")
                .help(unknown_name_help(name, allowed, "no nodes are allowed here")),
        );
    }

    /// Checks that `node` has only the properties in `allowed`, each once, and no arguments
    /// beyond `max_args`.
    fn shape(&mut self, node: &KdlNode, allowed: &[&str], max_args: usize) {
        let path = node.name().value();
        let mut seen: Vec<&str> = Vec::new();
        for e in node.entries() {
            match entry_name(e) {
                Some(name) if !allowed.contains(&name) => self.push(
                    Problem::new(ErrorKind::UnknownProperty, format!("unknown property `{name}` of `{path}`"))
                        .label(key_span(e), "unknown property")
                        .help(unknown_name_help(name, allowed, &format!("`{path}` has no properties"))),
                ),
                Some(name) if seen.contains(&name) => self.push(
                    Problem::new(ErrorKind::Duplicate, format!("property `{name}` of `{path}` is given twice"))
                        .label(key_span(e), "second one here")
                        .help("remove one of them"),
                ),
                Some(name) => seen.push(name),
                None => {}
            }
        }
        if let Some(extra) = doc::args(node).get(max_args) {
            let wanted = match max_args {
                0 => "no arguments".to_string(),
                1 => "one argument".to_string(),
                n => format!("{n} arguments"),
            };
            self.push(
                Problem::new(ErrorKind::WrongType, format!("`{path}` takes {wanted}"))
                    .label(extra.span(), "unexpected argument")
                    .help(format!("remove it; settings of `{path}` are properties (`name=value`)")),
            );
        }
    }

    fn wrong_type(&mut self, e: &KdlEntry, what: &str, wanted: &str) {
        self.push(
            Problem::new(ErrorKind::WrongType, format!("{what} must be {wanted}, not {}", describe(e.value())))
                .label(value_span(e), format!("expected {wanted}"))
                .help(format!("write {what} as {wanted}")),
        );
    }

    fn text_arg(&mut self, node: &KdlNode, what: &str) -> Option<(String, SourceSpan)> {
        match doc::args(node).first() {
            Some(e) => match e.value().as_string() {
                Some(s) if !s.is_empty() => Some((s.to_string(), value_span(e))),
                _ => {
                    self.wrong_type(e, what, "a non-empty string");
                    None
                }
            },
            None => {
                self.push(
                    Problem::new(ErrorKind::Missing, format!("`{}` needs {what}", node.name().value()))
                        .label(name_span(node), format!("no {what} here"))
                        .help(format!("write `{} \"...\"`", node.name().value())),
                );
                None
            }
        }
    }

    fn text_prop(&mut self, node: &KdlNode, name: &str) -> Option<String> {
        let e = doc::prop(node, name)?;
        match e.value().as_string() {
            Some(s) if !s.is_empty() => Some(s.to_string()),
            _ => {
                self.wrong_type(e, &format!("`{name}`"), "a non-empty string");
                None
            }
        }
    }

    fn required_text(&mut self, node: &KdlNode, name: &str) -> Option<String> {
        if doc::prop(node, name).is_none() {
            self.push(
                Problem::new(ErrorKind::Missing, format!("`{}` needs the property `{name}`", node.name().value()))
                    .label(name_span(node), format!("no `{name}` here"))
                    .help(format!("add `{name}=\"...\"`")),
            );
            return None;
        }
        self.text_prop(node, name)
    }

    fn positive(&mut self, node: &KdlNode, name: &str) -> Option<f64> {
        let e = doc::prop(node, name)?;
        match doc::number(e.value()) {
            Some(x) if x.is_finite() && x > 0.0 => Some(x),
            Some(_) => {
                self.push(
                    Problem::new(ErrorKind::OutOfRange, format!("`{name}` must be > 0"))
                        .label(value_span(e), "not > 0")
                        .help(format!("give `{name}` a positive number")),
                );
                None
            }
            None => {
                self.wrong_type(e, &format!("`{name}`"), "a number");
                None
            }
        }
    }

    /// A whole number >= `min` (a float that is an exact integer, e.g. `1e6`, is accepted).
    fn whole(&mut self, e: &KdlEntry, what: &str, min: u64) -> Option<u64> {
        let n = match e.value() {
            KdlValue::Integer(i) => u64::try_from(*i).ok(),
            KdlValue::Float(f) if f.fract() == 0.0 && *f >= 0.0 && *f < 9e18 => Some(*f as u64),
            _ => None,
        };
        match n {
            Some(n) if n >= min => Some(n),
            _ => {
                self.wrong_type(e, what, &format!("a whole number >= {min}"));
                None
            }
        }
    }

    fn bool_prop(&mut self, node: &KdlNode, name: &str) -> bool {
        match doc::prop(node, name) {
            None => false,
            Some(e) => match e.value() {
                KdlValue::Bool(b) => *b,
                _ => {
                    self.wrong_type(e, &format!("`{name}`"), "#true or #false");
                    false
                }
            },
        }
    }

    fn experiment(&mut self, document: &KdlDocument, file: &Path, text: &str) -> Option<Experiment> {
        let mut name = None;
        let mut description = String::new();
        let mut scene: Option<(SceneSource, SourceSpan)> = None;
        let mut run = None;
        let mut axes = Vec::new();
        let mut metrics = Vec::new();
        let (mut tables, mut plots, mut pareto) = (Vec::new(), Vec::new(), Vec::new());
        let mut seed = None;
        let mut profile_nodes = Vec::new();
        let mut seen: Vec<(&str, SourceSpan)> = Vec::new();
        for node in document.nodes() {
            let kind = node.name().value();
            let repeatable = matches!(kind, "sweep" | "table" | "plot" | "pareto" | "profile");
            if repeatable {
                seen.push((kind, name_span(node)));
            } else if !self.first_of_kind(node, &mut seen) {
                continue;
            }
            match kind {
                "experiment" => {
                    self.shape(node, &[], 1);
                    name = self.text_arg(node, "a name").map(|(n, span)| self.folder_name(n, span));
                    for child in doc::nodes(node.children()) {
                        match child.name().value() {
                            "description" => description = self.description(child),
                            _ => self.unknown_node(child, &["description"], "`experiment`"),
                        }
                    }
                }
                "scene" | "box" => {
                    if let Some((_, other)) = &scene {
                        self.push(
                            Problem::new(ErrorKind::Conflict, "`scene` and `box` cannot both be given")
                                .label(name_span(node), "second scene here")
                                .label(*other, "first scene here")
                                .help("an experiment runs one scene: a file (`scene`) or a generated box (`box`)"),
                        );
                        continue;
                    }
                    let source = if kind == "scene" && node.children().is_some() {
                        self.shape(node, &[], 1);
                        self.text_arg(node, "a scene name")
                            .map(|_| SceneSource::Inline { text: inline_scene(node, text) })
                    } else if kind == "scene" {
                        self.shape(node, &[], 1);
                        self.text_arg(node, "a scene file path")
                            .map(|(p, span)| SceneSource::File { path: PathBuf::from(p), span })
                    } else {
                        self.box_scene(node).map(SceneSource::Box)
                    };
                    if let Some(s) = source {
                        scene = Some((s, name_span(node)));
                    }
                }
                "run" => run = Some(self.run(node, None)),
                "sweep" => axes.extend(self.sweep(node, &axes)),
                "metrics" => {
                    self.shape(node, &[], 0);
                    for child in doc::nodes(node.children()) {
                        let name = child.name().value();
                        match Curve::ALL.into_iter().find(|c| c.node() == name) {
                            Some(curve) => {
                                let metric = self.curve_metric(child, curve, &metrics);
                                metrics.extend(metric);
                            }
                            None => self.unknown_node(child, &Curve::ALL.map(Curve::node), "`metrics`"),
                        }
                    }
                }
                "table" => {
                    self.shape(node, &["columns"], 1);
                    let name = self.text_arg(node, "a name");
                    let columns = self.required_text(node, "columns");
                    if let (Some((name, _)), Some(columns)) = (name, columns) {
                        tables.push(TableSpec {
                            name,
                            columns: columns.split_whitespace().map(str::to_string).collect(),
                        });
                    }
                }
                "plot" => {
                    self.shape(node, &["x", "y", "series", "log-x", "log-y", "ideal"], 1);
                    let name = self.text_arg(node, "a name");
                    let (x, y) = (self.required_text(node, "x"), self.required_text(node, "y"));
                    let series = self.text_prop(node, "series");
                    let (log_x, log_y) = (self.bool_prop(node, "log-x"), self.bool_prop(node, "log-y"));
                    let ideal = self.scaling(node);
                    if let (Some((name, _)), Some(x), Some(y)) = (name, x, y) {
                        plots.push(PlotSpec { name, x, y, series, log_x, log_y, ideal });
                    }
                }
                "pareto" => {
                    self.shape(node, &["cost", "error"], 1);
                    let name = self.text_arg(node, "a name");
                    let (cost, error) = (self.required_text(node, "cost"), self.required_text(node, "error"));
                    if let (Some((name, _)), Some(cost), Some(error)) = (name, cost, error) {
                        pareto.push(ParetoSpec { name, cost, error });
                    }
                }
                "seed" => {
                    self.shape(node, &["table", "by"], 0);
                    let by = self.text_prop(node, "by");
                    seed = self.seed(node).map(|table| SeedSpec { table, by });
                }
                "profile" => profile_nodes.push(node),
                "quick" => self.push(
                    Problem::new(ErrorKind::UnknownNode, "unknown node `quick` in an experiment")
                        .label(name_span(node), "profiles are named")
                        .help("write `profile \"quick\" { ... }` (run with `--quick` or `--profile quick`)"),
                ),
                _ => self.unknown_node(node, &TOP, "an experiment"),
            }
        }
        let anchor = document.nodes().first().map_or(SourceSpan::from((text.len(), 0)), name_span);
        let missing = |what: &str, example: &str| {
            Problem::new(ErrorKind::Missing, format!("the experiment has no `{what}` node"))
                .label(anchor, format!("no `{what}` in this experiment"))
                .help(format!("add `{example}`"))
        };
        if !seen.iter().any(|(n, _)| *n == "experiment") {
            self.push(missing("experiment", "experiment \"NAME\""));
        }
        if !seen.iter().any(|(n, _)| matches!(*n, "scene" | "box")) {
            self.push(missing("scene", "scene \"scenes/FILE.kdl\"` or `box particles=N { aspect 4 2 1 }"));
        }
        if !seen.iter().any(|(n, _)| *n == "run") {
            self.push(missing("run", "run backend=\"cpu\" steps=20 warmup=3 repeats=3"));
        }
        let run = run.flatten()?;
        let mut profiles: Vec<Profile> = Vec::new();
        for node in profile_nodes {
            if let Some(p) = self.profile(node, &run, &axes, &profiles) {
                profiles.push(p);
            }
        }
        let (scene, _) = scene?;
        let experiment = Experiment {
            name: name?,
            description,
            file: file.to_path_buf(),
            text: text.to_string(),
            scene,
            run,
            axes,
            metrics,
            tables,
            plots,
            pareto,
            seed,
            profiles,
        };
        if experiment.box_scene().is_none() {
            let sized = experiment.all_axes().flat_map(|a| &a.points).flat_map(|p| &p.settings);
            for s in sized.filter(|s| matches!(s.what, SettingKind::Particles(_) | SettingKind::Aspect(_))) {
                self.push(
                    Problem::new(ErrorKind::Conflict, "`particles` and `aspect` apply to a generated `box` only")
                        .label(s.span, "needs `box`")
                        .help("scale a scene with its own paths, e.g. `block.max=...`"),
                );
            }
        }
        Some(experiment)
    }

    /// A `description "TEXT"` node.
    fn description(&mut self, node: &KdlNode) -> String {
        self.shape(node, &[], 1);
        self.text_arg(node, "a text").map(|t| t.0).unwrap_or_default()
    }

    fn folder_name(&mut self, name: String, span: SourceSpan) -> String {
        if name.contains(['/', '\\']) || name == "." || name == ".." {
            self.push(
                Problem::new(ErrorKind::WrongType, format!("experiment name `{name}` is not a folder name"))
                    .label(span, "names the report folder")
                    .help("use letters, digits and `-`"),
            );
        }
        name
    }

    fn seed(&mut self, node: &KdlNode) -> Option<u32> {
        let e = doc::prop(node, "table");
        let Some(e) = e else {
            self.push(
                Problem::new(ErrorKind::Missing, "`seed` needs the property `table`")
                    .label(name_span(node), "no `table` here")
                    .help("name the seed report's table to compare with: `seed table=1` (1 to 4)"),
            );
            return None;
        };
        let n = self.whole(e, "`table`", 1)?;
        match u32::try_from(n).ok().filter(|n| SEED_TABLES.contains(n)) {
            Some(n) => Some(n),
            None => {
                self.push(
                    Problem::new(ErrorKind::OutOfRange, format!("the seed report has no table {n}"))
                        .label(value_span(e), "not a seed table")
                        .help("the seed report has tables 1 (one GPU), 2 (4 GPUs), 3 (strong), 4 (weak scaling)"),
                );
                None
            }
        }
    }

    fn box_scene(&mut self, node: &KdlNode) -> Option<BoxScene> {
        self.shape(node, &["particles", "spacing", "kernel-radius", "kernel"], 0);
        let particles = match doc::prop(node, "particles") {
            Some(e) => self.whole(e, "`particles`", 1)?,
            None => 1_000_000,
        };
        let mut aspect = [4.0, 2.0, 1.0];
        for child in doc::nodes(node.children()) {
            match child.name().value() {
                "aspect" => {
                    self.shape(child, &[], 3);
                    let args = doc::args(child);
                    let values: Vec<f64> =
                        args.iter().filter_map(|e| doc::number(e.value())).filter(|x| *x > 0.0).collect();
                    if values.len() == 3 {
                        aspect = [values[0], values[1], values[2]];
                    } else {
                        self.push(
                            Problem::new(ErrorKind::WrongType, "`aspect` takes three positive numbers")
                                .label(name_span(child), "expected `aspect X Y Z`")
                                .help("the ratio of lattice sites along x, y and z, e.g. `aspect 4 2 1`"),
                        );
                    }
                }
                _ => self.unknown_node(child, &["aspect"], "`box`"),
            }
        }
        // The scene language's defaults: a box is a scene (`experiment::generate`).
        let kernel = self.text_prop(node, "kernel").unwrap_or_else(|| schema::node_at("kernel").default.word().into());
        Some(BoxScene {
            particles,
            aspect,
            spacing: self.positive(node, "spacing").unwrap_or(0.01),
            radius: self
                .positive(node, "kernel-radius")
                .unwrap_or_else(|| schema::default_of("fluid", "kernel-spacings").real()),
            kernel,
        })
    }

    /// A `run` node; in a profile, unset properties keep the full experiment's values (`base`).
    fn run(&mut self, node: &KdlNode, base: Option<&RunParams>) -> Option<RunParams> {
        self.shape(node, &RUN_PROPS, 0);
        let mut run = base.cloned().unwrap_or(RunParams {
            backend: "auto".into(),
            ranks: 1,
            steps: None,
            until: None,
            warmup: 0,
            repeats: 1,
            threads: None,
        });
        if let Some(e) = doc::prop(node, "backend") {
            run.backend = self.backend(e)?;
        }
        if let Some(e) = doc::prop(node, "ranks") {
            run.ranks = self.whole(e, "`ranks`", 1)? as u32;
        }
        if let Some(e) = doc::prop(node, "warmup") {
            run.warmup = self.whole(e, "`warmup`", 0)?;
        }
        if let Some(e) = doc::prop(node, "repeats") {
            run.repeats = self.whole(e, "`repeats`", 1)? as u32;
        }
        if let Some(e) = doc::prop(node, "threads") {
            run.threads = Some(self.whole(e, "`threads`", 1)? as u32);
        }
        let steps = doc::prop(node, "steps");
        let until = doc::prop(node, "until");
        if let (Some(s), Some(u)) = (steps, until) {
            self.push(
                Problem::new(ErrorKind::Conflict, "`steps` and `until` cannot both be given")
                    .label(key_span(s), "`steps` here")
                    .label(key_span(u), "`until` here")
                    .help("measure a number of steps (`steps=`) or run to a simulated time (`until=`)"),
            );
            return None;
        }
        if let Some(e) = steps {
            run.steps = Some(self.whole(e, "`steps`", 1)?);
            run.until = None;
        }
        if until.is_some() {
            run.until = Some(self.positive(node, "until")?);
            run.steps = None;
        }
        if run.steps.is_none() && run.until.is_none() {
            self.push(
                Problem::new(ErrorKind::Missing, "`run` needs `steps` or `until`")
                    .label(name_span(node), "no stop condition")
                    .help("add `steps=N` (measured steps after `warmup`) or `until=T` (simulated seconds)"),
            );
            return None;
        }
        Some(run)
    }

    /// A plot's `ideal="strong"|"weak"`.
    fn scaling(&mut self, node: &KdlNode) -> Option<Scaling> {
        let e = doc::prop(node, "ideal")?;
        match self.choice(e, "ideal", "scaling", &["strong", "weak"])? {
            "strong" => Some(Scaling::Strong),
            _ => Some(Scaling::Weak),
        }
    }

    fn backend(&mut self, e: &KdlEntry) -> Option<String> {
        self.choice(e, "backend", "backend", &BACKENDS).map(str::to_string)
    }

    /// The value of `e` if it is one of `names` (else a diagnostic naming `what` it should be).
    fn choice(&mut self, e: &KdlEntry, key: &str, what: &str, names: &[&'static str]) -> Option<&'static str> {
        match e.value().as_string() {
            Some(v) => match names.iter().find(|n| **n == v) {
                Some(n) => Some(n),
                None => {
                    self.push(
                        Problem::new(ErrorKind::UnknownValue, format!("unknown {what} `{v}`"))
                            .label(value_span(e), format!("not a {what}"))
                            .help(unknown_name_help(v, names, "")),
                    );
                    None
                }
            },
            None => {
                self.wrong_type(e, &format!("`{key}`"), "a string");
                None
            }
        }
    }

    /// False (and a diagnostic) when a node of this kind is in `seen` already.
    fn first_of_kind<'a>(&mut self, node: &'a KdlNode, seen: &mut Vec<(&'a str, SourceSpan)>) -> bool {
        let kind = node.name().value();
        let Some((_, first)) = seen.iter().find(|(n, _)| *n == kind) else {
            seen.push((kind, name_span(node)));
            return true;
        };
        self.push(
            Problem::new(ErrorKind::Duplicate, format!("`{kind}` may appear only once"))
                .label(name_span(node), "second one here")
                .label(*first, "first one here")
                .help(format!("merge the two `{kind}` nodes into one")),
        );
        false
    }

    /// `Some(())` unless a `kind` of this name came `first` (then a diagnostic).
    fn unique(&mut self, kind: &str, name: &str, span: SourceSpan, first: Option<SourceSpan>) -> Option<()> {
        let Some(first) = first else { return Some(()) };
        self.push(
            Problem::new(ErrorKind::Duplicate, format!("{kind} `{name}` is given twice"))
                .label(span, "second one here")
                .label(first, "first one here")
                .help(format!("give each {kind} its own name")),
        );
        None
    }

    fn sweep(&mut self, node: &KdlNode, earlier: &[Axis]) -> Option<Axis> {
        let (name, span) = self.text_arg(node, "a name")?;
        let first = earlier.iter().find(|a| a.name == name).map(|a| a.span);
        self.unique("sweep", &name, span, first)?;
        self.shape(node, &[], usize::MAX);
        let args = doc::args(node);
        let values = &args[1..];
        let mut points = Vec::new();
        if node.children().is_none() {
            // Short form: `sweep "PATH" V1 V2 ...`, each value a point setting PATH.
            if values.is_empty() {
                self.push(
                    Problem::new(ErrorKind::Missing, format!("sweep `{name}` has no values"))
                        .label(span, "no values after the name")
                        .help(format!("list values (`sweep \"{name}\" 1 2 3`) or points in `{{ point \"...\" }}`")),
                );
                return None;
            }
            for e in values {
                let label = setting_text(e.value());
                let setting = self.setting(&name, span, e)?;
                points.push(AxisPoint { label, settings: vec![setting] });
            }
        } else {
            if let Some(extra) = values.first() {
                self.push(
                    Problem::new(ErrorKind::Conflict, "a sweep takes values or `point` children, not both")
                        .label(extra.span(), "value of the short form")
                        .help("move the value into a `point`, or drop the `{ ... }` block"),
                );
            }
            for child in doc::nodes(node.children()) {
                if child.name().value() != "point" {
                    self.unknown_node(child, &["point"], &format!("sweep `{name}`"));
                    continue;
                }
                let Some((label, label_span)) = self.text_arg(child, "a label") else { continue };
                if points.iter().any(|p: &AxisPoint| p.label == label) {
                    self.push(
                        Problem::new(ErrorKind::Duplicate, format!("point `{label}` is given twice in `{name}`"))
                            .label(label_span, "second one here")
                            .help("give each point its own label"),
                    );
                }
                if let Some(extra) = doc::args(child).get(1) {
                    self.push(
                        Problem::new(ErrorKind::WrongType, "`point` takes one label")
                            .label(extra.span(), "unexpected argument")
                            .help("settings are properties: `point \"label\" PATH=VALUE ...`"),
                    );
                }
                let settings = child
                    .entries()
                    .iter()
                    .filter_map(|e| entry_name(e).map(|key| (key.to_string(), e)))
                    .filter_map(|(key, e)| self.setting(&key, key_span(e), e))
                    .collect();
                points.push(AxisPoint { label, settings });
            }
            if points.is_empty() {
                self.push(
                    Problem::new(ErrorKind::Missing, format!("sweep `{name}` has no points"))
                        .label(span, "no `point` children")
                        .help("add `point \"LABEL\" PATH=VALUE ...`"),
                );
                return None;
            }
        }
        Some(Axis { name, points, span })
    }

    /// One setting `key=value`; `key_span` labels unknown run settings.
    fn setting(&mut self, key: &str, key_span: SourceSpan, e: &KdlEntry) -> Option<Setting> {
        let span = value_span(e);
        let what = match key {
            "backend" => SettingKind::Backend(self.backend(e)?),
            "ranks" => SettingKind::Ranks(self.whole(e, "`ranks`", 1)? as u32),
            "particles" => SettingKind::Particles(self.whole(e, "`particles`", 1)?),
            "aspect" => {
                let v: Vec<f64> = e
                    .value()
                    .as_string()
                    .map(|s| s.split_whitespace().filter_map(|w| w.parse().ok()).filter(|x: &f64| *x > 0.0).collect())
                    .unwrap_or_default();
                if v.len() != 3 {
                    self.wrong_type(e, "`aspect`", "three positive numbers in a string, e.g. \"8 2 1\"");
                    return None;
                }
                SettingKind::Aspect([v[0], v[1], v[2]])
            }
            "group" => match e.value().as_string() {
                Some(g) => SettingKind::Group(g.to_string()),
                None => {
                    self.wrong_type(e, "`group`", "a string");
                    return None;
                }
            },
            "without" => match e.value().as_string() {
                Some(s) => SettingKind::Without(s.split_whitespace().map(str::to_string).collect()),
                None => {
                    self.wrong_type(e, "`without`", "a string of scene node paths");
                    return None;
                }
            },
            path if closest(path, &RUN_SETTINGS).is_some() && !path.contains('.') => {
                self.push(
                    Problem::new(ErrorKind::UnknownProperty, format!("unknown run setting `{path}`"))
                        .label(key_span, "not a run setting or scene path")
                        .help(unknown_name_help(path, &RUN_SETTINGS, "")),
                );
                return None;
            }
            path => {
                let what = SettingKind::Scene(Override { path: path.to_string(), value: setting_text(e.value()) });
                return Some(Setting { what, span: key_span });
            }
        };
        Some(Setting { what, span })
    }

    fn curve_metric(&mut self, node: &KdlNode, curve: Curve, earlier: &[Metric]) -> Option<Metric> {
        const COMMON: [&str; 5] = ["probe", "reference", "length", "gravity", "t-max"];
        let extra: &[&str] = match curve {
            Curve::SurgeFront | Curve::ColumnHeight => &[],
            Curve::WaterLevel | Curve::Velocity => &["name"],
            Curve::ImpactOnset => &["name", "rest-density", "threshold"],
            Curve::PressureMean => &["name", "rest-density", "t-min"],
        };
        let props: Vec<&str> = COMMON.iter().chain(extra).copied().collect();
        self.shape(node, &props, 0);
        let probe = self.required_text(node, "probe");
        let reference = self.required_text(node, "reference");
        if doc::prop(node, "length").is_none() {
            let what = match curve {
                Curve::SurgeFront | Curve::ColumnHeight => {
                    "the column width a [m] that normalises lengths and time (x / a, T = t sqrt(g / a))"
                }
                Curve::WaterLevel | Curve::ImpactOnset | Curve::PressureMean => {
                    "the initial water height H [m] that normalises levels, pressures and time (h / H, p / (rho0 g H), T = t sqrt(g / H))"
                }
                Curve::Velocity => {
                    "the length L [m] that, with `gravity` g (the driving acceleration), normalises velocity and time (u / sqrt(g L), T = t sqrt(g / L))"
                }
            };
            self.push(
                Problem::new(ErrorKind::Missing, format!("`{}` needs the property `length`", curve.node()))
                    .label(name_span(node), "no `length` here")
                    .help(what),
            );
        }
        let length = self.positive(node, "length");
        let statistic = match curve {
            Curve::SurgeFront | Curve::ColumnHeight => Statistic::Rms,
            Curve::WaterLevel | Curve::Velocity => Statistic::RelativeMae,
            Curve::ImpactOnset => Statistic::Onset { threshold: self.positive(node, "threshold").unwrap_or(0.5) },
            Curve::PressureMean => {
                if doc::prop(node, "t-min").is_none() {
                    self.push(
                        Problem::new(ErrorKind::Missing, "`pressure-mean` needs the property `t-min`")
                            .label(name_span(node), "no `t-min` here")
                            .help("the window [t-min, t-max] (in T) over which the means are compared"),
                    );
                }
                Statistic::WindowMean { from: self.positive(node, "t-min")? }
            }
        };
        let probe = probe?;
        let named = self.text_prop(node, "name");
        let span = doc::prop(node, "name").map_or(name_span(node), value_span);
        let column = named.unwrap_or_else(|| curve.default_column(&probe));
        if column.is_empty() || !column.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c)) {
            self.push(
                Problem::new(ErrorKind::OutOfRange, format!("`{column}` cannot name a result column"))
                    .label(span, "letters, digits, `_`, `-` and `.` only")
                    .help("give the metric a `name=` of those characters: it names a column and its curve files"),
            );
            return None;
        }
        if earlier.iter().any(|m| m.column == column || m.key() == column) {
            self.push(
                Problem::new(ErrorKind::Duplicate, format!("two metrics score into the column `{column}`"))
                    .label(span, "the second one")
                    .help("give each metric its own `name=`; `surge-front` and `column-height` may appear once"),
            );
            return None;
        }
        Some(Metric {
            curve,
            statistic,
            probe,
            column,
            reference: PathBuf::from(reference?),
            length: length?,
            gravity: self.positive(node, "gravity").unwrap_or(9.81),
            rest_density: self.positive(node, "rest-density").unwrap_or(1000.0),
            t_max: self.positive(node, "t-max").unwrap_or(f64::INFINITY),
        })
    }

    /// A `profile "NAME"`: its `run` properties replace the full ones, its sweeps replace the
    /// full sweeps of the same name.
    fn profile(&mut self, node: &KdlNode, full: &RunParams, axes: &[Axis], earlier: &[Profile]) -> Option<Profile> {
        self.shape(node, &[], 1);
        let (name, span) = self.text_arg(node, "a name")?;
        let first = earlier.iter().find(|p| p.name == name).map(|p| p.span);
        self.unique("profile", &name, span, first)?;
        let name = self.folder_name(name, span);
        if name == FULL {
            self.push(
                Problem::new(ErrorKind::UnknownValue, format!("`{FULL}` is not a profile name"))
                    .label(span, "names the experiment without a profile")
                    .help("give the profile another name; `sph exp run` without `--profile` runs the full experiment"),
            );
            return None;
        }
        let context = format!("profile `{name}`");
        let mut run = full.clone();
        let mut description = String::new();
        let mut replaced: Vec<Axis> = Vec::new();
        let mut seen = Vec::new();
        for child in doc::nodes(node.children()) {
            if child.name().value() != "sweep" && !self.first_of_kind(child, &mut seen) {
                continue;
            }
            match child.name().value() {
                "description" => description = self.description(child),
                "run" => run = self.run(child, Some(full))?,
                "sweep" => {
                    let Some(axis) = self.sweep(child, &replaced) else { continue };
                    if axes.iter().any(|a| a.name == axis.name) {
                        replaced.push(axis);
                    } else {
                        let names: Vec<&str> = axes.iter().map(|a| a.name.as_str()).collect();
                        self.push(
                            Problem::new(
                                ErrorKind::UnknownValue,
                                format!("{context} replaces no sweep `{}`", axis.name),
                            )
                            .label(axis.span, "no full sweep of this name")
                            .help(unknown_name_help(
                                &axis.name,
                                &names,
                                "the experiment has no sweeps",
                            )),
                        );
                    }
                }
                _ => self.unknown_node(child, &PROFILE_NODES, &context),
            }
        }
        let axes =
            axes.iter().map(|a| replaced.iter().find(|r| r.name == a.name).unwrap_or(a).clone()).collect::<Vec<_>>();
        Some(Profile { name, description, run, axes, span })
    }
}

/// The scene of `scene "NAME" { ... }` at the offsets of `text`: `scene "NAME"; ...` (the
/// opening brace ends the `scene` node, the closing one goes), every other character of the
/// experiment blanked (newlines kept).
fn inline_scene(node: &KdlNode, text: &str) -> String {
    let span = node.span();
    let (start, end) = (span.offset(), (span.offset() + span.len()).min(text.len()));
    let after_name = node.entries().last().map_or(name_span(node), |e| e.span());
    let open =
        text[after_name.offset() + after_name.len()..end].find('{').map(|i| i + after_name.offset() + after_name.len());
    let close = text[..end].rfind('}');
    text.char_indices()
        .map(|(i, c)| match i {
            _ if Some(i) == open => ';',
            _ if c == '\n' || ((start..end).contains(&i) && Some(i) != close) => c,
            _ => ' ',
        })
        .collect()
}

/// Problems of names used by tables and plots: each must be a result column or `sweep.NAME`.
pub(crate) fn check_columns(exp: &Experiment, document: &KdlDocument, columns: &[&str]) -> Vec<Problem> {
    let source = exp.text.as_str();
    let mut axis_columns: Vec<String> = exp.axes.iter().map(|a| format!("sweep.{}", a.name)).collect();
    axis_columns.push("sweep.group".into());
    let mut known: Vec<&str> = columns.to_vec();
    known.extend(axis_columns.iter().map(String::as_str));
    known.extend(exp.metrics.iter().map(|m| m.column.as_str()));
    let mut problems = Vec::new();
    for node in document.nodes().iter().filter(|n| matches!(n.name().value(), "table" | "plot" | "pareto" | "seed")) {
        for e in node
            .entries()
            .iter()
            .filter(|e| matches!(entry_name(e), Some("columns" | "x" | "y" | "series" | "cost" | "error" | "by")))
        {
            let Some(text) = e.value().as_string() else { continue };
            let span = value_span(e);
            let quote = usize::from(source.get(span.offset()..).is_some_and(|s| s.starts_with('"')));
            let mut offset = 0;
            for word in text.split(' ') {
                if !word.is_empty() && !known.contains(&word) {
                    let start = span.offset() + quote + offset;
                    problems.push(
                        Problem::new(ErrorKind::UnknownValue, format!("unknown column `{word}`"))
                            .label((start, word.len()).into(), "not a result column")
                            .help(unknown_name_help(word, &known, &format!("result columns: {}", ticked_list(&known)))),
                    );
                }
                offset += word.len() + 1;
            }
        }
    }
    problems
}
