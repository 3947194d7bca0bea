//! Plugins as an author outside this repository meets them: found by name on the plugin search
//! path, `servoscore plugins check` (every shipped plugin passes; every deliberately broken test
//! plugin fails, naming what is wrong), `plugins install`, and `new-plugin` followed step by
//! step as docs/plugins.md's "From zero to a played note" walks through it.
//!
//! Every command runs with its own `SERVOSCORE_PLUGIN_PATH` and `XDG_DATA_HOME` (an empty temporary
//! folder unless a test says otherwise), so no library installed on the machine takes part.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use servoscore_tests::{
    build_plugin, cargo_in as cargo, servoscore_bin, target_subdir, text, workspace_root,
};

/// `servoscore ARGS` in `dir` with the plugin search path `plugin_path` (none: unset) and the
/// per-user folder under `data_home`.
fn servoscore(dir: &Path, data_home: &Path, plugin_path: Option<&Path>, args: &[&str]) -> Output {
    let mut command = Command::new(servoscore_bin());
    command
        .args(args)
        .current_dir(dir)
        .env("XDG_DATA_HOME", data_home)
        .env_remove("SERVOSCORE_PLUGIN_PATH");
    if let Some(path) = plugin_path {
        command.env("SERVOSCORE_PLUGIN_PATH", path);
    }
    command.output().expect("servoscore runs")
}

/// Asserts the exit status, showing both streams when it differs.
#[track_caller]
fn assert_status(o: &Output, code: i32) {
    assert_eq!(
        o.status.code(),
        Some(code),
        "--- stdout\n{}\n--- stderr\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    // The engine itself never panics; a plugin's caught panic is logged ("panicky/panic:
    // panicked at …") and expected of the broken test plugins.
    assert!(
        !text(&o.stderr).contains("thread 'main'"),
        "{}",
        text(&o.stderr)
    );
}

/// `plugins check LIB` in the workspace, with an empty per-user folder.
fn check(lib: &str, extra: &[&str]) -> Output {
    let home = tempfile::tempdir().unwrap();
    let mut args = vec!["plugins", "check", lib];
    args.extend_from_slice(extra);
    servoscore(&workspace_root(), home.path(), None, &args)
}

fn test_plugin(name: &str) -> PathBuf {
    build_plugin(&format!("servoscore-test-plugin-{name}"), &[])
}

fn xylophone() -> PathBuf {
    build_plugin("servoscore-example-xylophone", &[])
}

// ---------------------------------------------------------------- found by name

#[test]
fn the_example_rig_names_the_xylophone_and_plays_mary_as_written() {
    // cargo builds the example beside the servoscore binary of the same profile (it is a
    // default member), which is the last folder of the search path.
    let library = xylophone();
    assert_eq!(
        library.parent(),
        servoscore_bin().parent(),
        "the test builds put the example beside the binary"
    );
    let home = tempfile::tempdir().unwrap();
    let o = servoscore(
        &workspace_root(),
        home.path(),
        None,
        &[
            "compile",
            "scores/mary.score",
            "--rig",
            "rigs/xylophone.toml",
        ],
    );
    assert_status(&o, 0);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["instrument"]["name"], "xylophone");
    assert_eq!(json["transposed_by"], 0, "no --transpose needed");
    let o = servoscore(
        &workspace_root(),
        home.path(),
        None,
        &["plugins", "--rig", "rigs/xylophone.toml"],
    );
    assert_status(&o, 0);
    let out = text(&o.stdout);
    assert!(
        out.contains("found by name beside the servoscore binary"),
        "{out}"
    );
}

