//! The experiment language (KDL v2) to a typed [`Experiment`]: the structural check against its
//! table (`experiment::schema`), then the typed build. Problems are the scene's diagnostics
//! (`lang::diagnostic`): file, line, column, a label on the offending node or value, and "did you
//! mean" for misspelt names. The language is documented in `experiments/README.md`, whose
//! reference section is generated from the table.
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

use super::schema::{DEFAULT_REST_DENSITY, EXPERIMENT, RUN_SETTINGS};
use crate::lang::check;
use crate::lang::doc::{self, name_span, value_span};
use crate::lang::read::{self, first_arg, int, real, whole};
use crate::lang::schema::{closest, did_you_mean, ticked_list};
use crate::lang::{ErrorKind, Problem, Sources};
use crate::scene::Override;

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

/// Parses an experiment; `file` is its path (for diagnostics and relative paths). The structural
/// check against [`EXPERIMENT`] comes first (all its problems, or none); the build then reads
/// typed values and reports what the table cannot say, in document order.
pub fn parse(file: &Path, text: &str) -> Result<Experiment, miette::Report> {
    let sources = Sources::new(&file.display().to_string(), text, []);
    let document = sources.document()?;
    let problems = check::check(&EXPERIMENT, &document);
    if !problems.is_empty() {
        return Err(sources.report(problems));
    }
    let mut build = Build { problems: Vec::new() };
    let experiment = build.experiment(&document, file, text);
    build.problems.sort_by_key(|p| p.labels.first().map_or(usize::MAX, |(span, _)| span.offset()));
    match experiment {
        Some(e) if build.problems.is_empty() => Ok(e),
        _ => Err(sources.report(build.problems)),
    }
}

/// Reports problems found after parsing (e.g. sweep paths checked against the scene).
pub(crate) fn report(file: &Path, text: &str, problems: Vec<Problem>) -> miette::Report {
    Sources::new(&file.display().to_string(), text, []).report(problems)
}

/// The typed build of a checked document, with the problems the table cannot see.
struct Build {
    problems: Vec<Problem>,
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

/// The name (first argument, a string the check has seen) of a node, with its span.
fn name_arg(node: &KdlNode) -> Option<(String, SourceSpan)> {
    first_arg(node).and_then(|e| e.value().as_string().map(|s| (s.to_string(), value_span(e))))
}

/// A string property as an owned value.
fn owned(node: &KdlNode, name: &str) -> Option<String> {
    read::text(node, name).map(str::to_string)
}

/// The text of a `description` child, empty without one.
fn description(parent: &KdlNode) -> String {
    doc::find(parent.children(), "description").and_then(name_arg).map(|(t, _)| t).unwrap_or_default()
}

/// A whole number that the check has bounded to 32 bits.
fn whole32(value: &KdlValue) -> u32 {
    whole(value).and_then(|n| u32::try_from(n).ok()).unwrap_or(u32::MAX)
}

impl Build {
    fn push(&mut self, p: Problem) {
        self.problems.push(p);
    }

