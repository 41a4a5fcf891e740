//! Diagnostics of the scene and experiment languages: the internal `Problem` and the public
//! [`LangError`].
//!
//! Parsing, `--set` overrides and validation report `Problem`s whose spans are offsets into one
//! virtual text: the file, then each `--set` text after it (see [`Sources`]). Turning a
//! problem into a [`LangError`] resolves every span to its real source, so a label on a value
//! that came from `--set` points into the override text, under the source name `--set`.

use std::sync::Arc;

use miette::{Diagnostic, LabeledSpan, NamedSource, Severity, SourceCode, SourceSpan};

/// What went wrong, as a stable code (`LangError::code`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// The file is not valid KDL v2.
    Syntax,
    /// A node name the schema does not allow there.
    UnknownNode,
    /// A property name the node does not have.
    UnknownProperty,
    /// A word outside a closed set (kernel, face, axis, ...).
    UnknownValue,
    /// A value of the wrong type, or the wrong number of arguments.
    WrongType,
    /// A number outside its allowed range, or not finite.
    OutOfRange,
    /// A required node or property is absent.
    Missing,
    /// A node or property that may appear once appears again.
    Duplicate,
    /// Two settings that exclude each other, or a setting that does not apply.
    Conflict,
    /// Boxes that are empty, outside the tank, overlapping, or a bad periodic axis.
    Geometry,
    /// Too many particles for the machine or for 31-bit particle ids.
    TooLarge,
    /// A `--set` path that names nothing, or a malformed override.
    Override,
    /// The file cannot be read.
    Io,
}

impl ErrorKind {
    pub fn code(self) -> &'static str {
        match self {
            ErrorKind::Syntax => "sph::scene::syntax",
            ErrorKind::UnknownNode => "sph::scene::unknown_node",
            ErrorKind::UnknownProperty => "sph::scene::unknown_property",
            ErrorKind::UnknownValue => "sph::scene::unknown_value",
            ErrorKind::WrongType => "sph::scene::wrong_type",
            ErrorKind::OutOfRange => "sph::scene::out_of_range",
            ErrorKind::Missing => "sph::scene::missing",
            ErrorKind::Duplicate => "sph::scene::duplicate",
            ErrorKind::Conflict => "sph::scene::conflict",
            ErrorKind::Geometry => "sph::scene::geometry",
            ErrorKind::TooLarge => "sph::scene::too_large",
            ErrorKind::Override => "sph::scene::override",
            ErrorKind::Io => "sph::scene::io",
        }
    }
}

/// One problem found in a scene or experiment, with spans in the virtual text of [`Sources`].
#[derive(Debug, Clone)]
pub struct Problem {
    pub kind: ErrorKind,
    pub message: String,
    /// The first label is the primary one.
    pub labels: Vec<(SourceSpan, String)>,
    pub help: Option<String>,
}

impl Problem {
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        Problem { kind, message: message.into(), labels: Vec::new(), help: None }
    }

    pub fn label(mut self, span: SourceSpan, text: impl Into<String>) -> Self {
        self.labels.push((span, text.into()));
        self
    }

    pub fn help(mut self, text: impl Into<String>) -> Self {
        self.help = Some(text.into());
        self
    }
}

/// A scene or experiment diagnostic: message, source with file name, labelled spans, help, and further
/// problems found in the same pass as `related` diagnostics.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct LangError {
    kind: ErrorKind,
    message: String,
    help: Option<String>,
    text: Option<NamedSource<Arc<String>>>,
    labels: Vec<LabeledSpan>,
    related: Vec<LangError>,
    severity: Severity,
}

impl LangError {
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// The message without help or labels.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The other problems reported with this one.
    pub fn others(&self) -> &[LangError] {
        &self.related
    }

    /// An error without a source (e.g. the file cannot be read).
    pub fn bare(kind: ErrorKind, message: String, help: Option<String>) -> Self {
        LangError {
            kind,
            message,
            help,
            text: None,
            labels: Vec::new(),
            related: Vec::new(),
            severity: Severity::Error,
        }
    }
}

impl Diagnostic for LangError {
    fn code<'a>(&'a self) -> Option<Box<dyn std::fmt::Display + 'a>> {
        Some(Box::new(self.kind.code()))
    }

    fn severity(&self) -> Option<Severity> {
        Some(self.severity)
    }

    fn help<'a>(&'a self) -> Option<Box<dyn std::fmt::Display + 'a>> {
        self.help.as_ref().map(|h| Box::new(h) as Box<dyn std::fmt::Display>)
    }

    fn source_code(&self) -> Option<&dyn SourceCode> {
        self.text.as_ref().map(|s| s as &dyn SourceCode)
    }

    fn labels(&self) -> Option<Box<dyn Iterator<Item = LabeledSpan> + '_>> {
        if self.labels.is_empty() {
            None
        } else {
            Some(Box::new(self.labels.iter().cloned()))
        }
    }

    fn related<'a>(&'a self) -> Option<Box<dyn Iterator<Item = &'a dyn Diagnostic> + 'a>> {
        if self.related.is_empty() {
            None
        } else {
            Some(Box::new(self.related.iter().map(|r| r as &dyn Diagnostic)))
        }
    }
}

/// One text that spans can point into.
#[derive(Debug)]
struct Text {
    /// Offset of the text's first byte in the virtual text.
    base: usize,
    name: String,
    text: Arc<String>,
    /// For an override: its text, to mention in labels.
    origin: Option<String>,
}

