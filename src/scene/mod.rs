//! Scene files: reading a KDL v2 scene, applying `--set` overrides, validating it into the
//! typed [`Scene`], and summarising it. The language is documented in `docs/scenes.md`.
//!
//! The passes, in order (the first that finds problems stops, reporting all it found):
//! 1. KDL syntax (`kdl` crate), errors passed through with the file name;
//! 2. `--set` overrides applied to the KDL document (`overrides`);
//! 3. the structural check of every node, argument and property against the schema
//!    table (`check`, `schema`);
//! 4. the typed build with defaults and variant checks (`parse`);
//! 5. geometry, periodicity and size (`validate`).
//!
//! Every problem is a miette diagnostic ([`SceneError`]) labelled in the file, or in the
//! `--set` text the value came from.

mod check;
pub(crate) mod doc;
pub(crate) mod error;
pub mod geometry;
pub mod limits;
pub mod model;
mod overrides;
mod parse;
pub mod schema;
mod summary;
pub mod validate;

use std::path::Path;

pub use error::{ErrorKind, SceneError};
pub use model::*;
pub use overrides::{InvalidOverride, Override};
pub use summary::{check_report, expected_neighbours, summary, warnings, CheckReport};
pub(crate) use validate::bytes;
pub use validate::{mem_available, BYTES_PER_PARTICLE, HOST_BYTES_PER_PARTICLE, MAX_PARTICLES};

use error::{Problem, Sources};

/// Reads, parses, applies overrides and validates the scene file at `path`. The scene is
/// named by its `scene` node, else by the file stem.
pub fn load(path: &Path, overrides: &[Override]) -> Result<Scene, miette::Report> {
    load_with_text(path, overrides).map(|(scene, _)| scene)
}

/// [`load`], also returning the text that was read (what the run hashes and copies).
pub fn load_with_text(path: &Path, overrides: &[Override]) -> Result<(Scene, String), miette::Report> {
    let text = read_limited(path, "scene")?;
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    parse_str(&stem, &path.display().to_string(), &text, overrides).map(|scene| (scene, text))
}

/// The text of a scene or experiment file (`what`), refused before reading when it is larger
/// than [`limits::MAX_BYTES`].
pub(crate) fn read_limited(path: &Path, what: &str) -> Result<String, miette::Report> {
    let too_large = std::fs::metadata(path).map(|m| m.len() > limits::MAX_BYTES as u64).unwrap_or(false);
    if too_large {
        return Err(miette::Report::new(SceneError::bare(
            ErrorKind::Syntax,
            format!("{what} file `{}` is larger than {} bytes", path.display(), limits::MAX_BYTES),
            Some(format!("a {what} file describes geometry and parameters, not particle data")),
        )));
    }
    std::fs::read_to_string(path).map_err(|e| {
        miette::Report::new(SceneError::bare(
            ErrorKind::Io,
            format!("cannot read {what} file `{}`: {e}", path.display()),
            Some(format!("check the path of the {what} file")),
        ))
    })
}

/// Parses scene `text`: `name_hint` names the scene when it has no `scene` node, and
/// `source_name` is the file name shown in diagnostics.
pub fn parse_str(
    name_hint: &str,
    source_name: &str,
    text: &str,
    overrides: &[Override],
) -> Result<Scene, miette::Report> {
    let sources = Sources::new(source_name, text, overrides);
    let mut document = sources.document()?;
    stop_on(&sources, overrides::apply(&mut document, overrides, &sources))?;
    stop_on(&sources, check::check(&document))?;
    let (scene, spans) = parse::build(&document, name_hint, text.len()).map_err(|p| sources.report(p))?;
    stop_on(&sources, validate::validate(&scene, &spans))?;
    Ok(scene)
}

fn stop_on(sources: &Sources, problems: Vec<Problem>) -> Result<(), miette::Report> {
    if problems.is_empty() {
        Ok(())
    } else {
        Err(sources.report(problems))
    }
}
