//! The `dynamixel` plugin and the `dynamixel2` crate against the emulator, on a real
//! pseudo-terminal: the manual's golden packets on the wire, ping and scan, open's checks and
//! settings, gains, effort mode, every fault and what the plugin makes of it.

use std::path::{Path, PathBuf};
use std::sync::{PoisonError, RwLock};
use std::time::Duration;

use servoscore_dynamixel::{CloseMode, Dynamixel, DynamixelConfig};
use servoscore_dynamixel_emulator::{Emulator, options_for_rig};
use servoscore_plugin_sdk::abi::{
    GOAL_EFFORT, STATE_FAULT, STATE_OVERHEAT, STATE_OVERLOAD, STATE_VOLTAGE,
};
use servoscore_plugin_sdk::{Gains, Hardware, HardwareError, JointGains, JointGoal, JointState};

fn rigs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../rigs")
}

/// The Sciurus17 rig's `[hardware.config]` as TOML text.
fn hardware_config() -> String {
    let rig = std::fs::read_to_string(rigs().join("sciurus17-dynamixel.toml")).unwrap();
    let table: toml::Table = toml::from_str(&rig).unwrap();
    toml::to_string(&table["hardware"]["config"]).unwrap()
}

/// An emulator of the Sciurus17 rig in wall-clock mode, its bus file in `dir`, with `faults`
/// (`--fault` text): for the tests about timing.
fn emulator(dir: &Path, faults: &[&str]) -> Guarded {
    emulator_with(dir, faults, |_| {})
}

/// The same in lock-step: its time goes on one control period per cycle of the plugin, so
/// that what a test sees does not depend on how busy the machine is.
fn lock_step_emulator(dir: &Path, faults: &[&str]) -> Guarded {
    emulator_with(dir, faults, |o| o.lock_step = true)
}

/// Lock-step tests run as fast as the machine lets them: they share this lock, and each
/// wall-clock test holds it alone, so that they do not starve its real-time emulator.
static CLOCKS: RwLock<()> = RwLock::new(());

/// An emulator with its test's hold on [`CLOCKS`].
struct Guarded {
    emulator: Emulator,
    _clock: Box<dyn std::any::Any>,
}

impl std::ops::Deref for Guarded {
    type Target = Emulator;
    fn deref(&self) -> &Emulator {
        &self.emulator
    }
}

fn emulator_with(
    dir: &Path,
    faults: &[&str],
    adjust: impl FnOnce(&mut servoscore_dynamixel_emulator::EmulatorOptions),
) -> Guarded {
    let sim = std::fs::read_to_string(rigs().join("sim.toml")).unwrap();
    let mut options =
        options_for_rig(&hardware_config(), &rigs(), &sim, dir.join("bus.toml")).unwrap();
    adjust(&mut options);
    let clock: Box<dyn std::any::Any> = if options.lock_step {
        Box::new(CLOCKS.read().unwrap_or_else(PoisonError::into_inner))
    } else {
        Box::new(CLOCKS.write().unwrap_or_else(PoisonError::into_inner))
    };
    for f in faults {
        options
            .faults
            .push(servoscore_dynamixel_emulator::FaultSpec::parse(f).unwrap());
    }
    Guarded {
        emulator: Emulator::start(options).unwrap(),
        _clock: clock,
    }
}

/// The rig's plugin configuration on the emulator's port (no audio unless asked).
fn config(emulator: &Emulator) -> DynamixelConfig {
    let mut config: DynamixelConfig = toml::from_str(&hardware_config()).unwrap();
    config.port = emulator.port().display().to_string();
    config.audio_socket = None;
    config.lock_step = emulator.lock_step();
    config
}

/// A wall-clock test's configuration: the rig's 20 ms status timeout is for a real bus; on a
/// machine loaded to twice its cores the emulator's bus thread has been seen to wait longer
/// than its four tries for the CPU, and these tests are about what the emulator does with time,
/// not about how soon a loaded machine schedules it.
fn wall_clock_config(emulator: &Emulator) -> DynamixelConfig {
    let mut config = config(emulator);
    config.timeout_ms = 1000.0;
    config
}

