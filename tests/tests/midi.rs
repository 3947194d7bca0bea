//! MIDI import and export end to end: MIDI files built here → `servoscore_score::midi::import` →
//! the score compiled → the same notes; every example score → export → import → the same
//! notes; the CLI (`import`, `export`, and `compile`/`check` on a `.mid`); and mutated files
//! that must never panic.
//!
//! The binary tests need `cargo build -p servoscore` first (see `servoscore_bin`).

use proptest::prelude::*;
use servoscore::SourceFile;
use servoscore_score::eval::{Approach, Note, Timeline};
use servoscore_score::midi::smf::build::{FileBuilder, TrackBuilder};
use servoscore_score::midi::smf::{self, WarningKind};
use servoscore_score::midi::{ImportOptions, Imported, import};
use servoscore_tests::{assert_exit, example_scores, run_in, text};

mod common;

/// Within this much, two times are the same (the 1 ms, and float rounding).
const TIME_TOLERANCE_S: f64 = 0.001 + 1e-9;
/// Within this much (in semitones), two pitches are the same: half a cent.
const PITCH_TOLERANCE: f64 = 0.005;

fn import_ok(bytes: &[u8]) -> Imported {
    import_with(bytes, ImportOptions::default())
}

fn import_with(bytes: &[u8], options: ImportOptions) -> Imported {
    import(bytes, &options).unwrap_or_else(|e| panic!("import failed: {e}"))
}

/// The imported score compiled to notes; it must have no diagnostic at all.
fn compiled(imported: &Imported) -> Timeline {
    let source = SourceFile::new("imported.score", imported.score.clone());
    let (performance, diags) = servoscore_score::notes(&source);
    assert!(
        diags.is_empty(),
        "the imported score has diagnostics:\n{}\n--- score\n{}",
        common::render_all(&source, &diags),
        imported.score
    );
    performance
}

/// (midi, start, duration, velocity) expected from the MIDI file's melody, straight from the
/// reader's ticks and tempo map (not from the score writer).
fn melody_notes(imported: &Imported) -> Vec<(f64, f64, f64, u8)> {
    let tempo = &imported.song.tempo;
    imported
        .melody
        .notes
        .iter()
        .map(|n| {
            (
                f64::from(n.key),
                tempo.seconds(n.start),
                tempo.span_seconds(n.start, n.end),
                n.velocity,
            )
        })
        .collect()
}

#[track_caller]
fn assert_same_notes(got: &[Note], want: &[(f64, f64, f64, u8)], score: &str) {
    let show = |i: usize| {
        format!(
            "note {i}: got {:?}, want {:?}\n--- score\n{score}",
            got.get(i)
                .map(|n| (n.midi, n.start_s, n.duration_s, n.velocity)),
            want.get(i)
        )
    };
    assert_eq!(got.len(), want.len(), "{}", show(got.len().min(want.len())));
    for (i, (n, w)) in got.iter().zip(want).enumerate() {
        assert!((n.midi - w.0).abs() < PITCH_TOLERANCE, "pitch: {}", show(i));
        assert!(
            (n.start_s - w.1).abs() < TIME_TOLERANCE_S,
            "onset: {}",
            show(i)
        );
        assert!(
            (n.duration_s - w.2).abs() < TIME_TOLERANCE_S,
            "duration: {}",
            show(i)
        );
        assert_eq!(n.velocity, w.3, "velocity: {}", show(i));
        assert!((n.gate - 1.0).abs() < 1e-12, "gate: {}", show(i));
    }
}

/// A file in 3/4 at 90 bpm in D major with a tempo change in the middle of a tied note, a
/// triplet, a dotted rhythm, a quintuplet, accidentals, a rest and velocity changes.
fn notated_file() -> Vec<u8> {
    let q = 480u64;
    let mut conductor = TrackBuilder::new();
    conductor
        .track_name("Notated")
        .tempo(666_667)
        .time_signature(3, 2)
        .key_signature(2, false)
        .at(5 * q)
        .tempo(500_000);
    let mut melody = TrackBuilder::new();
    melody.track_name("Melody");
    // (key, start, length) in ticks.
    let notes: &[(u8, u64, u64)] = &[
        (62, 0, q),             // D
        (66, q, q / 2),         // F#
        (65, q + q / 2, q / 2), // F natural
        (69, 2 * q, q + q / 2), // A dotted quarter, across the bar line
        (71, 3 * q + q / 2, q / 2),
        (73, 4 * q, 2 * q), // across the tempo change at 5q
        (74, 6 * q, q / 3), // triplet eighths
        (76, 6 * q + q / 3, q / 3),
        (78, 6 * q + 2 * q / 3, q / 3),
        (79, 7 * q, q / 5), // quintuplet sixteenth, then a rest of 4/5 of a quarter
        (70, 8 * q, 3 * q), // B flat, a whole bar
    ];
    for (i, &(key, start, len)) in notes.iter().enumerate() {
        let velocity = if i < 3 { 80 } else { 101 };
        melody
            .at(start)
            .note_on(0, key, velocity)
            .at(start + len)
            .note_off(0, key);
    }
    FileBuilder::new(1, q as u16)
        .track(conductor)
        .track(melody)
        .build()
}

