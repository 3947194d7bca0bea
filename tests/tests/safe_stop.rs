//! Safe stops that are true (issue 15): a fault injected into `servoscore emulate` while the
//! finger presses a note, every fault kind the emulator has and the emulator killed; afterwards
//! the emulator's own finger (its status line: height above the stem, press force) must agree
//! with what `play` says of it and what report.json's `stop` says, in the same words.
//!
//! The emulator runs on the wall clock: the tests wait for outcomes (the finger pressing, the
//! run ending) with generous timeouts and assert outcomes, never timings. On a loaded machine
//! the emulator itself can fall behind, so that a run fails to start or stops for a servo that
//! was merely late: every stop is checked for the truth of what it says of the finger, and a
//! scenario is tried again (at most [`ATTEMPTS`] times) until the stop is the one its fault
//! causes. The tests take turns: one emulator at a time.
//!
//! Needs the binary: `cargo build -p servoscore-cli` before `cargo test -p servoscore-tests
//! --test safe_stop` (`cargo test --workspace` builds it).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use serde_json::Value;
use servoscore_tests::{Emulator, PipedChild, assert_exit, servoscore_bin, text, workspace_root};

/// Two whole notes at 60 bpm: the finger presses for 4 s at a time, long enough to stop it
/// while it presses however busy the machine.
const HELD: &str = "+++\ntitle = \"held\"\ntempo = \"4=60\"\nmeter = \"4/4\"\n+++\no4 c1 d1 |]\n";

/// The fingertip this high above the stem counts as lifted clear (the engine's `CLEAR_MM`).
const CLEAR_MM: f64 = 5.0;

/// Tries of a scenario before it fails (a loaded machine can stop a run for a late servo).
const ATTEMPTS: usize = 3;

/// One emulator at a time: the tests of this file take turns.
static TURN: Mutex<()> = Mutex::new(());

fn my_turn() -> MutexGuard<'static, ()> {
    TURN.lock().unwrap_or_else(PoisonError::into_inner)
}

/// How the rig's plugin leaves the arm when a run ends.
#[derive(Clone, Copy)]
enum Close {
    /// As shipped: back to the rest ticks and hold them (which needs every servo to answer).
    RestHold,
    /// The arm left where the safe stop put it: the emulator's finger afterwards is where the
    /// lift left it.
    Hold,
}

/// How long a run may take to stop after its fault: the stop of a slow bus waits out at most a
/// few cycles' timeouts, the lift (0.4 s) and its confirmation (1 s and one read); far more is
/// a hang.
const STOP_WITHIN: Duration = Duration::from_secs(120);

/// The shipped Sciurus17 rig, written into `dir`, closing as `close` says, with a status
/// timeout of 250 ms instead of 20 (four tries of 20 ms are too few for an emulator on a
/// machine loaded to twice its cores, where a run may then not even start), and a lateness
/// limit of 3 s instead of 1 to match (a failed cycle now costs 4 × 250 ms; two may fail
/// without a stop).
fn rig(dir: &Path, close: Close) -> PathBuf {
    let text =
        std::fs::read_to_string(workspace_root().join("rigs/sciurus17-dynamixel.toml")).unwrap();
    let world = workspace_root().join("rigs/sim.toml");
    let mut changed = text
        .replacen("timeout_ms = 20 ", "timeout_ms = 250 ", 1)
        .replacen("max_late_s = 1.0", "max_late_s = 3.0", 1)
        .replacen(
            "world = \"sim.toml\"",
            &format!("world = {:?}", world.display().to_string()),
            1,
        );
    if let Close::Hold = close {
        changed = changed.replacen("close = \"rest-hold\"", "close = \"hold\"", 1);
    }
    assert!(changed.contains("timeout_ms = 250") && changed.contains("rigs/sim.toml"));
    assert!(changed.contains("max_late_s = 3.0"));
    assert!(matches!(close, Close::RestHold) || changed.contains("close = \"hold\""));
    let path = dir.join("rig.toml");
    std::fs::write(&path, changed).unwrap();
    path
}