fn hold_goals(states: &[JointState]) -> Vec<JointGoal> {
    states
        .iter()
        .map(|s| JointGoal {
            position: s.position,
            ..JointGoal::default()
        })
        .collect()
}

/// Runs `cycles` control cycles holding the measured position (at the rig's 200 Hz in wall-clock
/// mode; as fast as it goes in lock-step); the first error, if any.
fn run(plugin: &mut Dynamixel, cycles: usize) -> Result<Vec<JointState>, HardwareError> {
    let mut states = vec![JointState::default(); 7];
    plugin.read_states(&mut states)?;
    let simulated = plugin.describe().simulated;
    for _ in 0..cycles {
        plugin.write_goals(&hold_goals(&states))?;
        plugin.read_states(&mut states)?;
        if !simulated {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    Ok(states)
}

fn hex(text: &str) -> Vec<u8> {
    text.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

/// What `dynamixel2` puts on the wire for each of the manual's worked examples, byte for byte.
#[test]
fn dynamixel2_sends_the_manual_s_golden_packets() {
    let (host, wire) = dynamixel2::serial2::SerialPort::pair().unwrap();
    let mut bus = dynamixel2::Bus::new(host).unwrap();
    let mut wire = wire;
    wire.set_read_timeout(Duration::from_millis(200)).unwrap();
    type Bus = dynamixel2::Bus<Vec<u8>, Vec<u8>>;
    let mut sent = |bus_call: &mut dyn FnMut(&mut Bus)| {
        bus_call(&mut bus);
        let mut buffer = [0u8; 64];
        let n = wire.read(&mut buffer).unwrap();
        buffer[..n].to_vec()
    };
    // Nothing answers on this pty: each call times out after sending, which is all we need.
    assert_eq!(
        sent(&mut |b| drop(b.ping(1))),
        hex("FF FF FD 00 01 03 00 01 19 4E")
    );
    assert_eq!(
        sent(&mut |b| drop(b.write_u32(1, 116, 512))),
        hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89")
    );
    assert_eq!(
        sent(&mut |b| drop(b.sync_read(&[1, 2], 132, 4))),
        hex("FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA")
    );
}

#[test]
fn ping_and_scan_find_the_rig_s_servos_and_models() {
    let dir = tempfile::tempdir().unwrap();
    // Lock-step: no physics thread competes with the bus (the Return Delay Time still waits).
    let emulator = lock_step_emulator(dir.path(), &[]);
    let mut bus = dynamixel2::Bus::open(emulator.port(), 3_000_000).unwrap();
    assert_eq!(bus.ping(10).unwrap().data.model, 1120);
    assert_eq!(bus.ping(13).unwrap().data.model, 1130);
    assert_eq!(bus.ping(16).unwrap().data.model, 1020);
    assert!(bus.ping(20).is_err(), "no servo 20 on the bus");
    let found: Vec<(u8, u16)> = bus
        .scan()
        .unwrap()
        .into_iter()
        .map(|r| {
            let r = r.unwrap();
            (r.motor_id, r.data.model)
        })
        .collect();
    assert_eq!(
        found,
        vec![
            (10, 1120),
            (11, 1120),
            (12, 1020),
            (13, 1130),
            (14, 1020),
            (15, 1020),
            (16, 1020)
        ]
    );
    // The factory Return Delay Time is honoured: 0.5 ms before each answer.
    let started = std::time::Instant::now();
    for _ in 0..10 {
        bus.ping(10).unwrap();
    }
    assert!(started.elapsed() >= Duration::from_millis(5));
}

#[test]
fn open_configures_every_servo_and_gains_are_written_to_the_control_table() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = lock_step_emulator(dir.path(), &[]);
    let mut plugin = Dynamixel::new(config(&emulator)).unwrap();
    assert!(plugin.describe().simulated, "a lock-step emulator's bus");
    plugin.open().unwrap();
    for id in 10..=16 {
        assert_eq!(
            emulator.item(id, 9),
            Some(0),
            "servo {id}: Return Delay Time 0"
        );
        assert_eq!(emulator.item(id, 11), Some(3), "servo {id}: position mode");
        assert_eq!(emulator.item(id, 64), Some(1), "servo {id}: torque on");
        assert_eq!(emulator.item(id, 84), Some(800), "servo {id}: factory P");
    }
    // Joint 4's limits −2.726204..0 rad are ticks 271..2048; joint 2's 0..π/2 are 2048..3072.
    assert_eq!(emulator.item(13, 52), Some(271));
    assert_eq!(emulator.item(13, 48), Some(2048));
    assert_eq!(emulator.item(11, 48), Some(3072));
    // At rest: the states read the rest pose within a few ticks of sag.
    let states = run(&mut plugin, 2).unwrap();
    // The rest ticks 2048, 3072, 2048, 271, 2048, 3413, 2048 in radians.
    let rest = [2048, 3072, 2048, 271, 2048, 3413, 2048]
        .map(|t: i32| f64::from(t - 2048) * std::f64::consts::TAU / 4096.0);
    for (s, r) in states.iter().zip(rest) {
        assert!((s.position - r).abs() < 0.03, "{} vs {r}", s.position);
        assert_eq!(s.flags, 0);
    }
    plugin
        .set_gains(&Gains {
            joints: vec![JointGains {
                joint: "l_arm_joint3".into(),
                kp: 10.0,
                ki: 0.2,
                kd: 2.0,
                feedforward_velocity: 285.0,
                feedforward_acceleration: 5.0,
                lag_s: 0.0,
                prefilter: None,
                design: None,
            }],
        })
        .unwrap();
    assert_eq!(emulator.item(12, 84), Some(1280), "P = 10 × 128");
    assert_eq!(emulator.item(12, 82), Some(13107), "I = 0.2 × 65536");
    assert_eq!(emulator.item(12, 80), Some(32), "D = 2 × 16");
    assert_eq!(emulator.item(12, 90), Some(1140), "FF1 = 285 × 4");
    assert_eq!(emulator.item(12, 88), Some(20), "FF2 = 5 × 4");
    assert_eq!(emulator.item(11, 84), Some(800), "other joints keep theirs");
    let err = plugin
        .set_gains(&Gains {
            joints: vec![JointGains {
                joint: "l_elbow".into(),
                kp: 1.0,
                ki: 0.0,
                kd: 0.0,
                feedforward_velocity: 0.0,
                feedforward_acceleration: 0.0,
                lag_s: 0.0,
                prefilter: None,
                design: None,
            }],
        })
        .unwrap_err();
    assert!(err.to_string().contains("l_elbow"), "{err}");
    // Goals beyond a joint's limits are clamped to them before they go out.
    let mut goals = hold_goals(&states);
    goals[1].position = 3.0;
    goals[3].position = -3.0;
    plugin.write_goals(&goals).unwrap();
    let mut s = states.clone();
    plugin.read_states(&mut s).unwrap();
    assert_eq!(emulator.item(11, 116), Some(3072));
    assert_eq!(emulator.item(13, 116), Some(271));
    plugin.close().unwrap();
    // close = "rest-hold": back at rest, torque on.
    assert_eq!(emulator.item(11, 64), Some(1));
    assert!((emulator.item(11, 116).unwrap() - 3072).abs() <= 1);
}

#[test]
fn a_wrong_model_or_a_missing_servo_is_refused_naming_the_id_and_joint() {
    let dir = tempfile::tempdir().unwrap();
    // Lock-step: not about timing, so a busy machine must not change what it sees.
    let emulator = lock_step_emulator(dir.path(), &[]);
    let mut wrong = config(&emulator);
    wrong.joints[2].model = servoscore_dynamixel::Model::Xm540W270;
    let err = Dynamixel::new(wrong)
        .unwrap()
        .open()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("servo 12 (l_arm_joint3)")
            && err.contains("model number 1020 (XM430-W350)")
            && err.contains("the rig says XM540-W270 (1120)"),
        "{err}"
    );
    let mut missing = config(&emulator);
    missing.joints[4].id = 24;
    missing.timeout_ms = 5.0;
    let err = Dynamixel::new(missing)
        .unwrap()
        .open()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("servo 24 (l_arm_joint5) did not answer a ping")
            // In lock-step a transfer is tried at least 10 times (docs/hardware.md §6a).
            && err.contains("after 10 tries (timed out)")
            && err.contains(&emulator.port().display().to_string()),
        "{err}"
    );
    // No torque was turned on by the refused opens.
    assert_eq!(emulator.item(10, 64), Some(0));
    let mut bad_port = config(&emulator);
    bad_port.port = "/dev/no-such-adapter".into();
    bad_port.lock_step = false;
    let err = Dynamixel::new(bad_port)
        .unwrap()
        .open()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("cannot open the servo bus at /dev/no-such-adapter"),
        "{err}"
    );
}