#[test]
fn a_name_is_looked_up_in_order_and_a_miss_lists_every_folder() {
    let library = xylophone();
    let (first, second, home) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    // `<name>.so` in the second folder of SERVOSCORE_PLUGIN_PATH.
    let copy = second
        .path()
        .join(format!("xylophone{}", std::env::consts::DLL_SUFFIX));
    std::fs::copy(&library, &copy).unwrap();
    let path = std::env::join_paths([first.path(), second.path()]).unwrap();
    let rigs = tempfile::tempdir().unwrap();
    let rig = rigs.path().join("named.toml");
    std::fs::write(&rig, "[instrument]\nplugin = \"xylophone\"\n").unwrap();
    let o = servoscore(
        rigs.path(),
        home.path(),
        Some(Path::new(&path)),
        &["plugins", "--rig", "named.toml"],
    );
    assert_status(&o, 0);
    let out = text(&o.stdout);
    assert!(out.contains(&copy.display().to_string()), "{out}");
    assert!(
        out.contains("found by name SERVOSCORE_PLUGIN_PATH"),
        "{out}"
    );

    std::fs::write(&rig, "[instrument]\nplugin = \"vibraphone\"\n").unwrap();
    let o = servoscore(
        rigs.path(),
        home.path(),
        Some(Path::new(&path)),
        &[
            "check",
            &workspace_root()
                .join("scores/mary.score")
                .display()
                .to_string(),
            "--rig",
            "named.toml",
        ],
    );
    assert_status(&o, 1);
    let err = text(&o.stderr);
    for folder in [
        first.path().to_path_buf(),
        second.path().to_path_buf(),
        home.path().join("servoscore").join("plugins"),
        servoscore_bin().parent().unwrap().to_path_buf(),
    ] {
        assert!(
            err.contains(&folder.display().to_string()),
            "{folder:?} missing:\n{err}"
        );
    }
    assert!(err.contains("libvibraphone"), "{err}");
    assert!(err.contains("servoscore plugins install"), "{err}");
    assert!(
        err.contains("named.toml:2:"),
        "the error points into the rig:\n{err}"
    );
}

#[test]
fn a_built_in_name_is_never_looked_up() {
    // A library called `libsim.so` on the path does not replace the built-in simulator.
    let dir = tempfile::tempdir().unwrap();
    let home = tempfile::tempdir().unwrap();
    std::fs::copy(
        test_plugin("counter-hardware"),
        dir.path()
            .join(format!("libsim{}", std::env::consts::DLL_SUFFIX)),
    )
    .unwrap();
    let o = servoscore(
        &workspace_root(),
        home.path(),
        Some(dir.path()),
        &["plugins", "--rig", "rigs/sim.toml"],
    );
    assert_status(&o, 0);
    let out = text(&o.stdout);
    assert!(out.contains("hardware    sim (built-in)"), "{out}");
    assert!(
        out.contains(&dir.path().display().to_string()),
        "the search path is listed:\n{out}"
    );
}

// ---------------------------------------------------------------- plugins check

#[test]
fn every_shipped_plugin_passes_its_check() {
    let xylophone = xylophone();
    let counter = test_plugin("counter-hardware");
    for plugin in [
        "otamatone".to_string(),
        "default".to_string(),
        "pmm".to_string(),
        "sim".to_string(),
        xylophone.display().to_string(),
        counter.display().to_string(),
    ] {
        let o = check(&plugin, &[]);
        assert_status(&o, 0);
        let out = text(&o.stdout);
        assert!(out.contains("all passed"), "{plugin}:\n{out}");
        assert!(!out.contains("FAIL"), "{plugin}:\n{out}");
        assert!(out.contains("ABI version    1"), "{plugin}:\n{out}");
        assert!(out.contains("panic strategy unwind"), "{plugin}:\n{out}");
    }
    let out = text(&check(&xylophone.display().to_string(), &[]).stdout);
    assert!(out.contains("kind           instrument"), "{out}");
    assert!(out.contains("name           xylophone"), "{out}");
    // The schema the xylophone declares, each default tried against its configuration.
    assert!(out.contains("lowest"), "{out}");
    assert!(out.contains("default \"c5\""), "{out}");
    assert!(
        out.contains("ok    accepts its declared key `bars` at its default"),
        "{out}"
    );
    assert!(
        out.contains("ok    maps its whole range monotonically (25 pitches"),
        "{out}"
    );
    assert!(
        out.contains("ok    answers its command \\mallet(hardness=0.5)"),
        "{out}"
    );
}

#[test]
fn the_config_file_reaches_the_plugin() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("sim.toml");
    std::fs::write(&config, "preset = \"paper\"\nrate_hz = 500\n").unwrap();
    let o = check("sim", &["--config", config.to_str().unwrap()]);
    assert_status(&o, 0);
    std::fs::write(&config, "colour = \"red\"\n").unwrap();
    let o = check("sim", &["--config", config.to_str().unwrap()]);
    assert_status(&o, 1);
    let out = text(&o.stdout);
    assert!(out.contains("FAIL  starts with the configuration"), "{out}");
    assert!(out.contains("colour"), "{out}");
    std::fs::write(&config, "rate_hz = \n").unwrap();
    let o = check("sim", &["--config", config.to_str().unwrap()]);
    assert_status(&o, 1);
    let err = text(&o.stderr);
    assert!(err.contains(&format!("{}:1:", config.display())), "{err}");
}

