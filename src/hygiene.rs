//! Checks of the source tree itself: lint allowances that would hide a defect, and
//! dependencies nothing uses.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The text of every `.rs` file under the crate's `dirs`, with its path.
fn sources(dirs: &[&str]) -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for d in dirs {
        rust_files(&root.join(d), &mut files);
    }
    files
        .into_iter()
        .filter_map(|p| std::fs::read_to_string(&p).ok().map(|s| (p, s)))
        .collect()
}

/// The service crate's and the core crate's manifests.
const MANIFEST: &str = include_str!("../Cargo.toml");
const CORE_MANIFEST: &str = include_str!("../crates/rockstudy-core/Cargo.toml");

/// The names of the entries of `[section]` in a Cargo.toml (`name = ...` lines).
fn manifest_entries(manifest: &str, section: &str) -> Vec<String> {
    let header = format!("[{section}]");
    let mut names = Vec::new();
    let mut inside = false;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            inside = line == header;
        } else if inside {
            if let Some((name, _)) = line.split_once('=') {
                let name = name.trim();
                if !name.is_empty() && !name.starts_with('#') {
                    names.push(name.to_string());
                }
            }
        }
    }
    names
}

/// A catch-all arm under an allowance of the `unreachable_patterns` lint turns off the
/// exhaustiveness check of a match: a new variant would silently take the fallback.
#[test]
fn no_match_silences_its_exhaustiveness_check() {
    let needle = ["allow(", "unreachable_patterns)"].concat();
    let offenders: Vec<String> = sources(&["src", "crates/rockstudy-core/src", "tests", "benches"])
        .into_iter()
        .filter(|(_, text)| text.contains(&needle))
        .map(|(p, _)| p.display().to_string())
        .collect();
    assert!(offenders.is_empty(), "{needle} in {offenders:?}");
}

/// Every dependency of both crates is named somewhere in that crate's code (as
/// `crate_name::` or `use crate_name`).
#[test]
fn every_dependency_is_used() {
    let text =
        |dirs: &[&str]| -> String { sources(dirs).into_iter().map(|(_, text)| text).collect() };
    let used = |text: &str, name: &str| {
        let ident = name.replace('-', "_");
        text.contains(&format!("{ident}::")) || text.contains(&format!("use {ident}"))
    };
    let mut unused = Vec::new();
    for (manifest, code, dev) in [
        (MANIFEST, text(&["src"]), text(&["src", "tests", "benches"])),
        (
            CORE_MANIFEST,
            text(&["crates/rockstudy-core/src"]),
            text(&["crates/rockstudy-core/src"]),
        ),
    ] {
        unused.extend(
            manifest_entries(manifest, "dependencies")
                .into_iter()
                .filter(|n| !used(&code, n)),
        );
        unused.extend(
            manifest_entries(manifest, "dev-dependencies")
                .into_iter()
                .filter(|n| !used(&dev, n)),
        );
    }
    assert!(unused.is_empty(), "unused dependencies: {unused:?}");
}
