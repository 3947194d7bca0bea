//! Listening in a room: `servoscore play` of Mary on the simulated rig with the simulator's room
//! reverb on judges every note as it does dry, and a wrong instrument is still reported wrong
//! (score-informed judging narrows the search, it does not snap to the score).

use std::path::Path;

use serde_json::Value;
use servoscore_tests::{assert_exit, run_in, workspace_root};

/// The built-in rig, edited by `edit`, written into `dir` as `name`.
fn rig(dir: &Path, name: &str, edit: impl Fn(&str) -> String) -> String {
    let text = std::fs::read_to_string(workspace_root().join("rigs/sim.toml")).unwrap();
    let edited = edit(&text);
    assert_ne!(edited, text, "the edit changed nothing");
    let path = dir.join(name);
    std::fs::write(&path, edited).unwrap();
    path.display().to_string()
}

/// The built-in rig's file, as it is.
fn builtin_rig() -> String {
    workspace_root().join("rigs/sim.toml").display().to_string()
}

/// A reverberant room: 1.2 s to decay by 60 dB, the microphone at about half the critical
/// distance (the reverberation 6 dB under the direct sound; on the room's resonances, G4 here,
/// it rings 9 dB over the dry level).
fn with_reverb(text: &str) -> String {
    text.replace(
        "\n[robot]\n",
        "\n[hardware.config.otamatone.reverb]\nrt60_s = 1.2\nwet = 0.5\nseed = 7\n\n[robot]\n",
    )
}

/// The simulated instrument a semitone sharp of the rig's: every note sounds 100 cents higher.
fn a_semitone_sharp(text: &str) -> String {
    let sharp = 1157.04 * 2f64.powf(1.0 / 12.0);
    text.replace("head_hz = 1157.04", &format!("head_hz = {sharp:.4}"))
}

/// `play` of Mary on `rig` into `dir/out`: the report's notes.
fn play_mary(dir: &Path, rig: &str, out: &str) -> Vec<Value> {
    let mary = workspace_root().join("scores/mary.score");
    let o = run_in(
        dir,
        &["play", mary.to_str().unwrap(), "--rig", rig, "--out", out],
    );
    assert_exit(&o, 0);
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(out).join("report.json")).unwrap())
            .unwrap();
    let notes = report["notes"].as_array().unwrap().clone();
    assert_eq!(notes.len(), 26);
    notes
}

fn number(note: &Value, key: &str) -> f64 {
    note[key]
        .as_f64()
        .unwrap_or_else(|| panic!("note {}: no {key}: {note}", note["index"]))
}

/// Every note heard at the pitch and (within the look-ahead) the time it is heard dry, and
/// struck again where it is struck again: in the room the level never falls silent between
/// notes, and the previous note rings on. One onset is late in this room: Mary's note 14, an E
/// after a half-note G that rings 9 dB over the dry level on the room's resonance, so that
/// neither the level nor the pitch shows the E until the G has died down (80 ms).
#[test]
fn mary_in_a_reverberant_room_is_judged_note_for_note_as_dry() {
    let dir = tempfile::tempdir().unwrap();
    let dry = play_mary(dir.path(), &builtin_rig(), "dry");
    let room = play_mary(
        dir.path(),
        &rig(dir.path(), "room.toml", with_reverb),
        "room",
    );
    let mut onset_differences = Vec::new();
    for (d, r) in dry.iter().zip(&room) {
        let index = &d["index"];
        let (dry_hz, room_hz) = (number(d, "measured_hz"), number(r, "measured_hz"));
        let cents = 1200.0 * (room_hz / dry_hz).log2();
        assert!(
            cents.abs() < 5.0,
            "note {index}: {room_hz:.2} Hz in the room, {dry_hz:.2} Hz dry ({cents:+.1} cents)"
        );
        assert_eq!(r["separated"], true, "note {index} in the room: {r}");
        let (dry_ms, room_ms) = (number(d, "onset_error_ms"), number(r, "onset_error_ms"));
        assert!(
            (room_ms - dry_ms).abs() <= 100.0,
            "note {index}: onset {room_ms:+.1} ms in the room, {dry_ms:+.1} ms dry"
        );
        onset_differences.push((room_ms - dry_ms).abs());
    }
    let mean = onset_differences.iter().sum::<f64>() / onset_differences.len() as f64;
    assert!(
        mean < 10.0,
        "onsets {mean:.1} ms from dry on average: {onset_differences:?}"
    );
}

#[test]
fn an_instrument_a_semitone_sharp_is_reported_a_semitone_sharp_dry_and_in_a_room() {
    let dir = tempfile::tempdir().unwrap();
    let dry = play_mary(dir.path(), &builtin_rig(), "dry");
    let sharp = play_mary(
        dir.path(),
        &rig(dir.path(), "sharp.toml", a_semitone_sharp),
        "sharp",
    );
    let sharp_room = play_mary(
        dir.path(),
        &rig(dir.path(), "sharp-room.toml", |t| {
            with_reverb(&a_semitone_sharp(t))
        }),
        "sharp-room",
    );
    for (d, (s, sr)) in dry.iter().zip(sharp.iter().zip(&sharp_room)) {
        let index = &d["index"];
        let dry_cents = number(d, "cents_error");
        for (what, note) in [("dry", s), ("in the room", sr)] {
            let off = number(note, "cents_error") - dry_cents;
            assert!(
                (off - 100.0).abs() < 5.0,
                "note {index} {what}: {off:+.1} cents from the in-tune instrument's error, not +100"
            );
        }
    }
}
