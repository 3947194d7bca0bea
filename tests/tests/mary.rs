//! The reference score, scores/mary.score, end to end; and every example score in scores/.

mod common;

use common::{check_keyframe_invariants, render_all};
use servoscore_otamatone::Otamatone;
use servoscore_plugin_sdk::{Calibration, PitchMap};
use servoscore_score::keyframes::Action;
use servoscore_score::{CompileOptions, Compiled, SourceFile};
use servoscore_tests::{example_scores, workspace_root};

fn mary_source() -> SourceFile {
    let path = workspace_root().join("scores/mary.score");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    SourceFile::new("scores/mary.score", text)
}

fn mary() -> Compiled {
    let source = mary_source();
    let mut instrument = Otamatone::nominal();
    let outcome = servoscore_score::compile(
        &source,
        &mut instrument,
        CompileOptions {
            strict: true,
            ..Default::default()
        },
    );
    assert!(
        outcome.diagnostics.is_empty(),
        "{}",
        render_all(&source, &outcome.diagnostics)
    );
    outcome.compiled.expect("mary compiles")
}

#[test]
fn mary_has_26_notes_pressed_and_released_once_each() {
    let c = mary();
    assert_eq!(c.timeline.notes.len(), 26);
    let count = |a: Action| c.keyframes.iter().filter(|k| k.action == a).count();
    assert_eq!(count(Action::Press), 26);
    assert_eq!(count(Action::Release), 26);
    assert_eq!(count(Action::Slide), 0);
    for i in 0..26 {
        let actions: Vec<Action> = c
            .keyframes
            .iter()
            .filter(|k| k.note == i)
            .map(|k| k.action)
            .collect();
        assert_eq!(
            actions,
            vec![Action::Move, Action::Press, Action::Release],
            "note {i}"
        );
    }
    check_keyframe_invariants(&c).unwrap();
}

#[test]
fn mary_lasts_24_seconds_at_4_80_and_starts_on_e4() {
    let c = mary();
    let notes = &c.timeline.notes;
    // 8 bars of 4/4 at 4=80: 32 quarters of 0.75 s.
    assert!((c.timeline.duration_s - 24.0).abs() < 1e-9);
    assert_eq!(c.timeline.title.as_deref(), Some("Mary Had a Little Lamb"));
    assert_eq!(notes[0].midi, 64.0);
    assert_eq!(notes[0].start_s, 0.0);
    assert!((notes[0].duration_s - 0.75).abs() < 1e-9);
    // The last note is the whole-note C4 of bar 8, from 21 s to 24 s.
    let last = notes.last().unwrap();
    assert_eq!(last.midi, 60.0);
    assert!((last.start_s - 21.0).abs() < 1e-9 && (last.duration_s - 3.0).abs() < 1e-9);
    // The melody, by hand: E D C D | E E E2 | D D D2 | E G G2 | E D C D | E E E E | D D E D | C1
    let melody = [
        64, 62, 60, 62, 64, 64, 64, 62, 62, 62, 64, 67, 67, 64, 62, 60, 62, 64, 64, 64, 64, 62, 62,
        64, 62, 60,
    ];
    let got: Vec<f64> = notes.iter().map(|n| n.midi).collect();
    assert_eq!(got, melody.map(f64::from).to_vec());
    // Notes follow one another without gaps.
    for w in notes.windows(2) {
        assert!((w[0].start_s + w[0].duration_s - w[1].start_s).abs() < 1e-9);
    }
}

