//! The experiment language as data ([`EXPERIMENT`]), in the types of `lang::schema`, like the
//! scene's (`scene::schema`): the structural check (`lang::check`), "did you mean", the typed
//! defaults `experiment::spec` reads and the reference section of `experiments/README.md` all
//! come from this table. What a table cannot say (a sweep's values typed by its name, `steps` or
//! `until`, names unique among sweeps and profiles, metric columns) is checked by
//! `experiment::spec`.

use crate::lang::schema::*;
use crate::scene::schema::{DEFAULT_KERNEL, DEFAULT_KERNEL_SPACINGS, KERNELS};

/// The backends a run or a point may name (as `sph run --backend`).
pub const BACKENDS: Choices = Choices { noun: "backend", options: &["auto", "cpu", "cuda"] };
/// Ideal scaling drawn beside a plot (`plot ideal=`).
pub const SCALINGS: Choices = Choices { noun: "scaling", options: &["strong", "weak"] };

/// rho0 of a metric's pressure scale when it gives none \[kg/m^3\].
pub const DEFAULT_REST_DENSITY: f64 = 1000.0;

/// A whole number >= 1 that fits 32 bits (ranks, repeats, threads).
const COUNT32: Value = Value::Whole { min: 1, max: u32::MAX as u64 };
/// A whole number >= 1 (particles, steps).
const COUNT64: Value = Value::Whole { min: 1, max: u64::MAX };

const DESCRIPTION: Node = leaf(
    "description",
    Args::One(Value::Text),
    "",
    Omitted::Absent("none"),
    "What the report says the experiment (or profile) is.",
);

const EXPERIMENT_NODE: Node = required(with_children(
    leaf(
        "experiment",
        Args::One(Value::Text),
        "",
        Omitted::Nothing,
        "The experiment's name, a folder name: its report goes to reports/NAME/ (reports/NAME-PROFILE/ for a profile).",
    ),
    &[DESCRIPTION],
));

const SCENE_NODE: Node = Node {
    foreign_children: true,
    ..leaf(
        "scene",
        Args::One(Value::Text),
        "",
        Omitted::Nothing,
        "The scene of every point: a scene file relative to this one (`scene \"scenes/dam-break.kdl\"`), or a scene \
         written here, `scene \"NAME\" { ... }`, whose children are the nodes of a scene file (docs/scenes.md) \
         without its `scene` line, checked like a file. One of `scene` and `box` is required.",
    )
};

const BOX: Node = with_children(
    with_props(
        leaf(
            "box",
            Args::None,
            "",
            Omitted::Nothing,
            "A generated scene, the seed's Table 1 setting: a block of `aspect`-proportioned lattice sites resting in \
             a tank twice as long and 1.5 times as high, the seed's water, linear EOS with the seed's force, Müller \
             2003 viscosity, gravity, fixed dt = 1e-4 s.",
        ),
        &[
            prop("particles", COUNT64, "", Omitted::Int(1_000_000), "Fluid particles (about: the lattice rounds)."),
            prop("spacing", POSITIVE, "m", Omitted::Real(0.01), "Lattice spacing s."),
            prop(
                "kernel-radius",
                POSITIVE,
                "",
                Omitted::Real(DEFAULT_KERNEL_SPACINGS),
                "Kernel support radius in spacings (the scene's `fluid kernel-spacings`).",
            ),
            prop("kernel", Value::Choice(&KERNELS), "", Omitted::Word(DEFAULT_KERNEL), "Smoothing kernel family."),
        ],
    ),
    &[leaf(
        "aspect",
        Args::Vector,
        "",
        Omitted::Vector([4.0, 2.0, 1.0]),
        "The ratio of lattice sites along x, y and z, each > 0.",
    )],
);

const RUN_PROPS: &[Prop] = &[
    prop("backend", Value::Choice(&BACKENDS), "", Omitted::Word("auto"), "The solver (`sph run --backend`)."),
    prop("ranks", COUNT32, "", Omitted::Int(1), "Ranks (mpiexec processes) of each run."),
    prop("steps", COUNT64, "", Omitted::Absent("run to `until`"), "Measured steps, after `warmup`; not with `until`."),
    prop("until", POSITIVE, "s", Omitted::Absent("measure `steps`"), "Simulated time to reach; not with `steps`."),
    prop("warmup", Value::Whole { min: 0, max: u64::MAX }, "", Omitted::Int(0), "Steps run first and not measured."),
    prop("repeats", COUNT32, "", Omitted::Int(1), "Runs of each point (tables and plots show medians and spreads)."),
    prop(
        "threads",
        COUNT32,
        "",
        Omitted::Absent("RAYON_NUM_THREADS if set, else the ranks on a host split its cores"),
        "CPU threads per rank (RAYON_NUM_THREADS of each run).",
    ),
];

/// `run`: how each point runs. In a profile, the properties it gives replace the full run's.
const RUN: Node = with_props(
    leaf(
        "run",
        Args::None,
        "",
        Omitted::Nothing,
        "How each point runs: `steps` measured after `warmup`, or `until` a simulated time; in a profile, the \
         properties given replace the full experiment's.",
    ),
    RUN_PROPS,
);

