//! The structural pass: every node, argument and property of a document (a scene's after its
//! `--set` overrides) against its language's table — names, counts, types, ranges, duplicates,
//! required and mutually exclusive items. After it passes, the language's build
//! (`scene::parse`, `experiment::spec`) may read values without re-checking their types.

use kdl::{KdlDocument, KdlEntry, KdlNode, KdlValue};
use miette::SourceSpan;

use super::diagnostic::{ErrorKind, Problem};
use super::schema::{closest, join_path, ticked_list, Args, Choices, Language, Node, Prop, Range, Value};
use crate::lang::doc::{self, describe, name_span, value_span};

const AXIS_NAMES: [&str; 3] = ["x", "y", "z"];

/// Checks the whole document; returns every problem found, in document order. A missing
/// top-level node is labelled at the first node (at the end of an empty document).
pub fn check(language: &Language, document: &KdlDocument) -> Vec<Problem> {
    let mut out = Vec::new();
    let end = document.span().offset() + document.span().len();
    let anchor = document.nodes().first().map_or(SourceSpan::from((end, 0)), name_span);
    check_children(language, Some(document), language.root, "", anchor, &mut out);
    out
}

/// Checks the children of a node (or of the document, for `ROOT`). `anchor` is where a
/// "missing child" label goes.
fn check_children(
    language: &Language,
    children: Option<&KdlDocument>,
    parent: &Node,
    path: &str,
    anchor: SourceSpan,
    out: &mut Vec<Problem>,
) {
    let mut seen: Vec<(&str, SourceSpan)> = Vec::new();
    for node in doc::nodes(children) {
        let name = node.name().value();
        let Some(spec) = parent.child(name) else {
            out.push(unknown_node(language, node, parent, path));
            continue;
        };
        let here = name_span(node);
        if let Some(first) = seen.iter().find(|(n, _)| *n == name).filter(|_| !spec.repeated) {
            out.push(
                Problem::new(ErrorKind::Duplicate, format!("`{}` may appear only once", join_path(path, name)))
                    .label(here, "second one here")
                    .label(first.1, "first one here")
                    .help(format!("merge the two `{name}` nodes into one")),
            );
        }
        if let Some(other) = exclusive_conflict(parent, name, &seen) {
            out.push(
                Problem::new(ErrorKind::Conflict, format!("`{name}` and `{}` cannot both be given", other.0))
                    .label(here, format!("`{name}` here"))
                    .label(other.1, format!("`{}` here", other.0))
                    .help(format!("keep only one of {}", ticked_list(parent.exclusive))),
            );
        }
        seen.push((name, here));
        check_node(language, node, spec, &join_path(path, name), out);
    }
    for spec in parent.children.iter().filter(|c| c.required) {
        if !seen.iter().any(|(n, _)| *n == spec.name) {
            out.push(missing_node(language, parent, path, spec, anchor));
        }
    }
}

fn exclusive_conflict<'a>(parent: &Node, name: &str, seen: &[(&'a str, SourceSpan)]) -> Option<(&'a str, SourceSpan)> {
    if !parent.exclusive.contains(&name) {
        return None;
    }
    seen.iter().copied().find(|(n, _)| *n != name && parent.exclusive.contains(n))
}

fn missing_node(language: &Language, parent: &Node, path: &str, spec: &Node, anchor: SourceSpan) -> Problem {
    let noun = language.noun;
    let (message, label) = if path.is_empty() {
        (format!("the {noun} has no `{}` node", spec.name), format!("no `{}` in this {noun}", spec.name))
    } else {
        (format!("`{path}` needs a `{}` node", spec.name), format!("this `{}` has no `{}`", parent.name, spec.name))
    };
    Problem::new(ErrorKind::Missing, message).label(anchor, label).help(format!(
        "add `{}`: {}",
        example(spec),
        spec.doc
    ))
}

/// A minimal example of a node: its name, argument placeholders, required properties and
/// required children.
fn example(spec: &Node) -> String {
    let mut s = spec.name.to_string();
    match spec.args {
        Args::Vector => s.push_str(" X Y Z"),
        Args::Ranks => s.push_str(" NX NY NZ"),
        Args::Pair(_) => s.push_str(" A B"),
        Args::One(_) => s.push_str(" VALUE"),
        _ => {}
    }
    for p in spec.props.iter().filter(|p| p.required) {
        s.push_str(&format!(" {}=VALUE", p.name));
    }
    let required: Vec<String> = spec.children.iter().filter(|c| c.required).map(example).collect();
    if !required.is_empty() {
        s.push_str(&format!(" {{ {} }}", required.join("; ")));
    }
    s
}

