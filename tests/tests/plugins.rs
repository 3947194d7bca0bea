//! Dynamic plugins loaded through the C ABI, and every way loading or calling one can fail.
//!
//! The test plugins live in `plugins/test-plugins/`; each test builds the ones it needs with
//! cargo ([`build_plugin`]), so `cargo test -p servoscore-tests --test plugins` is enough. Every
//! failure must leave the engine running with an error that names the library and the problem:
//! each test therefore ends by checking that a good plugin still works in this process.

use std::path::{Path, PathBuf};

use servoscore::plugins::{
    self, PluginError, PluginKind, PluginMeta, PluginSource, builtin_plugins, load_library,
};
use servoscore_plugin_sdk::abi::ABI_VERSION;
use servoscore_plugin_sdk::guest::SDK_VERSION;
use servoscore_plugin_sdk::hardware::{JointGoal, JointState};
use servoscore_plugin_sdk::pitch::midi_to_hz;
use servoscore_plugin_sdk::{
    Articulation, Gains, HardwareError, InstrumentCommand, InstrumentError, JointGains, NoteRequest,
};
use servoscore_tests::build_plugin;

/// The library of test plugin `name` (`plugins/test-plugins/<name>`), built normally.
fn test_plugin(name: &str) -> PathBuf {
    build_plugin(&format!("servoscore-test-plugin-{name}"), &[])
}

fn path(library: &Path) -> PluginSource {
    PluginSource::Path(library.to_path_buf())
}

fn note(midi: f64) -> NoteRequest {
    NoteRequest {
        hz: midi_to_hz(midi, 440.0),
        midi,
        velocity: 80,
        articulation: Articulation::NORMAL,
    }
}

fn command(name: &str) -> InstrumentCommand {
    InstrumentCommand {
        name: name.into(),
        args: vec![],
    }
}

/// Asserts that `message` names `library` (as given or canonicalised) and contains each of
/// `words` (ignoring case).
#[track_caller]
fn assert_names(message: &str, library: &Path, words: &[&str]) {
    let given = library.display().to_string();
    let canonical = std::fs::canonicalize(library)
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| given.clone());
    assert!(
        message.contains(&given) || message.contains(&canonical),
        "the message does not name the library {given}:\n{message}"
    );
    let lower = message.to_lowercase();
    for word in words {
        assert!(
            lower.contains(&word.to_lowercase()),
            "the message does not mention {word:?}:\n{message}"
        );
    }
}

/// The error of a load that must fail.
#[track_caller]
fn load_error(library: &Path) -> PluginError {
    match load_library(library) {
        Ok(meta) => panic!("{} loaded as {meta:?}", library.display()),
        Err(e) => e,
    }
}

/// The error of an instrument creation that must fail (`Box<dyn Instrument>` is not `Debug`).
#[track_caller]
fn instrument_error(source: &PluginSource, config: &str) -> PluginError {
    match plugins::instrument(source, config) {
        Ok(i) => panic!("{source:?} created {:?}", i.describe().name),
        Err(e) => e,
    }
}

/// The process survived whatever the test did: a good dynamic plugin still loads and answers.
#[track_caller]
fn engine_still_works() {
    let instrument =
        plugins::instrument(&path(&test_plugin("panicky")), "").expect("a good plugin still loads");
    let target = instrument
        .press_target(&note(60.0))
        .expect("a good plugin still answers");
    assert_eq!(target.position_mm, 120.0);
}

#[test]
fn a_wrong_abi_version_is_refused_with_both_versions() {
    let library = test_plugin("bad-abi");
    let message = load_error(&library).to_string();
    assert_names(
        &message,
        &library,
        &["999", &ABI_VERSION.to_string(), "rebuild"],
    );
    // Creating an instrument from it fails the same way (the library is not half-loaded).
    let again = instrument_error(&path(&library), "").to_string();
    assert_names(&again, &library, &["999", "rebuild"]);
    engine_still_works();
}

