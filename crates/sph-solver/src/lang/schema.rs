//! A language as data: every node with its arguments, properties and children, their types,
//! ranges, typed defaults, units and docs. One table per language ([`Language`]) drives its
//! structural check (`lang::check`), its "did you mean" suggestions and its generated reference
//! section, so none of them can drift apart; `scene::schema` and `experiment::schema` hold the
//! two tables.

use std::fmt::Write as _;

/// A language: what its files are called in messages and its table.
#[derive(Debug)]
pub struct Language {
    /// "scene", "experiment".
    pub noun: &'static str,
    /// The document: its children are the top-level nodes.
    pub root: &'static Node,
}

impl Language {
    /// Every node with its dotted path, depth first, the root excluded.
    pub fn all_nodes(&self) -> Vec<(String, &'static Node)> {
        fn walk(node: &'static Node, path: &str, out: &mut Vec<(String, &'static Node)>) {
            for c in node.children {
                let child_path = join_path(path, c.name);
                out.push((child_path.clone(), c));
                walk(c, &child_path, out);
            }
        }
        let mut out = Vec::new();
        walk(self.root, "", &mut out);
        out
    }

    /// The node at a dotted `path` from the root (`"effects.pressure"`), for the builders'
    /// defaults; a path the table lacks is a bug of the caller.
    pub fn node_at(&self, path: &str) -> &'static Node {
        path.split('.').fold(self.root, |node: &'static Node, name| {
            node.child(name).unwrap_or_else(|| panic!("the {} language has no node `{path}`", self.noun))
        })
    }

    /// What omitting property `prop` of the node at `path` gives (`Omitted::real` etc. say its
    /// value).
    pub fn default_of(&self, path: &str, prop: &str) -> Omitted {
        let node = self.node_at(path);
        node.prop(prop).unwrap_or_else(|| panic!("the {} language has no property `{path} {prop}`", self.noun)).default
    }

    /// The dotted paths (as in `--set`) of every node, and every property, with this name.
    pub fn paths_of(&self, name: &str) -> Vec<String> {
        let mut out = Vec::new();
        for (path, node) in std::iter::once((String::new(), self.root)).chain(self.all_nodes()) {
            if node.name == name && !path.is_empty() {
                out.push(path.clone());
            }
            out.extend(node.props.iter().filter(|p| p.name == name).map(|p| join_path(&path, p.name)));
        }
        out
    }

    /// Help for an unknown `name` where `candidates` are allowed: "did you mean `x`?" when one
    /// is close, else the valid names (`none` when there are none) and where else the table has
    /// a node or property of that name.
    pub fn unknown_name_help(&self, name: &str, candidates: &[&str], none: &str) -> String {
        let mut help = did_you_mean(name, candidates, none);
        let paths = self.paths_of(name);
        if closest(name, candidates).is_none() && !paths.is_empty() {
            let paths: Vec<&str> = paths.iter().map(String::as_str).collect();
            help.push_str(&format!("; `{name}` exists as {}", ticked_list(&paths)));
        }
        help
    }

    /// The reference section of the language's document (`docs/scenes.md`,
    /// `experiments/README.md`): one entry per node, with its arguments and a table of its
    /// properties. A test keeps each document equal to this text.
    pub fn reference_markdown(&self) -> String {
        let mut out = String::new();
        for (path, node) in self.all_nodes() {
            write_node_reference(&mut out, &path, node);
        }
        out
    }
}

/// A number > 0.
pub const POSITIVE: Value = Value::Real(Range::Positive);
/// A number >= 0.
pub const NON_NEGATIVE: Value = Value::Real(Range::NonNegative);
/// An integer >= 1 that fits 32 bits.
pub const COUNT: Value = Value::Int { min: 1, max: u32::MAX as u64 };

/// A closed set of words, with the noun used in messages ("kernel", "face").
#[derive(Debug)]
pub struct Choices {
    pub noun: &'static str,
    pub options: &'static [&'static str],
}

/// The allowed interval of a real number (always finite).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Range {
    Any,
    /// x > 0
    Positive,
    /// x >= 0
    NonNegative,
    /// 0 <= x <= 1
    Fraction,
    /// 0 < x <= 1
    UnitOpen,
    /// x > 1
    AboveOne,
}