fn unknown_node(language: &Language, node: &KdlNode, parent: &Node, path: &str) -> Problem {
    let name = node.name().value();
    let message = if path.is_empty() {
        format!("unknown top-level node `{name}`")
    } else {
        format!("unknown node `{name}` in `{path}`")
    };
    let retired = parent.retired.iter().find(|(old, _)| *old == name);
    let help = if let Some((_, help)) = retired {
        help.to_string()
    } else if parent.prop(name).is_some() {
        format!("`{name}` is a property of `{path}`: write `{} {name}=VALUE`", parent.name)
    } else {
        language.unknown_name_help(name, &parent.child_names(), &format!("`{path}` has no child nodes"))
    };
    Problem::new(ErrorKind::UnknownNode, message).label(name_span(node), "unknown node").help(help)
}

fn unknown_property(language: &Language, entry: &KdlEntry, name: &str, spec: &Node, path: &str) -> Problem {
    let span = entry.name().map_or(entry.span(), |n| n.span());
    let help = if spec.child(name).is_some() {
        format!("`{name}` is a child node, not a property: write `{} {{ {name} ... }}`", spec.name)
    } else {
        language.unknown_name_help(name, &spec.prop_names(), &format!("`{path}` has no properties"))
    };
    Problem::new(ErrorKind::UnknownProperty, format!("unknown property `{name}` of `{path}`"))
        .label(span, "unknown property")
        .help(help)
}

fn check_node(language: &Language, node: &KdlNode, spec: &Node, path: &str, out: &mut Vec<Problem>) {
    if let Some(ty) = node.ty() {
        out.push(type_annotation(language, ty.span()));
    }
    let mut seen_props: Vec<(&str, SourceSpan)> = Vec::new();
    for entry in node.entries() {
        if let Some(ty) = entry.ty() {
            out.push(type_annotation(language, ty.span()));
        }
        let Some(key) = entry.name() else { continue };
        let name = key.value();
        let Some(prop) = spec.prop(name) else {
            if !spec.open_props {
                out.push(unknown_property(language, entry, name, spec, path));
            }
            continue;
        };
        if let Some((_, first)) = seen_props.iter().find(|(n, _)| *n == name) {
            out.push(
                Problem::new(ErrorKind::Duplicate, format!("property `{name}` of `{path}` is given twice"))
                    .label(key.span(), "second one here")
                    .label(*first, "first one here")
                    .help("remove one of them"),
            );
        }
        seen_props.push((name, key.span()));
        out.extend(check_value(entry, &prop.value, &format!("`{name}` of `{path}`")).map(|p| with_doc(p, prop)));
    }
    for prop in spec.props.iter().filter(|p| p.required) {
        if !seen_props.iter().any(|(n, _)| *n == prop.name) {
            out.push(
                Problem::new(ErrorKind::Missing, format!("`{path}` needs the property `{}`", prop.name))
                    .label(name_span(node), format!("no `{}` here", prop.name))
                    .help(format!("add `{}=...` ({}): {}", prop.name, prop.value.describe(), prop.doc)),
            );
        }
    }
    check_args(node, spec, path, out);
    if !spec.foreign_children {
        check_children(language, node.children(), spec, path, name_span(node), out);
    }
}

/// Adds what the property means (and its unit) to a problem's help.
fn with_doc(mut p: Problem, prop: &Prop) -> Problem {
    let unit = if prop.unit.is_empty() { String::new() } else { format!(" [{}]", prop.unit) };
    let note = format!("`{}`{unit}: {}", prop.name, prop.doc);
    p.help = Some(match p.help {
        Some(h) => format!("{h}\n{note}"),
        None => note,
    });
    p
}

fn type_annotation(language: &Language, span: SourceSpan) -> Problem {
    Problem::new(ErrorKind::WrongType, format!("type annotations are not used in {} files", language.noun))
        .label(span, "type annotation")
        .help("remove the `(...)` annotation")
}

