//! `port = "emulator"` with a bus file left by an emulator that is not running: `open` says so,
//! naming the file and the pid, instead of trying the dead emulator's pseudo-terminal.
//!
//! The only test in its binary: it sets `SERVOSCORE_EMULATOR` for the whole process.

use servoscore_dynamixel::{BusFile, Dynamixel, DynamixelConfig, EMULATOR_ENV};
use servoscore_plugin_sdk::Hardware;

#[test]
fn open_refuses_a_stale_bus_file_naming_it_and_the_pid() {
    let dir = std::env::temp_dir().join(format!("servoscore-stale-bus-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bus.toml");
    // A pid that was a process and is not any more.
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let pid = child.id();
    child.wait().unwrap();
    // A pty that does exist (ours), so that only the pid says the emulator is gone.
    let file = BusFile {
        port: "/dev/ptmx".into(),
        audio_socket: dir.join("bus.toml.audio").display().to_string(),
        control_socket: dir.join("bus.toml.control").display().to_string(),
        pid,
        lock_step: false,
        rate_hz: None,
    };
    std::fs::write(&path, toml::to_string(&file).unwrap()).unwrap();
    // SAFETY: the only test in this binary, and no other thread reads the environment.
    unsafe { std::env::set_var(EMULATOR_ENV, &path) };
    let config: DynamixelConfig = toml::from_str(
        "port = \"emulator\"\nbaud = 3000000\naudio_socket = \"emulator\"\n\
         [[joints]]\nname = \"j\"\nid = 10\nmodel = \"XM540-W270\"\n\
         min_position = -1.0\nmax_position = 1.0\nmax_velocity = 5.0\nmax_effort = 4.0\n",
    )
    .unwrap();
    let err = Dynamixel::new(config)
        .unwrap()
        .open()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(&format!(
            "the emulator named by {} is not running (pid {pid})",
            path.display()
        )) && err.contains("servoscore emulate --rig RIG"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