/// Each deliberately broken test plugin, and the words its failure must contain.
#[test]
fn every_broken_test_plugin_fails_naming_what_is_wrong() {
    let abort = build_plugin("servoscore-test-plugin-abort", &["-C", "panic=abort"]);
    let cases: Vec<(PathBuf, Vec<&str>)> = vec![
        (
            test_plugin("bad-abi"),
            vec!["ABI 999", "rebuild the plugin"],
        ),
        (test_plugin("no-entry"), vec!["servoscore_plugin_entry"]),
        (abort, vec!["panic = \"abort\""]),
        (
            test_plugin("panicky"),
            vec!["FAIL  maps its whole range", "panicked", "A#4"],
        ),
        (
            test_plugin("tangled"),
            vec![
                "FAIL  maps its whole range monotonically",
                "not monotonic",
                "E4",
                "F4",
            ],
        ),
        (
            test_plugin("negative-gains"),
            vec!["FAIL  gives finite, non-negative gains", "kd is -"],
        ),
        (
            test_plugin("stuck-hardware"),
            vec!["FAIL  accepts position goals", "the bus is stuck"],
        ),
    ];
    for (library, words) in cases {
        let o = check(&library.display().to_string(), &[]);
        assert_status(&o, 1);
        let all = format!("{}{}", text(&o.stdout), text(&o.stderr));
        for word in words {
            assert!(
                all.contains(word),
                "{}: no {word:?} in\n{all}",
                library.display()
            );
        }
    }
    // The panicky instrument also declares \boom(), which panics: a failure of its own, from a
    // fresh instance (the range check's panic poisoned only that one).
    let out = text(&check(&test_plugin("panicky").display().to_string(), &[]).stdout);
    assert!(out.contains("FAIL  answers its command \\boom()"), "{out}");
    assert!(
        out.contains("ok    gives finite, non-negative timing"),
        "{out}"
    );
}

// ---------------------------------------------------------------- plugins install

/// `plugins install LIBRARY [--dir DIR]` in the workspace, the per-user folder under `home`.
fn install(home: &Path, library: &Path, dir: Option<&Path>) -> Output {
    let mut args = vec!["plugins", "install", library.to_str().unwrap()];
    if let Some(dir) = dir {
        args.extend(["--dir", dir.to_str().unwrap()]);
    }
    servoscore(&workspace_root(), home, None, &args)
}

#[test]
fn install_checks_then_copies_under_the_plugin_s_name() {
    let xylophone = xylophone();
    let (dir, home) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let target = dir.path().join("plugins");
    let o = install(home.path(), &xylophone, Some(&target));
    assert_status(&o, 0);
    let installed = target.join(format!(
        "{}xylophone{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    assert_eq!(
        std::fs::read(&installed).unwrap(),
        std::fs::read(&xylophone).unwrap()
    );
    assert!(
        text(&o.stdout).contains("SERVOSCORE_PLUGIN_PATH"),
        "--dir is not searched: say so"
    );

    // Without --dir: the per-user folder, which the search path then finds.
    let o = install(home.path(), &xylophone, None);
    assert_status(&o, 0);
    let user = home.path().join("servoscore").join("plugins");
    assert!(user.join(installed.file_name().unwrap()).is_file());
    let o = servoscore(
        &workspace_root(),
        home.path(),
        None,
        &["plugins", "check", "xylophone"],
    );
    assert_status(&o, 0);
    assert!(
        text(&o.stdout).contains(&user.display().to_string()),
        "{}",
        text(&o.stdout)
    );

    // A library that fails its check is not installed.
    let tangled = test_plugin("tangled");
    let o = install(home.path(), &tangled, Some(&target));
    assert_status(&o, 1);
    assert!(
        text(&o.stderr).contains("not installed"),
        "{}",
        text(&o.stderr)
    );
    let names: Vec<_> = std::fs::read_dir(&target)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "only the xylophone: {names:?}");
}

