//! The real-hardware path end to end: `servoscore emulate` serves the Sciurus17 rig's servo bus
//! on a pseudo-terminal, and `servoscore play --rig rigs/sciurus17-dynamixel.toml` plays on it
//! through the `dynamixel` plugin, as it would on the robot. Faults injected into the emulator
//! must end in the documented safe stop; Ctrl-C must leave the finger lifted.
//!
//! The emulator runs in lock-step (`--lock-step`: its simulated time advances one control
//! period per control cycle of the plugin, and the engine runs as fast as it can), so that the
//! results do not depend on how busy the machine is. Only the Ctrl-C test, a person's
//! interrupt at a moment of the performance, runs on the wall clock (in lock-step the world
//! stops with the last cycle, before the lifted finger has settled where the test looks).
//!
//! Needs the binary: `cargo build -p servoscore` before `cargo test -p servoscore-tests --test
//! hardware` (`cargo test --workspace` builds it).

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use servoscore_tests::{Emulator, assert_exit, servoscore_bin, text, workspace_root};

/// Four quarter notes at 120 bpm: a 2 s performance.
const SHORT: &str =
    "+++\ntitle = \"short\"\ntempo = \"4=120\"\nmeter = \"4/4\"\n+++\no4 e4 d c d |]\n";

/// Every test here runs its emulator in lock-step and they share the machine; a wall-clock test
/// added here would take this lock for writing, to run alone (lock-step runs go flat out and
/// would starve its real-time loop on a small machine).
static CLOCKS: std::sync::RwLock<()> = std::sync::RwLock::new(());

fn lock_step_together() -> std::sync::RwLockReadGuard<'static, ()> {
    CLOCKS
        .read()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn rig() -> String {
    workspace_root()
        .join("rigs/sciurus17-dynamixel.toml")
        .display()
        .to_string()
}

/// The value of `key=` in the emulator's status line.
fn status_value(emulator: &Emulator, key: &str) -> String {
    let status = emulator.command("status");
    status
        .split_whitespace()
        .find_map(|w| w.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("no {key} in {status:?}"))
        .to_string()
}

fn report(out: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// (cents_error, onset_error_ms) of each note; `None` for a note not heard, and an onset
/// `None` for a note heard but not separated from the one before.
fn notes(report: &Value) -> Vec<Option<(f64, Option<f64>)>> {
    report["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| Some((n["cents_error"].as_f64()?, n["onset_error_ms"].as_f64())))
        .collect()
}

fn play(command: &mut Command, score: &str, out: &Path, rig: Option<&str>) -> Output {
    command.args(["play", score, "--out"]).arg(out);
    if let Some(rig) = rig {
        command.args(["--rig", rig]);
    }
    command.output().expect("run servoscore play")
}

/// Compares a play through the emulator with the same score on the simulator: every note
/// heard, pitch within `cents` and onset within `ms` of the simulator's for all but `spare`
/// notes. Returns the table.
fn compare(emulated: &Value, simulated: &Value, cents: f64, ms: f64, spare: usize) -> String {
    let (e, s) = (notes(emulated), notes(simulated));
    assert_eq!(e.len(), s.len());
    let mut table = String::from("note  sim cents  emu cents  sim onset ms  emu onset ms\n");
    let mut off = Vec::new();
    for (i, (e, s)) in e.iter().zip(&s).enumerate() {
        let (Some(e), Some(s)) = (e, s) else {
            panic!("note {} not heard: emulated {e:?}, simulated {s:?}", i + 1)
        };
        let onset = |o: Option<f64>| o.map_or("—".to_string(), |o| format!("{o:.1}"));
        table += &format!(
            "{:>4} {:>10.1} {:>10.1} {:>13} {:>13}\n",
            i + 1,
            s.0,
            e.0,
            onset(s.1),
            onset(e.1)
        );
        let onsets_agree = match (e.1, s.1) {
            (Some(a), Some(b)) => (a - b).abs() <= ms,
            (None, None) => true,
            _ => false,
        };
        if (e.0 - s.0).abs() > cents || !onsets_agree {
            off.push(i + 1);
        }
    }
    assert!(
        off.len() <= spare,
        "notes {off:?} differ by more than {cents} cents or {ms} ms\n{table}"
    );
    table
}

#[test]
fn a_short_score_plays_through_the_emulated_bus_as_on_the_simulator() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("short.score"), SHORT).unwrap();
    let emulator = Emulator::start(dir.path(), rig(), &["--lock-step"]);
    let o = play(
        &mut emulator.servoscore(dir.path()),
        "short.score",
        &dir.path().join("emulated"),
        Some(&rig()),
    );
    assert_exit(&o, 0);
    let o = play(
        Command::new(servoscore_bin()).current_dir(dir.path()),
        "short.score",
        &dir.path().join("simulated"),
        None,
    );
    assert_exit(&o, 0);
    let emulated = report(&dir.path().join("emulated"));
    compare(
        &emulated,
        &report(&dir.path().join("simulated")),
        3.0,
        20.0,
        1,
    );
    assert_eq!(
        emulated["max_jitter_ms"].as_f64().unwrap(),
        0.0,
        "a lock-step run is on the simulated clock: no lateness"
    );
    // close = "rest-hold": back at the rest ticks with the torque on.
    let servos = status_value(&emulator, "servos");
    let rest = [2048, 3072, 2048, 271, 2048, 3413, 2048];
    for (servo, rest) in servos.split(',').zip(rest) {
        let fields: Vec<&str> = servo.split(':').collect();
        let tick: i64 = fields[2].parse().unwrap();
        assert!(
            fields[1] == "on" && (tick - rest).abs() <= 15,
            "{servo}: expected torque on near tick {rest} ({servos})"
        );
    }
    let height: f64 = status_value(&emulator, "height_mm").parse().unwrap();
    assert!(height > 50.0, "the finger rests {height} mm above the stem");
}