#[test]
fn corrupted_statuses_are_asked_for_again_within_the_cycle() {
    let dir = tempfile::tempdir().unwrap();
    // Lock-step: not about timing, so a busy machine must not change what it sees.
    let emulator = lock_step_emulator(dir.path(), &[]);
    let mut plugin = Dynamixel::new(config(&emulator)).unwrap();
    plugin.open().unwrap();
    // Three bad CRCs in a row, then good ones: retries 3 absorb them in one cycle.
    emulator.command("fault 12 crc count=3").unwrap();
    run(&mut plugin, 3).expect("the retries absorb three bad statuses");
    // Every status corrupted: the cycle fails naming the servo and what was wrong.
    emulator.command("fault 12 crc").unwrap();
    let err = run(&mut plugin, 1).unwrap_err().to_string();
    assert!(
        err.contains("servo 12 (l_arm_joint3) did not answer the Sync Read of its present state")
            && err.contains("4 status packet(s) with a bad CRC, then timed out"),
        "{err}"
    );
    emulator.command("clear 12").unwrap();
    run(&mut plugin, 2).expect("back to normal once the fault is cleared");
}

#[test]
fn a_silent_or_too_slow_servo_fails_the_cycle_and_a_slightly_slow_one_does_not() {
    // Lock-step: the plugin waits at least 0.5 s for a status (LOCK_STEP_TIMEOUT), so "slightly
    // slow" and "too slow" are 2 ms and 1.5 s (beyond its two tries) whatever the load; a
    // 10 ms timeout on the wall clock failed here once at load 4.6 (the emulator's bus thread
    // was late).
    let dir = tempfile::tempdir().unwrap();
    let emulator = lock_step_emulator(dir.path(), &[]);
    let mut config = config(&emulator);
    config.retries = 1;
    let mut plugin = Dynamixel::new(config).unwrap();
    plugin.open().unwrap();
    emulator.command("fault 14 slow delay_ms=2").unwrap();
    run(&mut plugin, 3).expect("2 ms late is within the timeout");
    emulator.command("fault 14 slow delay_ms=1500").unwrap();
    let err = run(&mut plugin, 1).unwrap_err().to_string();
    assert!(
        err.contains("servo 14 (l_arm_joint5)") && err.contains("after 2 tries (timed out)"),
        "{err}"
    );
    emulator.command("clear 14").unwrap();
    // The bus is still busy with the late answers asked for above.
    std::thread::sleep(Duration::from_millis(3_500));
    // A cycle that is answered, so that the lock-step timeout applies again (after a failed
    // one the rig's own short one does).
    assert!(
        (0..10).any(|_| run(&mut plugin, 1).is_ok()),
        "the bus did not come back: {}",
        emulator.status()
    );
    emulator.command("fault 16 silent").unwrap();
    let err = run(&mut plugin, 1).unwrap_err().to_string();
    assert!(
        err.contains("servo 16 (l_arm_joint7) did not answer") && err.contains("timed out"),
        "{err}"
    );
    assert!(err.contains("check its id, the bus's baud rate, its cable and its power"));
    // Two servos gone: the error names both (the safe stop reports every joint it names).
    emulator.command("fault 13 silent").unwrap();
    let err = run(&mut plugin, 1).unwrap_err().to_string();
    assert!(
        err.contains("servo 13 (l_arm_joint4) did not answer")
            && err.contains("; nor did servo 16 (l_arm_joint7);"),
        "{err}"
    );
}