// ---------------------------------------------------------------- from zero to a played note

/// docs/plugins.md, "From zero to a played note", step by step, for each kind: scaffold in a
/// folder outside the repository, build it, run its own test, check and install the library,
/// and use it by name from the rig the scaffold wrote.
#[test]
fn from_zero_to_a_played_note() {
    let outside = tempfile::tempdir().unwrap();
    let home = tempfile::tempdir().unwrap();
    let installed = outside.path().join("installed");
    // Shared by the three crates and kept between runs: their dependencies compile once.
    let target = target_subdir("scaffold-target");
    let mary = workspace_root().join("scores/mary.score");
    for (name, kind) in [
        ("marimba", "instrument"),
        ("my-tuner", "tuner"),
        ("my-arm", "hardware"),
    ] {
        // 1. servoscore new-plugin NAME --kind KIND
        let o = servoscore(
            outside.path(),
            home.path(),
            None,
            &["new-plugin", name, "--kind", kind],
        );
        assert_status(&o, 0);
        let crate_dir = outside.path().join(name);
        for file in ["Cargo.toml", "src/lib.rs", "tests/abi.rs", "README.md"] {
            assert!(crate_dir.join(file).is_file(), "{name}: no {file}");
        }
        let cargo_toml = std::fs::read_to_string(crate_dir.join("Cargo.toml")).unwrap();
        assert!(
            cargo_toml.contains("crate-type = [\"cdylib\", \"rlib\"]"),
            "{cargo_toml}"
        );
        // A second time: the folder exists, and nothing is touched.
        let o = servoscore(
            outside.path(),
            home.path(),
            None,
            &["new-plugin", name, "--kind", kind],
        );
        assert_status(&o, 1);
        assert!(
            text(&o.stderr).contains("already exists"),
            "{}",
            text(&o.stderr)
        );

        // 2. cargo build --release, and the crate's own test through the C table
        cargo(&crate_dir, &target, &["build", "--release"]);
        cargo(&crate_dir, &target, &["test", "--release"]);
        let file = format!(
            "{}{}{}",
            std::env::consts::DLL_PREFIX,
            name.replace('-', "_"),
            std::env::consts::DLL_SUFFIX
        );
        let library = target.join("release").join(&file);
        assert!(library.is_file(), "{}", library.display());

        // 3. servoscore plugins check, 4. servoscore plugins install --dir
        let o = servoscore(
            &crate_dir,
            home.path(),
            None,
            &["plugins", "check", library.to_str().unwrap()],
        );
        assert_status(&o, 0);
        assert!(
            text(&o.stdout).contains(&format!(
                "kind           {}",
                match kind {
                    "tuner" => "controller-tuning",
                    k => k,
                }
            )),
            "{}",
            text(&o.stdout)
        );
        let o = servoscore(
            &crate_dir,
            home.path(),
            None,
            &[
                "plugins",
                "install",
                library.to_str().unwrap(),
                "--dir",
                installed.to_str().unwrap(),
            ],
        );
        assert_status(&o, 0);

        // 5. the scaffold's rig names the plugin; SERVOSCORE_PLUGIN_PATH finds the install
        let rig = format!("{name}-rig.toml");
        let o = servoscore(
            &crate_dir,
            home.path(),
            Some(&installed),
            &["plugins", "--rig", &rig],
        );
        assert_status(&o, 0);
        assert!(
            text(&o.stdout).contains("found by name SERVOSCORE_PLUGIN_PATH"),
            "{}",
            text(&o.stdout)
        );
        // 6. the score on that rig
        let o = servoscore(
            &crate_dir,
            home.path(),
            Some(&installed),
            &["compile", mary.to_str().unwrap(), "--rig", &rig],
        );
        assert_status(&o, 0);
        let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        if kind == "tuner" {
            // 7. the tuner's rig is the simulated one: its gains play Mary there, every note
            // heard (the simulated otamatone is uncalibrated, so not in tune: that is not the
            // tuner's doing).
            let out = outside.path().join("played");
            let o = servoscore(
                &crate_dir,
                home.path(),
                Some(&installed),
                &[
                    "play",
                    mary.to_str().unwrap(),
                    "--rig",
                    &rig,
                    "--out",
                    out.to_str().unwrap(),
                ],
            );
            assert_status(&o, 0);
            let report: serde_json::Value =
                serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
            let notes = report["notes"].as_array().unwrap();
            assert_eq!(notes.len(), 26);
            assert!(
                notes.iter().all(|n| n["measured_hz"].as_f64().is_some()),
                "every note heard: {notes:?}"
            );
        }
        if kind == "instrument" {
            assert_eq!(json["instrument"]["name"], name);
            let presses = json["keyframes"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|k| k["action"] == "press")
                .count();
            assert_eq!(presses, 26, "Mary's 26 notes");
        }
    }
}