/// The "done when": Mary's 26 notes through the emulated Sciurus17 bus, the report
/// within a few cents and milliseconds of the simulator's.
#[test]
fn mary_plays_all_26_notes_on_the_emulated_sciurus17_like_the_simulator() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    let mary = workspace_root()
        .join("scores/mary.score")
        .display()
        .to_string();
    let emulator = Emulator::start(dir.path(), rig(), &["--lock-step"]);
    let o = play(
        &mut emulator.servoscore(dir.path()),
        &mary,
        &dir.path().join("emulated"),
        Some(&rig()),
    );
    assert_exit(&o, 0);
    assert!(
        text(&o.stdout).contains("26 notes: 26 heard"),
        "{}",
        text(&o.stdout)
    );
    let o = play(
        Command::new(servoscore_bin()).current_dir(dir.path()),
        &mary,
        &dir.path().join("simulated"),
        None,
    );
    assert_exit(&o, 0);
    let table = compare(
        &report(&dir.path().join("emulated")),
        &report(&dir.path().join("simulated")),
        3.0,
        20.0,
        // In lock-step a busy machine changes nothing; the spare notes are kept from the
        // real-time days (docs/hardware.md §8 gives the measured differences).
        2,
    );
    println!("{table}");
}

/// Lock-step: the test is about what Ctrl-C does, not about time; on the wall clock a machine
/// loaded to twice its cores once kept the emulator from answering `play`'s opening writes.
#[test]
fn ctrl_c_stops_safely_and_leaves_the_emulated_finger_lifted() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    let mary = workspace_root()
        .join("scores/mary.score")
        .display()
        .to_string();
    let emulator = Emulator::start(dir.path(), rig(), &["--lock-step"]);
    let mut child = emulator
        .servoscore(dir.path())
        .args(["play", &mary, "--rig", &rig(), "--out"])
        .arg(dir.path().join("out"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the finger to press a note, then interrupt, as a person at the keyboard would.
    // A loaded machine only makes the wait longer; a run that ended first says why.
    let started = Instant::now();
    while status_value(&emulator, "finger") != "pressing" {
        if child.try_wait().unwrap().is_some() {
            let o = child.wait_with_output().unwrap();
            panic!(
                "play ended before the finger pressed ({}):\n{}{}",
                o.status,
                text(&o.stdout),
                text(&o.stderr)
            );
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the finger never pressed within 120 s; the emulator: {}",
            emulator.command("status")
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let o = child.wait_with_output().unwrap();
    assert_exit(&o, 1);
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("stopped safely") && stderr.contains("interrupted"),
        "{stderr}"
    );
    assert!(
        dir.path().join("out/report.json").exists(),
        "the report up to the stop"
    );
    assert_eq!(status_value(&emulator, "finger"), "lifted");
    let height: f64 = status_value(&emulator, "height_mm").parse().unwrap();
    assert!(height > 20.0, "the finger is {height} mm above the stem");
}

#[test]
fn an_overload_stops_the_performance_safely_naming_the_joint() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("short.score"), SHORT).unwrap();
    let emulator = Emulator::start(
        dir.path(),
        rig(),
        &["--lock-step", "--fault", "12 overload after_s=1.5"],
    );
    let o = play(
        &mut emulator.servoscore(dir.path()),
        "short.score",
        &dir.path().join("out"),
        Some(&rig()),
    );
    assert_exit(&o, 1);
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("stopped safely")
            && stderr.contains("l_arm_joint3 (#2) reports an overload"),
        "{stderr}"
    );
    assert!(dir.path().join("out/report.json").exists());
    // The servo shut down (torque off, Overload Error) and stays so until a reboot.
    let servos = status_value(&emulator, "servos");
    assert!(
        servos.contains("12:off:") && servos.contains(":error=0x20"),
        "{servos}"
    );
    let o = play(
        &mut emulator.servoscore(dir.path()),
        "short.score",
        &dir.path().join("again"),
        Some(&rig()),
    );
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("servo 12 (l_arm_joint3)")
            && text(&o.stderr).contains("reports a hardware error: overload"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn a_servo_that_stops_answering_stops_the_performance_naming_it() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("short.score"), SHORT).unwrap();
    let emulator = Emulator::start(
        dir.path(),
        rig(),
        &["--lock-step", "--fault", "14 silent after_s=1.5"],
    );
    let o = play(
        &mut emulator.servoscore(dir.path()),
        "short.score",
        &dir.path().join("out"),
        Some(&rig()),
    );
    assert_exit(&o, 1);
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("stopped safely")
            && stderr.contains("servo 14 (l_arm_joint5) did not answer")
            && stderr.contains("cycle(s) in a row failed"),
        "{stderr}"
    );
}

