//! The `// expect:` checker of the bad-input suites (tests/scenes/bad, tests/experiments/bad):
//! every file starts with `// expect: LINE:COL TEXT`; loading it must fail with the primary label
//! of the main diagnostic at LINE:COL (1-based) of that file, TEXT in the rendered diagnostic
//! (message, labels or help), and a help text.

use std::path::{Path, PathBuf};

use miette::{Diagnostic, GraphicalReportHandler, GraphicalTheme, Report};

/// A diagnostic as the terminal shows it (no colour, wide lines).
pub fn render(report: &Report) -> String {
    let mut out = String::new();
    GraphicalReportHandler::new_themed(GraphicalTheme::unicode_nocolor())
        .with_width(200)
        .render_report(&mut out, report.as_ref())
        .expect("rendering a diagnostic");
    out
}

/// Source name, line and column (1-based) where the primary label starts.
pub fn primary_location(diagnostic: &dyn Diagnostic) -> Option<(String, usize, usize)> {
    let labels: Vec<_> = diagnostic.labels()?.collect();
    let label = labels.iter().find(|l| l.primary()).or(labels.first())?;
    let contents = diagnostic.source_code()?.read_span(label.inner(), 0, 0).ok()?;
    Some((contents.name().unwrap_or_default().to_string(), contents.line() + 1, contents.column() + 1))
}

/// The `.kdl` files of a folder, sorted.
pub fn kdl_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "kdl"))
        .collect();
    files.sort();
    files
}

/// `(line, column, text)` from the first line `// expect: LINE:COL TEXT`.
fn expectation(path: &Path) -> Result<(usize, usize, String), String> {
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let first = text.lines().next().unwrap_or_default();
    let rest = first.strip_prefix("// expect: ").ok_or("no `// expect:` line")?;
    let (position, message) = rest.split_once(' ').ok_or("expected `LINE:COL TEXT`")?;
    let (line, col) = position.split_once(':').ok_or("expected `LINE:COL`")?;
    let number = |s: &str| s.parse::<usize>().map_err(|e| format!("`{s}`: {e}"));
    Ok((number(line)?, number(col)?, message.to_string()))
}

/// Loads the bad file at `path` with `load` and checks the diagnostic against its expectation.
pub fn check_expected<T>(path: &Path, load: impl Fn(&Path) -> Result<T, Report>) -> Result<(), String> {
    let (line, col, text) = expectation(path)?;
    let report = match load(path) {
        Ok(_) => return Err("loaded without error".into()),
        Err(r) => r,
    };
    let rendered = render(&report);
    let location = primary_location(report.as_ref());
    let wanted = (path.display().to_string(), line, col);
    if location.as_ref() != Some(&wanted) {
        return Err(format!("primary label at {location:?}, expected {wanted:?}\n{rendered}"));
    }
    if !rendered.contains(&format!("{}:{line}:{col}", path.display())) {
        return Err(format!("rendered diagnostic does not show {line}:{col}\n{rendered}"));
    }
    if !rendered.contains(&text) {
        return Err(format!("rendered diagnostic lacks `{text}`\n{rendered}"));
    }
    if report.help().is_none() {
        return Err(format!("no help text\n{rendered}"));
    }
    Ok(())
}

/// Checks every bad file of `dir` (at least `min` of them), failing with all the misses at once.
pub fn check_all_expected<T>(dir: &Path, min: usize, load: impl Fn(&Path) -> Result<T, Report>) {
    let files = kdl_files(dir);
    assert!(files.len() >= min, "only {} bad files in {}", files.len(), dir.display());
    let failures: Vec<String> =
        files.iter().filter_map(|p| check_expected(p, &load).err().map(|e| format!("{}: {e}", p.display()))).collect();
    assert!(
        failures.is_empty(),
        "{} of {} bad files failed:\n\n{}",
        failures.len(),
        files.len(),
        failures.join("\n\n")
    );
}

const REFERENCE_BEGIN: &str = "<!-- BEGIN GENERATED REFERENCE";
const REFERENCE_END: &str = "<!-- END GENERATED REFERENCE -->";

/// The generated reference section of the document at `path` (repository-relative, between the
/// markers) must equal `generated`, the language table's `reference_markdown()`; with the
/// environment variable `update` set, the section is rewritten instead.
pub fn check_generated_reference(path: &str, generated: &str, update: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    let docs = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let begin = docs.find(REFERENCE_BEGIN).expect("reference begin marker");
    let begin = begin + docs[begin..].find('\n').expect("end of marker line") + 1;
    let end = docs.find(REFERENCE_END).expect("reference end marker");
    let generated = format!("\n{generated}");
    if docs[begin..end] == generated {
        return;
    }
    if std::env::var_os(update).is_some() {
        std::fs::write(&path, format!("{}{generated}{}", &docs[..begin], &docs[end..])).expect("writing docs");
        return;
    }
    panic!("{} is out of date with its language table; rerun with {update}=1", path.display());
}
