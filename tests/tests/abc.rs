//! ABC files as scores: `servoscore import` (with `--list` and `--tune`), and `compile`, `check`
//! and `play` taking an ABC file directly, told by its content. The tunes in
//! tests/data/abc/features.abc were written for these tests; the expected times are worked out
//! by hand from the ABC standard (2.1) in the comments.

use servoscore_score::import::{self, abc};
use servoscore_tests::{
    Rng, assert_exit, assert_onsets, compiled_notes, run_in, text, workspace_root,
};
use std::path::PathBuf;

fn features() -> PathBuf {
    workspace_root().join("tests/data/abc/features.abc")
}

#[test]
fn a_tune_with_repeats_endings_tuplets_chords_and_graces_plays_as_the_standard_says() {
    let file = features().display().to_string();
    let notes = compiled_notes(tempfile::tempdir().unwrap().path(), &[&file, "--tune", "1"]);
    // Q:3/8=80: a dotted quarter is 0.75 s, an eighth 0.25 s. K:Ador has G major's F sharp.
    // Bar 1: A>B (3/16 + 1/16), c, (3ded (three eighths in two), g.
    let e = 0.25;
    let t = 2.0 * e / 3.0;
    let pass = |start: f64| {
        vec![
            ("A4", start),
            ("B4", start + 1.5 * e),
            ("C5", start + 2.0 * e),
            ("D5", start + 3.0 * e),
            ("E5", start + 3.0 * e + t),
            ("D5", start + 3.0 * e + 2.0 * t),
            ("G5", start + 5.0 * e),
            // Bar 2: ^f2 g [ceg]2 (its top note) z.
            ("F#5", start + 6.0 * e),
            ("G5", start + 8.0 * e),
            ("G5", start + 9.0 * e),
        ]
    };
    let mut want = pass(0.0);
    // Ending 1 (from 3.0 s): the grace note {g} on the beat, a quarter of L (a 32nd, 0.0625 s)
    // taken from the note after it, then a3- a2 tied, e.
    let grace = e / 4.0;
    want.extend([("G5", 12.0 * e), ("A5", 12.0 * e + grace), ("E5", 17.0 * e)]);
    // The repeat goes back to |:, then ending 2: a3 !fermata!a3.
    want.extend(pass(18.0 * e));
    want.extend([("A5", 30.0 * e), ("A5", 33.0 * e)]);
    assert_onsets(&notes, &want);
    // The tie makes one note of a3- a2 (five eighths, less the grace note's time).
    let tied = notes.iter().find(|n| n.0 == "A5").unwrap();
    assert!((tied.2 - (5.0 * e - grace)).abs() < 1e-6, "{tied:?}");
    // --priority lowest keeps the chord's bottom note, c, in both passes; nothing else moves.
    let lowest = compiled_notes(
        tempfile::tempdir().unwrap().path(),
        &[&file, "--tune", "1", "--priority", "lowest"],
    );
    let mut want_lowest = want.clone();
    for k in [9, 22] {
        want_lowest[k].0 = "C5";
    }
    assert_onsets(&lowest, &want_lowest);
}

#[test]
fn an_accidental_holds_to_the_end_of_its_bar_and_broken_rhythm_and_pickups_are_read() {
    let file = features().display().to_string();
    // ^f f =f f | f4: F♯ F♯ F F | F (L:1/4 at 4=120: 0.5 s each).
    let notes = compiled_notes(tempfile::tempdir().unwrap().path(), &[&file, "--tune", "2"]);
    assert_onsets(
        &notes,
        &[
            ("F#5", 0.0),
            ("F#5", 0.5),
            ("F5", 1.0),
            ("F5", 1.5),
            ("F5", 2.0),
        ],
    );
    // By a part of its title. d | B<c d>B | G4: the pickup, then B 1/16, c 3/16, d 3/16, B 1/16.
    let notes = compiled_notes(
        tempfile::tempdir().unwrap().path(),
        &[&file, "--tune", "broken RHYTHM"],
    );
    let s = 0.125; // a sixteenth at 4=120
    assert_onsets(
        &notes,
        &[
            ("D5", 0.0),
            ("B4", 2.0 * s),
            ("C5", 3.0 * s),
            ("D5", 6.0 * s),
            ("B4", 9.0 * s),
            ("G4", 10.0 * s),
        ],
    );
    // The pickup is said as one: `--strict` finds nothing wrong with the bars.
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(dir.path(), &["check", &file, "--tune", "3", "--strict"]);
    assert_exit(&o, 0);
}