fn status(emulator: &Emulator) -> Status {
    Status::parse(&emulator.command("status"))
}

/// The emulator's status line, the parts these tests read.
#[derive(Debug, Clone)]
struct Status {
    line: String,
    pressing: bool,
    height_mm: f64,
    force_n: f64,
}

impl Status {
    fn parse(line: &str) -> Status {
        let value = |key: &str| {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix(&format!("{key}=")))
                .unwrap_or_else(|| panic!("no {key} in {line:?}"))
                .to_string()
        };
        Status {
            line: line.to_string(),
            pressing: value("finger") == "pressing",
            height_mm: value("height_mm").parse().unwrap(),
            force_n: value("force_n").parse().unwrap(),
        }
    }

    fn lifted_clear(&self) -> bool {
        !self.pressing && self.force_n == 0.0 && self.height_mm >= CLEAR_MM
    }
}

/// What to do to the emulator while the finger presses.
#[derive(Clone, Copy)]
enum Fault<'a> {
    /// `fault …` on the control socket.
    Inject(&'a str),
    /// The emulator process killed.
    Kill,
}

/// A run stopped by a fault: the stop message, report.json's `stop`, the emulator's status
/// just before the fault, and the emulator (killed or alive, as the fault left it).
struct Stopped {
    message: String,
    stop: Value,
    before: Status,
    emulator: Emulator,
    close: Close,
    killed: bool,
    /// The folder of the emulator's bus file and sockets, kept while they are.
    _dir: Option<tempfile::TempDir>,
}

impl Stopped {
    fn state(&self) -> &str {
        self.stop["finger"]["state"].as_str().unwrap()
    }
}

