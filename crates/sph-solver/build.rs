//! Bakes in what the binary was built from: the git commit (`-dirty` when the code differs from
//! it), "unknown" outside a checkout, or `SPH_GIT_COMMIT` when set (a build from a copy of the
//! tree). The run never asks git: a binary copied elsewhere keeps saying what it is.

use std::path::Path;
use std::process::Command;

/// What goes into the binary, relative to the repository root (two folders above this crate):
/// changes here make a build dirty.
const CODE: [&str; 6] = ["src", "crates", "kernels", "assets", "Cargo.toml", "Cargo.lock"];

fn git(dir: &Path, args: &[&str]) -> Option<String> {
    // --no-optional-locks: `status` must not refresh the index, whose change would rerun this.
    let out = Command::new("git").arg("-C").arg(dir).arg("--no-optional-locks").args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let root = Path::new(&manifest).join("../..");
    let root = root.as_path();
    println!("cargo:rerun-if-env-changed=SPH_GIT_COMMIT");
    for path in CODE {
        println!("cargo:rerun-if-changed={}", root.join(path).display());
    }
    let commit = match std::env::var("SPH_GIT_COMMIT").ok().filter(|c| !c.is_empty()) {
        Some(c) => c,
        None => match git(root, &["rev-parse", "--short=12", "HEAD"]) {
            Some(c) => {
                // HEAD, the branch it names and the index say when the commit or the dirty flag
                // may have changed.
                let mut watched = vec!["HEAD".to_string(), "index".to_string(), "packed-refs".to_string()];
                watched.extend(git(root, &["symbolic-ref", "-q", "HEAD"]));
                for name in watched {
                    if let Some(path) = git(root, &["rev-parse", "--path-format=absolute", "--git-path", &name]) {
                        println!("cargo:rerun-if-changed={path}");
                    }
                }
                let mut status = vec!["status", "--porcelain", "--untracked-files=no", "--"];
                status.extend(CODE);
                match git(root, &status) {
                    Some(s) if !s.is_empty() => format!("{c}-dirty"),
                    _ => c,
                }
            }
            None => "unknown".to_string(),
        },
    };
    let features: Vec<String> = std::env::vars()
        .filter_map(|(k, _)| k.strip_prefix("CARGO_FEATURE_").map(|f| f.to_lowercase().replace('_', "-")))
        .filter(|f| f != "default")
        .collect();
    let features = features.join(",");
    println!("cargo:rustc-env=SPH_BUILD_COMMIT={commit}");
    println!("cargo:rustc-env=SPH_BUILD_FEATURES={features}");
    let listed = if features.is_empty() { "none" } else { features.as_str() };
    println!(
        "cargo:rustc-env=SPH_LONG_VERSION={} (commit {commit}, features: {listed})",
        std::env::var("CARGO_PKG_VERSION").expect("cargo sets CARGO_PKG_VERSION")
    );
}