#[test]
fn a_notated_file_imports_as_readable_music_that_plays_the_same_notes() {
    let imported = import_ok(&notated_file());
    assert!(imported.warnings.is_empty(), "{:?}", imported.warnings);
    let score = &imported.score;
    for expected in [
        "title = \"Notated\"",
        "tempo = \"4=90\"",
        "meter = \"3/4\"",
        "key = \"d major\"",
        "gate = \"100%\"",
        "\\tempo 4=120",
        "\\tuplet 3/2 { d8 e f }",
        " fn ",
        "a4~ |\na8 b o5 c4~ \\tempo 4=120 c |",
        "\\vel 101",
        "o4 a#~ |\na#2 r4 |]",
    ] {
        assert!(score.contains(expected), "missing {expected:?} in\n{score}");
    }
    assert!(
        !score.contains("ms"),
        "every length is a note value:\n{score}"
    );
    let performance = compiled(&imported);
    assert_same_notes(&performance.notes, &melody_notes(&imported), score);
}

#[test]
fn timing_that_is_no_note_value_is_written_in_milliseconds() {
    // Played by hand: onsets and lengths off the grid.
    let mut t = TrackBuilder::new();
    let mut at = 7u64;
    for (i, key) in [60u8, 64, 67, 72, 67, 64, 60].iter().enumerate() {
        let len = 400 + 37 * i as u64;
        t.at(at)
            .note_on(0, *key, 70 + i as u8)
            .at(at + len)
            .note_off(0, *key);
        at += len + 13 * (i as u64 % 3);
    }
    let imported = import_ok(&FileBuilder::new(0, 480).track(t).build());
    assert!(imported.score.contains("ms"), "{}", imported.score);
    let performance = compiled(&imported);
    assert_same_notes(
        &performance.notes,
        &melody_notes(&imported),
        &imported.score,
    );
}

#[test]
fn smpte_and_extreme_tempos_keep_their_times() {
    let mut t = TrackBuilder::new();
    for i in 0..6u64 {
        t.at(i * 100)
            .note_on(0, 60 + i as u8, 90)
            .at(i * 100 + 77)
            .note_off(0, 60 + i as u8);
    }
    for file in [
        FileBuilder::smpte(0, 29, 40).track_ref(&t).build(),
        FileBuilder::smpte(0, 25, 4).track_ref(&t).build(),
    ] {
        let imported = import_ok(&file);
        let performance = compiled(&imported);
        assert_same_notes(
            &performance.notes,
            &melody_notes(&imported),
            &imported.score,
        );
    }
    // 0.03 s a quarter note (2000 bpm) and 4 s a quarter note.
    let mut fast = TrackBuilder::new();
    fast.tempo(30_000);
    for i in 0..4u64 {
        fast.at(i * 960)
            .note_on(0, 70, 90)
            .at(i * 960 + 480)
            .note_off(0, 70);
    }
    fast.at(3840)
        .tempo(4_000_000)
        .note_on(0, 72, 90)
        .at(4800)
        .note_off(0, 72);
    let imported = import_ok(&FileBuilder::new(0, 480).track(fast).build());
    assert!(
        imported.score.contains("tempo = \"2=1000\""),
        "{}",
        imported.score
    );
    assert!(
        imported.score.contains("\\tempo 4=15"),
        "{}",
        imported.score
    );
    let performance = compiled(&imported);
    assert_same_notes(
        &performance.notes,
        &melody_notes(&imported),
        &imported.score,
    );
}

#[test]
fn notes_too_short_to_time_are_folded_or_dropped_with_a_warning() {
    // At 960 ticks a quarter and 120 bpm a tick is 0.52 ms.
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90)
        .at(960)
        .note_off(0, 60)
        .at(961) // a 0.52 ms rest: folded into the C
        .note_on(0, 62, 90)
        .at(1921)
        .note_off(0, 62)
        .note_on(0, 64, 90)
        .at(1922) // a 0.52 ms note: dropped
        .note_off(0, 64)
        .note_on(0, 65, 90)
        .at(2882)
        .note_off(0, 65);
    let imported = import_ok(&FileBuilder::new(0, 960).track(t).build());
    let performance = compiled(&imported);
    let midis: Vec<f64> = performance.notes.iter().map(|n| n.midi).collect();
    assert_eq!(midis, vec![60.0, 62.0, 65.0]);
    let w = imported
        .warnings
        .iter()
        .find(|w| w.kind == WarningKind::ZeroLengthNote)
        .expect("a warning for the dropped note");
    assert!(
        w.message.contains("E4") && w.message.contains("1 ms"),
        "{w}"
    );
    let mut want = melody_notes(&imported);
    want.remove(2);
    assert_same_notes(&performance.notes, &want, &imported.score);
}

