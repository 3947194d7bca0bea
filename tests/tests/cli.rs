//! The real `servoscore` binary, run as a user would.
//!
//! The binary is the one cargo built next to this test (`target/<profile>/servoscore`); run
//! `cargo test --workspace` so that it exists.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use servoscore_plugin_sdk::{CalibrationPoint, PitchMap};
use servoscore_tests::{assert_exit, servoscore_bin, workspace_root};

fn mary_path() -> PathBuf {
    workspace_root().join("scores/mary.score")
}

fn run(args: &[&str]) -> Output {
    Command::new(servoscore_bin())
        .args(args)
        .current_dir(workspace_root())
        .output()
        .expect("run servoscore")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn json(o: &Output) -> Value {
    serde_json::from_str(&stdout(o)).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}):\n{}\n--- stderr\n{}",
            stdout(o),
            stderr(o)
        )
    })
}

fn midis(v: &Value) -> Vec<f64> {
    v["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["midi"].as_f64().unwrap())
        .collect()
}

#[test]
fn check_accepts_mary() {
    let o = run(&["check", mary_path().to_str().unwrap()]);
    assert_exit(&o, 0);
    assert!(stderr(&o).contains("no errors"), "{}", stderr(&o));
}

#[test]
fn check_reports_file_line_col_and_a_caret() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(dir.path(), "bad.score", "c4 d4\nc4 dx e\n");
    let o = run(&["check", bad.to_str().unwrap()]);
    assert_exit(&o, 1);
    let err = stderr(&o);
    assert!(
        err.contains(&format!("{}:2:5", bad.display())),
        "no file:line:col in\n{err}"
    );
    assert!(err.contains("error: expected a duration"), "{err}");
    // The caret sits under the bad character of the quoted line.
    let lines: Vec<&str> = err.lines().collect();
    let quoted = lines
        .iter()
        .position(|l| l.ends_with("| c4 dx e"))
        .unwrap_or_else(|| panic!("the line is not quoted:\n{err}"));
    let caret = lines[quoted + 1];
    let x = lines[quoted].find("dx").unwrap() + 1;
    assert_eq!(caret.find('^'), Some(x), "caret misplaced:\n{err}");
}

#[test]
fn warnings_pass_unless_strict() {
    let dir = tempfile::tempdir().unwrap();
    let score = write(dir.path(), "warn.score", "c1 | c4 d e |\n");
    let o = run(&["check", score.to_str().unwrap()]);
    assert_exit(&o, 0);
    assert!(
        stderr(&o).contains("warning: this bar has 3 beats"),
        "{}",
        stderr(&o)
    );
    let o = run(&["check", "--strict", score.to_str().unwrap()]);
    assert_exit(&o, 1);
    assert!(
        stderr(&o).contains("this bar has 3 beats"),
        "{}",
        stderr(&o)
    );
    // compile follows the same rule.
    assert_exit(&run(&["compile", score.to_str().unwrap()]), 0);
    assert_exit(&run(&["compile", "--strict", score.to_str().unwrap()]), 1);
}

#[test]
fn check_fails_if_any_file_fails() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(dir.path(), "bad.score", "c4 C4\n");
    let o = run(&[
        "check",
        mary_path().to_str().unwrap(),
        bad.to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("bad.score:1:4"), "{}", stderr(&o));
}

