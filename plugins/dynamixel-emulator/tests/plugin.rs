//! The `dynamixel` plugin and the `dynamixel2` crate against the emulator, on a real
//! pseudo-terminal: the manual's golden packets on the wire, ping and scan, open's checks and
//! settings, gains, effort mode, every fault and what the plugin makes of it.

use std::path::{Path, PathBuf};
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

/// An emulator of the Sciurus17 rig, its bus file in `dir`, with `faults` (`--fault` text).
fn emulator(dir: &Path, faults: &[&str]) -> Emulator {
    let sim = std::fs::read_to_string(rigs().join("sim.toml")).unwrap();
    let mut options =
        options_for_rig(&hardware_config(), &rigs(), &sim, dir.join("bus.toml")).unwrap();
    for f in faults {
        options
            .faults
            .push(servoscore_dynamixel_emulator::FaultSpec::parse(f).unwrap());
    }
    Emulator::start(options).unwrap()
}

/// The rig's plugin configuration on the emulator's port (no audio unless asked).
fn config(emulator: &Emulator) -> DynamixelConfig {
    let mut config: DynamixelConfig = toml::from_str(&hardware_config()).unwrap();
    config.port = emulator.port().display().to_string();
    config.audio_socket = None;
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

/// Runs `cycles` control cycles holding the measured position; the first error, if any.
fn run(plugin: &mut Dynamixel, cycles: usize) -> Result<Vec<JointState>, HardwareError> {
    let mut states = vec![JointState::default(); 7];
    plugin.read_states(&mut states)?;
    for _ in 0..cycles {
        plugin.write_goals(&hold_goals(&states))?;
        plugin.read_states(&mut states)?;
        std::thread::sleep(Duration::from_millis(5));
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
    let emulator = emulator(dir.path(), &[]);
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
    let emulator = emulator(dir.path(), &[]);
    let mut plugin = Dynamixel::new(config(&emulator)).unwrap();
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
    let emulator = emulator(dir.path(), &[]);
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
            && err.contains("after 4 tries (timed out)")
            && err.contains(&emulator.port().display().to_string()),
        "{err}"
    );
    // No torque was turned on by the refused opens.
    assert_eq!(emulator.item(10, 64), Some(0));
    let mut bad_port = config(&emulator);
    bad_port.port = "/dev/no-such-adapter".into();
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
    let emulator = emulator(dir.path(), &[]);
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
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path(), &[]);
    let mut config = config(&emulator);
    config.timeout_ms = 10.0;
    config.retries = 1;
    let mut plugin = Dynamixel::new(config).unwrap();
    plugin.open().unwrap();
    emulator.command("fault 14 slow delay_ms=2").unwrap();
    run(&mut plugin, 3).expect("2 ms late is within the timeout");
    emulator.command("fault 14 slow delay_ms=40").unwrap();
    let err = run(&mut plugin, 1).unwrap_err().to_string();
    assert!(
        err.contains("servo 14 (l_arm_joint5)") && err.contains("after 2 tries (timed out)"),
        "{err}"
    );
    emulator.command("clear 14").unwrap();
    // The bus is still busy with the late answers asked for above.
    std::thread::sleep(Duration::from_millis(300));
    emulator.command("fault 16 silent").unwrap();
    let err = run(&mut plugin, 1).unwrap_err().to_string();
    assert!(
        err.contains("servo 16 (l_arm_joint7) did not answer") && err.contains("timed out"),
        "{err}"
    );
    assert!(err.contains("check its id, the bus's baud rate, its cable and its power"));
}

#[test]
fn hardware_errors_set_the_state_flags_and_shut_down_as_the_manual_says() {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulator(dir.path(), &["12 overload after_s=0.3"]);
    let mut plugin = Dynamixel::new(config(&emulator)).unwrap();
    plugin.open().unwrap();
    // The rig's fault: 0.3 s after the torque went on.
    std::thread::sleep(Duration::from_millis(300));
    let states = run(&mut plugin, 1).unwrap();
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
    // The physics raises the bit at its next step (1 ms; longer on a busy machine).
    std::thread::sleep(Duration::from_millis(100));
    let states = run(&mut plugin, 1).unwrap();
    assert_eq!(states[4].flags, STATE_VOLTAGE);
    assert_eq!(emulator.item(14, 64), Some(1));
    emulator.command("fault 15 overheat").unwrap();
    // The physics raises the bit at its next step (1 ms; longer on a busy machine).
    std::thread::sleep(Duration::from_millis(100));
    let states = run(&mut plugin, 1).unwrap();
    assert_eq!(states[5].flags, STATE_OVERHEAT);
    assert_eq!(emulator.item(15, 146), Some(85), "above the 80 °C limit");
    emulator.command("fault 16 electrical-shock").unwrap();
    // The physics raises the bit at its next step (1 ms; longer on a busy machine).
    std::thread::sleep(Duration::from_millis(100));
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
    let emulator = emulator(dir.path(), &[]);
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
        std::thread::sleep(Duration::from_millis(5));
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
    let mut config = config(&emulator);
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
    // The recording starts at the first cycle and keeps the wall clock's pace.
    let expected = started.elapsed().as_secs_f64() * 44_100.0;
    assert!(
        (total as f64 - expected).abs() < 0.1 * expected + 2205.0,
        "{total} samples in {:?}",
        started.elapsed()
    );
    plugin.close().unwrap();
}
