//! Typed reads of a document that `lang::check` has passed: a property's value, or its
//! language's default when omitted. The check has typed every value already, so a read never
//! fails; a default of the wrong kind is a bug of the table (`Omitted::real` etc. panic).

use kdl::{KdlEntry, KdlNode, KdlValue};

use super::doc;
use super::schema::Language;

/// Property `name` of `node` as a number.
pub fn real(node: &KdlNode, name: &str) -> Option<f64> {
    doc::prop(node, name).and_then(|e| doc::number(e.value()))
}

/// Property `name` of `node` as a whole number (an integer, or a number that is one).
pub fn int(node: &KdlNode, name: &str) -> Option<u64> {
    doc::prop(node, name).and_then(|e| whole(e.value()))
}

/// A value as a whole number: an integer >= 0, or a float that is one (`1e6`).
pub fn whole(value: &KdlValue) -> Option<u64> {
    match value {
        KdlValue::Integer(i) => u64::try_from(*i).ok(),
        KdlValue::Float(f) if f.fract() == 0.0 && *f >= 0.0 && *f < 9e18 => Some(*f as u64),
        _ => None,
    }
}

/// Property `name` of `node` as a string.
pub fn text<'a>(node: &'a KdlNode, name: &str) -> Option<&'a str> {
    doc::prop(node, name).and_then(|e| e.value().as_string())
}

/// The first argument of `node`.
pub fn first_arg(node: &KdlNode) -> Option<&KdlEntry> {
    doc::args(node).into_iter().next()
}

impl Language {
    /// Property `name` of `node` (the table's node at `path`), or the table's default for it.
    pub fn real(&self, node: Option<&KdlNode>, path: &str, name: &str) -> f64 {
        node.and_then(|n| real(n, name)).unwrap_or_else(|| self.default_of(path, name).real())
    }

    /// [`Language::real`] for a whole-number property.
    pub fn int(&self, node: Option<&KdlNode>, path: &str, name: &str) -> u64 {
        node.and_then(|n| int(n, name)).unwrap_or_else(|| self.default_of(path, name).int())
    }

    /// [`Language::int`] saturated to u32.
    pub fn count(&self, node: Option<&KdlNode>, path: &str, name: &str) -> u32 {
        u32::try_from(self.int(node, path, name)).unwrap_or(u32::MAX)
    }

    /// [`Language::real`] for a boolean property.
    pub fn flag(&self, node: Option<&KdlNode>, path: &str, name: &str) -> bool {
        node.and_then(|n| doc::prop(n, name))
            .and_then(|e| e.value().as_bool())
            .unwrap_or_else(|| self.default_of(path, name).bool())
    }

    /// [`Language::real`] for a word of a closed set.
    pub fn word<'a>(&self, node: Option<&'a KdlNode>, path: &str, name: &str) -> &'a str {
        node.and_then(|n| text(n, name)).unwrap_or_else(|| self.default_of(path, name).word())
    }

    /// The first argument of `node` (the table's node at `path`) as a word, or the table's
    /// default.
    pub fn arg_word<'a>(&self, node: Option<&'a KdlNode>, path: &str) -> &'a str {
        node.and_then(first_arg)
            .and_then(|e| e.value().as_string())
            .unwrap_or_else(|| self.node_at(path).default.word())
    }
}
