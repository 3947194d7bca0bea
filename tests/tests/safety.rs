//! The executor's watchdog seen from the command line: a safe stop keeps what was played.

use servoscore_tests::{assert_exit, run_in, text, workspace_root};

#[test]
fn a_following_error_stops_safely_names_the_joint_and_keeps_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let rig = std::fs::read_to_string(workspace_root().join("rigs/sim.toml")).unwrap();
    // A limit the factory gains miss once the arm moves: 10 mrad.
    let strict = rig.replace(
        "max_following_error_rad = 0.3",
        "max_following_error_rad = 0.01",
    );
    assert_ne!(strict, rig);
    std::fs::write(dir.path().join("strict.toml"), strict).unwrap();
    let mary = workspace_root().join("scores/mary.score");
    let o = run_in(
        dir.path(),
        &[
            "play",
            mary.to_str().unwrap(),
            "--rig",
            "strict.toml",
            "--out",
            "stopped",
        ],
    );
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(
        err.contains("stopped safely at") && err.contains("following-error limit 0.01"),
        "{err}"
    );
    assert!(err.contains("l_arm_joint"), "{err}");
    assert!(err.contains("(up to the stop)"), "{err}");
    // The lift was measured (the simulator answers every read): the message says how high.
    let finger = err
        .lines()
        .find_map(|l| l.strip_prefix("error: "))
        .and_then(|l| l.split("; ").last())
        .unwrap_or_default()
        .to_string();
    assert!(
        finger.starts_with("the finger was lifted (confirmed: ")
            && finger.ends_with(" mm above the stem)"),
        "{err}"
    );
    // What was played up to the stop is written, and the stop in the same words.
    let report = std::fs::read_to_string(dir.path().join("stopped/report.json")).unwrap();
    assert!(report.contains("\"notes\""), "{report}");
    let json: serde_json::Value = serde_json::from_str(&report).unwrap();
    let stop = &json["stop"];
    assert!(
        stop["reason"]
            .as_str()
            .is_some_and(|r| r.contains("following-error limit 0.01")),
        "{stop}"
    );
    assert!(
        stop["joint"]
            .as_str()
            .is_some_and(|j| j.starts_with("l_arm_joint")),
        "{stop}"
    );
    assert_eq!(stop["finger"]["state"], "lifted_confirmed", "{stop}");
    assert_eq!(stop["finger"]["message"], finger.as_str(), "{stop}");
    assert!(
        stop["finger"]["height_mm"].as_f64().unwrap() > 5.0,
        "{stop}"
    );
    assert!(err.contains(&format!(
        "stopped safely at {:.3} s in the score (cycle {})",
        stop["time_s"].as_f64().unwrap(),
        stop["cycle"]
    )));
    let log = std::fs::read_to_string(dir.path().join("stopped/run-log.csv")).unwrap();
    assert!(log.lines().count() > 2, "{log}");
    // A bad value in [control] is a clear error naming the field.
    let bad = rig.replace("max_failed_cycles = 3", "max_failed_cycles = -1");
    assert_ne!(bad, rig);
    std::fs::write(dir.path().join("bad.toml"), bad).unwrap();
    let o = run_in(
        dir.path(),
        &["play", mary.to_str().unwrap(), "--rig", "bad.toml"],
    );
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("max_failed_cycles"),
        "{}",
        text(&o.stderr)
    );
}
