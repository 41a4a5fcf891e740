//! What produced a run: the sph version, the git commit and features baked in at build time
//! (build.rs; git is never asked at run time), and the SHA-256 of the scene text.

use sha2::{Digest, Sha256};

/// The crate version.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// `sph --version`: "0.1.0 (commit 0123456789ab, features: mpi)".
pub const LONG_VERSION: &str = env!("SPH_LONG_VERSION");

/// The commit the binary was built from (`-dirty` when its code differed from it, "unknown"
/// when built outside a checkout); `SPH_GIT_COMMIT` at run time names it instead (a binary run
/// from a copy of the tree whose history is elsewhere).
pub fn commit() -> String {
    std::env::var("SPH_GIT_COMMIT").ok().filter(|c| !c.is_empty()).unwrap_or_else(|| env!("SPH_BUILD_COMMIT").into())
}

/// The cargo features the binary was built with (e.g. `mpi`).
pub fn features() -> Vec<String> {
    env!("SPH_BUILD_FEATURES").split(',').filter(|f| !f.is_empty()).map(String::from).collect()
}

/// The SHA-256 of `bytes`, as 64 lowercase hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Now in UTC, ISO 8601 (`2026-12-12T09:50:00Z`).
pub fn now_utc() -> String {
    chrono::Utc::now().format("%Y-%m-%dT%H:%M:%SZ").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_known_texts() {
        assert_eq!(sha256_hex(b""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    }

    #[test]
    fn the_long_version_names_version_commit_and_features() {
        assert!(LONG_VERSION.starts_with(VERSION), "{LONG_VERSION}");
        assert!(LONG_VERSION.contains(env!("SPH_BUILD_COMMIT")), "{LONG_VERSION}");
        assert_eq!(features().contains(&"mpi".to_string()), cfg!(feature = "mpi"));
    }
}
