//! Rig files from the command line: the example plugin loaded by path, the built-in rig, the
//! `plugins` listing, and rig errors.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use servoscore_tests::{build_plugin, servoscore_bin, workspace_root};

fn run(args: &[&str]) -> Output {
    Command::new(servoscore_bin())
        .args(args)
        .current_dir(workspace_root())
        .output()
        .expect("servoscore runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A rig using the example xylophone from `library`.
fn xylophone_rig(dir: &Path, library: &Path) -> std::path::PathBuf {
    let rig = dir.join("xylophone.toml");
    std::fs::write(
        &rig,
        format!(
            "name = \"test xylophone\"\n[instrument]\npath = {:?}\n[instrument.config]\nbars = 25\n",
            library.display().to_string()
        ),
    )
    .unwrap();
    rig
}

#[test]
fn mary_compiles_on_the_example_plugin_loaded_by_path() {
    let library = build_plugin("servoscore-example-xylophone", &[]);
    let dir = tempfile::tempdir().unwrap();
    let rig = xylophone_rig(dir.path(), &library);
    let o = run(&[
        "compile",
        "scores/mary.score",
        "--rig",
        rig.to_str().unwrap(),
        "--transpose",
        "auto",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let json: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["instrument"]["name"], "xylophone");
    assert_eq!(json["transposed_by"], 12);
    let notes = json["notes"].as_array().unwrap();
    assert_eq!(notes.len(), 26);
    let keyframes = json["keyframes"].as_array().unwrap();
    let presses: Vec<&Value> = keyframes
        .iter()
        .filter(|k| k["action"] == "press")
        .collect();
    assert_eq!(presses.len(), 26);
    // Mary's first note E4, an octave up, is E5: bar 4 from C5, 24 mm apart.
    assert_eq!(presses[0]["position_mm"], 96.0);
    for p in &presses {
        let mm = p["position_mm"].as_f64().unwrap();
        assert!(
            (mm / 24.0 - (mm / 24.0).round()).abs() < 1e-9,
            "{mm} is not on a bar"
        );
    }
}

#[test]
fn the_builtin_rig_file_gives_the_same_result_as_no_rig() {
    let default = run(&["compile", "scores/mary.score"]);
    let file = run(&["compile", "scores/mary.score", "--rig", "rigs/sim.toml"]);
    assert_eq!(default.status.code(), Some(0), "{}", text(&default.stderr));
    assert_eq!(file.status.code(), Some(0), "{}", text(&file.stderr));
    assert_eq!(text(&default.stdout), text(&file.stdout));
}

#[test]
fn plugins_lists_the_builtins_and_the_rig() {
    let o = run(&["plugins"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("instrument         otamatone"), "{out}");
    assert!(out.contains("controller-tuning  default"), "{out}");
    assert!(out.contains("rig 'sim' (built-in)"), "{out}");

    let library = build_plugin("servoscore-example-xylophone", &[]);
    let dir = tempfile::tempdir().unwrap();
    let rig = xylophone_rig(dir.path(), &library);
    let o = run(&["plugins", "--rig", rig.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(
        out.contains("xylophone 0.1.0 (instrument plugin, ABI 1"),
        "{out}"
    );
}

#[test]
fn a_broken_rig_names_its_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("broken.toml");
    std::fs::write(&rig, "name = \"x\"\n[instrument]\nplugn = \"otamatone\"\n").unwrap();
    let o = run(&["check", "scores/mary.score", "--rig", rig.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.contains(&format!("{}:3:1", rig.display())), "{err}");
    assert!(err.contains("unknown field `plugn`"), "{err}");

    let missing = dir.path().join("missing.toml");
    std::fs::write(&missing, "[instrument]\npath = \"no-such-lib.so\"\n").unwrap();
    let o = run(&[
        "check",
        "scores/mary.score",
        "--rig",
        missing.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.contains("no-such-lib.so"), "{err}");
}

#[test]
fn an_instrument_without_calibration_refuses_one_clearly() {
    let library = build_plugin("servoscore-example-xylophone", &[]);
    let dir = tempfile::tempdir().unwrap();
    let rig = xylophone_rig(dir.path(), &library);
    let o = run(&[
        "check",
        "scores/mary.score",
        "--rig",
        rig.to_str().unwrap(),
        "--calibration",
        "plugins/otamatone/nominal-calibration.toml",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = text(&o.stderr);
    assert!(err.contains("xylophone"), "{err}");
}

#[test]
fn a_plugins_log_lines_reach_the_engines_log_with_its_name() {
    let library = build_plugin("servoscore-test-plugin-panicky", &[]);
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("panicky.toml");
    std::fs::write(
        &rig,
        format!("[instrument]\npath = {:?}\n", library.display().to_string()),
    )
    .unwrap();
    let o = Command::new(servoscore_bin())
        .args(["check", "scores/mary.score", "--rig", rig.to_str().unwrap()])
        .env("SERVOSCORE_LOG", "info")
        .current_dir(workspace_root())
        .output()
        .unwrap();
    let err = text(&o.stderr);
    assert!(
        err.contains("info: plugin: panicky/servoscore_test_plugin_panicky: keys 10 mm apart"),
        "{err}"
    );
}