// ---------------------------------------------------------------- the second example: a tuner

/// The example IMC tuner (plugins/examples/tuner-imc), loaded by path through the engine's
/// loader: its gains on the study's models are the IMC rule's, and its check passes.
#[test]
fn the_imc_example_tuner_loads_by_path_and_passes_its_check() {
    use servoscore::plugins::{self, PluginSource};
    let library = build_plugin("servoscore-example-tuner-imc", &[]);
    let tuner = plugins::tuner(&PluginSource::Path(library.clone()), "lambda_s = 0.1").unwrap();
    assert_eq!(tuner.describe().name, "imc");
    let model =
        servoscore::rig::setup::published_joint_models(&servoscore::rig::Rig::builtin().arm.model);
    assert!(!model.joints.is_empty());
    let gains = tuner.compute_gains(&model).unwrap();
    assert_eq!(gains.joints.len(), model.joints.len());
    for (j, g) in model.joints.iter().zip(&gains.joints) {
        assert_eq!(g.joint, j.joint);
        let scale = 1.0 / (2.0 * j.a * 0.1);
        for (got, want) in [(g.kp, j.b * scale), (g.ki, j.c * scale), (g.kd, scale)] {
            assert!(
                (got - want).abs() <= 1e-12 * want.abs(),
                "{}: {got} vs {want}",
                j.joint
            );
        }
        assert!((g.lag_s - 0.2).abs() < 1e-15);
    }
    let Err(err) = plugins::tuner(&PluginSource::Path(library.clone()), "lambda_s = -1") else {
        panic!("a negative λ is refused")
    };
    assert!(err.to_string().contains("lambda_s = -1"), "{err}");

    let o = check(&library.display().to_string(), &[]);
    assert_status(&o, 0);
    let out = text(&o.stdout);
    assert!(out.contains("kind           controller-tuning"), "{out}");
    assert!(out.contains("lambda_s"), "{out}");
    assert!(out.contains("all passed"), "{out}");
}

/// The `dynamixel` plugin needs a bus to open: on the emulated one (`servoscore emulate`), with
/// the configuration of rigs/sciurus17-dynamixel.toml, it passes too.
#[test]
fn the_dynamixel_plugin_passes_its_check_on_the_emulated_bus() {
    let dir = tempfile::tempdir().unwrap();
    let rig_file = workspace_root().join("rigs/sciurus17-dynamixel.toml");
    let rig = servoscore::rig::Rig::load(&rig_file).unwrap();
    let config = dir.path().join("dynamixel.toml");
    std::fs::write(&config, &rig.hardware.as_ref().unwrap().config_toml).unwrap();
    let emulator = servoscore_tests::Emulator::start(dir.path(), &rig_file, &[]);
    let o = emulator
        .servoscore(&workspace_root())
        .args([
            "plugins",
            "check",
            "dynamixel",
            "--config",
            config.to_str().unwrap(),
        ])
        .env("XDG_DATA_HOME", dir.path())
        .output()
        .unwrap();
    assert_status(&o, 0);
    let out = text(&o.stdout);
    assert!(out.contains("ok    opens"), "{out}");
    assert!(
        out.contains("ok    accepts position goals inside its limits"),
        "{out}"
    );
}

/// `plugins check NAME` for a name that is neither a file, a built-in nor on the search path
/// says where it looked and what to give instead.
#[test]
fn checking_an_unknown_name_says_where_it_looked() {
    let o = check("vibraphone", &[]);
    assert_status(&o, 1);
    let err = text(&o.stderr);
    assert!(err.contains("no built-in plugin"), "{err}");
    assert!(err.contains("beside the servoscore binary"), "{err}");
    assert!(err.contains("give the library's file"), "{err}");
}