#[test]
fn a_panic_abort_build_is_refused() {
    let library = build_plugin("servoscore-test-plugin-abort", &["-C", "panic=abort"]);
    assert_ne!(library, test_plugin("abort"), "the abort build is a copy");
    let message = load_error(&library).to_string();
    assert_names(&message, &library, &["panic", "abort"]);
    engine_still_works();
}

#[test]
fn the_same_plugin_built_with_unwind_loads() {
    // The control for the test above: only the panic strategy differs.
    let library = test_plugin("abort");
    let meta = load_library(&library).unwrap();
    assert_eq!(meta.kind, PluginKind::Instrument);
    assert_eq!(meta.name, "abort");
    let instrument = plugins::instrument(&path(&library), "").unwrap();
    assert_eq!(
        instrument.press_target(&note(62.0)).unwrap().position_mm,
        20.0
    );
}

#[test]
fn a_library_without_the_entry_symbol_is_refused() {
    let library = test_plugin("no-entry");
    let message = load_error(&library).to_string();
    assert_names(&message, &library, &["servoscore_plugin_entry"]);
    engine_still_works();
}

#[test]
fn a_file_that_is_not_a_library_is_refused_with_dlopen_s_reason() {
    let dir = tempfile::tempdir().unwrap();
    let library = dir.path().join(format!(
        "{}not_a_plugin{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    // Longer than an ELF header, so the loader's complaint is about the header itself.
    std::fs::write(
        &library,
        "This is a text file with a library's name. It is not a shared library at all, \
         and the dynamic loader must say so.\n",
    )
    .unwrap();
    let message = load_error(&library).to_string();
    assert_names(&message, &library, &[]);
    assert!(
        !message.trim_end().ends_with("dlopen failed"),
        "the message lacks dlopen's reason:\n{message}"
    );
    #[cfg(target_os = "linux")]
    assert!(
        message.contains("invalid ELF header"),
        "the message lacks dlopen's reason:\n{message}"
    );
    engine_still_works();
}

#[test]
fn a_missing_library_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let library = dir.path().join("libnowhere.so");
    let message = load_error(&library).to_string();
    assert_names(&message, &library, &["no such file"]);
    let again = instrument_error(&path(&library), "").to_string();
    assert_names(&again, &library, &["no such file"]);
    engine_still_works();
}

#[test]
fn a_panic_in_a_call_poisons_that_instance_only() {
    let library = test_plugin("panicky");
    let source = path(&library);
    let mut instrument = plugins::instrument(&source, "").unwrap();
    let info = instrument.describe();
    assert_eq!(info.name, "panicky");

    // Below A4 it works, and an ordinary refusal does not poison it.
    assert_eq!(
        instrument.press_target(&note(69.0)).unwrap().position_mm,
        210.0
    );
    assert!(matches!(
        instrument.press_target(&note(40.0)),
        Err(InstrumentError::OutOfRange { .. })
    ));
    let refused = instrument.apply_command(&command("nothing")).unwrap_err();
    assert!(refused.to_string().contains("no command"), "{refused}");
    assert_eq!(
        instrument.press_target(&note(60.0)).unwrap().position_mm,
        120.0
    );

    // Above A4 it panics: that call fails with the panic's message…
    match instrument.press_target(&note(72.0)) {
        Err(InstrumentError::Other(message)) => {
            assert_names(&message, &library, &["panicked", "above A4"]);
        }
        other => panic!("expected the panic as an error, got {other:?}"),
    }
    // …and every later call is refused without entering the plugin.
    let refused = instrument
        .press_target(&note(60.0))
        .unwrap_err()
        .to_string();
    assert_names(&refused, &library, &["disabled"]);
    let refused = instrument
        .apply_command(&command("boom"))
        .unwrap_err()
        .to_string();
    assert_names(&refused, &library, &["disabled"]);
    assert_eq!(instrument.describe(), info, "the cached description");
    drop(instrument);

    // A fresh instance from the same library is not poisoned.
    let fresh = plugins::instrument(&source, "").unwrap();
    assert_eq!(fresh.press_target(&note(60.0)).unwrap().position_mm, 120.0);
    engine_still_works();
}

#[test]
fn a_panicking_command_poisons_the_instance() {
    let library = test_plugin("panicky");
    let mut instrument = plugins::instrument(&path(&library), "spacing_mm = 5.0").unwrap();
    assert!(info_has_command(&instrument.describe(), "boom"));
    assert_eq!(
        instrument.press_target(&note(50.0)).unwrap().position_mm,
        10.0
    );
    match instrument.apply_command(&command("boom")) {
        Err(InstrumentError::Other(message)) => {
            assert_names(&message, &library, &["panicked", "boom"]);
        }
        other => panic!("expected the panic as an error, got {other:?}"),
    }
    let refused = instrument
        .press_target(&note(50.0))
        .unwrap_err()
        .to_string();
    assert_names(&refused, &library, &["disabled"]);
    engine_still_works();
}

fn info_has_command(info: &servoscore_plugin_sdk::InstrumentInfo, name: &str) -> bool {
    info.commands.iter().any(|c| c.name == name)
}

#[test]
fn a_config_with_an_unknown_key_is_refused_naming_the_key() {
    let panicky = test_plugin("panicky");
    let message = instrument_error(&path(&panicky), "colour = \"red\"").to_string();
    assert_names(&message, &panicky, &["colour"]);

    let hardware = test_plugin("counter-hardware");
    let message = match plugins::hardware(&path(&hardware), "joints = 7\nspeed = 3") {
        Ok(_) => panic!("an unknown key was accepted"),
        Err(e) => e.to_string(),
    };
    assert_names(&message, &hardware, &["speed"]);

    // A plugin's own refusal of a value reaches the user too.
    let message = match plugins::hardware(&path(&hardware), "joints = 0") {
        Ok(_) => panic!("0 joints were accepted"),
        Err(e) => e.to_string(),
    };
    assert_names(&message, &hardware, &["joints must be 1 to 64"]);
    engine_still_works();
}

#[test]
fn a_plugin_of_another_kind_is_refused_naming_both_kinds() {
    let hardware = test_plugin("counter-hardware");
    let message = instrument_error(&path(&hardware), "").to_string();
    assert_names(&message, &hardware, &["hardware", "instrument"]);

    let instrument = test_plugin("panicky");
    let message = match plugins::hardware(&path(&instrument), "") {
        Ok(_) => panic!("an instrument was used as hardware"),
        Err(e) => e.to_string(),
    };
    assert_names(&message, &instrument, &["hardware", "instrument"]);
    engine_still_works();
}

#[test]
fn loading_the_same_library_twice_gives_the_same_plugin() {
    let library = test_plugin("counter-hardware");
    let first = load_library(&library).unwrap();
    let second = load_library(&library).unwrap();
    // The same file by another spelling of its path.
    let dir = library.parent().unwrap();
    let other_spelling = dir.join(".").join(library.file_name().unwrap());
    let third = load_library(&other_spelling).unwrap();
    assert_eq!(first, second);
    assert_eq!(first, third);
    check_meta(&first, PluginKind::Hardware, "counter-hardware", &library);

    // Instances from either spelling are independent.
    let mut a = plugins::hardware(&path(&library), "joints = 2").unwrap();
    let mut b = plugins::hardware(&path(&other_spelling), "joints = 2").unwrap();
    let goal = |position| JointGoal {
        position,
        ..JointGoal::default()
    };
    a.write_goals(&[goal(1.0), goal(2.0)]).unwrap();
    b.write_goals(&[goal(-1.0), goal(-2.0)]).unwrap();
    let mut states = [JointState::default(); 2];
    a.read_states(&mut states).unwrap();
    assert_eq!(states[1].position, 2.0);
    b.read_states(&mut states).unwrap();
    assert_eq!(states[1].position, -2.0);
}

#[track_caller]
fn check_meta(meta: &PluginMeta, kind: PluginKind, name: &str, library: &Path) {
    assert_eq!(meta.kind, kind);
    assert_eq!(meta.name, name);
    assert_eq!(
        meta.version,
        env!("CARGO_PKG_VERSION"),
        "the workspace version"
    );
    assert_eq!(meta.sdk_version, SDK_VERSION);
    assert_eq!(meta.abi_version, ABI_VERSION);
    assert_names(&meta.origin, library, &[]);
}

#[test]
fn hardware_round_trip_through_the_abi() {
    let library = test_plugin("counter-hardware");
    let mut hardware = plugins::hardware(&path(&library), "joints = 7").unwrap();
    let info = hardware.describe();
    assert_eq!(info.name, "counter-hardware");
    assert_eq!(info.joints.len(), 7);
    assert_eq!(info.joints[6].name, "joint6");
    hardware.open().unwrap();

    let goals: Vec<JointGoal> = (0..7)
        .map(|i| JointGoal {
            position: 0.1 * i as f64,
            velocity: -0.5 * i as f64,
            effort: 0.0,
            mode: servoscore_plugin_sdk::abi::GOAL_POSITION,
            reserved: 0,
        })
        .collect();
    hardware.write_goals(&goals).unwrap();
    let mut states = [JointState::default(); 7];
    assert_eq!(hardware.read_states(&mut states).unwrap(), 7);
    for (i, (state, goal)) in states.iter().zip(&goals).enumerate() {
        assert_eq!(state.position, goal.position, "joint {i}");
        assert_eq!(state.velocity, goal.velocity, "joint {i}");
        assert_eq!(state.stamp_ns, 1, "joint {i}");
        assert_eq!(state.flags, 0, "joint {i}");
    }

    // New goals, a smaller buffer: the plugin fills what fits, and the stamp counts reads.
    let moved: Vec<JointGoal> = goals
        .iter()
        .map(|g| JointGoal {
            position: g.position + 1.0,
            ..*g
        })
        .collect();
    hardware.write_goals(&moved).unwrap();
    let mut few = [JointState::default(); 3];
    assert_eq!(hardware.read_states(&mut few).unwrap(), 3);
    assert_eq!(few[2].position, moved[2].position);
    assert_eq!(few[0].stamp_ns, 2);

    // Errors come back as errors, and do not disable the hardware.
    let message = hardware.write_goals(&goals[..6]).unwrap_err().to_string();
    assert!(message.contains("6 goals for 7 joints"), "{message}");
    let gains = |joint: &str| Gains {
        joints: vec![JointGains {
            joint: joint.into(),
            kp: 2.0,
            ki: 0.1,
            kd: 0.01,
            feedforward_velocity: 0.0,
            feedforward_acceleration: 0.0,
            lag_s: 0.0,
            prefilter: None,
            design: None,
        }],
    };
    hardware.set_gains(&gains("joint3")).unwrap();
    let message = hardware.set_gains(&gains("elbow")).unwrap_err().to_string();
    assert!(message.contains("\"elbow\""), "{message}");
    assert!(matches!(
        hardware.read_audio(&mut [0.0; 16]),
        Err(HardwareError::Unsupported(_))
    ));
    assert_eq!(hardware.read_states(&mut states).unwrap(), 7);
    assert_eq!(states[6].position, moved[6].position);
    assert_eq!(states[6].stamp_ns, 3);
    hardware.close().unwrap();
}

#[test]
fn builtin_plugins_are_listed_and_created_by_name() {
    let builtins = builtin_plugins();
    let find = |kind: PluginKind, name: &str| {
        builtins
            .iter()
            .find(|m| m.kind == kind && m.name == name)
            .unwrap_or_else(|| panic!("no built-in {kind} {name:?} in {builtins:?}"))
    };
    let otamatone = find(PluginKind::Instrument, "otamatone");
    assert_eq!(otamatone.abi_version, ABI_VERSION);
    find(PluginKind::Tuner, "default");

    let instrument = plugins::instrument(&PluginSource::Builtin("otamatone".into()), "").unwrap();
    assert_eq!(instrument.describe().name, "otamatone");
    plugins::tuner(&PluginSource::Builtin("default".into()), "").unwrap();

    let message = instrument_error(&PluginSource::Builtin("theremin".into()), "").to_string();
    assert!(
        message.contains("theremin") && message.contains("otamatone"),
        "the message names the unknown plugin and the ones there are:\n{message}"
    );
}