#[test]
fn hardware_errors_set_the_state_flags_and_shut_down_as_the_manual_says() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = lock_step_emulator(dir.path(), &["12 overload after_s=0.3"]);
    let mut plugin = Dynamixel::new(config(&emulator)).unwrap();
    plugin.open().unwrap();
    // The rig's fault: 0.3 s of simulated time after the torque went on (open's move to rest
    // took some of it).
    let states = run(&mut plugin, 1).unwrap();
    assert_eq!(states[2].flags, 0, "not yet at {}", emulator.status());
    let states = run(&mut plugin, 60).unwrap();
    assert_eq!(states[2].flags, STATE_OVERLOAD);
    assert!(
        states
            .iter()
            .enumerate()
            .all(|(j, s)| j == 2 || s.flags == 0)
    );
    assert_eq!(emulator.item(12, 64), Some(0), "shut down: torque off");
    assert_eq!(emulator.item(12, 70), Some(0x20));
    // Input voltage is not in the factory Shutdown mask: flagged, torque stays on.
    emulator.command("fault 14 voltage").unwrap();
    // The physics raises the bit at its next step: the next cycle's period.
    let states = run(&mut plugin, 1).unwrap();
    assert_eq!(states[4].flags, STATE_VOLTAGE);
    assert_eq!(emulator.item(14, 64), Some(1));
    emulator.command("fault 15 overheat").unwrap();
    // The physics raises the bit at its next step: the next cycle's period.
    let states = run(&mut plugin, 1).unwrap();
    assert_eq!(states[5].flags, STATE_OVERHEAT);
    assert_eq!(emulator.item(15, 146), Some(85), "above the 80 °C limit");
    emulator.command("fault 16 electrical-shock").unwrap();
    assert_eq!(run(&mut plugin, 1).unwrap()[6].flags, STATE_FAULT);
    plugin.close().unwrap();
    // The alert stays until a reboot: open refuses, naming the servo and the error …
    let err = Dynamixel::new(config(&emulator))
        .unwrap()
        .open()
        .unwrap_err();
    assert!(matches!(err, HardwareError::Fault(_)), "{err:?}");
    let err = err.to_string();
    assert!(
        err.contains("servo 12 (l_arm_joint3)") && err.contains("overload"),
        "{err}"
    );
    // … unless told to reboot it.
    let mut rebooting = config(&emulator);
    rebooting.reboot_on_error = true;
    let mut plugin = Dynamixel::new(rebooting).unwrap();
    plugin.open().unwrap();
    let states = run(&mut plugin, 1).unwrap();
    assert!(states.iter().all(|s| s.flags == 0), "{states:?}");
    for id in 10..=16 {
        assert_eq!(emulator.item(id, 64), Some(1), "servo {id}");
    }
}

