//! The `servoscore` binary itself starts and answers, from the path cargo built it at.
//!
//! Having integration tests here also makes `cargo test --workspace` build the binary into
//! `target/<profile>/`, where the end-to-end CLI tests in `tests/` run it.

use std::process::Command;

#[test]
fn binary_prints_its_version() {
    let out = Command::new(env!("CARGO_BIN_EXE_servoscore"))
        .arg("--version")
        .output()
        .expect("the servoscore binary runs");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.starts_with("servoscore "), "{text}");
}

#[test]
fn usage_error_exits_with_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_servoscore"))
        .arg("no-such-command")
        .output()
        .expect("the servoscore binary runs");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no-such-command"));
}

/// `emulate` shows a broken rig file as every command does, at its file, line and column, and
/// fails before it opens anything (no pty, no bus file).
#[test]
fn emulate_names_a_broken_rigs_file_line_and_column() {
    use std::process::Stdio;
    use std::time::{Duration, Instant};

    let dir = std::env::temp_dir().join(format!("servoscore-cli-bad-rig-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rig = dir.join("bad.toml");
    let bus_file = dir.join("bus.toml");
    std::fs::write(&rig, "name = \"bad\"\n[hardware]\nplugin = \"dynamixel\n").unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_servoscore"))
        .arg("emulate")
        .arg("--rig")
        .arg(&rig)
        .arg("--bus-file")
        .arg(&bus_file)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the servoscore binary runs");
    // It must fail at once; an emulator that started would run until stopped.
    let started = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > Duration::from_secs(30) {
            child.kill().unwrap();
            panic!("emulate started on a broken rig instead of failing");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    let bus_written = bus_file.exists();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.starts_with("error: invalid rig\n"), "{err}");
    assert!(err.contains(&format!("{}:3:", rig.display())), "{err}");
    assert!(err.contains("plugin = \"dynamixel"), "{err}");
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(!bus_written, "a bus file was written for a broken rig");
}
