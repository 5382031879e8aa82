//! The folder layout shows the layers (docs/architecture.md, "Layers"), and the dependencies
//! keep to them: every crate under `crates/core` builds without IPC, OS plumbing or files —
//! no iceoryx2, no libc, no crate of `crates/io` or `crates/processes` — as `cargo tree` sees
//! its normal dependencies.

use std::path::Path;
use std::process::Command;
use torqueloop_system_tests::workspace_root;

/// The package names of the crates under `dir` (each `dir/*/Cargo.toml`'s `name`).
fn packages_under(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| {
            let manifest = std::fs::read_to_string(e.ok()?.path().join("Cargo.toml")).ok()?;
            let line = manifest.lines().find(|l| l.starts_with("name = "))?;
            Some(
                line.trim_start_matches("name = ")
                    .trim_matches('"')
                    .to_owned(),
            )
        })
        .collect();
    names.sort();
    names
}

#[test]
fn the_core_crates_depend_on_no_ipc_os_or_io_crate() {
    let root = workspace_root();
    let core = packages_under(&root.join("crates/core"));
    assert!(
        core.len() >= 6 && core.iter().any(|c| c == "torqueloop-cycle"),
        "{core:?}"
    );
    let mut outer = packages_under(&root.join("crates/io"));
    outer.extend(packages_under(&root.join("crates/processes")));
    assert!(outer.iter().any(|c| c == "torqueloop-proto"), "{outer:?}");
    let forbidden: Vec<&str> = ["iceoryx2", "libc", "core_affinity", "signal-hook"]
        .into_iter()
        .chain(outer.iter().map(String::as_str))
        .collect();
    for krate in &core {
        let out = Command::new(option_env!("CARGO").unwrap_or("cargo"))
            .current_dir(&root)
            .args([
                "tree",
                "--offline",
                "-q",
                "-e",
                "normal",
                "--prefix",
                "none",
                "-p",
            ])
            .arg(krate)
            .output()
            .expect("cargo starts");
        assert!(
            out.status.success(),
            "cargo tree -p {krate}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let tree = String::from_utf8_lossy(&out.stdout);
        let found: Vec<&str> = tree
            .lines()
            .filter_map(|l| l.split_whitespace().next())
            .filter(|name| forbidden.contains(name))
            .collect();
        assert!(
            found.is_empty(),
            "{krate} is in crates/core but depends on {found:?}: move it to crates/io, or the dependency out of it"
        );
    }
}
