//! Input limits checked before the KDL parser sees a file: its size, and the nesting of `{ }`
//! blocks, found by one linear scan that knows KDL v2's strings and comments. The `kdl` crate
//! parses children blocks by recursion (a file of `a{` nested ~1300 deep overflows the stack)
//! and its error recovery is slow on long runs of unclosed blocks; scenes and experiments nest
//! a few levels and are a few kilobytes, so the limits are far from any real file.

use miette::SourceSpan;

use std::path::Path;

use super::diagnostic::{ErrorKind, LangError, Problem, Sources};

/// The largest scene or experiment file read (bytes).
pub const MAX_BYTES: usize = 1 << 20;
/// The deepest nesting of children blocks.
pub const MAX_DEPTH: usize = 64;
/// The most `{`, `/*` and `/-` a file may hold in all, wherever they are. The parser recurses on
/// each of them, and its error recovery does not always see strings and comments where the
/// scan below does, so this bounds its depth whatever it makes of the file; with at most ~6 kB
/// of stack per level (measured: ~1300 levels overflow 8 MiB), [`PARSER_STACK`] holds it.
pub const MAX_OPENERS: usize = 8192;
/// The stack of the thread that runs the KDL parser.
pub const PARSER_STACK: usize = 64 << 20;

/// The limit problems of `text` (empty when it is within them): too large, a block nested
/// deeper than [`MAX_DEPTH`], a `}` without its `{`, a `{` never closed.
pub(crate) fn check(text: &str) -> Vec<Problem> {
    if text.len() > MAX_BYTES {
        return vec![Problem::new(
            ErrorKind::Syntax,
            format!("the file is {} bytes, more than the {MAX_BYTES} a scene or experiment may have", text.len()),
        )
        .help("scene and experiment files describe geometry and parameters, not particle data")];
    }
    let openers = text.as_bytes().windows(2).filter(|w| matches!(w, [b'/', b'*' | b'-'])).count()
        + text.bytes().filter(|&c| c == b'{').count();
    if openers > MAX_OPENERS {
        return vec![Problem::new(
            ErrorKind::Syntax,
            format!("the file has {openers} `{{`, `/*` and `/-`, more than the {MAX_OPENERS} a scene or experiment may have"),
        )
        .help("scene and experiment files nest a few blocks; look for text pasted by mistake")];
    }
    let mut open: Vec<usize> = Vec::new();
    let mut problem = None;
    let deep = scan(text, |at, brace| {
        if brace == b'{' {
            open.push(at);
            if open.len() > MAX_DEPTH {
                problem = Some(
                    Problem::new(ErrorKind::Syntax, format!("blocks are nested more than {MAX_DEPTH} deep"))
                        .label(span(at), format!("level {}", open.len()))
                        .help("a scene nests a few levels (scene > fluid > block); look for a missing `}`"),
                );
            }
        } else if open.pop().is_none() {
            problem = Some(
                Problem::new(ErrorKind::Syntax, "invalid KDL: this `}` closes no block")
                    .label(span(at), "no `{` before it is open")
                    .help("remove it, or add the `{` it belongs to"),
            );
        }
        problem.is_none()
    });
    if let Some((at, what)) = deep {
        let (message, help) = match what {
            Deep::Comment => (
                format!("`/* */` comments are nested more than {MAX_DEPTH} deep"),
                "every `/*` opens a comment inside the one it is in; close them with `*/`",
            ),
            Deep::Slashdash => (
                format!("more than {MAX_DEPTH} `/-` in a row"),
                "one `/-` comments out the node, argument or block after it",
            ),
        };
        return vec![Problem::new(ErrorKind::Syntax, message)
            .label(span(at), format!("number {}", MAX_DEPTH + 1))
            .help(help)];
    }
    if let (None, Some(&at)) = (&problem, open.first()) {
        problem = Some(
            Problem::new(ErrorKind::Syntax, "invalid KDL: this `{` is never closed")
                .label(span(at), "opened here")
                .help("add the matching `}`"),
        );
    }
    problem.into_iter().collect()
}

