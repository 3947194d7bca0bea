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
