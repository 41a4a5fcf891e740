//! `--set PATH=VALUE` overrides, applied to the parsed KDL document before the structural and
//! typed passes, so overridden values get exactly the same checks as values in the file.
//!
//! PATH is node names separated by `.`, each optionally followed by `[i]` to pick the i-th
//! (0-based) of repeated nodes of that name. The last segment is a property when the node
//! before it has a property of that name; otherwise it is a child node whose arguments are
//! replaced by VALUE, a comma- or space-separated list of KDL values (bare words are strings).
//! Missing nodes along the path are created where the schema allows them (`block[N]` with N
//! the number of blocks appends one); creating one of mutually exclusive nodes (`time.fixed`,
//! `time.cfl`) removes the other. New entries carry spans into the override's text (see
//! `lang::diagnostic::Sources`), so diagnostics about them point at `--set`.

use std::fmt;
use std::str::FromStr;

use kdl::{KdlDocument, KdlEntry, KdlEntryFormat, KdlIdentifier, KdlNode, KdlValue};
use miette::SourceSpan;

use super::schema::{ROOT, SCENE};
use crate::lang::diagnostic::{ErrorKind, Problem, Sources};
use crate::lang::schema::{join_path, ticked_list, Args, Node};

/// One `--set PATH=VALUE` override from the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Override {
    pub path: String,
    pub value: String,
}

/// A `--set` argument that is not `PATH=VALUE`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid --set `{0}`: expected PATH=VALUE, e.g. `fluid.spacing=0.01` or `effects.gravity=0,0,-9.81`")]
pub struct InvalidOverride(pub String);

impl FromStr for Override {
    type Err = InvalidOverride;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (path, value) = s.split_once('=').ok_or_else(|| InvalidOverride(s.to_string()))?;
        let path = path.trim();
        if path.is_empty() {
            return Err(InvalidOverride(s.to_string()));
        }
        Ok(Override { path: path.to_string(), value: value.trim().to_string() })
    }
}

impl fmt::Display for Override {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}={}", self.path, self.value)
    }
}

/// One `name` or `name[i]` of a path, with its span in the virtual text.
#[derive(Debug)]
struct Segment {
    name: String,
    index: Option<usize>,
    span: SourceSpan,
}

/// The parsed VALUE of an override.
struct Assignment {
    entries: Vec<KdlEntry>,
    /// Span of the whole VALUE text.
    span: SourceSpan,
}

/// Applies every override in order; returns the problems of those that could not be applied.
pub(crate) fn apply(document: &mut KdlDocument, overrides: &[Override], sources: &Sources) -> Vec<Problem> {
    let mut problems = Vec::new();
    for (i, o) in overrides.iter().enumerate() {
        let base = sources.override_base(i);
        let result = parse_path(&o.path, base).and_then(|segments| {
            let value_base = base + o.path.len() + 1;
            let value =
                Assignment { entries: parse_values(&o.value, value_base), span: (value_base, o.value.len()).into() };
            apply_at(document, &ROOT, "", &segments, &value)
        });
        if let Err(p) = result {
            problems.push(p);
        }
    }
    problems
}

fn override_error(message: String, span: SourceSpan, label: &str, help: String) -> Problem {
    Problem::new(ErrorKind::Override, message).label(span, label).help(help)
}

fn parse_path(path: &str, base: usize) -> Result<Vec<Segment>, Problem> {
    let mut segments = Vec::new();
    let mut offset = 0;
    for piece in path.split('.') {
        let span = SourceSpan::from((base + offset, piece.len()));
        segments.push(parse_segment(piece, span)?);
        offset += piece.len() + 1;
    }
    Ok(segments)
}

fn parse_segment(piece: &str, span: SourceSpan) -> Result<Segment, Problem> {
    let bad = |label: &str| {
        override_error(
            format!("invalid `--set` path segment `{piece}`"),
            span,
            label,
            "a path is node names separated by `.`, each optionally followed by `[INDEX]`, e.g. `block[1].velocity`"
                .into(),
        )
    };
    let (name, index) = match piece.split_once('[') {
        None => (piece, None),
        Some((name, rest)) => {
            let digits = rest.strip_suffix(']').ok_or_else(|| bad("expected `]` at the end"))?;
            (name, Some(digits.parse::<usize>().map_err(|_| bad("the index must be a whole number >= 0"))?))
        }
    };
    let valid = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
    if name.is_empty() || !name.chars().all(valid) {
        return Err(bad("expected a node or property name"));
    }
    let name_span = SourceSpan::from((span.offset(), name.len()));
    Ok(Segment { name: name.to_string(), index, span: if index.is_some() { span } else { name_span } })
}