#[test]
fn grace_notes_keep_their_own_octave_whatever_the_note_after_them() {
    let file = features().display().to_string();
    // A,2 {g}f2 {G}c2 {c'}C2: each grace note in another octave than the note it leads to.
    let notes = compiled_notes(tempfile::tempdir().unwrap().path(), &[&file, "--tune", "4"]);
    let names: Vec<&str> = notes.iter().map(|n| n.0.as_str()).collect();
    assert_eq!(names, ["A3", "G5", "F5", "G4", "C5", "C6", "C4"]);
}

#[test]
fn an_accidental_holds_in_every_octave_unless_the_tune_says_otherwise() {
    let file = features().display().to_string();
    let names = |tune: &str| -> Vec<String> {
        compiled_notes(
            tempfile::tempdir().unwrap().path(),
            &[&file, "--tune", tune],
        )
        .into_iter()
        .map(|n| n.0)
        .collect()
    };
    // ^f F f F | F4: the sharp holds for F4 too (abc2midi's reading, %%propagate-accidentals
    // pitch), and ends with the bar.
    assert_eq!(names("5"), ["F#5", "F#4", "F#5", "F#4", "F4"]);
    // %%propagate-accidentals octave: only F5 is sharpened.
    assert_eq!(names("6"), ["F#5", "F4", "F#5", "F4", "F4"]);
}

#[test]
fn midi_nobarlines_makes_an_accidental_the_note_s_own_until_midi_barlines() {
    // Josquin's La Deploration in music21's corpus: no bar lines, and %%MIDI nobarlines so that
    // a flat is for its note alone (abc2midi's directive for early music).
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("early.abc"),
        "X:1\nT:No bar lines\n%%MIDI nobarlines\nM:4/4\nL:1/4\nK:C\n^f F f F F4\n\
         %%MIDI barlines\n^f F f F |]\n",
    )
    .unwrap();
    let names: Vec<String> = compiled_notes(dir.path(), &["early.abc"])
        .into_iter()
        .map(|n| n.0)
        .collect();
    assert_eq!(
        names,
        ["F#5", "F4", "F5", "F4", "F4", "F#5", "F#4", "F#5", "F#4"]
    );
}

#[test]
fn header_fields_after_a_header_voice_are_the_tune_s() {
    // Aird's Airs book 6, X:1003: V:1 and V:2 declared in the header, then Q: and K:. They
    // are the tune's, not the last-named voice's: voice 1 has the tempo and the key.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("voices.abc"),
        "X:1\nT:Header voices\nM:C|\nL:1/8\nV:1\nV:2 merge\nQ:1/2=100\nK:G\n\
         [V:1] gfed cBAG|\n[V:2] x8|\n",
    )
    .unwrap();
    let notes = compiled_notes(dir.path(), &["voices.abc"]);
    // A half is 0.6 s at 2=100: an eighth 0.15 s.
    assert_eq!(notes.len(), 8, "{notes:?}");
    assert!((notes[1].1 - 0.15).abs() < 1e-6, "{notes:?}");
    assert_eq!(notes[1].0, "F#5", "{notes:?}");
    let o = run_in(dir.path(), &["import", "voices.abc"]);
    assert_exit(&o, 0);
    let score = text(&o.stdout);
    assert!(score.contains("\\tempo 2=100"), "{score}");
    assert!(score.contains("\\key g \\major"), "{score}");
}

#[test]
fn a_repeat_plays_the_pickup_again_only_where_its_last_bar_leaves_room_for_it() {
    let file = features().display().to_string();
    let onsets = |tune: &str| -> Vec<(String, f64)> {
        compiled_notes(
            tempfile::tempdir().unwrap().path(),
            &[&file, "--tune", tune],
        )
        .into_iter()
        .map(|n| (n.0, n.1))
        .collect()
    };
    // d | AFD DFA | fdd d2 :| in 6/8: the last bar is short by the pickup, which completes it on
    // the way back (an eighth is 0.25 s at the default 4=120): 11 notes, twice.
    let seven = onsets("7");
    assert_eq!(seven.len(), 22, "{seven:?}");
    assert_eq!(seven[11], ("D5".to_string(), 3.0), "{seven:?}");
    assert_eq!(seven[12], ("A4".to_string(), 3.25), "{seven:?}");
    // … | fdd d3 :|: a full last bar, so the repeat goes back to the first full bar and the
    // pickup is played once (the score says \partial).
    let eight = onsets("8");
    assert_eq!(eight.len(), 21, "{eight:?}");
    assert_eq!(eight[11], ("A4".to_string(), 3.25), "{eight:?}");
    let dir = tempfile::tempdir().unwrap();
    for tune in ["7", "8"] {
        let o = run_in(dir.path(), &["check", &file, "--tune", tune, "--strict"]);
        assert_exit(&o, 0);
    }
}

