//! Small read helpers over `kdl` documents shared by the scene passes: finding nodes,
//! splitting entries into arguments and properties, spans of values, value type names.

use kdl::{KdlDocument, KdlEntry, KdlNode, KdlValue};
use miette::SourceSpan;

/// The child nodes of an optional document (empty when absent).
pub fn nodes(doc: Option<&KdlDocument>) -> &[KdlNode] {
    doc.map_or(&[], |d| d.nodes())
}

/// The first node named `name`.
pub fn find<'a>(doc: Option<&'a KdlDocument>, name: &str) -> Option<&'a KdlNode> {
    nodes(doc).iter().find(|n| n.name().value() == name)
}

/// All nodes named `name`, in document order.
pub fn find_all<'a>(doc: Option<&'a KdlDocument>, name: &'a str) -> impl Iterator<Item = &'a KdlNode> + 'a {
    nodes(doc).iter().filter(move |n| n.name().value() == name)
}

/// The arguments (entries without a name) of a node.
pub fn args(node: &KdlNode) -> Vec<&KdlEntry> {
    node.entries().iter().filter(|e| e.name().is_none()).collect()
}

/// The last property named `name` of a node.
pub fn prop<'a>(node: &'a KdlNode, name: &str) -> Option<&'a KdlEntry> {
    node.entries().iter().rev().find(|e| e.name().is_some_and(|n| n.value() == name))
}

/// The span of a node's name, where node labels go.
pub fn name_span(node: &KdlNode) -> SourceSpan {
    node.name().span()
}

/// The span of an entry's value (without `name=`); the whole entry when unknown.
pub fn value_span(entry: &KdlEntry) -> SourceSpan {
    let span = entry.span();
    match entry.format() {
        Some(f) if !f.value_repr.is_empty() && f.value_repr.len() <= span.len() => {
            (span.offset() + span.len() - f.value_repr.len(), f.value_repr.len()).into()
        }
        _ => span,
    }
}

/// A number as f64 (integers converted), `None` for other types.
pub fn number(value: &KdlValue) -> Option<f64> {
    match value {
        KdlValue::Integer(i) => Some(*i as f64),
        KdlValue::Float(f) => Some(*f),
        _ => None,
    }
}

/// The type of a value in words, for messages: "a string \"abc\"", "the integer 3".
pub fn describe(value: &KdlValue) -> String {
    match value {
        KdlValue::String(s) => format!("the string \"{s}\""),
        KdlValue::Integer(i) => format!("the integer {i}"),
        KdlValue::Float(f) => format!("the number {}", KdlValue::Float(*f)),
        KdlValue::Bool(b) => format!("the boolean #{b}"),
        KdlValue::Null => "#null".into(),
    }
}

/// A computed number for messages: at most 6 significant digits, shortest form
/// (`0.0522`, not `0.052199999999999996`).
pub fn num(x: f64) -> String {
    let rounded: f64 = format!("{x:.5e}").parse().unwrap_or(x);
    format!("{rounded}")
}

/// `x` rounded up to two significant digits, for suggested values.
pub fn round_up(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return x;
    }
    let exponent = x.log10().floor() as i32 - 1;
    if exponent < 0 {
        let scale = 10f64.powi(-exponent);
        (x * scale).ceil() / scale
    } else {
        let scale = 10f64.powi(exponent);
        (x / scale).ceil() * scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_for_messages() {
        assert_eq!(num(3.0 * 0.0174), "0.0522");
        assert_eq!(num(0.1 - 0.095), "0.005");
        assert_eq!(num(12.0), "12");
        assert_eq!(round_up(0.003_891), 0.0039);
        assert_eq!(round_up(1347.0), 1400.0);
    }
}