#[test]
fn a_rig_naming_the_wrong_servo_model_is_refused_before_anything_moves() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("short.score"), SHORT).unwrap();
    let emulator = Emulator::start(dir.path(), rig(), &["--lock-step"]);
    let text_of_rig = std::fs::read_to_string(rig()).unwrap();
    let wrong = text_of_rig.replacen(
        "id = 12\nmodel = \"XM430-W350\"",
        "id = 12\nmodel = \"XM540-W150\"",
        1,
    );
    assert_ne!(wrong, text_of_rig);
    let wrong_rig = dir.path().join("wrong.toml");
    std::fs::write(&wrong_rig, wrong).unwrap();
    let o = play(
        &mut emulator.servoscore(dir.path()),
        "short.score",
        &dir.path().join("out"),
        Some(&wrong_rig.display().to_string()),
    );
    assert_exit(&o, 1);
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("servo 12 (l_arm_joint3)")
            && stderr.contains("model number 1020 (XM430-W350)")
            && stderr.contains("the rig says XM540-W150 (1130)"),
        "{stderr}"
    );
    assert!(
        status_value(&emulator, "servos")
            .split(',')
            .all(|s| s.contains(":off:")),
        "no torque was turned on"
    );
}

#[test]
fn without_a_running_emulator_play_says_how_to_start_one() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("short.score"), SHORT).unwrap();
    let o = Command::new(servoscore_bin())
        .current_dir(dir.path())
        .env("SERVOSCORE_EMULATOR", dir.path().join("none.toml"))
        .args(["play", "short.score", "--rig", &rig()])
        .output()
        .unwrap();
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("start `servoscore emulate --rig RIG` first"),
        "{}",
        text(&o.stderr)
    );
}

/// `args(output file)` run through the emulated bus (`emulated.toml`), then on the built-in
/// simulated rig (`simulated.toml`), in `dir`: each must succeed. Their stderr and stdout.
fn on_the_bus_and_the_simulator(
    emulator: &Emulator,
    dir: &Path,
    args: impl Fn(&str) -> Vec<String>,
) -> (String, String) {
    let o = emulator
        .servoscore(dir)
        .args(args("emulated.toml"))
        .args(["--rig", &rig()])
        .output()
        .unwrap();
    assert_exit(&o, 0);
    let emulated = text(&o.stderr) + &text(&o.stdout);
    let o = Command::new(servoscore_bin())
        .current_dir(dir)
        .args(args("simulated.toml"))
        .output()
        .unwrap();
    assert_exit(&o, 0);
    (emulated, text(&o.stderr) + &text(&o.stdout))
}