#[test]
fn pitch_bends_become_slides_and_cents() {
    // 480 ticks a quarter at 120 bpm: a tick is 1/960 s.
    let mut t = TrackBuilder::new();
    // +15 cents with a ±12 range: 8192 + 102 is 14.94 cents.
    t.bend_range(0, 12, 0).pitch_bend(0, 8192 + 102);
    t.note_on(0, 64, 90).at(480);
    // A ramp from +15 cents up to two semitones over 48 ticks (50 ms), from 0.5 s.
    for k in 0..=12u64 {
        let semitones = 0.15 + (2.0 - 0.15) * k as f64 / 12.0;
        t.at(480 + 4 * k)
            .pitch_bend(0, (8192.0 + semitones / 12.0 * 8192.0).round() as u16);
    }
    // An instant step down a semitone at 1.5 s, and the end at 2 s.
    t.at(1440)
        .pitch_bend(0, 8192 + 8192 / 12)
        .at(1920)
        .note_off(0, 64);
    t.pitch_bend(0, 8192)
        .note_on(0, 60, 70)
        .at(2400)
        .note_off(0, 60);
    let imported = import_ok(&FileBuilder::new(0, 480).track(t).build());
    let score = &imported.score;
    assert!(score.contains("e550ms+14.94c"), "{score}");
    assert!(score.contains("~>[50ms]"), "{score}");
    assert!(
        score.contains('(') && score.contains(')'),
        "a slur for the step:\n{score}"
    );
    let performance = compiled(&imported);
    let notes = &performance.notes;
    let want = [
        (64.15, 0.0, 0.55),
        (66.0, 0.55, 0.95),
        (65.0, 1.5, 0.5),
        (60.0, 2.0, 0.5),
    ];
    assert_eq!(notes.len(), want.len(), "{score}");
    for (n, w) in notes.iter().zip(want) {
        assert!((n.midi - w.0).abs() < 0.01, "{n:?} vs {w:?}\n{score}");
        assert!((n.start_s - w.1).abs() < TIME_TOLERANCE_S, "{n:?} vs {w:?}");
        assert!(
            (n.duration_s - w.2).abs() < TIME_TOLERANCE_S,
            "{n:?} vs {w:?}"
        );
    }
    match notes[1].approach {
        Approach::Slide(shape) => {
            assert!((shape.start_s - 0.5).abs() < 1e-6, "{shape:?}");
            assert!((shape.duration_s - 0.050).abs() < 1e-6, "{shape:?}");
        }
        other => panic!("expected a slide, got {other:?}"),
    }
    assert_eq!(notes[2].approach, Approach::Legato);
    assert_eq!(notes[3].approach, Approach::Detached);
}

#[test]
fn a_band_file_plays_its_lead_and_says_what_it_dropped() {
    let mut chords = TrackBuilder::new();
    chords.track_name("Chords");
    let mut lead = TrackBuilder::new();
    lead.track_name("Lead vocal");
    let mut drums = TrackBuilder::new();
    for bar in 0..2u64 {
        for key in [48u8, 52, 55] {
            chords.at(bar * 1920).note_on(0, key, 60);
        }
        for key in [48u8, 52, 55] {
            chords.at(bar * 1920 + 1920).note_off(0, key);
        }
    }
    // (tick, key, on): the fourth note is held under the fifth, which shortens it.
    let mut events: Vec<(u64, u8, bool)> = Vec::new();
    for (i, key) in [67u8, 69, 71, 72, 74, 72, 71, 69].iter().enumerate() {
        let at = i as u64 * 480;
        let len = if i == 3 { 720 } else { 480 };
        events.push((at, *key, true));
        events.push((at + len, *key, false));
    }
    events.sort_by_key(|e| (e.0, e.2));
    for (tick, key, on) in events {
        lead.at(tick);
        if on {
            lead.note_on(1, key, 100);
        } else {
            lead.note_off(1, key);
        }
    }
    for i in 0..16u64 {
        drums
            .at(i * 240)
            .note_on(9, 42, 100)
            .at(i * 240 + 100)
            .note_off(9, 42);
    }
    let file = FileBuilder::new(1, 480)
        .track(chords)
        .track(lead)
        .track(drums)
        .build();
    let imported = import_ok(&file);
    assert_eq!(imported.melody.chosen, vec![(1, 1)]);
    assert_eq!(imported.melody.shortened, 1);
    assert!(
        imported
            .score
            .contains("% Melody: track 2 \"Lead vocal\" channel 2 — 8 notes; the skyline dropped 0 and shortened 1."),
        "{}",
        imported.score
    );
    assert!(
        imported.score.contains("track 1 \"Chords\" channel 1"),
        "{}",
        imported.score
    );
    let performance = compiled(&imported);
    assert_same_notes(
        &performance.notes,
        &melody_notes(&imported),
        &imported.score,
    );

    let bass = import_with(
        &file,
        ImportOptions {
            reduce: smf::ReduceOptions {
                track: Some(1),
                priority: smf::Priority::Lowest,
                ..smf::ReduceOptions::default()
            },
            ..ImportOptions::default()
        },
    );
    let performance = compiled(&bass);
    assert!(performance.notes.iter().all(|n| n.midi == 48.0));
    assert_eq!(bass.melody.dropped, 4);
}

