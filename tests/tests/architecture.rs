//! The dependency invariants of ARCHITECTURE.md ("Dependency invariants"), checked: each crate's
//! dependencies from `cargo metadata`, and the engine's modules from their `use crate::…` paths.
//! A change that breaks one fails here, naming the crate or the modules.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use servoscore_tests::workspace_root;

/// Each workspace crate's normal (non-dev) dependencies, by crate name.
fn dependencies() -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "metadata",
            "--no-deps",
            "--format-version",
            "1",
            "--offline",
        ])
        .current_dir(workspace_root())
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let metadata: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    metadata["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null() || d["kind"] == "build")
                .map(|d| d["name"].as_str().unwrap().to_string())
                .collect();
            (p["name"].as_str().unwrap().to_string(), deps)
        })
        .collect()
}

const PLUGIN_CRATES: &[&str] = &[
    "servoscore-otamatone",
    "servoscore-tuner-default",
    "servoscore-tuner-pmm",
    "servoscore-sim",
    "servoscore-dynamixel",
    "servoscore-dynamixel-emulator",
    "servoscore-ros2",
];

/// Only the binary's crate may use these.
const CLI_ONLY: &[&str] = &["anyhow", "clap", "ctrlc", "indicatif"];

#[test]
fn crates_depend_only_on_what_their_stage_may_know() {
    let deps = dependencies();
    let mut broken = Vec::new();
    let mut must_not = |krate: &str, forbidden: &[&str], why: &str| {
        let Some(have) = deps.get(krate) else {
            broken.push(format!("crate {krate} is missing from the workspace"));
            return;
        };
        for f in forbidden {
            if have.contains(*f) {
                broken.push(format!("{krate} depends on {f}: {why}"));
            }
        }
    };
    let engine_side = [
        "servoscore",
        "servoscore-cli",
        "servoscore-robot",
        "servoscore-listen",
        "libloading",
    ];
    let mut score_forbidden: Vec<&str> = engine_side.to_vec();
    score_forbidden.extend(PLUGIN_CRATES);
    must_not(
        "servoscore-score",
        &score_forbidden,
        "the score crate knows nothing of robots, listening or plugin loading",
    );
    let mut leaf: Vec<&str> = engine_side.to_vec();
    leaf.extend(PLUGIN_CRATES);
    leaf.extend(["servoscore-score", "servoscore-plugin-sdk"]);
    must_not(
        "servoscore-listen",
        &leaf,
        "the detector hears samples; it knows no score, robot or plugin",
    );
    must_not(
        "servoscore-robot",
        &leaf,
        "the arm model knows no score, engine or plugin",
    );
    // MIDI may use the SDK's pitch helpers (note names, Hz), nothing else of servoscore.
    let midi_forbidden: Vec<&str> = leaf
        .iter()
        .copied()
        .filter(|c| *c != "servoscore-plugin-sdk")
        .collect();
    must_not(
        "servoscore-midi",
        &midi_forbidden,
        "MIDI is read and written at the MIDI level only",
    );
    must_not(
        "servoscore-grammar",
        &leaf,
        "the grammar is the grammar, nothing else",
    );
    let mut capture_forbidden: Vec<&str> = vec![
        "servoscore",
        "servoscore-cli",
        "servoscore-score",
        "servoscore-robot",
        "libloading",
    ];
    capture_forbidden.extend(PLUGIN_CRATES);
    must_not(
        "servoscore-capture",
        &capture_forbidden,
        "the microphone hands samples to the detector; it knows no score, robot or plugin",
    );
    for plugin in PLUGIN_CRATES.iter().chain(&["servoscore-plugin-sdk"]) {
        must_not(
            plugin,
            &[
                "servoscore",
                "servoscore-cli",
                "servoscore-score",
                "libloading",
            ],
            "plugins see the engine only through the SDK",
        );
    }
    for (krate, have) in &deps {
        if krate == "servoscore-cli" {
            continue;
        }
        for f in CLI_ONLY {
            if have.contains(*f) {
                broken.push(format!(
                    "{krate} depends on {f}: only the CLI crate uses {}",
                    CLI_ONLY.join(", ")
                ));
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("\n"));
}

/// Every `.rs` file below `dir`, with its module path (`run/executor.rs` → `run::executor`).
fn modules(dir: &Path) -> Vec<(String, PathBuf)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(dir).unwrap().with_extension("");
                let mut parts: Vec<String> = rel
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect();
                if parts.last().is_some_and(|p| p == "mod" || p == "lib") {
                    parts.pop();
                }
                out.push((parts.join("::"), path));
            }
        }
    }
    out.sort();
    out
}

/// The code of a file without its unit tests (they may reach anywhere in the crate) and without
/// comments (a doc link is no import).
fn without_tests(text: &str) -> String {
    let code = text
        .find("#[cfg(test)]\nmod tests")
        .map_or(text, |i| &text[..i]);
    code.lines()
        .map(|line| line.find("//").map_or(line, |i| &line[..i]))
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn no_two_engine_modules_import_each_other() {
    let src = workspace_root().join("engine/src");
    let modules = modules(&src);
    let names: Vec<&str> = modules.iter().map(|(m, _)| m.as_str()).collect();
    // Which modules each module names through `crate::…`, longest module path first.
    let mut uses: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for (module, path) in &modules {
        let text = std::fs::read_to_string(path).unwrap();
        let code = without_tests(&text);
        let code = code.as_str();
        let mut named = BTreeSet::new();
        for (i, _) in code.match_indices("crate::") {
            let rest = &code[i + "crate::".len()..];
            let path: String = rest
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            let target = names
                .iter()
                .filter(|n| !n.is_empty())
                .filter(|n| path == **n || path.starts_with(&format!("{n}::")))
                .max_by_key(|n| n.len());
            if let Some(target) = target
                && *target != module.as_str()
                && !module.starts_with(&format!("{target}::"))
                && !target.starts_with(&format!("{module}::"))
            {
                named.insert(*target);
            }
        }
        uses.insert(module.as_str(), named);
    }
    let mut pairs = Vec::new();
    for (a, targets) in &uses {
        for b in targets {
            if a < b && uses.get(b).is_some_and(|t| t.contains(a)) {
                pairs.push(format!("{a} ↔ {b}"));
            }
        }
    }
    assert!(
        pairs.is_empty(),
        "these engine modules import each other (one of them should own what both need): {}",
        pairs.join(", ")
    );
}

#[test]
fn the_engine_names_plugin_crates_only_where_built_ins_are_registered() {
    let src = workspace_root().join("engine/src");
    let mut found = Vec::new();
    for (module, path) in modules(&src) {
        if module == "plugins::builtin" {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        for krate in PLUGIN_CRATES {
            let ident = krate.replace('-', "_");
            if without_tests(&text).contains(&format!("{ident}::")) {
                found.push(format!("{} names {ident}", path.display()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "the engine reaches into plugin crates outside plugins/builtin.rs (move the data to the robot crate, the SDK or the plugin's description):\n{}",
        found.join("\n")
    );
}