const POINT: Node = Node {
    open_props: true,
    ..repeated(with_props(
        leaf(
            "point",
            Args::One(Value::Text),
            "",
            Omitted::Nothing,
            "One labelled point: its settings are run settings (below) or scene paths `PATH=VALUE`, exactly `sph run \
             --set PATH=VALUE`.",
        ),
        &[
            prop("backend", Value::Choice(&BACKENDS), "", Omitted::Absent("the run's"), "The solver of this point."),
            prop("ranks", COUNT32, "", Omitted::Absent("the run's"), "Ranks of this point."),
            prop("particles", COUNT64, "", Omitted::Absent("the box's"), "Fluid particles of a generated `box`."),
            prop(
                "aspect",
                Value::Text,
                "",
                Omitted::Absent("the box's"),
                "Lattice-site ratio of a generated `box`: three numbers > 0 in a string, e.g. \"8 2 1\".",
            ),
            prop(
                "without",
                Value::Text,
                "",
                Omitted::Absent("none"),
                "Scene nodes to remove, dotted paths separated by spaces, e.g. \"effects.viscosity\".",
            ),
            prop(
                "group",
                Value::Text,
                "",
                Omitted::Absent("none"),
                "A label for grouping points in tables and plots (column `sweep.group`); changes no run.",
            ),
        ],
    ))
};

/// The run settings a sweep point may give besides scene paths.
pub const RUN_SETTINGS: &Node = &POINT;

const SWEEP: Node = repeated(with_children(
    leaf(
        "sweep",
        Args::Named(Value::Any),
        "",
        Omitted::Nothing,
        "A sweep: `sweep \"PATH\" V1 V2 ...` (one point per value, setting PATH, a run setting or scene path) or \
         `sweep \"NAME\" { point ... }`. The points of all sweeps are crossed (the first varies slowest).",
    ),
    &[POINT],
));

/// What every metric has.
const PROBE: Prop = required_prop("probe", Value::Text, "", "The probe (scene `probes`) whose curve is scored.");
const REFERENCE: Prop = required_prop(
    "reference",
    Value::Text,
    "",
    "CSV of measured (T, value) points in normalised units, relative to this file.",
);
const GRAVITY: Prop =
    prop("gravity", POSITIVE, "m/s^2", Omitted::Real(9.81), "|g|, the driving acceleration of T and values.");
const T_MAX: Prop = prop("t-max", POSITIVE, "", Omitted::Absent("the whole reference"), "Compare up to this T.");
const NAME: Prop = prop(
    "name",
    Value::Text,
    "",
    Omitted::Derived("KIND_error_PROBE"),
    "The result column of the score (letters, digits, `_-.`).",
);
const REST_DENSITY: Prop = prop(
    "rest-density",
    POSITIVE,
    "kg/m^3",
    Omitted::Real(DEFAULT_REST_DENSITY),
    "rho0 of the pressure scale rho0 g H.",
);
const LENGTH_A: Prop = required_prop(
    "length",
    POSITIVE,
    "m",
    "The column width a that normalises lengths and time (x / a, T = t sqrt(g / a)).",
);
const LENGTH_H: Prop = required_prop(
    "length",
    POSITIVE,
    "m",
    "The initial water height H that normalises levels, pressures and time (h / H, p / (rho0 g H), T = t sqrt(g / H)).",
);
const LENGTH_L: Prop = required_prop(
    "length",
    POSITIVE,
    "m",
    "The length L that, with `gravity` g (the driving acceleration), normalises velocity and time (u / sqrt(g L), \
     T = t sqrt(g / L)).",
);

const fn metric(name: &'static str, doc: &'static str, props: &'static [Prop]) -> Node {
    repeated(with_props(leaf(name, Args::None, "", Omitted::Nothing, doc), props))
}

const METRICS: Node = with_children(
    leaf(
        "metrics",
        Args::None,
        "",
        Omitted::Nothing,
        "Error metrics from each run's probes against measured curves in normalised units; each run's curve is kept \
         in the report's curves/ and drawn over the measured points.",
    ),
    &[
        metric(
            "surge-front",
            "The surge front Z = x / a (Martin & Moyce 1952), scored by RMS (column `front_rms`).",
            &[PROBE, REFERENCE, LENGTH_A, GRAVITY, T_MAX],
        ),
        metric(
            "column-height",
            "The residual column height H = eta / a at the back wall, scored by RMS (column `height_rms`).",
            &[PROBE, REFERENCE, LENGTH_A, GRAVITY, T_MAX],
        ),
        metric(
            "water-level",
            "A water level h / H at a gauge, scored by the mean absolute error over the largest measured value \
             (default column `level_error_PROBE`).",
            &[PROBE, REFERENCE, LENGTH_H, GRAVITY, T_MAX, NAME],
        ),
        metric(
            "impact-onset",
            "A wall pressure p / (rho0 g H), scored by when the impact comes: |T sim - T measured| of the first T \
             the value exceeds `threshold` (default column `onset_error_PROBE`).",
            &[
                PROBE,
                REFERENCE,
                LENGTH_H,
                GRAVITY,
                T_MAX,
                NAME,
                REST_DENSITY,
                prop("threshold", POSITIVE, "", Omitted::Real(0.5), "The normalised pressure that marks the impact."),
            ],
        ),
        metric(
            "pressure-mean",
            "A wall pressure p / (rho0 g H), scored by its mean over [t-min, t-max] (default column \
             `mean_error_PROBE`).",
            &[
                PROBE,
                REFERENCE,
                LENGTH_H,
                GRAVITY,
                T_MAX,
                NAME,
                REST_DENSITY,
                required_prop("t-min", POSITIVE, "", "Start of the window (in T) over which the means are compared."),
            ],
        ),
        metric(
            "velocity",
            "A velocity u / sqrt(g L) (a `velocity` probe), scored like `water-level` (default column \
             `velocity_error_PROBE`).",
            &[PROBE, REFERENCE, LENGTH_L, GRAVITY, T_MAX, NAME],
        ),
    ],
);

