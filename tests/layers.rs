//! The layers the compiler holds: the pure crates (the leaf vocabulary, the learning core and the
//! virtual brick) depend on no I/O crate, directly or through another crate of this workspace.
//! Clippy holds the rest of "pure" (their clippy.toml refuses a clock read or a sleep).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Crates that do I/O or own a runtime: none may be under a pure crate.
const IO_CRATES: &[&str] = &[
    "tokio",
    "crossterm",
    "serialport",
    "rusb",
    "notify",
    "axum",
    "hyper",
    "nix",
    "libc",
    "signal-hook",
    "tempfile",
    "directories",
    "indicatif",
    "nxt-learn",
];

/// The pure crates, by manifest directory under the workspace root.
const PURE: &[&str] = &[
    "crates/nxt-common",
    "crates/nxt-core",
    "crates/nxt-sim",
    "protocol",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The normal (not dev-) dependencies of the crate in `dir`: (name, path if a workspace crate).
fn dependencies(dir: &Path) -> Vec<(String, Option<PathBuf>)> {
    let path = dir.join("Cargo.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let manifest: toml::Table = text
        .parse()
        .unwrap_or_else(|e| panic!("{} is not TOML: {e}", path.display()));
    let mut out = Vec::new();
    let mut tables = vec![manifest.get("dependencies")];
    if let Some(targets) = manifest.get("target").and_then(|t| t.as_table()) {
        tables.extend(targets.values().map(|t| t.get("dependencies")));
    }
    for deps in tables.into_iter().flatten().filter_map(|d| d.as_table()) {
        for (name, spec) in deps {
            let path = spec
                .get("path")
                .and_then(|p| p.as_str())
                .map(|p| dir.join(p));
            out.push((name.clone(), path));
        }
    }
    out
}

#[test]
fn the_pure_crates_depend_on_no_io_crate() {
    for pure in PURE {
        let mut seen = BTreeSet::new();
        let mut todo = vec![root().join(pure)];
        while let Some(dir) = todo.pop() {
            for (name, path) in dependencies(&dir) {
                assert!(
                    !IO_CRATES.contains(&name.as_str()),
                    "{pure} depends on {name} (through {})",
                    dir.display()
                );
                if let Some(p) = path {
                    if seen.insert(p.clone()) {
                        todo.push(p);
                    }
                }
            }
        }
    }
}

/// The check itself sees a dependency: nxt-learn, which is not pure, has the I/O crates.
#[test]
fn the_layer_check_sees_the_io_crates_of_the_library() {
    let names: BTreeSet<String> = dependencies(&root()).into_iter().map(|(n, _)| n).collect();
    for io in ["tokio", "crossterm", "serialport", "rusb", "notify", "axum"] {
        assert!(
            names.contains(io),
            "nxt-learn's manifest has no {io}: {names:?}"
        );
    }
}

/// Clippy's half of "pure": each pure crate's own clippy.toml (clippy reads the nearest one
/// only) refuses a clock read and a sleep. Removing a line from one fails here.
#[test]
fn every_pure_crate_refuses_a_clock_read_and_a_sleep() {
    for pure in PURE.iter().filter(|p| p.starts_with("crates/")) {
        let path = root().join(pure).join("clippy.toml");
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let config: toml::Table = text
            .parse()
            .unwrap_or_else(|e| panic!("{} is not TOML: {e}", path.display()));
        let refused: BTreeSet<&str> = config
            .get("disallowed-methods")
            .and_then(|m| m.as_array())
            .into_iter()
            .flatten()
            .filter_map(|m| m.get("path").and_then(|p| p.as_str()))
            .collect();
        for method in [
            "std::time::Instant::now",
            "std::time::SystemTime::now",
            "std::thread::sleep",
        ] {
            assert!(
                refused.contains(method),
                "{} does not refuse {method}: {refused:?}",
                path.display()
            );
        }
    }
}
