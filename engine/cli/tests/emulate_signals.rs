//! `servoscore emulate` stopped by a plain `kill` (SIGTERM) or a closed terminal (SIGHUP) stops
//! as Ctrl-C does: its bus file and its sockets are removed, so that a rig does not find a bus
//! file naming a dead emulator's pseudo-terminal.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn rig() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../rigs/sciurus17-dynamixel.toml")
}

/// Waits (generously: the machine may be busy) until `done`, or fails saying `what`.
fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let started = Instant::now();
    while !done() {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "gave up waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn start(bus_file: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_servoscore"))
        .arg("emulate")
        .arg("--rig")
        .arg(rig())
        .arg("--bus-file")
        .arg(bus_file)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the servoscore binary runs")
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

/// Starts an emulator, sends it `signal` once its bus file is there, and checks that it exits
/// cleanly and leaves nothing behind.
fn stops_cleanly_on(signal: &str, dir: &Path) {
    let bus_file = dir.join(format!("bus-{signal}.toml"));
    let files = [
        bus_file.clone(),
        with_suffix(&bus_file, ".audio"),
        with_suffix(&bus_file, ".control"),
    ];
    let mut child = start(&bus_file);
    wait_for("the bus file", || {
        if let Ok(Some(status)) = child.try_wait() {
            panic!("`servoscore emulate` exited early: {status}");
        }
        bus_file.is_file()
    });
    for f in &files {
        assert!(f.exists(), "{} while it runs", f.display());
    }
    let killed = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(killed.success());
    let mut status = None;
    wait_for("the emulator to exit", || {
        status = child.try_wait().unwrap();
        status.is_some()
    });
    let status = status.unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(
        status.success(),
        "SIG{signal}: {status}, not a clean stop as on Ctrl-C; stderr: {stderr}"
    );
    for f in &files {
        assert!(!f.exists(), "{signal}: {} left behind", f.display());
    }
}

#[test]
fn sigterm_and_sighup_stop_the_emulator_cleanly_removing_its_files() {
    let dir =
        std::env::temp_dir().join(format!("servoscore-emulate-signals-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    stops_cleanly_on("TERM", &dir);
    stops_cleanly_on("HUP", &dir);
    let _ = std::fs::remove_dir_all(&dir);
}