#[test]
fn every_press_is_where_the_pitch_map_puts_its_note() {
    let c = mary();
    let o = Otamatone::nominal();
    let map: &PitchMap = &o.calibration().map;
    // The shipped calibration file names a point for every semitone from D3 to D6; Mary's notes
    // are all semitones, so each press lies exactly on one of those points.
    let shipped = Calibration::from_toml_str(servoscore_otamatone::NOMINAL_CALIBRATION_TOML)
        .expect("the nominal calibration parses");
    for k in c.keyframes.iter().filter(|k| k.action == Action::Press) {
        let note = &c.timeline.notes[k.note];
        assert_eq!(k.time_s, note.start_s, "a press is the note's onset");
        let expected = map.position_mm(note.hz).expect("in range");
        assert_eq!(k.position_mm, expected, "note {}", k.note);
        // Round trip: the position sounds the note's pitch again.
        let back = map.hz_at(k.position_mm).expect("on the stem");
        assert!(
            (back - note.hz).abs() <= note.hz * 1e-9,
            "note {}: {} Hz → {} mm → {back} Hz",
            k.note,
            note.hz,
            k.position_mm
        );
        let point = shipped
            .map
            .points()
            .iter()
            .find(|p| (p.hz - note.hz).abs() <= note.hz * 1e-12)
            .unwrap_or_else(|| panic!("no calibration point for {} Hz", note.hz));
        assert!(
            (point.position_mm - k.position_mm).abs() < 1e-9,
            "{point:?} vs {}",
            k.position_mm
        );
        assert_eq!(k.hz, note.hz);
    }
    // E4 by hand from the stem model x = L + a(1 − f_head/f): 150 + (150/7)(1 − 1174.659…/329.628…).
    let e4 = c
        .keyframes
        .iter()
        .find(|k| k.action == Action::Press)
        .unwrap();
    let model = 150.0 + 150.0 / 7.0 * (1.0 - 1_174.659_071_669_630_3 / 329.627_556_912_869_9);
    assert!((e4.position_mm - model).abs() < 1e-6, "{}", e4.position_mm);
}

#[test]
fn mary_json_snapshot() {
    let c = mary();
    insta::assert_snapshot!("mary_json", servoscore_score::output::to_json(&c));
}

#[test]
fn every_example_score_compiles_strictly() {
    let files = example_scores();
    assert!(
        files.iter().any(|f| f.ends_with("mary.score")),
        "scores/ has no mary.score: {files:?}"
    );
    let mut failures = Vec::new();
    for path in &files {
        let text = std::fs::read_to_string(path).unwrap();
        let name = path
            .strip_prefix(workspace_root())
            .unwrap_or(path)
            .display()
            .to_string();
        failures.extend(strict_failure(name, text));
    }
    assert!(
        failures.is_empty(),
        "{} of {} example scores fail with --strict:\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
}

/// What is wrong with `text` compiled with --strict: a diagnostic, no notes, broken keyframes.
fn strict_failure(name: String, text: String) -> Option<String> {
    let source = SourceFile::new(name.clone(), text);
    let mut instrument = Otamatone::nominal();
    let outcome = servoscore_score::compile(
        &source,
        &mut instrument,
        CompileOptions {
            strict: true,
            ..Default::default()
        },
    );
    if !outcome.diagnostics.is_empty() {
        return Some(render_all(&source, &outcome.diagnostics));
    }
    let compiled = outcome.compiled.expect("no diagnostics, so compiled");
    if compiled.timeline.notes.is_empty() {
        return Some(format!("{name}: no notes"));
    }
    check_keyframe_invariants(&compiled)
        .err()
        .map(|e| format!("{name}: {e}"))
}

#[test]
fn every_score_example_in_the_language_guide_compiles_strictly() {
    // The ```score blocks of docs/score-language.md are what a reader copies first.
    let guide = workspace_root().join("docs/score-language.md");
    let text = std::fs::read_to_string(&guide).unwrap();
    let mut blocks = Vec::new();
    let mut current: Option<(usize, String)> = None;
    for (i, line) in text.lines().enumerate() {
        match &mut current {
            None if line.trim_start() == "```score" => current = Some((i + 1, String::new())),
            Some(_) if line.trim_start().starts_with("```") => blocks.extend(current.take()),
            Some((_, block)) => {
                block.push_str(line.trim_start());
                block.push('\n');
            }
            None => {}
        }
    }
    assert!(
        blocks.len() >= 50,
        "only {} score blocks found",
        blocks.len()
    );
    let failures: Vec<String> = blocks
        .into_iter()
        .filter_map(|(line, block)| {
            strict_failure(
                format!("docs/score-language.md, block at line {line}"),
                block,
            )
        })
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
