//! Scene files: reading a KDL v2 scene, applying `--set` overrides, validating it into the
//! typed [`Scene`], and summarising it. The language is documented in `docs/scenes.md`.
//!
//! The passes, in order (the first that finds problems stops, reporting all it found):
//! 1. KDL syntax (`kdl` crate), errors passed through with the file name;
//! 2. `--set` overrides applied to the KDL document (`overrides`);
//! 3. the structural check of every node, argument and property against the schema
//!    table (`lang::check`, `schema`);
//! 4. the typed build with defaults and variant checks (`parse`);
//! 5. geometry, periodicity and size (`validate`).
//!
//! Every problem is a miette diagnostic ([`crate::lang::LangError`]) labelled in the file, or in the
//! `--set` text the value came from.

pub mod geometry;
pub mod model;
mod overrides;
mod parse;
pub mod schema;
mod summary;
pub mod validate;

use std::path::Path;

pub use model::*;
pub use overrides::{InvalidOverride, Override};
pub use summary::{check_report, expected_neighbours, summary, warnings, CheckReport};
pub use validate::MAX_PARTICLES;

use crate::lang::{check, read_limited, Problem, Sources};
use schema::SCENE;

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

/// Parses scene `text`: `name_hint` names the scene when it has no `scene` node, and
/// `source_name` is the file name shown in diagnostics.
pub fn parse_str(
    name_hint: &str,
    source_name: &str,
    text: &str,
    overrides: &[Override],
) -> Result<Scene, miette::Report> {
    let sources = Sources::new(source_name, text, overrides.iter().map(Override::to_string));
    let mut document = sources.document()?;
    stop_on(&sources, overrides::apply(&mut document, overrides, &sources))?;
    stop_on(&sources, check::check(&SCENE, &document))?;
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