/// Splits VALUE at commas and whitespace outside double quotes; each token is parsed as a KDL
/// value, a token that is not one becoming a string.
fn parse_values(value: &str, base: usize) -> Vec<KdlEntry> {
    tokens(value).into_iter().map(|(start, tok)| value_entry(tok, (base + start, tok.len()).into())).collect()
}

fn tokens(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = None;
    let (mut quoted, mut escaped) = (false, false);
    for (i, c) in text.char_indices() {
        let separator = !quoted && (c == ',' || c.is_whitespace());
        if separator {
            if let Some(s) = start.take() {
                out.push((s, &text[s..i]));
            }
            continue;
        }
        start.get_or_insert(i);
        match c {
            '\\' if quoted => escaped = !escaped,
            '"' if !escaped => quoted = !quoted,
            _ => escaped = false,
        }
    }
    if let Some(s) = start {
        out.push((s, &text[s..]));
    }
    out
}

fn value_entry(tok: &str, span: SourceSpan) -> KdlEntry {
    let parsed = format!("_ {tok}").parse::<KdlDocument>().ok().and_then(|d| {
        let node = d.nodes().first()?;
        let single = d.nodes().len() == 1 && node.entries().len() == 1 && node.children().is_none();
        node.entries().first().filter(|e| single && e.name().is_none() && e.ty().is_none()).cloned()
    });
    let mut entry = parsed.unwrap_or_else(|| {
        let mut e = KdlEntry::new(KdlValue::String(tok.to_string()));
        e.set_format(KdlEntryFormat { value_repr: tok.to_string(), ..Default::default() });
        e
    });
    entry.set_span(span);
    entry
}

fn apply_at(
    document: &mut KdlDocument,
    parent: &Node,
    parent_path: &str,
    segments: &[Segment],
    value: &Assignment,
) -> Result<(), Problem> {
    let Some((seg, rest)) = segments.split_first() else { return Ok(()) };
    let spec = parent.child(&seg.name).ok_or_else(|| unknown_segment(seg, parent, parent_path, rest.is_empty()))?;
    let path = join_path(parent_path, spec.name);
    let node = select(document, parent, spec, seg, &path)?;
    match rest {
        [] => set_args(node, spec, &path, seg, value),
        [last] if last.index.is_none() && spec.prop(&last.name).is_some() => set_prop(node, &path, last, value),
        _ => apply_at(node.ensure_children(), spec, &path, rest, value),
    }
}

fn unknown_segment(seg: &Segment, parent: &Node, parent_path: &str, last: bool) -> Problem {
    let name = seg.name.as_str();
    if parent.prop(name).is_some() {
        return override_error(
            format!("`--set`: property `{name}` of `{parent_path}` cannot be indexed or have children"),
            seg.span,
            "a property",
            format!("write `{parent_path}.{name}=VALUE`"),
        );
    }
    let mut candidates = parent.child_names();
    if last {
        candidates.extend(parent.prop_names());
    }
    let message = if parent_path.is_empty() {
        format!("`--set`: there is no top-level node `{name}`")
    } else {
        format!("`--set`: `{parent_path}` has no {} `{name}`", if last { "property or child" } else { "child" })
    };
    let none = format!("`{parent_path}` has no {}", if last { "properties or children" } else { "children" });
    let help = SCENE.unknown_name_help(name, &candidates, &none);
    override_error(message, seg.span, "unknown name", help)
}

/// The node that a segment names, created when absent and allowed.
fn select<'a>(
    document: &'a mut KdlDocument,
    parent: &Node,
    spec: &Node,
    seg: &Segment,
    path: &str,
) -> Result<&'a mut KdlNode, Problem> {
    let count = document.nodes().iter().filter(|n| n.name().value() == spec.name).count();
    let index = match seg.index {
        None if count > 1 => {
            return Err(override_error(
                format!("`--set`: the scene has {count} `{path}` nodes"),
                seg.span,
                "which one?",
                format!("pick one with `{}[0]` ... `{}[{}]`", spec.name, spec.name, count - 1),
            ))
        }
        None => 0,
        Some(i) if !spec.repeated && i > 0 => {
            return Err(override_error(
                format!("`--set`: `{path}` appears at most once"),
                seg.span,
                "no such node",
                format!("write `{}` without an index", spec.name),
            ))
        }
        Some(i) if i > count => {
            return Err(override_error(
                format!("`--set`: `{}[{i}]` does not exist, the scene has {count} `{path}` nodes", spec.name),
                seg.span,
                "no such node",
                format!("use an index below {count}, or `{}[{count}]` to add one", spec.name),
            ))
        }
        Some(i) => i,
    };
    if index == count {
        create(document, parent, spec, seg);
    }
    let found = document.nodes_mut().iter_mut().filter(|n| n.name().value() == spec.name).nth(index);
    found.ok_or_else(|| {
        Problem::new(ErrorKind::Override, format!("`--set`: cannot create `{path}`")).label(seg.span, "here")
    })
}