    fn experiment(&mut self, document: &KdlDocument, file: &Path, text: &str) -> Option<Experiment> {
        let root = Some(document);
        let head = doc::find(root, "experiment")?;
        let name = name_arg(head).map(|(n, span)| self.folder_name(n, span));
        let scene = self.scene(document, text);
        let run = self.run(doc::find(root, "run")?, None);
        let mut axes = Vec::new();
        for node in doc::find_all(root, "sweep") {
            let axis = self.sweep(node, &axes);
            axes.extend(axis);
        }
        let mut metrics = Vec::new();
        for node in doc::nodes(doc::find(root, "metrics").and_then(KdlNode::children)) {
            let Some(curve) = Curve::ALL.into_iter().find(|c| c.node() == node.name().value()) else { continue };
            let metric = self.curve_metric(node, curve, &metrics);
            metrics.extend(metric);
        }
        let tables = doc::find_all(root, "table")
            .filter_map(|node| {
                let columns = read::text(node, "columns")?.split_whitespace().map(str::to_string).collect();
                Some(TableSpec { name: name_arg(node)?.0, columns })
            })
            .collect();
        let plots = doc::find_all(root, "plot")
            .filter_map(|node| {
                let n = Some(node);
                Some(PlotSpec {
                    name: name_arg(node)?.0,
                    x: owned(node, "x")?,
                    y: owned(node, "y")?,
                    series: owned(node, "series"),
                    log_x: EXPERIMENT.flag(n, "plot", "log-x"),
                    log_y: EXPERIMENT.flag(n, "plot", "log-y"),
                    ideal: read::text(node, "ideal")
                        .map(|w| if w == "strong" { Scaling::Strong } else { Scaling::Weak }),
                })
            })
            .collect();
        let pareto = doc::find_all(root, "pareto")
            .filter_map(|node| {
                Some(ParetoSpec { name: name_arg(node)?.0, cost: owned(node, "cost")?, error: owned(node, "error")? })
            })
            .collect();
        let seed = doc::find(root, "seed").and_then(|node| {
            Some(SeedSpec { table: whole32(doc::prop(node, "table")?.value()), by: owned(node, "by") })
        });
        let run = run?;
        let mut profiles: Vec<Profile> = Vec::new();
        for node in doc::find_all(root, "profile") {
            if let Some(p) = self.profile(node, &run, &axes, &profiles) {
                profiles.push(p);
            }
        }
        let experiment = Experiment {
            name: name?,
            description: description(head),
            file: file.to_path_buf(),
            text: text.to_string(),
            scene: scene?,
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

    /// The scene: a generated box, a file, or one written inline (the check allows one of them).
    fn scene(&mut self, document: &KdlDocument, text: &str) -> Option<SceneSource> {
        if let Some(node) = doc::find(Some(document), "box") {
            return self.box_scene(node).map(SceneSource::Box);
        }
        let Some(node) = doc::find(Some(document), "scene") else {
            let anchor = document.nodes().first().map_or(SourceSpan::from((text.len(), 0)), name_span);
            self.push(
                Problem::new(ErrorKind::Missing, "the experiment has no `scene` node")
                    .label(anchor, "no `scene` in this experiment")
                    .help("add `scene \"scenes/FILE.kdl\"` or `box particles=N { aspect 4 2 1 }`"),
            );
            return None;
        };
        if node.children().is_some() {
            return Some(SceneSource::Inline { text: inline_scene(node, text) });
        }
        name_arg(node).map(|(path, span)| SceneSource::File { path: PathBuf::from(path), span })
    }

    fn box_scene(&mut self, node: &KdlNode) -> Option<BoxScene> {
        let n = Some(node);
        let aspect = match doc::find(node.children(), "aspect") {
            None => EXPERIMENT.node_at("box.aspect").default.vector(),
            Some(child) => {
                let args = doc::args(child);
                if let Some(bad) = args.iter().find(|e| doc::number(e.value()).is_none_or(|x| x <= 0.0)) {
                    self.push(
                        Problem::new(ErrorKind::OutOfRange, "`aspect` takes three positive numbers")
                            .label(value_span(bad), "not > 0")
                            .help("the ratio of lattice sites along x, y and z, e.g. `aspect 4 2 1`"),
                    );
                    return None;
                }
                let v: Vec<f64> = args.iter().filter_map(|e| doc::number(e.value())).collect();
                [v[0], v[1], v[2]]
            }
        };
        Some(BoxScene {
            particles: EXPERIMENT.int(n, "box", "particles"),
            aspect,
            spacing: EXPERIMENT.real(n, "box", "spacing"),
            radius: EXPERIMENT.real(n, "box", "kernel-radius"),
            kernel: EXPERIMENT.word(n, "box", "kernel").to_string(),
        })
    }

    /// A `run` node; in a profile, unset properties keep the full experiment's values (`base`).
    fn run(&mut self, node: &KdlNode, base: Option<&RunParams>) -> Option<RunParams> {
        let mut run = base.cloned().unwrap_or_else(|| RunParams {
            backend: EXPERIMENT.word(None, "run", "backend").to_string(),
            ranks: EXPERIMENT.count(None, "run", "ranks"),
            steps: None,
            until: None,
            warmup: EXPERIMENT.int(None, "run", "warmup"),
            repeats: EXPERIMENT.count(None, "run", "repeats"),
            threads: None,
        });
        let given = |name| doc::prop(node, name).map(KdlEntry::value);
        if let Some(backend) = read::text(node, "backend") {
            run.backend = backend.to_string();
        }
        run.ranks = given("ranks").map_or(run.ranks, whole32);
        run.warmup = int(node, "warmup").unwrap_or(run.warmup);
        run.repeats = given("repeats").map_or(run.repeats, whole32);
        run.threads = given("threads").map(whole32).or(run.threads);
        match (doc::prop(node, "steps"), doc::prop(node, "until")) {
            (Some(s), Some(u)) => {
                self.push(
                    Problem::new(ErrorKind::Conflict, "`steps` and `until` cannot both be given")
                        .label(key_span(s), "`steps` here")
                        .label(key_span(u), "`until` here")
                        .help("measure a number of steps (`steps=`) or run to a simulated time (`until=`)"),
                );
                return None;
            }
            (Some(s), None) => (run.steps, run.until) = (whole(s.value()), None),
            (None, Some(u)) => (run.steps, run.until) = (None, doc::number(u.value())),
            (None, None) => {}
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
        let (name, span) = name_arg(node)?;
        let first = earlier.iter().find(|a| a.name == name).map(|a| a.span);
        self.unique("sweep", &name, span, first)?;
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
            return Some(Axis { name, points, span });
        }
        if let Some(extra) = values.first() {
            self.push(
                Problem::new(ErrorKind::Conflict, "a sweep takes values or `point` children, not both")
                    .label(extra.span(), "value of the short form")
                    .help("move the value into a `point`, or drop the `{ ... }` block"),
            );
        }
        for child in doc::find_all(node.children(), "point") {
            let Some((label, label_span)) = name_arg(child) else { continue };
            if points.iter().any(|p: &AxisPoint| p.label == label) {
                self.push(
                    Problem::new(ErrorKind::Duplicate, format!("point `{label}` is given twice in `{name}`"))
                        .label(label_span, "second one here")
                        .help("give each point its own label"),
                );
            }
            let settings = child
                .entries()
                .iter()
                .filter_map(|e| e.name().map(|key| (key.value().to_string(), e)))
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
        Some(Axis { name, points, span })
    }

    /// One setting `key=value`: a run setting typed by its entry in the table's `point`
    /// ([`RUN_SETTINGS`]), else a scene path; `key_span` labels unknown run settings.
    fn setting(&mut self, key: &str, key_span: SourceSpan, e: &KdlEntry) -> Option<Setting> {
        let span = value_span(e);
        if let Some(prop) = RUN_SETTINGS.prop(key) {
            if let Some(p) = check::check_value(e, &prop.value, &format!("`{key}`")) {
                self.push(p);
                return None;
            }
        }
        let words = || e.value().as_string().unwrap_or_default();
        let what = match key {
            "backend" => SettingKind::Backend(words().to_string()),
            "ranks" => SettingKind::Ranks(whole32(e.value())),
            "particles" => SettingKind::Particles(whole(e.value()).unwrap_or(u64::MAX)),
            "aspect" => {
                let v: Vec<f64> =
                    words().split_whitespace().filter_map(|w| w.parse().ok()).filter(|x: &f64| *x > 0.0).collect();
                if v.len() != 3 {
                    self.push(
                        Problem::new(ErrorKind::WrongType, "`aspect` must be three positive numbers in a string")
                            .label(span, "expected e.g. \"8 2 1\"")
                            .help("write `aspect=\"X Y Z\"`: the ratio of lattice sites along x, y and z"),
                    );
                    return None;
                }
                SettingKind::Aspect([v[0], v[1], v[2]])
            }
            "group" => SettingKind::Group(words().to_string()),
            "without" => SettingKind::Without(words().split_whitespace().map(str::to_string).collect()),
            path if !path.contains('.') && closest(path, &RUN_SETTINGS.prop_names()).is_some() => {
                self.push(
                    Problem::new(ErrorKind::UnknownProperty, format!("unknown run setting `{path}`"))
                        .label(key_span, "not a run setting or scene path")
                        .help(EXPERIMENT.unknown_name_help(path, &RUN_SETTINGS.prop_names(), "")),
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
        let path = format!("metrics.{}", curve.node());
        let n = Some(node);
        let statistic = match curve {
            Curve::SurgeFront | Curve::ColumnHeight => Statistic::Rms,
            Curve::WaterLevel | Curve::Velocity => Statistic::RelativeMae,
            Curve::ImpactOnset => Statistic::Onset { threshold: EXPERIMENT.real(n, &path, "threshold") },
            Curve::PressureMean => Statistic::WindowMean { from: real(node, "t-min")? },
        };
        let probe = owned(node, "probe")?;
        let span = doc::prop(node, "name").map_or(name_span(node), value_span);
        let column = owned(node, "name").unwrap_or_else(|| curve.default_column(&probe));
        if !column.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c)) {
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
            reference: PathBuf::from(read::text(node, "reference")?),
            length: real(node, "length")?,
            gravity: EXPERIMENT.real(n, &path, "gravity"),
            rest_density: if curve.is_pressure() {
                EXPERIMENT.real(n, &path, "rest-density")
            } else {
                DEFAULT_REST_DENSITY
            },
            t_max: real(node, "t-max").unwrap_or(f64::INFINITY),
        })
    }

    /// A `profile "NAME"`: its `run` properties replace the full ones, its sweeps replace the
    /// full sweeps of the same name.
    fn profile(&mut self, node: &KdlNode, full: &RunParams, axes: &[Axis], earlier: &[Profile]) -> Option<Profile> {
        let (name, span) = name_arg(node)?;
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
        let run = match doc::find(node.children(), "run") {
            Some(child) => self.run(child, Some(full))?,
            None => full.clone(),
        };
        let mut replaced: Vec<Axis> = Vec::new();
        for child in doc::find_all(node.children(), "sweep") {
            let Some(axis) = self.sweep(child, &replaced) else { continue };
            if axes.iter().any(|a| a.name == axis.name) {
                replaced.push(axis);
            } else {
                let names: Vec<&str> = axes.iter().map(|a| a.name.as_str()).collect();
                self.push(
                    Problem::new(
                        ErrorKind::UnknownValue,
                        format!("profile `{name}` replaces no sweep `{}`", axis.name),
                    )
                    .label(axis.span, "no full sweep of this name")
                    .help(EXPERIMENT.unknown_name_help(
                        &axis.name,
                        &names,
                        "the experiment has no sweeps",
                    )),
                );
            }
        }
        let axes =
            axes.iter().map(|a| replaced.iter().find(|r| r.name == a.name).unwrap_or(a).clone()).collect::<Vec<_>>();
        Some(Profile { name, description: description(node), run, axes, span })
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
        for e in node.entries().iter().filter(|e| {
            matches!(e.name().map(|n| n.value()), Some("columns" | "x" | "y" | "series" | "cost" | "error" | "by"))
        }) {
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
                            .help(did_you_mean(word, &known, &format!("result columns: {}", ticked_list(&known)))),
                    );
                }
                offset += word.len() + 1;
            }
        }
    }
    problems
}