/// Effective (pitch, onset, sounding length, velocity) of compiled notes, as a synthesiser
/// hears them: a note joined to the next by a slur or slide sounds until it, others for their
/// gate; a note reached by a slide that arrives before its onset starts where it arrives.
///
/// A note reached by a slide is part of the MIDI note it slides from, whose velocity it has
/// (one MIDI note has one velocity): its velocity is given as `0` here, not compared.
fn heard(timeline: &Timeline) -> Vec<(f64, f64, f64, u8)> {
    let notes = &timeline.notes;
    let mut out: Vec<(f64, f64, f64, u8)> = Vec::new();
    for (i, n) in notes.iter().enumerate() {
        let joined = notes.get(i + 1).is_some_and(|m| {
            matches!(m.approach, Approach::Legato | Approach::Slide(_))
                && (m.start_s - (n.start_s + n.duration_s)).abs() < 1e-6
        });
        let mut start = n.start_s;
        let end = n.start_s
            + if joined {
                n.duration_s
            } else {
                n.duration_s * n.gate
            };
        if let Approach::Slide(shape) = n.approach {
            let arrives = shape.start_s + shape.duration_s;
            if arrives < start - 1e-9 {
                start = arrives;
                if let Some(prev) = out.last_mut() {
                    prev.2 = arrives - prev.1;
                }
            }
        }
        let velocity = match n.approach {
            Approach::Slide(_) => 0,
            _ => n.velocity,
        };
        out.push((n.midi, start, end - start, velocity));
    }
    out
}

#[test]
fn every_example_score_survives_export_and_import() {
    let scores = example_scores();
    assert!(scores.len() >= 5, "the example scores are missing");
    for path in scores {
        let text = std::fs::read_to_string(&path).unwrap();
        let source = SourceFile::new(path.display().to_string(), text);
        let (original, _) = servoscore_score::notes(&source);
        let (exported, _) = servoscore_score::midi::export(&source)
            .unwrap_or_else(|d| panic!("{} does not export: {d:?}", path.display()));
        let imported = import_ok(&exported.bytes);
        let back = compiled(&imported);
        let want = heard(&original);
        // Re-imported notes are pressed for their whole length (gate 100 %).
        let got: Vec<Note> = back.notes.clone();
        assert_eq!(
            got.len(),
            want.len(),
            "{}: {} notes came back for {}\n{}",
            path.display(),
            got.len(),
            want.len(),
            imported.score
        );
        let got_heard = heard(&back);
        for (i, (g, w)) in got_heard.iter().zip(&want).enumerate() {
            let ctx = || format!("{} note {i}: got {g:?}, want {w:?}", path.display());
            assert!((g.0 - w.0).abs() < PITCH_TOLERANCE, "pitch: {}", ctx());
            assert!((g.1 - w.1).abs() < TIME_TOLERANCE_S, "onset: {}", ctx());
            assert!((g.2 - w.2).abs() < TIME_TOLERANCE_S, "length: {}", ctx());
            assert_eq!(g.3, w.3, "velocity: {}", ctx());
        }
        // The file's tempo map is the score's: one change per tempo it plays at (a ramp's
        // notes each at their own), in whole microseconds a quarter note.
        let mut micros: Vec<u32> = original
            .tempo
            .iter()
            .map(|p| (1e6 / (4.0 * p.whole_per_s)).round() as u32)
            .collect();
        micros.dedup();
        assert_eq!(
            imported.song.tempo.changes().count(),
            micros.len().max(1),
            "{}",
            path.display()
        );
        assert_eq!(back.title, original.title, "{}", path.display());
    }
}

// ---------------------------------------------------------------- the binary

fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().expect("a temporary folder")
}