fn create(document: &mut KdlDocument, parent: &Node, spec: &Node, seg: &Segment) {
    if parent.exclusive.contains(&spec.name) {
        document.nodes_mut().retain(|n| {
            let name = n.name().value();
            name == spec.name || !parent.exclusive.contains(&name)
        });
    }
    let mut ident = KdlIdentifier::from(spec.name);
    ident.set_span(seg.span);
    let mut node = KdlNode::new(ident);
    node.set_span(seg.span);
    document.nodes_mut().push(node);
}

fn set_args(node: &mut KdlNode, spec: &Node, path: &str, seg: &Segment, value: &Assignment) -> Result<(), Problem> {
    if matches!(spec.args, Args::None) {
        let mut names = spec.prop_names();
        names.extend(spec.child_names());
        return Err(override_error(
            format!("`--set`: `{path}` takes no values"),
            seg.span,
            "has no arguments",
            format!("set one of its properties or children instead: {}", ticked_list(&names)),
        ));
    }
    node.entries_mut().retain(|e| e.name().is_some());
    for (i, entry) in value.entries.iter().enumerate() {
        node.entries_mut().insert(i, entry.clone());
    }
    Ok(())
}

fn set_prop(node: &mut KdlNode, path: &str, seg: &Segment, value: &Assignment) -> Result<(), Problem> {
    let name = seg.name.as_str();
    let entry = match value.entries.as_slice() {
        [entry] => entry,
        [] => {
            return Err(override_error(
                format!("`--set`: no value given for `{name}` of `{path}`"),
                value.span,
                "empty",
                format!("write `{path}.{name}=VALUE`"),
            ))
        }
        [_, second, ..] => {
            return Err(override_error(
                format!("`--set`: property `{name}` of `{path}` takes one value, found {}", value.entries.len()),
                second.span(),
                "unexpected value",
                "properties take a single value; only node arguments take lists".into(),
            ))
        }
    };
    let mut key = KdlIdentifier::from(name);
    key.set_span(seg.span);
    let mut entry = entry.clone();
    let end = entry.span().offset() + entry.span().len();
    entry.set_name(Some(key));
    entry.set_span((seg.span.offset(), end - seg.span.offset()));
    node.entries_mut().retain(|e| e.name().is_none_or(|n| n.value() != name));
    node.entries_mut().push(entry);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_split_at_commas_and_spaces_outside_quotes() {
        let t: Vec<&str> = tokens("1, 2 ,3  \"a, b\" x").into_iter().map(|(_, t)| t).collect();
        assert_eq!(t, ["1", "2", "3", "\"a, b\"", "x"]);
    }

    #[test]
    fn values_are_kdl_values_or_bare_strings() {
        let v: Vec<KdlValue> =
            parse_values("1,-2.5,#true,tait,0.1.2,\"q\"", 0).iter().map(|e| e.value().clone()).collect();
        assert_eq!(
            v,
            [
                KdlValue::Integer(1),
                KdlValue::Float(-2.5),
                KdlValue::Bool(true),
                KdlValue::String("tait".into()),
                KdlValue::String("0.1.2".into()),
                KdlValue::String("q".into()),
            ]
        );
    }

    #[test]
    fn from_str_needs_an_equals_sign() {
        assert!("fluid.spacing".parse::<Override>().is_err());
        assert!("=3".parse::<Override>().is_err());
        let o: Override = " time.cfl = 0.3 ".parse().expect("valid");
        assert_eq!((o.path.as_str(), o.value.as_str()), ("time.cfl", "0.3"));
        assert_eq!(o.to_string(), "time.cfl=0.3");
    }

    #[test]
    fn segments_with_indices() {
        let s = parse_path("probes.water-height[2].at", 10).expect("valid");
        assert_eq!(s[1].name, "water-height");
        assert_eq!(s[1].index, Some(2));
        assert_eq!(s[2].span, SourceSpan::from((10 + 23, 2)));
        assert!(parse_path("block[x].min", 0).is_err());
        assert!(parse_path("fluid..spacing", 0).is_err());
    }
}