/// The text of a scene or experiment file (`what`), refused before reading when it is larger
/// than [`MAX_BYTES`].
pub fn read_limited(path: &Path, what: &str) -> Result<String, miette::Report> {
    let too_large = std::fs::metadata(path).map(|m| m.len() > MAX_BYTES as u64).unwrap_or(false);
    if too_large {
        return Err(miette::Report::new(LangError::bare(
            ErrorKind::Syntax,
            format!("{what} file `{}` is larger than {} bytes", path.display(), MAX_BYTES),
            Some(format!("a {what} file describes geometry and parameters, not particle data")),
        )));
    }
    std::fs::read_to_string(path).map_err(|e| {
        miette::Report::new(LangError::bare(
            ErrorKind::Io,
            format!("cannot read {what} file `{}`: {e}", path.display()),
            Some(format!("check the path of the {what} file")),
        ))
    })
}

/// Runs the KDL parser `parse` on a thread with a [`PARSER_STACK`] stack (its recursion is
/// bounded by [`MAX_OPENERS`], not by the caller's stack, which may be a 2 MiB worker's).
pub(crate) fn with_parser_stack<T: Send>(parse: impl FnOnce() -> T + Send) -> std::io::Result<T> {
    std::thread::scope(|scope| {
        let parser = std::thread::Builder::new()
            .name("kdl-parser".into())
            .stack_size(PARSER_STACK)
            .spawn_scoped(scope, parse)?;
        Ok(parser.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
    })
}

fn span(at: usize) -> SourceSpan {
    (at, 1).into()
}

/// What the parser recurses on besides blocks.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Deep {
    /// `/*` inside `/*`.
    Comment,
    /// `/-` after `/-`.
    Slashdash,
}

/// Calls `brace(offset, b'{' | b'}')` for every brace outside strings and comments, in order,
/// until it returns false. Strings: `"…"` (with `\` escapes), `"""…"""`, raw `#"…"#` and
/// `#"""…"""#` with any number of `#`; comments: `//` to the end of the line, `/* */` nested.
/// The parser recurses on nested comments and chained `/-` too: the first one past
/// [`MAX_DEPTH`] ends the scan and is returned.
fn scan(text: &str, mut brace: impl FnMut(usize, u8) -> bool) -> Option<(usize, Deep)> {
    let b = text.as_bytes();
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'{' | b'}' => {
                if !brace(i, b[i]) {
                    return None;
                }
                i += 1;
            }
            b'/' if b.get(i + 1) == Some(&b'-') => {
                let mut chained = 0;
                while b[i..].starts_with(b"/-") {
                    chained += 1;
                    if chained > MAX_DEPTH {
                        return Some((i, Deep::Slashdash));
                    }
                    i += 2;
                    i += b[i..].iter().take_while(|c| c.is_ascii_whitespace()).count();
                }
            }
            b'/' if b.get(i + 1) == Some(&b'/') => {
                i = b[i..].iter().position(|&c| c == b'\n').map_or(b.len(), |n| i + n);
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                let mut depth = 0usize;
                while i < b.len() {
                    if b[i..].starts_with(b"/*") {
                        depth += 1;
                        if depth > MAX_DEPTH {
                            return Some((i, Deep::Comment));
                        }
                        i += 2;
                    } else if b[i..].starts_with(b"*/") {
                        depth -= 1;
                        i += 2;
                        if depth == 0 {
                            break;
                        }
                    } else {
                        i += 1;
                    }
                }
            }
            b'"' => i = string_end(b, i, 0),
            b'#' => {
                let hashes = b[i..].iter().take_while(|&&c| c == b'#').count();
                i = if b.get(i + hashes) == Some(&b'"') { string_end(b, i + hashes, hashes) } else { i + hashes };
            }
            _ => i += 1,
        }
    }
    None
}