#[test]
fn cli_import_writes_a_score_and_warns_with_track_and_offset() {
    let dir = scratch();
    // Running status after a meta event, and a note never released.
    let mut t = TrackBuilder::new();
    t.running_status(true)
        .keep_running_status_across_meta(true)
        .note_on(0, 60, 90)
        .at(480)
        .note_on(0, 60, 0)
        .track_name("Solo")
        .note_on(0, 62, 90)
        .at(960)
        .note_on(0, 62, 0)
        .note_on(0, 64, 90)
        .at(1920)
        .end_of_track();
    std::fs::write(
        dir.path().join("broken.mid"),
        FileBuilder::new(0, 480).track(t).build(),
    )
    .unwrap();
    let o = run_in(dir.path(), &["import", "broken.mid", "-o", "broken.score"]);
    assert_exit(&o, 0);
    let err = text(&o.stderr);
    assert!(
        err.contains("warning: broken.mid: track 1, byte 0x26 (38): midly stops reading"),
        "{err}"
    );
    assert!(
        err.contains("running status continues after a meta"),
        "{err}"
    );
    assert!(
        err.contains(
            "track 1, byte 0x2d (45), 1.000 s (tick 960): note E4 on channel 1 is never released"
        ),
        "{err}"
    );
    assert!(err.contains("wrote broken.score"), "{err}");
    let score = std::fs::read_to_string(dir.path().join("broken.score")).unwrap();
    assert!(score.contains("title = \"Solo\""), "{score}");
    let o = run_in(dir.path(), &["check", "broken.score"]);
    assert_exit(&o, 0);
}