fn check_args(node: &KdlNode, spec: &Node, path: &str, out: &mut Vec<Problem>) {
    let args = doc::args(node);
    let arity = |min: usize, max: usize, wanted: &str, out: &mut Vec<Problem>| {
        if (min..=max).contains(&args.len()) {
            return true;
        }
        let span = match (args.get(max), args.first(), args.last()) {
            (Some(extra), _, _) => extra.span(),
            (None, Some(first), Some(last)) => span_between(first.span(), last.span()),
            _ => name_span(node),
        };
        out.push(
            Problem::new(ErrorKind::WrongType, format!("`{path}` takes {wanted}, found {}", count_args(args.len())))
                .label(span, if args.len() > max { "unexpected argument" } else { "too few arguments" })
                .help(arg_help(spec, wanted)),
        );
        false
    };
    match spec.args {
        Args::None => {
            arity(0, 0, "no arguments", out);
        }
        Args::Vector => {
            if arity(3, 3, "three numbers (X Y Z)", out) {
                for (e, axis) in args.iter().zip(AXIS_NAMES) {
                    out.extend(check_value(e, &Value::Real(Range::Any), &format!("{axis} of `{path}`")));
                }
            }
        }
        Args::Ranks => {
            if arity(2, 3, "two or three integers (ranks along x y [z])", out) {
                let rank = Value::Int { min: 1, max: u32::MAX as u64 };
                for (e, axis) in args.iter().zip(AXIS_NAMES) {
                    out.extend(check_value(e, &rank, &format!("ranks along {axis} of `{path}`")));
                }
            }
        }
        Args::Pair(v) => {
            if arity(2, 2, &format!("two arguments (each {})", v.describe()), out) {
                for (i, e) in args.iter().enumerate() {
                    out.extend(check_value(e, &v, &format!("argument {} of `{path}`", i + 1)));
                }
            }
        }
        Args::One(v) => {
            if arity(1, 1, &format!("one argument ({})", v.describe()), out) {
                out.extend(check_value(args[0], &v, &format!("the argument of `{path}`")));
            }
        }
        Args::Optional(v) => {
            if arity(0, 1, &format!("at most one argument ({})", v.describe()), out) {
                out.extend(args.first().and_then(|e| check_value(e, &v, &format!("the argument of `{path}`"))));
            }
        }
        Args::List(v) => check_list(&args, &v, path, out),
        Args::Named(v) => {
            if arity(1, usize::MAX, &format!("a name, then values (each {})", v.describe()), out) {
                out.extend(check_value(args[0], &Value::Text, &format!("the name of `{path}`")));
                for (i, e) in args.iter().enumerate().skip(1) {
                    out.extend(check_value(e, &v, &format!("argument {} of `{path}`", i + 1)));
                }
            }
        }
    }
}

/// From the start of `a` to the end of `b` (both in the same text).
fn span_between(a: SourceSpan, b: SourceSpan) -> SourceSpan {
    let end = (b.offset() + b.len()).max(a.offset() + a.len());
    (a.offset(), end - a.offset()).into()
}

fn count_args(n: usize) -> String {
    match n {
        0 => "none".into(),
        1 => "1 argument".into(),
        n => format!("{n} arguments"),
    }
}

fn arg_help(spec: &Node, wanted: &str) -> String {
    if matches!(spec.args, Args::None) && !spec.props.is_empty() {
        format!(
            "scalars are properties: write `{} NAME=VALUE` with NAME one of {}",
            spec.name,
            ticked_list(&spec.prop_names())
        )
    } else {
        format!("write `{}` with {wanted}", example(spec))
    }
}

fn check_list(args: &[&KdlEntry], v: &Value, path: &str, out: &mut Vec<Problem>) {
    for (i, e) in args.iter().enumerate() {
        if let Some(p) = check_value(e, v, &format!("argument {} of `{path}`", i + 1)) {
            out.push(p);
            continue;
        }
        if let Some(first) = args[..i].iter().find(|f| f.value() == e.value()) {
            out.push(
                Problem::new(ErrorKind::Duplicate, format!("`{}` is listed twice in `{path}`", plain(e.value())))
                    .label(value_span(e), "listed again here")
                    .label(value_span(first), "first listed here")
                    .help("remove the repetition"),
            );
        }
    }
}