/// Plays [`HELD`] on a fresh emulator of the shipped rig (closing as `close` says) in `dir`,
/// applies `fault` once the finger presses, and waits for the run to end; `Err` when it ended
/// before the finger pressed (it did not start, or stopped for a late servo first).
fn stop_while_pressing(dir: &Path, close: Close, fault: Fault<'_>) -> Result<Stopped, String> {
    std::fs::create_dir_all(dir).unwrap();
    let rig = rig(dir, close);
    std::fs::write(dir.join("held.score"), HELD).unwrap();
    let mut emulator = Emulator::start(dir, &rig, &[]);
    let mut child = PipedChild::spawn(
        Command::new(servoscore_bin())
            .current_dir(dir)
            .env("SERVOSCORE_EMULATOR", emulator.bus_file())
            .args(["play", "held.score", "--out", "out", "--rig"])
            .arg(&rig),
    );
    let started = Instant::now();
    let before = loop {
        let status = status(&emulator);
        if status.pressing && status.force_n > 1.0 {
            break status;
        }
        if child.has_exited() {
            let o = child.output_within(STOP_WITHIN).unwrap_or_else(|o| o);
            return Err(format!(
                "the run ended before the finger pressed ({}): {}",
                o.status,
                text(&o.stderr)
            ));
        }
        assert!(
            started.elapsed() < Duration::from_secs(180),
            "the finger never pressed: {}",
            status.line
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    match fault {
        Fault::Inject(fault) => assert_eq!(emulator.command(&format!("fault {fault}")), "ok"),
        Fault::Kill => emulator.kill(),
    }
    let o = child.output_within(STOP_WITHIN).unwrap_or_else(|o| {
        panic!(
            "play did not stop within {STOP_WITHIN:?} of the fault (killed):\n{}",
            tail(&text(&o.stderr))
        )
    });
    let message = stop_message(&o);
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/report.json")).unwrap())
            .unwrap();
    let stop = report["stop"].clone();
    assert!(stop.is_object(), "report.json has no stop: {report}");
    // The report says what the message says, in the same words.
    assert_eq!(
        message,
        format!(
            "the performance stopped safely at {:.3} s in the score (cycle {}): {}; {}",
            stop["time_s"].as_f64().unwrap(),
            stop["cycle"].as_u64().unwrap(),
            stop["reason"].as_str().unwrap(),
            stop["finger"]["message"].as_str().unwrap()
        ),
        "{stop}"
    );
    let stopped = Stopped {
        message,
        stop,
        before,
        emulator,
        close,
        killed: matches!(fault, Fault::Kill),
        _dir: None,
    };
    check_the_truth(&stopped);
    Ok(stopped)
}

/// The last lines of a long stderr (a slow bus warns every cycle).
fn tail(stderr: &str) -> String {
    let lines: Vec<&str> = stderr.lines().collect();
    lines[lines.len().saturating_sub(20)..].join("\n")
}

/// The `error: …` line of a run that stopped safely (exit status 1).
fn stop_message(o: &Output) -> String {
    assert_exit(o, 1);
    let stderr = text(&o.stderr);
    let line = stderr
        .lines()
        .find_map(|l| l.strip_prefix("error: "))
        .unwrap_or_else(|| panic!("no error line in:\n{stderr}"));
    assert!(line.contains("stopped safely"), "{stderr}");
    assert!(
        !line.contains("holds its position"),
        "the old unconditional claim: {line}"
    );
    line.to_string()
}

/// Polls the emulator until its finger is lifted clear (the lift's goals may still be on
/// their way through a slow bus), at most `within`; the last status.
fn lifted_within(emulator: &Emulator, within: Duration) -> Status {
    let started = Instant::now();
    loop {
        let status = status(emulator);
        if status.lifted_clear() || started.elapsed() > within {
            return status;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// What the stop says of the finger is what the emulator's finger shows, whatever stopped it.
fn check_the_truth(stopped: &Stopped) {
    let Stopped {
        message,
        stop,
        before,
        emulator,
        close,
        killed,
        ..
    } = stopped;
    let finger = &stop["finger"];
    let message_ends = |words: &str| {
        assert!(
            message.ends_with(&format!("; {words}")),
            "{message}\n{finger}"
        )
    };
    match stopped.state() {
        "lifted_confirmed" => {
            let height = finger["height_mm"].as_f64().unwrap();
            assert!(height >= CLEAR_MM, "{finger}");
            message_ends(&format!(
                "the finger was lifted (confirmed: {height:.1} mm above the stem)"
            ));
            let after = status(emulator);
            assert!(after.lifted_clear(), "{message}\nafter: {}", after.line);
            // Where the plugin leaves the arm, the emulator's finger is where the message says
            // (within a few encoder steps: measured angles are whole ticks).
            if let Close::Hold = close {
                assert!(
                    (after.height_mm - height).abs() < 5.0,
                    "said {height:.1} mm; the emulator: {}",
                    after.line
                );
            }
        }
        "lifted_not_confirmed" => {
            let joints: Vec<&str> = finger["not_answering"]
                .as_array()
                .map(|a| a.iter().map(|j| j.as_str().unwrap()).collect())
                .unwrap_or_default();
            assert!(
                message.contains("; the finger was lifted but not confirmed: "),
                "{message}"
            );
            if let [joint] = joints[..] {
                message_ends(&format!(
                    "the finger was lifted but not confirmed: joint {joint} did not answer"
                ));
            }
            let after = lifted_within(emulator, Duration::from_secs(10));
            assert!(
                after.lifted_clear(),
                "pressing with {:.2} N before the fault; after the stop: {}\n{message}",
                before.force_n,
                after.line
            );
        }
        "not_lifted" => {
            assert!(
                message.contains("; the finger could not be lifted: "),
                "{message}"
            );
            if !killed {
                let after = status(emulator);
                assert!(
                    !after.lifted_clear(),
                    "{message}\nbut the emulator's finger is clear: {}",
                    after.line
                );
            }
        }
        other => panic!("finger state {other:?}: {stop}"),
    }
}

/// Runs `fault` while the finger presses until the stop is the one `expected` recognises (at
/// most [`ATTEMPTS`] tries; every stop's claim about the finger checked on the way).
fn scenario(close: Close, fault: Fault<'_>, expected: impl Fn(&Stopped) -> bool) -> Stopped {
    let _turn = my_turn();
    let dir = tempfile::tempdir().unwrap();
    let mut seen = Vec::new();
    for attempt in 0..ATTEMPTS {
        match stop_while_pressing(&dir.path().join(attempt.to_string()), close, fault) {
            Ok(stopped) if expected(&stopped) => {
                eprintln!("attempt {}: {}", attempt + 1, stopped.message);
                return Stopped {
                    _dir: Some(dir),
                    ..stopped
                };
            }
            Ok(stopped) => seen.push(stopped.message),
            Err(why) => seen.push(why),
        }
        eprintln!("attempt {}: {}", attempt + 1, seen.last().unwrap());
    }
    panic!("no attempt gave the stop expected:\n{}", seen.join("\n"));
}

/// A servo that stops answering, or answers with bad CRCs: the lift is still written to the
/// end (the finger clear in the emulator), and the message says it could not be checked.
fn unanswered(stopped: &Stopped) -> bool {
    stopped
        .message
        .contains("servo 12 (l_arm_joint3) did not answer")
        && stopped.state() == "lifted_not_confirmed"
        && stopped.stop["joint"] == "l_arm_joint3"
        && stopped.stop["finger"]["not_answering"] == serde_json::json!(["l_arm_joint3"])
}

/// The case, on the shipped rig (closing with `rest-hold`): servo 12 goes silent
/// mid-piece. Before the fix the lift gave up at its first failed read and the emulated finger
/// went on pressing (4.4 N, 2.2 mm into the stem) while `play` said it was lifted.
#[test]
fn a_servo_gone_silent_mid_piece_is_lifted_clear_and_the_stop_says_it_is_not_confirmed() {
    let stopped = scenario(Close::RestHold, Fault::Inject("12 silent"), |s| {
        unanswered(s) && s.message.contains("(timed out)")
    });
    assert!(
        stopped.message.ends_with(
            "cycle(s) in a row failed); the finger was lifted but not confirmed: joint l_arm_joint3 did not answer"
        ),
        "{}",
        stopped.message
    );
}

#[test]
fn bad_crcs_mid_piece_lift_the_finger_clear_and_the_stop_says_it_is_not_confirmed() {
    scenario(Close::Hold, Fault::Inject("12 crc"), |s| {
        unanswered(s) && s.message.contains("with a bad CRC")
    });
}

/// A servo slower than the status timeout: as `silent` (docs/hardware.md §7). The emulator
/// queues the late statuses and goes on taking the host's packets (as a bus does: the host's
/// bytes reach the servos whatever one servo is waiting to say), so the lift's goals arrive on
/// time; the stop may not be able to confirm the lift, and then must say so.
#[test]
fn a_servo_that_answers_too_late_still_gets_the_lift_and_the_stop_claims_only_what_was_seen() {
    scenario(Close::Hold, Fault::Inject("12 slow delay_ms=1000"), |s| {
        s.state() != "not_lifted"
    });
}

/// A servo 600 ms late with four tries of 250 ms: each try's answer comes during a later try,
/// so the reads work, but each takes most of a second. No three cycles in a row fail; before
/// the lateness watchdog such a run went on a second behind per cycle (a 9.6 s piece took
/// 1,616 s, in CI). Now the loop that falls behind stops.
#[test]
fn a_servo_whose_late_answers_still_come_within_the_tries_stops_the_loop_that_falls_behind() {
    scenario(Close::Hold, Fault::Inject("12 slow delay_ms=600"), |s| {
        s.message.contains("behind its schedule") && s.state() != "not_lifted"
    });
}

/// A fault bit while the reads still work: the lift is confirmed from the measured angles,
/// and the emulator's finger is where the message says.
fn confirmed(stopped: &Stopped, says: &str) -> bool {
    stopped
        .message
        .contains(&format!("joint l_arm_joint3 (#2) reports {says}; "))
        && stopped.stop["joint"] == "l_arm_joint3"
        && stopped.state() == "lifted_confirmed"
}

/// Overload, overheating and electrical shock are in the servos' factory Shutdown mask: the
/// firmware turns that servo's torque off, so joint 3 goes limp. The lift keeps joint 3 where
/// it was measured in its plan and moves the other six; the limp joint swings as they move,
/// and the outcome is whatever the measured angles then say (in the emulator: clear, the
/// fingertip swung along the stem). The servo stays off until a reboot.
fn torque_off(kind: &str, says: &str, bit: &str) {
    let stopped = scenario(Close::Hold, Fault::Inject(&format!("12 {kind}")), |s| {
        confirmed(s, says)
    });
    let after = status(&stopped.emulator);
    assert!(
        after.line.contains("12:off:") && after.line.contains(bit),
        "{}",
        after.line
    );
}

#[test]
fn an_overload_mid_piece_turns_the_servo_off_and_the_others_lift_the_finger_as_measured() {
    torque_off("overload", "an overload", ":error=0x20");
}

#[test]
fn overheating_mid_piece_turns_the_servo_off_and_the_others_lift_the_finger_as_measured() {
    torque_off("overheat", "overheating", ":error=0x04");
}

#[test]
fn an_electrical_shock_mid_piece_turns_the_servo_off_and_the_others_lift_the_finger_as_measured() {
    torque_off("electrical-shock", "a fault", ":error=0x10");
}

/// An input-voltage error is not in the Shutdown mask: the torque stays on and the lift is
/// measured clear.
#[test]
fn an_input_voltage_error_mid_piece_keeps_the_torque_on_and_the_lift_is_confirmed() {
    let stopped = scenario(Close::Hold, Fault::Inject("12 voltage"), |s| {
        confirmed(s, "an input-voltage error")
    });
    let after = status(&stopped.emulator);
    assert!(
        after.line.contains("12:on:") && after.line.contains(":error=0x01"),
        "{}",
        after.line
    );
}

/// A servo slower than usual but within the status timeout makes cycles late, not a stop:
/// the piece ends and the finger is off the instrument at its end, as always. Lock-step: on
/// the wall clock a machine loaded to twice its cores could make a cycle late for other reasons
/// (and once failed `play` at its start), which is not what this test is about.
#[test]
fn a_servo_that_answers_late_within_the_timeout_does_not_stop_the_piece() {
    let _turn = my_turn();
    let dir = tempfile::tempdir().unwrap();
    let rig = rig(dir.path(), Close::Hold);
    std::fs::write(dir.path().join("held.score"), HELD).unwrap();
    let emulator = Emulator::start(dir.path(), &rig, &["--lock-step"]);
    assert_eq!(emulator.command("fault 12 slow delay_ms=2"), "ok");
    let o = Command::new(servoscore_bin())
        .current_dir(dir.path())
        .env("SERVOSCORE_EMULATOR", emulator.bus_file())
        .args(["play", "held.score", "--out", "out", "--rig"])
        .arg(&rig)
        .output()
        .unwrap();
    assert_exit(&o, 0);
    let report = std::fs::read_to_string(dir.path().join("out/report.json")).unwrap();
    assert!(!report.contains("\"stop\""), "a complete run has no stop");
    let after = status(&emulator);
    assert!(!after.pressing && after.force_n == 0.0, "{}", after.line);
}

/// The emulator killed mid-piece: the bus is gone, no goal of the lift gets through and
/// nothing can be read back. The stop says so, and claims nothing about where the finger is.
#[test]
fn the_emulator_killed_mid_piece_gives_a_stop_that_says_nothing_could_be_lifted_or_confirmed() {
    let stopped = scenario(Close::RestHold, Fault::Kill, |s| s.state() == "not_lifted");
    let (message, finger) = (&stopped.message, &stopped.stop["finger"]);
    assert!(finger.get("height_mm").is_none(), "{finger}");
    assert!(
        message.contains(
            "; the finger could not be lifted: none of the lift's goals reached the hardware ("
        ) && message.contains("nothing about the finger could be confirmed"),
        "{message}"
    );
    assert!(!message.contains("was lifted"), "{message}");
}