#[test]
fn effort_goals_run_the_joint_in_current_mode_and_back() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = lock_step_emulator(dir.path(), &[]);
    let mut config = config(&emulator);
    config.close = CloseMode::TorqueOff;
    let mut plugin = Dynamixel::new(config).unwrap();
    plugin.open().unwrap();
    let mut states = run(&mut plugin, 1).unwrap();
    let mut goals = hold_goals(&states);
    goals[2] = JointGoal {
        effort: 0.5,
        mode: GOAL_EFFORT,
        ..JointGoal::default()
    };
    for _ in 0..20 {
        plugin.write_goals(&goals).unwrap();
        plugin.read_states(&mut states).unwrap();
    }
    assert_eq!(emulator.item(12, 11), Some(0), "current mode");
    // 0.5 N·m / 1.783 N·m/A / 2.69 mA = 104 units.
    assert_eq!(emulator.item(12, 102), Some(104));
    assert!(
        (states[2].effort - 0.5).abs() < 0.01,
        "the measured effort is the current's: {}",
        states[2].effort
    );
    let goals = hold_goals(&states);
    plugin.write_goals(&goals).unwrap();
    assert_eq!(emulator.item(12, 11), Some(3), "back to position mode");
    plugin.read_states(&mut states).unwrap();
    plugin.close().unwrap();
    for id in 10..=16 {
        assert_eq!(
            emulator.item(id, 64),
            Some(0),
            "close = torque-off: servo {id}"
        );
    }
}