/// Checks one value against its schema type; `what` names it in messages.
pub fn check_value(entry: &KdlEntry, expected: &Value, what: &str) -> Option<Problem> {
    let value = entry.value();
    let span = value_span(entry);
    let wrong = |help: String| {
        Some(
            Problem::new(
                ErrorKind::WrongType,
                format!("{what} must be {}, found {}", expected.describe(), describe(value)),
            )
            .label(span, format!("expected {}", expected.describe()))
            .help(help),
        )
    };
    match (expected, value) {
        (Value::Real(range) | Value::RealOrAuto(range), v) if doc::number(v).is_some() => {
            check_real(doc::number(v).unwrap_or(f64::NAN), *range, what, span)
        }
        (Value::RealOrAuto(_), KdlValue::String(s)) if s == "auto" => None,
        (Value::Real(_) | Value::RealOrAuto(_), KdlValue::String(_)) => wrong("write the number without quotes".into()),
        (Value::Int { min, max }, KdlValue::Integer(i)) => check_int(*i, *min, *max, what, span),
        (Value::Int { .. }, KdlValue::Float(f)) if f.fract() == 0.0 && f.is_finite() => {
            wrong(format!("write the integer without a decimal point or exponent: {}", *f as i128))
        }
        (Value::Bool, KdlValue::Bool(_)) => None,
        (Value::Bool, KdlValue::String(s)) if s == "true" || s == "false" => {
            wrong(format!("KDL v2 booleans are written #{s}"))
        }
        (Value::Text, KdlValue::String(s)) if !s.is_empty() => None,
        (Value::Text, KdlValue::String(_)) => Some(
            Problem::new(ErrorKind::OutOfRange, format!("{what} must not be empty"))
                .label(span, "empty string")
                .help("give a non-empty string"),
        ),
        (Value::Choice(choices), KdlValue::String(s)) => check_choice(s, choices, span),
        (Value::Whole { min, max }, KdlValue::Integer(i)) => check_int(*i, *min, *max, what, span),
        (Value::Whole { min, max }, KdlValue::Float(f)) if f.fract() == 0.0 && f.is_finite() => {
            check_int(*f as i128, *min, *max, what, span)
        }
        (Value::Any, _) => None,
        _ => wrong(format!("use {}", expected.describe())),
    }
}

fn check_real(x: f64, range: Range, what: &str, span: SourceSpan) -> Option<Problem> {
    if !x.is_finite() {
        return Some(
            Problem::new(ErrorKind::OutOfRange, format!("{what} must be finite, found {}", KdlValue::Float(x)))
                .label(span, "not finite")
                .help("give a finite number"),
        );
    }
    if range.contains(x) {
        return None;
    }
    Some(
        Problem::new(ErrorKind::OutOfRange, format!("{what} must be {}, found {x}", range.describe()))
            .label(span, format!("must be {}", range.describe()))
            .help(format!("give a value {}", range.describe())),
    )
}

fn check_int(i: i128, min: u64, max: u64, what: &str, span: SourceSpan) -> Option<Problem> {
    let bound = if i < min as i128 {
        format!(">= {min}")
    } else if i > max as i128 {
        format!("<= {max}")
    } else {
        return None;
    };
    Some(
        Problem::new(ErrorKind::OutOfRange, format!("{what} must be an integer {bound}, found {i}"))
            .label(span, format!("must be {bound}"))
            .help(format!("give an integer {bound}")),
    )
}

/// A value as written in a list, without quotes for strings.
fn plain(value: &KdlValue) -> String {
    value.as_string().map_or_else(|| value.to_string(), str::to_string)
}

fn check_choice(s: &str, choices: &Choices, span: SourceSpan) -> Option<Problem> {
    if choices.options.contains(&s) {
        return None;
    }
    let valid = format!("valid {} names: {}", choices.noun, ticked_list(choices.options));
    let help = match closest(s, choices.options) {
        Some(c) => format!("did you mean `{c}`? {valid}"),
        None => valid,
    };
    Some(
        Problem::new(ErrorKind::UnknownValue, format!("unknown {} `{s}`", choices.noun))
            .label(span, format!("not a known {}", choices.noun))
            .help(help),
    )
}