/// A scale search through the emulated bus finds the pitches where the simulator does and
/// checks them within ±3 cents.
#[test]
fn calibrate_through_the_emulated_bus_finds_what_the_simulator_does() {
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    let emulator = Emulator::start(dir.path(), rig(), &["--lock-step"]);
    let args = |out: &str| {
        vec![
            "calibrate".to_string(),
            "--notes".into(),
            "c4,e4,g4,c5".into(),
            "-o".into(),
            out.to_string(),
        ]
    };
    let (emulated, simulated) = on_the_bus_and_the_simulator(&emulator, dir.path(), args);
    assert!(emulated.contains("check within ±3 cents"), "{emulated}");
    // "  C4     261.63 Hz  found at   78.06 mm   -0.9 cents …": the press positions.
    let found = |log: &str| -> Vec<f64> {
        log.lines()
            .filter_map(|l| l.split("found at").nth(1))
            .filter_map(|rest| rest.split_whitespace().next()?.parse().ok())
            .collect()
    };
    let (e, s) = (found(&emulated), found(&simulated));
    assert_eq!(e.len(), 4, "{emulated}");
    assert_eq!(s.len(), 4, "{simulated}");
    for (a, b) in e.iter().zip(&s) {
        assert!(
            (a - b).abs() < 0.5,
            "{a} mm through the bus, {b} mm on the simulator"
        );
    }
}

/// `identify` through the emulated bus finds the wrist's and the shoulder's mechanics where the
/// simulator does, although the bus reads the servo's torque in steps of its Present Current
/// (2.69 mA: 4.8 mN·m on the wrist's XM430, 6.5 on the shoulder's XM540) and the simulator
/// exactly. Each of A, B and C agrees within 2.5 standard errors of the difference (the
/// datasheet test's own allowance where a record does not resolve 5 %), and the bus's record
/// still resolves A within 10 %. With the readings taken as exact through the holds (this
/// test with `identify::settled_windows` bypassed) the wrist came out A 119.7 ± 7.6 against
/// 206.2 ± 9.2 (7.3 standard errors) and the shoulder 23.1 ± 0.8 against 33.7 ± 0.9, its B
/// 9.9 standard errors off; with it every difference is within 1.0. Two joints, 8 s each
/// (some 20 s of simulated time each, about 13 s for the test in a debug build).
#[test]
fn identify_through_the_emulated_bus_finds_what_the_simulator_does() {
    use servoscore::studies::identify::ModelFile;
    use servoscore_score::diagnostic::SourceFile;
    let _turn = lock_step_together();
    let dir = tempfile::tempdir().unwrap();
    let emulator = Emulator::start(dir.path(), rig(), &["--lock-step"]);
    let args = |out: &str| {
        vec![
            "identify".to_string(),
            "--joints".into(),
            "l_arm_joint2,l_arm_joint5".into(),
            "--seconds".into(),
            "8".into(),
            "--plots".into(),
            "plots".into(),
            "-o".into(),
            out.to_string(),
        ]
    };
    on_the_bus_and_the_simulator(&emulator, dir.path(), args);
    let model = |name: &str| {
        let text = std::fs::read_to_string(dir.path().join(name)).unwrap();
        ModelFile::parse(&SourceFile::new(name, text)).unwrap()
    };
    let (emulated, simulated) = (model("emulated.toml"), model("simulated.toml"));
    assert_eq!(emulated.joints.len(), 2, "{:?}", emulated.not_identified);
    assert_eq!(simulated.joints.len(), 2, "{:?}", simulated.not_identified);
    let mut table = String::new();
    let mut worst: f64 = 0.0;
    for k in 0..2 {
        let (je, js) = (&emulated.joints[k], &simulated.joints[k]);
        let (fe, fs) = (&emulated.fit[k], &simulated.fit[k]);
        assert_eq!(je.joint, js.joint);
        // The bus's record was fitted as quantised; the simulator's as exact.
        assert!(fe.excitation.contains("settles"), "{}", fe.excitation);
        assert!(!fs.excitation.contains("settles"), "{}", fs.excitation);
        for (name, e, es, s, ss) in [
            ("A", je.a, fe.a_se, js.a, fs.a_se),
            ("B", je.b, fe.b_se, js.b, fs.b_se),
            ("C", je.c, fe.c_se, js.c, fs.c_se),
        ] {
            let sigmas = (e - s).abs() / es.hypot(ss);
            worst = worst.max(sigmas);
            table += &format!(
                "{} {name}: {e:.3} ± {es:.3} through the bus, {s:.3} ± {ss:.3} on the simulator ({sigmas:.1} se)\n",
                je.joint
            );
        }
        assert!(fe.a_se < 0.1 * je.a, "{table}");
    }
    eprintln!("{table}");
    assert!(worst < 2.5, "{table}");
}