/// The offset after the string whose opening quote is at `start`: raw (no escapes) when
/// `hashes > 0`, closed by the same quotes followed by as many `#`.
fn string_end(b: &[u8], start: usize, hashes: usize) -> usize {
    let quotes = if b[start..].starts_with(b"\"\"\"") { 3 } else { 1 };
    let mut i = start + quotes;
    while i < b.len() {
        if hashes == 0 && b[i] == b'\\' {
            i += 2;
        } else if b[i..].starts_with(&b"\"\"\""[..quotes])
            && b[i + quotes..].iter().take(hashes).filter(|&&c| c == b'#').count() == hashes
        {
            return i + quotes + hashes;
        } else {
            i += 1;
        }
    }
    b.len()
}

impl Sources {
    /// The file's KDL document, parsed once it is within the input limits (`limits`); a file
    /// past them, or one with syntax errors, is a report.
    pub fn document(&self) -> Result<kdl::KdlDocument, miette::Report> {
        let text = self.text();
        let problems = check(text);
        if !problems.is_empty() {
            return Err(self.report(problems));
        }
        match with_parser_stack(|| kdl::KdlDocument::parse_v2(text)) {
            Ok(parsed) => parsed.map_err(|e| self.syntax(e)),
            Err(e) => Err(miette::Report::new(LangError::bare(
                ErrorKind::Io,
                format!("cannot start the KDL parser's thread ({} MiB of stack): {e}", PARSER_STACK >> 20),
                Some("the process is short of memory or threads".into()),
            ))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn messages(text: &str) -> Vec<String> {
        check(text).into_iter().map(|p| p.message).collect()
    }

    #[test]
    fn braces_in_strings_and_comments_do_not_count() {
        let text =
            "a \"{\" b=\"\\\"}\" { c #\"}\"# d #\"\"\"\n}\n\"\"\"# }\n// }\n/* { /* } */ { */ e \"\"\"\n{\n\"\"\"\n";
        assert!(check(text).is_empty(), "{:?}", messages(text));
    }

    #[test]
    fn unbalanced_and_deep_blocks_are_located() {
        let stray = check("a { }\n}\n");
        assert_eq!(stray.len(), 1);
        assert_eq!(stray[0].labels[0].0.offset(), 6);
        let unclosed = check("a {\n b {\n }\n");
        assert_eq!(unclosed[0].labels[0].0.offset(), 2);
        assert!(check(&format!("{}{}", "a {".repeat(MAX_DEPTH), "}".repeat(MAX_DEPTH))).is_empty());
        let deep = check(&"a {".repeat(MAX_DEPTH + 1));
        assert_eq!(deep[0].labels[0].0.offset(), 3 * MAX_DEPTH + 2);
        assert!(messages(&"a {".repeat(50_000))[0].contains("more than the 8192"));
        let comments = format!("a\n{}", "/*".repeat(MAX_DEPTH + 1));
        assert_eq!(check(&comments)[0].labels[0].0.offset(), 2 + 2 * MAX_DEPTH);
        assert!(check(&format!("{}{}", "/*".repeat(MAX_DEPTH), "*/".repeat(MAX_DEPTH))).is_empty());
        let slashdashes = format!("a\n{}b", "/- ".repeat(MAX_DEPTH + 1));
        assert_eq!(check(&slashdashes)[0].labels[0].0.offset(), 2 + 3 * MAX_DEPTH);
        assert!(check(&format!("{}b", "/- ".repeat(MAX_DEPTH))).is_empty());
    }

    #[test]
    fn openers_are_counted_wherever_they_are() {
        let inside_a_string = format!("a \"{}\"", "/*".repeat(MAX_OPENERS + 1));
        assert!(messages(&inside_a_string)[0].contains("`{`, `/*` and `/-`"));
        let closed = "a { }\n".repeat(MAX_OPENERS);
        assert!(check(&closed).is_empty());
    }

    #[test]
    fn size_is_limited() {
        let big = format!("// {}\n", "x".repeat(MAX_BYTES));
        assert!(messages(&big)[0].contains("bytes"));
    }
}