impl Range {
    pub fn contains(self, x: f64) -> bool {
        match self {
            Range::Any => true,
            Range::Positive => x > 0.0,
            Range::NonNegative => x >= 0.0,
            Range::Fraction => (0.0..=1.0).contains(&x),
            Range::UnitOpen => x > 0.0 && x <= 1.0,
            Range::AboveOne => x > 1.0,
        }
    }

    /// The constraint in words, e.g. "> 0" (empty for `Any`).
    pub fn describe(self) -> &'static str {
        match self {
            Range::Any => "",
            Range::Positive => "> 0",
            Range::NonNegative => ">= 0",
            Range::Fraction => "in [0, 1]",
            Range::UnitOpen => "in (0, 1]",
            Range::AboveOne => "> 1",
        }
    }
}

/// The type (and constraint) of one KDL value.
#[derive(Debug, Clone, Copy)]
pub enum Value {
    /// A finite number (integers are accepted) within a range.
    Real(Range),
    /// An integer in `[min, max]` (no decimal point).
    Int { min: u64, max: u64 },
    /// `#true` or `#false`.
    Bool,
    /// A non-empty string.
    Text,
    /// One word of a closed set (a string; quotes optional for bare words).
    Choice(&'static Choices),
    /// A finite number within a range, or the string `"auto"`.
    RealOrAuto(Range),
    /// A whole number in `[min, max]`: an integer, or a number that is one (`1e6`).
    Whole { min: u64, max: u64 },
    /// Any value (its meaning depends on another entry, checked by the language's build).
    Any,
}

impl Value {
    /// The type in words for messages and docs, e.g. "a number > 0".
    pub fn describe(&self) -> String {
        match self {
            Value::Real(Range::Any) => "a number".into(),
            Value::Real(r) => format!("a number {}", r.describe()),
            Value::Int { min, max } if *max >= u32::MAX as u64 => format!("an integer >= {min}"),
            Value::Int { min, max } => format!("an integer in [{min}, {max}]"),
            Value::Bool => "#true or #false".into(),
            Value::Text => "a string".into(),
            Value::Choice(c) => format!("one of {}", quoted_list(c.options)),
            Value::RealOrAuto(r) => format!("a number {} or \"auto\"", r.describe()),
            Value::Whole { min, max } if *max >= u32::MAX as u64 => format!("a whole number >= {min}"),
            Value::Whole { min, max } => format!("a whole number in [{min}, {max}]"),
            Value::Any => "any value".into(),
        }
    }
}

/// What a node takes as arguments (values without a name).
#[derive(Debug, Clone, Copy)]
pub enum Args {
    None,
    /// Exactly three finite numbers `X Y Z`.
    Vector,
    /// Two or three integers >= 1 (ranks along x, y[, z]).
    Ranks,
    /// Exactly two values.
    Pair(Value),
    /// Exactly one value.
    One(Value),
    /// Zero or one value.
    Optional(Value),
    /// Any number of distinct values.
    List(Value),
    /// A name (a non-empty string), then any number of values.
    Named(Value),
}

impl Args {
    /// The arguments in words for docs, e.g. "three numbers X Y Z".
    pub fn describe(&self) -> String {
        match self {
            Args::None => "none".into(),
            Args::Vector => "three numbers `X Y Z`".into(),
            Args::Ranks => "two or three integers >= 1 (`NX NY [NZ]`)".into(),
            Args::Pair(v) => format!("two values, each {}", v.describe()),
            Args::One(v) => format!("one value: {}", v.describe()),
            Args::Optional(v) => format!("optional, one value: {}", v.describe()),
            Args::List(v) => format!("zero or more distinct values, each {}", v.describe()),
            Args::Named(v) => format!("a name, then zero or more values, each {}", v.describe()),
        }
    }
}

/// What an omitted property or argument becomes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Omitted {
    /// Nothing to say (a required value, or a node without arguments).
    Nothing,
    /// Not set: the option is off (the words say what that means).
    Absent(&'static str),
    /// Computed by the parser from other values (in words).
    Derived(&'static str),
    Real(f64),
    Int(u64),
    Bool(bool),
    /// One word of the value's choices.
    Word(&'static str),
    /// Words of a list's choices.
    Words(&'static [&'static str]),
    Vector([f64; 3]),
    Ints(&'static [u64]),
}

impl Omitted {
    /// The default in words, as the reference documents it ("" for `Nothing`).
    pub fn describe(&self) -> String {
        let join = |items: Vec<String>| items.join(" ");
        match *self {
            Omitted::Nothing => String::new(),
            Omitted::Absent(words) | Omitted::Derived(words) | Omitted::Word(words) => words.into(),
            Omitted::Real(x) => x.to_string(),
            Omitted::Int(n) => n.to_string(),
            Omitted::Bool(b) => format!("#{b}"),
            Omitted::Words(words) => words.join(" "),
            Omitted::Vector(v) => join(v.iter().map(f64::to_string).collect()),
            Omitted::Ints(v) => join(v.iter().map(u64::to_string).collect()),
        }
    }

    /// A typed default is what the build applies, so it must be a value the file could give: a
    /// number in the property's range, an integer within its bounds, one of its choices.
    pub fn fits(self, value: Value) -> bool {
        match (self, value) {
            (Omitted::Nothing | Omitted::Absent(_) | Omitted::Derived(_), _) => true,
            (Omitted::Real(x), Value::Real(r) | Value::RealOrAuto(r)) => r.contains(x),
            (Omitted::Int(n), Value::Int { min, max } | Value::Whole { min, max }) => (min..=max).contains(&n),
            (Omitted::Bool(_), Value::Bool) => true,
            (Omitted::Word("auto"), Value::RealOrAuto(_)) => true,
            (Omitted::Word(w), Value::Choice(c)) => c.options.contains(&w),
            _ => false,
        }
    }

    fn wrong(&self, what: &str) -> ! {
        panic!("the default {self:?} is not {what} (a language's table and its build disagree)")
    }

    /// The number (the parser's use of a `Real` default).
    pub fn real(&self) -> f64 {
        match *self {
            Omitted::Real(x) => x,
            _ => self.wrong("a number"),
        }
    }

    pub fn int(&self) -> u64 {
        match *self {
            Omitted::Int(n) => n,
            _ => self.wrong("an integer"),
        }
    }

    pub fn bool(&self) -> bool {
        match *self {
            Omitted::Bool(b) => b,
            _ => self.wrong("a boolean"),
        }
    }

    pub fn word(&self) -> &'static str {
        match *self {
            Omitted::Word(w) => w,
            _ => self.wrong("a word"),
        }
    }

    pub fn words(&self) -> &'static [&'static str] {
        match *self {
            Omitted::Words(w) => w,
            _ => self.wrong("a list of words"),
        }
    }

    pub fn vector(&self) -> [f64; 3] {
        match *self {
            Omitted::Vector(v) => v,
            _ => self.wrong("a vector"),
        }
    }

    pub fn ints(&self) -> &'static [u64] {
        match *self {
            Omitted::Ints(v) => v,
            _ => self.wrong("a list of integers"),
        }
    }
}