#[test]
fn compile_json_has_notes_and_keyframes() {
    let o = run(&["compile", mary_path().to_str().unwrap(), "--format", "json"]);
    assert_exit(&o, 0);
    let v = json(&o);
    let notes = v["notes"].as_array().expect("notes");
    assert_eq!(notes.len(), 26);
    for n in notes {
        for field in [
            "index",
            "midi",
            "hz",
            "start_s",
            "duration_s",
            "velocity",
            "articulation",
            "line",
            "col",
        ] {
            assert!(n.get(field).is_some(), "note without {field}: {n}");
        }
    }
    assert_eq!(notes[0]["midi"], 64.0);
    assert_eq!(notes[0]["start_s"], 0.0);
    assert_eq!(notes[0]["duration_s"], 0.75);
    assert_eq!(notes[0]["velocity"], 80);
    assert_eq!(notes[0]["articulation"], "normal");
    assert_eq!(
        (notes[0]["line"].as_u64(), notes[0]["col"].as_u64()),
        (Some(8), Some(4))
    );
    let frames = v["keyframes"].as_array().expect("keyframes");
    assert_eq!(frames.len(), 78);
    let mut last = f64::NEG_INFINITY;
    for k in frames {
        for field in ["time_s", "action", "position_mm", "note"] {
            assert!(k.get(field).is_some(), "keyframe without {field}: {k}");
        }
        let t = k["time_s"].as_f64().unwrap();
        assert!(t > last);
        last = t;
        assert!(
            ["move", "press", "slide", "release"].contains(&k["action"].as_str().unwrap()),
            "{k}"
        );
    }
    assert_eq!(v["duration_s"], 24.0);
    // The default format is JSON too.
    let o2 = run(&["compile", mary_path().to_str().unwrap()]);
    assert_exit(&o2, 0);
    assert_eq!(json(&o2), v);
}

#[test]
fn compile_table() {
    let o = run(&[
        "compile",
        mary_path().to_str().unwrap(),
        "--format",
        "table",
    ]);
    assert_exit(&o, 0);
    let out = stdout(&o);
    assert!(out.starts_with("Mary Had a Little Lamb"), "{out}");
    assert!(
        out.contains("26 notes, 78 keyframes, 24.00 s on the otamatone"),
        "{out}"
    );
    assert!(out.lines().any(|l| l == "notes") && out.lines().any(|l| l == "keyframes"));
    assert!(out.contains("E4") && out.contains("press") && out.contains("release"));
}