#[test]
fn cli_compile_and_check_accept_midi_and_export_round_trips() {
    let dir = scratch();
    std::fs::write(dir.path().join("notated.mid"), notated_file()).unwrap();
    let o = run_in(dir.path(), &["check", "notated.mid"]);
    assert_exit(&o, 0);
    assert!(
        text(&o.stderr).contains("checked 1 file: no errors"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(dir.path(), &["compile", "notated.mid", "--format", "table"]);
    assert_exit(&o, 0);
    assert!(text(&o.stdout).contains("press"), "{}", text(&o.stdout));

    let mary = servoscore_tests::workspace_root().join("scores/mary.score");
    let o = run_in(
        dir.path(),
        &["export", mary.to_str().unwrap(), "-o", "mary.mid"],
    );
    assert_exit(&o, 0);
    assert!(
        text(&o.stderr).contains("exported 26 notes to mary.mid"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(dir.path(), &["import", "mary.mid"]);
    assert_exit(&o, 0);
    assert!(text(&o.stdout).contains("title = \"Mary Had a Little Lamb\""));
    // Export refuses to overwrite its input and reports score errors.
    std::fs::write(dir.path().join("bad.score"), "c4 dx e").unwrap();
    let o = run_in(dir.path(), &["export", "bad.score"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("expected a duration"),
        "{}",
        text(&o.stderr)
    );
    assert!(!dir.path().join("bad.mid").exists());
}

#[test]
fn cli_refuses_broken_files_with_the_file_name_and_what_to_do() {
    let dir = scratch();
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90).at(10).note_off(0, 60);
    std::fs::write(
        dir.path().join("zero.mid"),
        FileBuilder::new(0, 0).track(t).build(),
    )
    .unwrap();
    std::fs::write(dir.path().join("text.mid"), "MIDI? no").unwrap();
    let o = run_in(dir.path(), &["import", "zero.mid"]);
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(err.contains("'zero.mid' cannot be imported"), "{err}");
    assert!(err.contains("time division of 0"), "{err}");
    assert!(err.contains("help: the file is damaged"), "{err}");
    let o = run_in(dir.path(), &["play", "text.mid"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("not a MIDI file"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(dir.path(), &["import", "zero.mid", "--track", "x"]);
    assert_exit(&o, 2);
}

#[test]
fn cli_import_options_choose_track_channel_sequence_and_transposition() {
    let dir = scratch();
    let mut first = TrackBuilder::new();
    first.note_on(0, 40, 90).at(480).note_off(0, 40);
    let mut second = TrackBuilder::new();
    second.note_on(3, 45, 90).at(480).note_off(3, 45);
    std::fs::write(
        dir.path().join("seq.mid"),
        FileBuilder::new(2, 480).track(first).track(second).build(),
    )
    .unwrap();
    let o = run_in(
        dir.path(),
        &[
            "import",
            "seq.mid",
            "--sequence",
            "2",
            "--transpose",
            "auto",
        ],
    );
    assert_exit(&o, 0);
    let err = text(&o.stderr);
    assert!(err.contains("reading sequence 2"), "{err}");
    assert!(err.contains("transposed by +12"), "{err}");
    assert!(text(&o.stdout).contains("o3 a"), "{}", text(&o.stdout));
    let o = run_in(dir.path(), &["import", "seq.mid", "--channel", "2"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("no track has notes on channel 2"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(dir.path(), &["import", "seq.mid", "--transpose", "-3"]);
    assert_exit(&o, 0);
    assert!(
        text(&o.stderr).contains("is outside the instrument's range"),
        "{}",
        text(&o.stderr)
    );
}

// ---------------------------------------------------------------- no input panics

/// A small file with a bit of everything the reader handles.
fn seed_file() -> Vec<u8> {
    let mut conductor = TrackBuilder::new();
    conductor
        .tempo(600_000)
        .time_signature(6, 3)
        .key_signature(-3, true);
    let mut t = TrackBuilder::new();
    t.running_status(true)
        .track_name("lead")
        .program(0, 81)
        .bend_range(0, 4, 0);
    for i in 0..12u64 {
        let key = 60 + (i * 5 % 12) as u8;
        t.at(i * 160).note_on(0, key, 60 + i as u8);
        if i % 4 == 1 {
            t.pitch_bend(0, 8192 + 600 * i as u16);
        }
        if i % 5 == 2 {
            t.controller(0, 64, 127);
        }
        t.at(i * 160 + 150).note_on(0, key, 0);
        if i % 5 == 3 {
            t.controller(0, 64, 0);
        }
    }
    t.note_on(9, 36, 100).at(2000).note_off(9, 36);
    FileBuilder::new(1, 96).track(conductor).track(t).build()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    /// Random byte changes, cuts and insertions: import returns a score or an error, never
    /// panics, and whatever score it writes compiles without errors.
    #[test]
    fn mutated_files_never_panic(
        edits in prop::collection::vec((0usize..4000, any::<u8>(), 0u8..4), 1..12),
        cut in prop::option::of(0usize..4000),
    ) {
        let mut bytes = seed_file();
        for (at, byte, op) in edits {
            let at = at % (bytes.len() + 1);
            match op {
                0 | 1 if at < bytes.len() => bytes[at] = byte,
                2 => bytes.insert(at, byte),
                _ if at < bytes.len() => { bytes.remove(at); }
                _ => {}
            }
        }
        if let Some(c) = cut {
            bytes.truncate(c % (bytes.len() + 1));
        }
        if let Ok(imported) = import(&bytes, &ImportOptions::default()) {
            let source = SourceFile::new("fuzz.score", imported.score.clone());
            let (_, diags) = servoscore_score::notes(&source);
            let errors: Vec<_> = diags.iter().filter(|d| d.is_error()).collect();
            prop_assert!(errors.is_empty(), "{}\n{}", common::render_all(&source, &diags), imported.score);
        }
    }
}

#[test]
fn the_seed_of_the_fuzz_test_is_itself_readable() {
    let imported = import_ok(&seed_file());
    assert!(imported.melody.notes.len() >= 10);
}

#[test]
fn play_takes_a_midi_file_and_plays_every_note_of_it() {
    let dir = scratch();
    let mary = servoscore_tests::workspace_root().join("scores/mary.score");
    let o = run_in(
        dir.path(),
        &["export", mary.to_str().unwrap(), "-o", "mary.mid"],
    );
    assert_exit(&o, 0);
    let o = run_in(dir.path(), &["play", "mary.mid", "--out", "played"]);
    assert_exit(&o, 0);
    let out = text(&o.stdout);
    assert!(out.contains("26 notes: 26 heard, 26 separated"), "{out}");
    let report = std::fs::read_to_string(dir.path().join("played/report.json")).unwrap();
    assert!(report.contains("\"onset_error_ms\""), "{report}");
}

// ---------------------------------------------------------------- issue 17: real files

/// A file cut right after its first note-on: nothing is left to play.
fn cut_file() -> Vec<u8> {
    let mut t = TrackBuilder::new();
    t.note_on(0, 60, 90)
        .at(480)
        .note_off(0, 60)
        .note_on(0, 62, 90);
    let mut bytes = FileBuilder::new(0, 480).track(t).build();
    bytes.truncate(14 + 8 + 4);
    bytes
}

/// Item 3: when the import fails, the reading's warnings come with the error, and the error
/// says the file is damaged rather than only that it has no notes.
#[test]
fn a_failed_import_keeps_the_warnings_that_say_why() {
    let failure = servoscore_score::midi::import_reporting(&cut_file(), &ImportOptions::default())
        .expect_err("nothing to play");
    let message = failure.error.to_string();
    assert!(message.contains("the file is damaged"), "{message}");
    assert!(message.contains("cut short at byte 0x1a (26)"), "{message}");
    assert!(
        failure
            .warnings
            .iter()
            .any(|w| w.kind == WarningKind::TrackLength && w.message.contains("cut short")),
        "{:?}",
        failure.warnings
    );
    // `import` gives the same error.
    assert_eq!(
        import(&cut_file(), &ImportOptions::default())
            .unwrap_err()
            .to_string(),
        message
    );
}

/// Item 5: a tempo with no short decimal (550 000 µs a quarter, 109.0909… a minute) must not
/// drift over a long piece: 27.5 minutes of notated notes end within 1 ms.
#[test]
fn a_long_piece_at_a_tempo_with_no_short_decimal_does_not_drift() {
    let q = 480u64;
    let mut conductor = TrackBuilder::new();
    conductor.tempo(550_000);
    let mut melody = TrackBuilder::new();
    // 3000 quarter notes (27.5 minutes): 375 notes of two bars each.
    for i in 0..375u64 {
        let key = 60 + (i % 12) as u8;
        melody
            .at(i * 8 * q)
            .note_on(0, key, 80)
            .at((i + 1) * 8 * q)
            .note_off(0, key);
    }
    let imported = import_ok(
        &FileBuilder::new(1, q as u16)
            .track(conductor)
            .track(melody)
            .build(),
    );
    assert!(
        !imported.score.contains("tempo = \"4=109.091\""),
        "the short decimal drifts 1.4 ms:\n{}",
        &imported.score[..400]
    );
    assert!(!imported.score.contains("ms"), "all note values");
    let performance = compiled(&imported);
    let want = melody_notes(&imported);
    let last = performance.notes.last().unwrap();
    assert!((want.last().unwrap().1 - 1650.0 + 4.4).abs() < 1e-6);
    assert!(
        (last.start_s - want.last().unwrap().1).abs() < 0.000_2,
        "the last onset is {} s, not {} s",
        last.start_s,
        want.last().unwrap().1
    );
    assert_same_notes(&performance.notes, &want, "(long)");

    // A short piece keeps its short tempo (4=90 for 666 667 µs).
    let imported = import_ok(&notated_file());
    assert!(
        imported.score.contains("tempo = \"4=90\""),
        "{}",
        imported.score
    );
}

/// Item 6: a rest over more than 16 bars that starts in the middle of a bar is written in ms
/// only from its first to its last bar line: the bars around it are complete, so the score
/// passes `check --strict` and every later bar line stays where it was.
#[test]
fn a_long_rest_from_the_middle_of_a_bar_keeps_the_bar_lines() {
    let q = 480u64;
    let bar = 3 * q;
    let mut conductor = TrackBuilder::new();
    conductor.time_signature(3, 2);
    let mut melody = TrackBuilder::new();
    // C on beat 1, then a rest of 20 bars and a beat, then D E on beats 2 and 3 and F a bar.
    let notes = [
        (60u8, 0, q),
        (62, 20 * bar + q, q),
        (64, 20 * bar + 2 * q, q),
        (65, 21 * bar, bar),
        (67, 22 * bar, 17 * bar + q), // a note over 17 bar lines, then a rest
        (69, 39 * bar + 2 * q, q),
    ];
    for &(key, start, len) in &notes {
        melody
            .at(start)
            .note_on(0, key, 80)
            .at(start + len)
            .note_off(0, key);
    }
    let imported = import_ok(
        &FileBuilder::new(1, q as u16)
            .track(conductor)
            .track(melody)
            .build(),
    );
    // `compiled` refuses any diagnostic, the bar check's warnings included.
    let performance = compiled(&imported);
    assert_same_notes(
        &performance.notes,
        &melody_notes(&imported),
        &imported.score,
    );
    // The first bar is completed by the rest's first piece, the ms lie between bar lines,
    // and the bar the rest ends in starts at its bar line (before: `c r28750ms |` then a bar of
    // two beats, `d e |`, and every bar line after it a beat early).
    assert!(
        imported
            .score
            .contains("c r2 |\nr28500ms |\nr4 d e |\nf2. |\ng~ |\ng24000ms~ |\ng4 r a |]"),
        "{}",
        imported.score
    );
    let strict = servoscore_score::compile(
        &SourceFile::new("imported.score", imported.score.clone()),
        &mut servoscore_otamatone::Otamatone::nominal(),
        servoscore_score::CompileOptions {
            strict: true,
            ..Default::default()
        },
    );
    assert!(!strict.has_errors(), "{}", imported.score);
}

/// Item 10: zero-length drum hits are not warned about unless the drums are played.
#[test]
fn zero_length_drum_hits_are_not_warned_about_when_the_drums_are_not_played() {
    let mut lead = TrackBuilder::new();
    lead.track_name("Lead");
    let mut drums = TrackBuilder::new();
    for i in 0..8u64 {
        lead.at(i * 480)
            .note_on(0, 72 + i as u8, 90)
            .at(i * 480 + 480)
            .note_off(0, 72 + i as u8);
        drums.at(i * 480).note_on(9, 36, 100).note_off(9, 36);
    }
    drums.at(3840).note_on(9, 38, 100).at(3900).note_off(9, 38);
    let bytes = FileBuilder::new(1, 480).track(lead).track(drums).build();
    let imported = import_ok(&bytes);
    assert!(
        imported
            .warnings
            .iter()
            .all(|w| w.kind != WarningKind::ZeroLengthNote),
        "{:?}",
        imported.warnings
    );
    let mut options = ImportOptions::default();
    options.reduce.channel = Some(10);
    let drummed = import_with(&bytes, options);
    assert!(
        drummed
            .warnings
            .iter()
            .any(|w| w.kind == WarningKind::ZeroLengthNote),
        "{:?}",
        drummed.warnings
    );
}

/// Item 10: a tempo of 0 plays at the tempo before it (with a warning), and a melody whose
/// every note is too short to time is an error, not an empty score.
#[test]
fn a_tempo_of_0_and_notes_too_short_for_any_time_are_not_an_empty_score() {
    let mut t = TrackBuilder::new();
    t.tempo(0);
    for i in 0..4u64 {
        t.at(i * 480)
            .note_on(0, 60 + i as u8, 90)
            .at(i * 480 + 480)
            .note_off(0, 60 + i as u8);
    }
    let imported = import_ok(&FileBuilder::new(0, 480).track_ref(&t).build());
    assert_eq!(compiled(&imported).notes.len(), 4);
    assert!(
        imported
            .warnings
            .iter()
            .any(|w| w.kind == WarningKind::BadTempo),
        "{:?}",
        imported.warnings
    );

    let mut fast = TrackBuilder::new();
    fast.tempo(1);
    for i in 0..4u64 {
        fast.at(i * 480)
            .note_on(0, 60 + i as u8, 90)
            .at(i * 480 + 480)
            .note_off(0, 60 + i as u8);
    }
    let err = import(
        &FileBuilder::new(0, 480).track(fast).build(),
        &ImportOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("shorter than the 1 ms"), "{err}");
}

/// Items 3, 8, 9 and 10 on the command line.
#[test]
fn cli_midi_is_told_by_its_bytes_takes_the_midi_options_everywhere_and_explains_failures() {
    let dir = scratch();
    // Item 3: the warnings that explain a failure are printed before it.
    std::fs::write(dir.path().join("cut.mid"), cut_file()).unwrap();
    let o = run_in(dir.path(), &["import", "cut.mid"]);
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(
        err.contains("warning: cut.mid: track 1, byte 0xe (14): the track chunk declares"),
        "{err}"
    );
    assert!(err.contains("cut short at byte 0x1a (26)"), "{err}");
    assert!(err.contains("'cut.mid' cannot be imported"), "{err}");

    // Item 8: a karaoke file is a MIDI file, whatever it is called.
    std::fs::write(dir.path().join("song.kar"), notated_file()).unwrap();
    std::fs::write(dir.path().join("song.bin"), notated_file()).unwrap();
    for name in ["song.kar", "song.bin"] {
        let o = run_in(dir.path(), &["check", name]);
        assert_exit(&o, 0);
        let o = run_in(dir.path(), &["compile", name, "--format", "table"]);
        assert_exit(&o, 0);
        assert!(text(&o.stdout).contains("press"), "{}", text(&o.stdout));
    }

    // Item 9: --track and --channel on compile, check and play.
    let mut low = TrackBuilder::new();
    low.track_name("Low");
    let mut high = TrackBuilder::new();
    high.track_name("Lead");
    for i in 0..3u64 {
        low.at(i * 480)
            .note_on(1, 31 + i as u8, 90)
            .at(i * 480 + 480)
            .note_off(1, 31 + i as u8);
        high.at(i * 480)
            .note_on(0, 72 + i as u8, 90)
            .at(i * 480 + 480)
            .note_off(0, 72 + i as u8);
    }
    std::fs::write(
        dir.path().join("two.mid"),
        FileBuilder::new(1, 480).track(high).track(low).build(),
    )
    .unwrap();
    let o = run_in(
        dir.path(),
        &[
            "compile",
            "two.mid",
            "--track",
            "2",
            "--channel",
            "2",
            "--transpose",
            "auto",
        ],
    );
    assert_exit(&o, 0);
    let out = text(&o.stdout);
    assert!(
        out.contains("\"midi\": 55") || out.contains("\"midi\":55"),
        "{out}"
    );
    // Item 10: --transpose auto on a MIDI file: no warnings about notes it then moves.
    assert!(
        !text(&o.stderr).contains("outside the instrument's range"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(dir.path(), &["check", "two.mid", "--track", "3"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("there is no track 3"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(
        dir.path(),
        &[
            "play",
            "two.mid",
            "--track",
            "1",
            "--priority",
            "lowest",
            "--out",
            "played",
        ],
    );
    assert_exit(&o, 0);
    assert!(text(&o.stdout).contains("3 notes"), "{}", text(&o.stdout));
    let o = run_in(
        dir.path(),
        &["export", "two.mid", "--track", "1", "-o", "one.mid"],
    );
    assert_exit(&o, 0);
    std::fs::write(dir.path().join("plain.score"), "c4 d e").unwrap();
    let o = run_in(dir.path(), &["check", "plain.score", "--track", "2"]);
    assert_exit(&o, 0);
    assert!(
        text(&o.stderr).contains("--track apply only to MIDI files"),
        "{}",
        text(&o.stderr)
    );
}