#[test]
fn the_emulated_otamatone_is_heard_through_the_audio_socket() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path(), &[]);
    let mut config = wall_clock_config(&emulator);
    config.audio_socket = Some(emulator.audio_socket().display().to_string());
    let mut plugin = Dynamixel::new(config).unwrap();
    assert!(plugin.describe().has_audio);
    plugin.open().unwrap();
    let mut states = vec![JointState::default(); 7];
    plugin.read_states(&mut states).unwrap();
    let goals = hold_goals(&states);
    let mut buffer = vec![0.0f32; 4096];
    let mut total = 0;
    let started = std::time::Instant::now();
    for _ in 0..40 {
        plugin.write_goals(&goals).unwrap();
        plugin.read_states(&mut states).unwrap();
        loop {
            let (n, rate) = plugin.read_audio(&mut buffer).unwrap();
            assert_eq!(rate, 44_100.0);
            total += n;
            if n < buffer.len() {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // The recording starts at the first cycle and keeps the wall clock's pace: no more than
    // the time since (a busy machine may leave the physics a little behind; printed).
    let expected = started.elapsed().as_secs_f64() * 44_100.0;
    println!(
        "wall clock: {total} samples in {:?} ({:.0} % of its time)",
        started.elapsed(),
        total as f64 / expected * 100.0
    );
    assert!(
        total > 0 && (total as f64) < 1.02 * expected + 2205.0,
        "{total} samples in {:?}",
        started.elapsed()
    );
    plugin.close().unwrap();
}

/// Lock-step: each cycle's `read_audio` returns exactly the sound of that cycle's period (at
/// 200 Hz, 5 ms: 220 or 221 samples of 44.1 kHz), and the simulated clock has gone on by
/// exactly one period per cycle, however long the cycles took.
#[test]
fn in_lock_step_each_cycle_hears_exactly_its_own_period() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = lock_step_emulator(dir.path(), &[]);
    let mut config = config(&emulator);
    config.audio_socket = Some(emulator.audio_socket().display().to_string());
    let mut plugin = Dynamixel::new(config).unwrap();
    assert!(plugin.describe().simulated && plugin.describe().has_audio);
    plugin.open().unwrap();
    let mut states = vec![JointState::default(); 7];
    plugin.read_states(&mut states).unwrap();
    let goals = hold_goals(&states);
    let t0 = emulator.status().time_s;
    let mut buffer = vec![0.0f32; 4096];
    let mut total = 0;
    for cycle in 1..=40 {
        plugin.write_goals(&goals).unwrap();
        plugin.read_states(&mut states).unwrap();
        if cycle % 7 == 0 {
            // A host that is late (a busy machine) changes nothing.
            std::thread::sleep(Duration::from_millis(15));
        }
        let (n, rate) = plugin.read_audio(&mut buffer).unwrap();
        assert_eq!(rate, 44_100.0);
        assert!(
            (220..=221).contains(&n),
            "cycle {cycle}: {n} samples instead of one 5 ms period's"
        );
        total += n;
        assert_eq!(plugin.read_audio(&mut buffer).unwrap().0, 0, "nothing more");
    }
    // The world steps whole milliseconds: 40 cycles of 5 ms are 200 steps of 44.1 samples.
    assert_eq!(total, 8820);
    let status = emulator.status();
    assert!(
        (status.time_s - t0 - 0.2).abs() < 1e-9,
        "{} s of simulated time",
        status.time_s - t0
    );
    assert!(status.lock_step && status.overruns == 0, "{status}");
    // 7 servos at 3 Mbps: the cycle's 217 bytes are 0.723 ms on the wire (counted, not waited).
    assert!(
        (status.cycle_wire_s - 0.000723).abs() < 2e-5,
        "{} ms",
        status.cycle_wire_s * 1000.0
    );
    plugin.close().unwrap();
}

/// Wall clock: the emulator answers only after the bytes' time on the wire at the rig's baud
/// rate, so the plugin's cycle takes at least a real bus's (at 57600 baud, 7 servos: 217
/// bytes, 37.7 ms). Only a lower bound is checked; the times are printed.
#[test]
fn in_wall_clock_mode_a_cycle_takes_at_least_its_wire_time() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator_with(dir.path(), &[], |o| {
        o.baud = 57_600;
        o.host_rate_hz = 20.0;
    });
    let mut config = wall_clock_config(&emulator);
    config.baud = 57_600;
    config.rate_hz = 20.0;
    let mut plugin = Dynamixel::new(config).unwrap();
    assert!(!plugin.describe().simulated);
    plugin.open().unwrap();
    let mut states = vec![JointState::default(); 7];
    plugin.read_states(&mut states).unwrap();
    let goals = hold_goals(&states);
    let wire = servoscore_dynamixel::model::wire_time_s(
        servoscore_dynamixel::model::cycle_bytes(7),
        57_600,
    );
    let mut shortest = f64::INFINITY;
    let mut sum = 0.0;
    let cycles = 8;
    for _ in 0..cycles {
        let began = std::time::Instant::now();
        plugin.write_goals(&goals).unwrap();
        plugin.read_states(&mut states).unwrap();
        let took = began.elapsed().as_secs_f64();
        shortest = shortest.min(took);
        sum += took;
    }
    println!(
        "57600 baud, 7 servos: wire time {:.2} ms, cycles {:.2} ms shortest, {:.2} ms mean",
        wire * 1000.0,
        shortest * 1000.0,
        sum / f64::from(cycles) * 1000.0
    );
    assert!(
        shortest >= wire,
        "a cycle took {:.2} ms, less than its {:.2} ms on the wire",
        shortest * 1000.0,
        wire * 1000.0
    );
    // The emulator's tally: at least the cycle's bytes (more where a status was asked again).
    let status = emulator.status();
    assert!(
        status.cycle_wire_s >= wire - 1e-6,
        "{} ms",
        status.cycle_wire_s * 1000.0
    );
    plugin.close().unwrap();
}