/// A property `name=value` of a node.
#[derive(Debug)]
pub struct Prop {
    pub name: &'static str,
    pub value: Value,
    /// SI unit of the value ("" when dimensionless or not a number).
    pub unit: &'static str,
    pub required: bool,
    /// What an omitted property becomes.
    pub default: Omitted,
    pub doc: &'static str,
}

/// A node: its arguments, properties and allowed children.
#[derive(Debug)]
pub struct Node {
    pub name: &'static str,
    pub args: Args,
    /// SI unit of the arguments ("" when dimensionless or not numbers).
    pub unit: &'static str,
    /// What omitted arguments become.
    pub default: Omitted,
    pub props: &'static [Prop],
    pub children: &'static [Node],
    /// The node must appear (once) in its parent.
    pub required: bool,
    /// The node may appear more than once.
    pub repeated: bool,
    /// Children of which at most one may appear.
    pub exclusive: &'static [&'static str],
    /// Properties other than `props` are allowed (their names are paths of another language,
    /// checked by the build); the listed ones are checked as usual.
    pub open_props: bool,
    /// The children block is another language's document (checked by that language).
    pub foreign_children: bool,
    /// Child names no longer accepted, each with the help that says what replaced it.
    pub retired: &'static [(&'static str, &'static str)],
    pub doc: &'static str,
}

impl Node {
    pub fn child(&self, name: &str) -> Option<&'static Node> {
        self.children.iter().find(|c| c.name == name)
    }

    pub fn prop(&self, name: &str) -> Option<&'static Prop> {
        self.props.iter().find(|p| p.name == name)
    }

    pub fn child_names(&self) -> Vec<&'static str> {
        self.children.iter().map(|c| c.name).collect()
    }

    pub fn prop_names(&self) -> Vec<&'static str> {
        self.props.iter().map(|p| p.name).collect()
    }
}