#[test]
fn rolls_trills_and_mordents_are_played_not_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    let o = run_in(dir.path(), &["import", &file, "--tune", "9"]);
    assert_exit(&o, 0);
    let score = text(&o.stdout);
    // ~ (a roll, as abc2midi plays it: the note above as a grace of L/4 first), T, M, P.
    for written in [
        "\\acciaccatura a32 g4",
        "g\\trill",
        "g\\mordent",
        "g\\prall",
        "Nothing was dropped",
    ] {
        assert!(score.contains(written), "{written} in\n{score}");
    }
    let notes = compiled_notes(tempfile::tempdir().unwrap().path(), &[&file, "--tune", "9"]);
    assert_eq!((notes[0].0.as_str(), notes[0].1), ("A4", 0.0), "{notes:?}");
    assert_eq!(
        (notes[1].0.as_str(), notes[1].1),
        ("G4", 0.0625),
        "{notes:?}"
    );
    // The mordent: G F♯ G (F sharp in G major), from 1.0 s.
    let mordent: Vec<&str> = notes
        .iter()
        .filter(|n| (1.0..1.5).contains(&n.1))
        .map(|n| n.0.as_str())
        .collect();
    assert_eq!(mordent, ["G4", "F#4", "G4"], "{notes:?}");
}

#[test]
fn a_grace_group_waits_for_its_note_and_a_bar_line_s_fermata_lengthens_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    // {c}vB2: the bowing between the grace group and its note does not lose the grace note.
    let notes = compiled_notes(
        tempfile::tempdir().unwrap().path(),
        &[&file, "--tune", "10"],
    );
    let names: Vec<&str> = notes.iter().map(|n| n.0.as_str()).collect();
    assert_eq!(names, ["C5", "B4", "A4", "G4"], "{notes:?}");
    // H| is a fermata over the bar line: G4 keeps its written length (a half note, 1 s).
    assert!((notes[3].2 - 1.0).abs() < 1e-6, "{notes:?}");
    let o = run_in(dir.path(), &["import", &file, "--tune", "10"]);
    assert!(
        text(&o.stdout).contains("1 × fermatas on bar lines"),
        "{}",
        text(&o.stdout)
    );
}

#[test]
fn explicit_accidentals_written_onto_a_key_are_read() {
    let file = features().display().to_string();
    // K:Dmix=c: D mixolydian (F sharp, C natural); then K:D^g: D major with G sharp.
    let names: Vec<String> = compiled_notes(
        tempfile::tempdir().unwrap().path(),
        &[&file, "--tune", "11"],
    )
    .into_iter()
    .map(|n| n.0)
    .collect();
    assert_eq!(names, ["F#4", "C4", "C5", "G#4", "C#4", "C#5"]);
}

#[test]
fn bar_lines_run_together_are_one_and_a_jump_in_text_is_said_not_played() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    // `|\` then `|` on the next line is one bar line; `|]:|` ends the section and repeats it.
    let o = run_in(dir.path(), &["check", &file, "--tune", "12", "--strict"]);
    assert_exit(&o, 0);
    let notes = compiled_notes(
        tempfile::tempdir().unwrap().path(),
        &[&file, "--tune", "12"],
    );
    assert_eq!(notes.len(), 16, "{notes:?}");
    assert_eq!((notes[8].0.as_str(), notes[8].1), ("C4", 4.0), "{notes:?}");
    let o = run_in(dir.path(), &["import", &file, "--tune", "12"]);
    let score = text(&o.stdout);
    assert!(
        score.contains("1 × jumps written as text") && !score.contains("\\dc"),
        "{score}"
    );
}

#[test]
fn one_voice_is_chosen_by_its_id_or_its_place() {
    let file = features().display().to_string();
    let names = |extra: &[&str]| -> Vec<String> {
        let mut args = vec![file.as_str(), "--tune", "13"];
        args.extend_from_slice(extra);
        compiled_notes(tempfile::tempdir().unwrap().path(), &args)
            .into_iter()
            .map(|n| n.0)
            .collect()
    };
    assert_eq!(names(&[]), ["C5", "D5", "E5", "F5"]);
    assert_eq!(names(&["--voice", "2"]), ["C4", "D4", "E4", "F4"]);
    assert_eq!(names(&["--voice", "low"]), ["C4", "D4", "E4", "F4"]);
    assert_eq!(names(&["--voice", "top"]), ["C5", "D5", "E5", "F5"]);
}