/// `click` (what `servoscore roundtrip --emulator` measures with): refused without a sound out;
/// with one, the click is in the sound where the answer says (`sample`, the sound's own count)
/// and its time (`at_ns`, CLOCK_MONOTONIC) is about 10 ms after the command.
#[test]
fn a_click_is_made_in_the_sound_out_where_and_when_the_emulator_says() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path(), &[]);
    let refused = emulator.command("click").unwrap_err();
    assert!(refused.contains("--sound-out"), "{refused}");
    let heard = std::sync::Arc::new(std::sync::Mutex::new(Vec::<f32>::new()));
    let sink = heard.clone();
    emulator
        .play_sound_into(Box::new(move |s| sink.lock().unwrap().extend_from_slice(s)))
        .unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let asked = servoscore_capture::clock::monotonic_ns(std::time::Instant::now());
    let answer = emulator.command("click").unwrap();
    let field = |key: &str| -> i64 {
        answer
            .split(&format!("{key}="))
            .nth(1)
            .and_then(|v| v.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no {key} in {answer:?}"))
    };
    let (sample, at_ns) = (field("sample"), field("at_ns"));
    let ahead_ms = (at_ns - asked) as f64 / 1e6;
    assert!(
        (5.0..60.0).contains(&ahead_ms),
        "the click is made {ahead_ms} ms after it was asked for"
    );
    let started = std::time::Instant::now();
    while heard.lock().unwrap().len() < 44_100 / 2 {
        assert!(started.elapsed() < Duration::from_secs(30), "no sound came");
        std::thread::sleep(Duration::from_millis(10));
    }
    let heard = heard.lock().unwrap().clone();
    // The finger is up: the sound is silence but for the click, which starts at its peak.
    let first = heard
        .iter()
        .position(|s| s.abs() > 1e-6)
        .expect("the click");
    let rate = servoscore_dynamixel_emulator::SOUND_RATE_HZ as u32;
    for (k, s) in heard[first..first + 300].iter().enumerate() {
        let want = servoscore_capture::roundtrip::click_sample(k, rate);
        assert!(
            (s - want).abs() < 1e-6,
            "sample {k} of the click: {s}, not {want}"
        );
    }
    // Where it starts in the sound's count: the emulator's count when the sink came in is not
    // known here, but the click is the one sound in the first half second, so the count of
    // samples before it in the sink and the answer's sample differ by that start only.
    assert!(
        sample as usize >= first,
        "sample {sample} before the sink's {first}"
    );
}