/// A table or figure name.
const NAMED: Args = Args::One(Value::Text);
const COLUMNS: &str = "result columns (src/experiment/record.rs) or `sweep.NAME`";

const TABLE: Node = repeated(with_props(
    leaf("table", NAMED, "", Omitted::Nothing, "A table, one row per point: medians over repeats, min–max spread."),
    &[required_prop("columns", Value::Text, "", "Its columns, separated by spaces: result columns or `sweep.NAME`.")],
));

const PLOT: Node = repeated(with_props(
    leaf(
        "plot",
        NAMED,
        "",
        Omitted::Nothing,
        "A figure: medians with min–max error bars over repeats, one line per `series` and per other sweep that \
         differs at the same x.",
    ),
    &[
        required_prop("x", Value::Text, "", COLUMNS),
        required_prop("y", Value::Text, "", COLUMNS),
        prop("series", Value::Text, "", Omitted::Absent("one line per other sweep"), COLUMNS),
        prop("log-x", Value::Bool, "", Omitted::Bool(false), "Logarithmic x axis."),
        prop("log-y", Value::Bool, "", Omitted::Bool(false), "Logarithmic y axis."),
        prop(
            "ideal",
            Value::Choice(&SCALINGS),
            "",
            Omitted::Absent("none"),
            "Ideal scaling from each series' first point, dashed (`strong`: y0 x0 / x, `weak`: y0), and the figure \
             NAME-efficiency.",
        ),
    ],
));

const PARETO: Node = repeated(with_props(
    leaf(
        "pareto",
        NAMED,
        "",
        Omitted::Nothing,
        "The Pareto front of `error` over `cost`: which settings are worth it.",
    ),
    &[required_prop("cost", Value::Text, "", COLUMNS), required_prop("error", Value::Text, "", COLUMNS)],
));

const SEED: Node = with_props(
    leaf("seed", Args::None, "", Omitted::Nothing, "The seed report's table beside ours."),
    &[
        required_prop(
            "table",
            Value::Whole { min: 1, max: 4 },
            "",
            "The seed report's table: 1 (one GPU), 2 (4 GPUs), 3 (strong), 4 (weak scaling).",
        ),
        prop(
            "by",
            Value::Text,
            "",
            Omitted::Absent("one table"),
            "Split the seed's table by this column (tables 3 and 4).",
        ),
    ],
);

const PROFILE: Node = repeated(with_children(
    leaf(
        "profile",
        NAMED,
        "",
        Omitted::Nothing,
        "A named variant (a folder name, not `full`) run with `--profile NAME` (`--quick` = `--profile quick`) into \
         reports/EXPERIMENT-NAME/: its `run` properties and its sweeps (by name) replace the full ones.",
    ),
    &[DESCRIPTION, RUN, SWEEP],
));

/// The document itself: its children are the top-level nodes.
const ROOT: Node = Node {
    exclusive: &["scene", "box"],
    retired: &[(
        "quick",
        "profiles are named: write `profile \"quick\" { ... }` (run with `--quick` or `--profile quick`)",
    )],
    ..with_children(
        leaf("", Args::None, "", Omitted::Nothing, "An experiment file."),
        &[EXPERIMENT_NODE, SCENE_NODE, BOX, required(RUN), SWEEP, METRICS, TABLE, PLOT, PARETO, SEED, PROFILE],
    )
};

/// The experiment language.
pub const EXPERIMENT: Language = Language { noun: "experiment", root: &ROOT };

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_typed_default_fits_its_value() {
        for (path, node) in EXPERIMENT.all_nodes() {
            for p in node.props {
                assert!(p.default.fits(p.value), "`{path} {}`: {:?} for {:?}", p.name, p.default, p.value);
            }
        }
    }

    #[test]
    fn the_profile_run_is_the_run() {
        assert_eq!(EXPERIMENT.node_at("profile.run").prop_names(), EXPERIMENT.node_at("run").prop_names());
        assert!(EXPERIMENT.node_at("run").required && !EXPERIMENT.node_at("profile.run").required);
    }
}