#[test]
fn output_file_is_written_whole_and_nothing_else_is_left() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mary.json");
    let o = run(&[
        "compile",
        mary_path().to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    assert!(stdout(&o).is_empty(), "{}", stdout(&o));
    assert!(
        stderr(&o).contains("wrote 26 notes and 78 keyframes"),
        "{}",
        stderr(&o)
    );
    let written = std::fs::read_to_string(&out).unwrap();
    let direct = stdout(&run(&["compile", mary_path().to_str().unwrap()]));
    assert_eq!(written, direct);
    let entries: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        entries,
        vec!["mary.json".to_string()],
        "left behind: {entries:?}"
    );
    // Overwriting works too, with --output and the table format.
    let o = run(&[
        "compile",
        mary_path().to_str().unwrap(),
        "--format",
        "table",
        "--output",
        out.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    assert!(std::fs::read_to_string(&out).unwrap().starts_with("Mary"));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn output_into_a_missing_folder_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("no/such/folder/mary.json");
    let o = run(&[
        "compile",
        mary_path().to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("cannot write"), "{}", stderr(&o));
}

#[test]
fn custom_calibration_moves_the_presses() {
    let dir = tempfile::tempdir().unwrap();
    let points = [(140.0, 10.0), (300.0, 60.0), (1200.0, 140.0)];
    let mut text = String::from(
        "instrument = \"otamatone\"\nnominal = false\nsource = \"measured by hand\"\n",
    );
    for (hz, mm) in points {
        text.push_str(&format!("\n[[point]]\nhz = {hz:?}\nposition_mm = {mm:?}\n"));
    }
    let cal = write(dir.path(), "mine.toml", &text);
    let o = run(&[
        "compile",
        mary_path().to_str().unwrap(),
        "--calibration",
        cal.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    let v = json(&o);
    assert_eq!(v["instrument"]["calibration"], cal.to_str().unwrap());
    assert_eq!(v["instrument"]["calibration_nominal"], false);
    assert_eq!(v["instrument"]["min_hz"], 140.0);
    let map = PitchMap::new(
        points
            .iter()
            .map(|&(hz, position_mm)| CalibrationPoint { hz, position_mm })
            .collect(),
    )
    .unwrap();
    let nominal = json(&run(&["compile", mary_path().to_str().unwrap()]));
    for (k, n) in v["keyframes"]
        .as_array()
        .unwrap()
        .iter()
        .zip(nominal["keyframes"].as_array().unwrap())
    {
        if k["action"] != "press" {
            continue;
        }
        let hz = k["hz"].as_f64().unwrap();
        let pos = k["position_mm"].as_f64().unwrap();
        assert!((pos - map.position_mm(hz).unwrap()).abs() < 1e-9, "{k}");
        assert!(
            (pos - n["position_mm"].as_f64().unwrap()).abs() > 0.1,
            "the custom calibration did not move {k}"
        );
    }
}

#[test]
fn broken_calibration_names_the_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let cal = write(
        dir.path(),
        "broken.toml",
        "instrument = \"otamatone\"\nnominal = false\nsource = \"broken\"\n\
         [[point]]\nhz = 150\nposition_mm = 0\n[[point]]\nhz = 150\nposition_mm = 10\n",
    );
    let o = run(&[
        "check",
        mary_path().to_str().unwrap(),
        "--calibration",
        cal.to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    let err = stderr(&o);
    assert!(err.contains("invalid calibration file"), "{err}");
    assert!(err.contains("both have hz = 150"), "{err}");
    // The second point's hz, line 8, column 6.
    assert!(err.contains(&format!("{}:8:6", cal.display())), "{err}");
    // A calibration for another instrument, and a TOML error.
    let other = write(
        dir.path(),
        "kazoo.toml",
        "instrument = \"kazoo\"\nnominal = false\nsource = \"x\"\n",
    );
    let o = run(&[
        "check",
        mary_path().to_str().unwrap(),
        "--calibration",
        other.to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    assert!(
        stderr(&o).contains(&format!("{}:1:14", other.display())),
        "{}",
        stderr(&o)
    );
    let toml = write(
        dir.path(),
        "syntax.toml",
        "instrument = \"otamatone\"\nnominal = \n",
    );
    let o = run(&[
        "compile",
        mary_path().to_str().unwrap(),
        "--calibration",
        toml.to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    assert!(
        stderr(&o).contains(&format!("{}:2:", toml.display())),
        "{}",
        stderr(&o)
    );
}

#[test]
fn transpose_auto_moves_by_octaves() {
    let dir = tempfile::tempdir().unwrap();
    // C2–F2 is two octaves below the otamatone's D3–D6.
    let low = write(dir.path(), "low.score", "o2 c4 d e f\n");
    let o = run(&["compile", low.to_str().unwrap()]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("outside the otamatone's playable range"));
    let o = run(&["compile", low.to_str().unwrap(), "--transpose", "auto"]);
    assert_exit(&o, 0);
    let v = json(&o);
    assert_eq!(v["transposed_by"], 24);
    assert_eq!(midis(&v), vec![60.0, 62.0, 64.0, 65.0]);
    // Already in range: no shift.
    let o = run(&[
        "compile",
        mary_path().to_str().unwrap(),
        "--transpose",
        "auto",
    ]);
    assert_exit(&o, 0);
    assert_eq!(json(&o)["transposed_by"], 0);
    let table = run(&[
        "compile",
        low.to_str().unwrap(),
        "--transpose",
        "auto",
        "--format",
        "table",
    ]);
    assert!(
        stdout(&table).contains("transposed by +24 semitones"),
        "{}",
        stdout(&table)
    );
}

#[test]
fn transpose_by_semitones() {
    let dir = tempfile::tempdir().unwrap();
    let high = write(dir.path(), "high.score", "o5 c4 d e\n");
    for args in [vec!["--transpose", "-12"], vec!["--transpose=-12"]] {
        let mut all = vec!["compile", high.to_str().unwrap()];
        all.extend(args.iter());
        let o = run(&all);
        assert_exit(&o, 0);
        let v = json(&o);
        assert_eq!(v["transposed_by"], -12);
        assert_eq!(midis(&v), vec![60.0, 62.0, 64.0]);
        let hz = v["notes"][0]["hz"].as_f64().unwrap();
        assert!((hz - 440.0 * (-9.0_f64 / 12.0).exp2()).abs() < 1e-9);
    }
    let o = run(&["compile", high.to_str().unwrap(), "--transpose", "+2"]);
    assert_exit(&o, 0);
    assert_eq!(midis(&json(&o)), vec![74.0, 76.0, 78.0]);
    let o = run(&["compile", high.to_str().unwrap(), "--transpose", "100"]);
    assert_exit(&o, 2);
    assert!(stderr(&o).contains("from -48 to 48"), "{}", stderr(&o));
}

#[test]
fn help_of_every_subcommand_shows_an_example() {
    for args in [
        vec!["--help"],
        vec!["check", "--help"],
        vec!["compile", "--help"],
        vec!["help", "check"],
        vec!["help", "compile"],
        vec!["play", "--help"],
    ] {
        let o = run(&args);
        assert_exit(&o, 0);
        let out = stdout(&o);
        assert!(out.contains("Examples:"), "{args:?}:\n{out}");
        assert!(
            out.lines()
                .any(|l| l.trim_start().starts_with("servoscore ") && l.contains(".score")),
            "{args:?} shows no example command:\n{out}"
        );
    }
}

#[test]
fn missing_input_is_a_clear_error() {
    for args in [
        vec!["check", "no-such-file.score"],
        vec!["compile", "no-such-file.score"],
        vec!["compile", "no-such-file.score", "-o", "x.json"],
    ] {
        let o = run(&args);
        assert_exit(&o, 1);
        let err = stderr(&o);
        assert!(
            err.contains("cannot read 'no-such-file.score'"),
            "{args:?}:\n{err}"
        );
        assert!(stdout(&o).is_empty());
    }
    assert!(!workspace_root().join("x.json").exists());
    let o = run(&[
        "check",
        mary_path().to_str().unwrap(),
        "--calibration",
        "no-such-calibration.toml",
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("cannot read 'no-such-calibration.toml'"));
}

#[test]
fn non_utf8_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("latin1.score");
    std::fs::write(&path, b"c4 d4 \xe9 e4\n").unwrap();
    let o = run(&["check", path.to_str().unwrap()]);
    assert_exit(&o, 1);
    assert!(
        stderr(&o).contains("is not UTF-8 text (invalid byte at offset 6)"),
        "{}",
        stderr(&o)
    );
}

// ---------------------------------------------------------------- play

/// `servoscore play` as a newcomer runs it: every output is written, and the report holds what
/// the issue asks for.
#[test]
fn play_writes_the_report_the_audio_the_log_and_the_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mary-run");
    let o = run(&[
        "play",
        mary_path().to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_exit(&o, 0);
    let table = stdout(&o);
    assert!(table.contains("26 notes: 26 heard"), "{table}");
    assert!(table.contains("error norm"), "{table}");
    for name in [
        "report.json",
        "performance.wav",
        "run-log.csv",
        "fingertip.svg",
        "pitch.svg",
    ] {
        let path = out.join(name);
        let len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        assert!(len > 100, "{} is missing or empty", path.display());
    }
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let notes = report["notes"].as_array().unwrap();
    assert_eq!(notes.len(), 26);
    for key in [
        "index",
        "line",
        "target_hz",
        "measured_hz",
        "cents_error",
        "onset_error_ms",
        "separated",
    ] {
        assert!(
            notes.iter().all(|n| n.get(key).is_some()),
            "a note lacks {key}"
        );
    }
    assert_eq!(notes[0]["line"], 8);
    assert!((notes[0]["target_hz"].as_f64().unwrap() - 329.63).abs() < 0.01);
    assert!(report["error_norm_mm"]["y"].as_f64().unwrap() > 0.0);
    assert!(report["error_norm_mm"]["z"].as_f64().unwrap() > 0.0);
    assert!(report["duration_s"].as_f64().unwrap() > 24.0);
    assert!(report["wall_s"].as_f64().unwrap() > 0.0);
    // The WAV is 44.1 kHz mono 16-bit and as long as the run.
    let wav = std::fs::read(out.join("performance.wav")).unwrap();
    assert_eq!(&wav[..4], b"RIFF");
    assert_eq!(u32::from_le_bytes(wav[24..28].try_into().unwrap()), 44_100);
    let seconds = (wav.len() - 44) as f64 / 2.0 / 44_100.0;
    assert!(
        (seconds - report["duration_s"].as_f64().unwrap()).abs() < 0.01,
        "{seconds} s"
    );
    let log = std::fs::read_to_string(out.join("run-log.csv")).unwrap();
    assert!(log.starts_with("cycle,time_s,measured_at_s,command_l_arm_joint1_rad"));
    assert!(log.lines().count() > 200 * 24);
}

#[test]
fn play_twice_with_the_same_seed_gives_the_same_report() {
    let dir = tempfile::tempdir().unwrap();
    let report = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        let o = run(&[
            "play",
            mary_path().to_str().unwrap(),
            "--seed",
            seed,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_exit(&o, 0);
        let mut v: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap())
                .unwrap();
        v["wall_s"] = Value::Null;
        v
    };
    assert_eq!(report("a", "5"), report("b", "5"));
}

#[test]
fn play_reports_score_errors_and_bad_gains_files_with_their_place() {
    let dir = tempfile::tempdir().unwrap();
    let bad_score = write(dir.path(), "bad.score", "c4 d4 | e4 q4 |\n");
    let o = run(&[
        "play",
        bad_score.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("bad.score:1:"), "{}", stderr(&o));
    assert!(
        !dir.path().join("x").exists(),
        "nothing is written for a score with errors"
    );
    let gains = write(
        dir.path(),
        "gains.toml",
        "[[joints]]\njoint = \"l_arm_joint1\"\nkp = 6.25\nki = 0\nkd = 0\n\n[[joints]]\njoint = \"l_arm_joint2\"\nkp = \"fast\"\n",
    );
    let o = run(&[
        "play",
        mary_path().to_str().unwrap(),
        "--gains",
        gains.to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    let err = stderr(&o);
    assert!(err.contains("gains.toml:9:6"), "{err}");
    let unknown = write(
        dir.path(),
        "unknown.toml",
        "[[joints]]\njoint = \"elbow\"\nkp = 1\nki = 0\nkd = 0\n",
    );
    let o = run(&[
        "play",
        mary_path().to_str().unwrap(),
        "--gains",
        unknown.to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    assert!(stderr(&o).contains("'elbow'"), "{}", stderr(&o));
}

#[test]
fn play_refuses_a_passage_too_fast_for_the_arm_naming_the_note() {
    let dir = tempfile::tempdir().unwrap();
    let fast = write(
        dir.path(),
        "fast.score",
        "\\tempo 4=400 o3 d64 d''' d d''' d d''' d d''' |\n",
    );
    let o = run(&[
        "play",
        fast.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_exit(&o, 1);
    let err = stderr(&o);
    assert!(
        err.contains("too fast for l_arm_joint") && err.contains("(line 1, column"),
        "{err}"
    );
}

/// Runs the binary with standard output or standard error (`stream`) connected to a pipe whose
/// reading end is already closed, the other stream captured: every write to it fails with a
/// broken pipe, as when `| head -1` has stopped reading.
fn run_into_closed_pipe(args: &[&str], stream: &str) -> Output {
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let mut command = Command::new(servoscore_bin());
    command.args(args).current_dir(workspace_root());
    match stream {
        "stdout" => command.stdout(writer).stderr(std::process::Stdio::piped()),
        _ => command.stderr(writer).stdout(std::process::Stdio::piped()),
    };
    command
        .spawn()
        .expect("run servoscore")
        .wait_with_output()
        .expect("servoscore ends")
}

#[test]
fn a_closed_standard_error_ends_quietly_with_the_usual_status() {
    // `servoscore check several_errors.score 2>&1 | head -1` used to panic (exit status 101).
    let o = run_into_closed_pipe(
        &["check", "tests/diagnostics/several_errors.score"],
        "stderr",
    );
    // The score has errors: status 1, as with a reader that reads everything.
    assert_eq!(o.status.code(), Some(1), "{:?}", o.status);
    let o = run_into_closed_pipe(&["check", mary_path().to_str().unwrap()], "stderr");
    assert_eq!(o.status.code(), Some(0), "{:?}", o.status);
}

#[test]
fn a_closed_standard_output_ends_quietly_with_the_usual_status() {
    for format in ["json", "table"] {
        let o = run_into_closed_pipe(
            &["compile", "--format", format, mary_path().to_str().unwrap()],
            "stdout",
        );
        assert_exit(&o, 0);
        assert_eq!(stderr(&o), "", "{format}: nothing to say on standard error");
    }
    // A command that prints with println! (the plugin list) as well.
    let o = run_into_closed_pipe(&["plugins"], "stdout");
    assert_exit(&o, 0);
    assert_eq!(stderr(&o), "");
}