#[test]
fn import_lists_the_tunes_and_writes_the_chosen_one_with_what_it_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    let o = run_in(dir.path(), &["import", &file, "--list"]);
    assert_exit(&o, 0);
    let list = text(&o.stdout);
    assert_eq!(list.lines().count(), 13, "{list}");
    assert!(list.lines().next().unwrap().starts_with("X:1"), "{list}");
    assert!(
        list.contains("Accidentals hold to the end of the bar"),
        "{list}"
    );

    let out = dir.path().join("features.score");
    let o = run_in(
        dir.path(),
        &["import", &file, "--tune", "1", "-o", out.to_str().unwrap()],
    );
    assert_exit(&o, 0);
    let score = std::fs::read_to_string(&out).unwrap();
    // The structure is kept: a repeat with two endings, not unrolled; the key with its mode.
    for kept in [
        "|:",
        ":|2",
        "|1",
        "\\key a \\dorian",
        "\\tuplet 3/2",
        "\\acciaccatura",
        "~",
    ] {
        assert!(score.contains(kept), "{kept} in\n{score}");
    }
    assert!(
        score.contains("2 × chord note(s) below the top note"),
        "{score}"
    );
    // And it compiles as the ABC file does.
    assert_eq!(
        compiled_notes(
            tempfile::tempdir().unwrap().path(),
            &[out.to_str().unwrap()]
        ),
        compiled_notes(tempfile::tempdir().unwrap().path(), &[&file, "--tune", "1"])
    );

    // A tune that is not there: named, with the way to list them.
    let o = run_in(dir.path(), &["import", &file, "--tune", "99"]);
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(
        err.contains("no tune X:99") && err.contains("--list"),
        "{err}"
    );
}

#[test]
fn an_abc_tune_plays_on_the_simulated_rig() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    let o = run_in(
        dir.path(),
        &["play", &file, "--tune", "3", "--out", "played"],
    );
    assert_exit(&o, 0);
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("played/report.json")).unwrap())
            .unwrap();
    assert_eq!(report["notes"].as_array().unwrap().len(), 6, "{report}");
}

#[test]
fn a_score_file_is_not_taken_for_abc_and_abc_options_elsewhere_are_warned_of() {
    let dir = tempfile::tempdir().unwrap();
    let mary = workspace_root().join("scores/mary.score");
    let o = run_in(
        dir.path(),
        &["check", mary.to_str().unwrap(), "--tune", "2"],
    );
    assert_exit(&o, 0);
    assert!(
        text(&o.stderr).contains(
            "is not an ABC or MusicXML file: --tune apply only to ABC and MusicXML files"
        ),
        "{}",
        text(&o.stderr)
    );
}

// ---------------------------------------------------------------- no panic on any input

/// Mutated ABC (characters deleted, duplicated, swapped for ABC's own symbols, lines cut and
/// repeated) and random text: the reader, the writer and the compiler's front end return, never
/// panic.
#[test]
fn mutated_and_random_abc_never_panics() {
    let base = std::fs::read_to_string(features()).unwrap();
    let symbols: Vec<char> = "|:[]()<>{}!+^_=,'/-~.0123456789zxZXABCDEFGabcdefgKLMQTVX%\\\"\n &"
        .chars()
        .collect();
    let mut rng = Rng(0x5EED_ABC0_2026_1224);
    for case in 0..1500 {
        let mut chars: Vec<char> = base.chars().collect();
        let edits = 1 + rng.below(12);
        for _ in 0..edits {
            if chars.is_empty() {
                break;
            }
            let at = rng.below(chars.len());
            match rng.below(4) {
                0 => {
                    chars.remove(at);
                }
                1 => chars.insert(at, chars[at]),
                2 => chars[at] = symbols[rng.below(symbols.len())],
                _ => {
                    let end = (at + rng.below(40)).min(chars.len());
                    let piece: Vec<char> = chars[at..end].to_vec();
                    let times = rng.below(30);
                    for _ in 0..times {
                        chars.splice(at..at, piece.iter().copied());
                    }
                }
            }
        }
        let text: String = if case % 10 == 9 {
            (0..rng.below(400))
                .map(|_| symbols[rng.below(symbols.len())])
                .collect()
        } else {
            chars.into_iter().collect()
        };
        for tune in abc::tunes(&text) {
            let options = abc::AbcOptions {
                tune: (!tune.number.is_empty()).then(|| tune.number.clone()),
                voice: None,
                file_name: format!("case{case}.abc"),
                priority: Default::default(),
            };
            if let Ok(melody) = abc::read(&text, &options) {
                let score = import::write(&melody);
                let source = servoscore_score::SourceFile::new(format!("case{case}"), score);
                let _ = servoscore_score::notes(&source);
            }
        }
    }
}