/// An optional property.
pub const fn prop(name: &'static str, value: Value, unit: &'static str, default: Omitted, doc: &'static str) -> Prop {
    Prop { name, value, unit, required: false, default, doc }
}

/// A property that must be given.
pub const fn required_prop(name: &'static str, value: Value, unit: &'static str, doc: &'static str) -> Prop {
    Prop { name, value, unit, required: true, default: Omitted::Nothing, doc }
}

/// A node with arguments only (add properties and children with the `with_*` functions).
pub const fn leaf(name: &'static str, args: Args, unit: &'static str, default: Omitted, doc: &'static str) -> Node {
    Node {
        name,
        args,
        unit,
        default,
        props: &[],
        children: &[],
        required: false,
        repeated: false,
        exclusive: &[],
        open_props: false,
        foreign_children: false,
        retired: &[],
        doc,
    }
}

/// `node`, which must appear (once) in its parent.
pub const fn required(mut node: Node) -> Node {
    node.required = true;
    node
}

/// `node`, which may appear more than once.
pub const fn repeated(mut node: Node) -> Node {
    node.repeated = true;
    node
}

/// `node` with these properties.
pub const fn with_props(mut node: Node, props: &'static [Prop]) -> Node {
    node.props = props;
    node
}

/// `node` with these children.
pub const fn with_children(mut node: Node, children: &'static [Node]) -> Node {
    node.children = children;
    node
}

/// `"a", "b", "c"`.
pub fn quoted_list(names: &[&str]) -> String {
    names.iter().map(|n| format!("\"{n}\"")).collect::<Vec<_>>().join(", ")
}

/// `` `a`, `b`, `c` ``.
pub fn ticked_list(names: &[&str]) -> String {
    names.iter().map(|n| format!("`{n}`")).collect::<Vec<_>>().join(", ")
}

/// The candidate closest to `word`, if it is close enough to be a likely typo.
pub fn closest<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    candidates
        .iter()
        .map(|c| (strsim::jaro_winkler(word, c), *c))
        .filter(|(score, _)| *score >= 0.8)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

/// Help for an unknown `name` where `candidates` are allowed: "did you mean `x`?" when one is
/// close, else the valid names (`none` when there are none).
pub fn did_you_mean(name: &str, candidates: &[&str], none: &str) -> String {
    match closest(name, candidates) {
        Some(c) => format!("did you mean `{c}`?"),
        None if candidates.is_empty() => none.to_string(),
        None => format!("valid names: {}", ticked_list(candidates)),
    }
}

/// `parent.child`, or `child` at the top level.
pub fn join_path(parent: &str, child: &str) -> String {
    if parent.is_empty() {
        child.to_string()
    } else {
        format!("{parent}.{child}")
    }
}

fn write_node_reference(out: &mut String, path: &str, node: &Node) {
    let mut flags = Vec::new();
    if node.required {
        flags.push("required");
    }
    flags.push(if node.repeated { "repeatable" } else { "at most once" });
    let _ = writeln!(out, "### `{path}` ({})\n\n{}\n", flags.join(", "), node.doc);
    let mut facts = Vec::new();
    if !matches!(node.args, Args::None) {
        let unit = if node.unit.is_empty() { String::new() } else { format!(" [{}]", node.unit) };
        let default = match node.default.describe() {
            d if d.is_empty() => d,
            d => format!("; default: {d}"),
        };
        facts.push(format!("- arguments: {}{unit}{default}", node.args.describe()));
    }
    if !node.children.is_empty() {
        facts.push(format!("- children: {}", ticked_list(&node.child_names())));
    }
    if !node.exclusive.is_empty() {
        facts.push(format!("- at most one of: {}", ticked_list(node.exclusive)));
    }
    if !facts.is_empty() {
        let _ = writeln!(out, "{}\n", facts.join("\n"));
    }
    if !node.props.is_empty() {
        let _ = writeln!(out, "| property | value | unit | default | meaning |\n|---|---|---|---|---|");
        for p in node.props {
            let default = if p.required { "**required**".into() } else { p.default.describe() };
            let cells = [format!("`{}`", p.name), p.value.describe(), p.unit.into(), default, p.doc.into()];
            let cells: Vec<String> = cells.iter().map(|c| c.replace('|', "\\|")).collect();
            let _ = writeln!(out, "| {} |", cells.join(" | "));
        }
        out.push('\n');
    }
}