/// The file followed by each `--set` text (a scene's overrides), as one virtual text for spans.
#[derive(Debug)]
pub struct Sources {
    texts: Vec<Text>,
}

/// The most diagnostics one report shows.
pub const MAX_DIAGNOSTICS: usize = 20;

/// The source name of override texts in diagnostics.
pub const OVERRIDE_SOURCE: &str = "--set";

impl Sources {
    /// The file `text` under `source_name`, then the `--set` texts `overrides` (`path=value`).
    pub fn new(source_name: &str, text: &str, overrides: impl IntoIterator<Item = String>) -> Self {
        let mut texts =
            vec![Text { base: 0, name: source_name.to_string(), text: Arc::new(text.to_string()), origin: None }];
        let mut base = text.len() + 1;
        for t in overrides {
            let len = t.len();
            texts.push(Text { base, name: OVERRIDE_SOURCE.into(), text: Arc::new(t.clone()), origin: Some(t) });
            base += len + 1;
        }
        Sources { texts }
    }

    /// Offset of override `i`'s text (`path=value`) in the virtual text.
    pub fn override_base(&self, i: usize) -> usize {
        self.texts[i + 1].base
    }

    fn text_of(&self, span: SourceSpan) -> &Text {
        self.texts.iter().rev().find(|t| t.base <= span.offset()).unwrap_or(&self.texts[0])
    }

    /// Problems to one report: the first is the main diagnostic, the others are related, up to
    /// [`MAX_DIAGNOSTICS`] in all and then a count of the rest (a file of a thousand stray
    /// tokens reports what a reader can act on, in time linear in the file).
    pub fn report(&self, problems: Vec<Problem>) -> miette::Report {
        let more = problems.len().saturating_sub(MAX_DIAGNOSTICS);
        let mut errors = problems.into_iter().take(MAX_DIAGNOSTICS).map(|p| self.diagnostic(p));
        let mut first = errors
            .next()
            .unwrap_or_else(|| LangError::bare(ErrorKind::Io, "invalid input (no detail available)".into(), None));
        first.related.extend(errors);
        if more > 0 {
            let kind = first.kind;
            first.related.push(LangError {
                severity: Severity::Advice,
                ..LangError::bare(kind, format!("{more} more problems not shown"), Some("fix these first".into()))
            });
        }
        miette::Report::new(first)
    }

    /// Resolves a problem's spans. Labels in another source than the primary one become a
    /// related advice, so that every label is shown against its own text.
    fn diagnostic(&self, p: Problem) -> LangError {
        let Some((primary, _)) = p.labels.first() else {
            return LangError::bare(p.kind, p.message, p.help);
        };
        let home = self.text_of(*primary);
        let (own, foreign): (Vec<_>, Vec<_>) =
            p.labels.into_iter().partition(|(span, _)| std::ptr::eq(self.text_of(*span), home));
        // A value from `--set` is marked as such; an error in a `--set` path is about `--set` anyway.
        let mark = p.kind != ErrorKind::Override;
        let labels = own
            .into_iter()
            .enumerate()
            .map(|(i, (span, text))| self.resolve_label(home, i == 0, mark, span, text))
            .collect();
        let related = foreign
            .into_iter()
            .map(|(span, text)| {
                let t = self.text_of(span);
                LangError {
                    labels: vec![self.resolve_label(t, true, mark, span, text)],
                    text: Some(named(t)),
                    severity: Severity::Advice,
                    ..LangError::bare(p.kind, "related location".into(), None)
                }
            })
            .collect::<Vec<_>>();
        let mut help = p.help;
        if let Some(origin) = home.origin.as_ref().filter(|_| mark) {
            let note = format!("this value comes from `--set {origin}`");
            help = Some(help.map_or(note.clone(), |h| format!("{h}\n{note}")));
        }
        LangError {
            kind: p.kind,
            message: p.message,
            help,
            text: Some(named(home)),
            labels,
            related,
            severity: Severity::Error,
        }
    }

    /// A label in text `t`; with `mark`, a label in a `--set` text says so.
    fn resolve_label(&self, t: &Text, primary: bool, mark: bool, span: SourceSpan, text: String) -> LabeledSpan {
        let offset = (span.offset() - t.base).min(t.text.len());
        let len = span.len().min(t.text.len() - offset);
        let text = if mark && t.origin.is_some() { format!("{text} (from --set)") } else { text };
        if primary {
            LabeledSpan::new_primary_with_span(Some(text), (offset, len))
        } else {
            LabeledSpan::new_with_span(Some(text), (offset, len))
        }
    }

    /// The text of the file itself (not of the overrides).
    pub(super) fn text(&self) -> &str {
        &self.texts[0].text
    }

    /// A KDL syntax error of the file, one diagnostic per parser message.
    pub(super) fn syntax(&self, err: kdl::KdlError) -> miette::Report {
        let problems = err
            .diagnostics
            .into_iter()
            .map(|d| {
                let help = d.help.unwrap_or_else(|| {
                    "scene and experiment files are KDL v2 (https://kdl.dev): booleans are #true/#false, strings are \
                     \"quoted\" or bare words, comments are // and /* */"
                        .into()
                });
                let message = format!("invalid KDL: {}", d.message.unwrap_or_else(|| "syntax error".into()));
                Problem::new(ErrorKind::Syntax, message)
                    .label(d.span, d.label.unwrap_or_else(|| "here".into()))
                    .help(help)
            })
            .collect();
        self.report(problems)
    }
}

fn named(t: &Text) -> NamedSource<Arc<String>> {
    NamedSource::new(t.name.clone(), t.text.clone())
}
