//! MusicXML files as scores: `servoscore import` (with `--list`, `--part`, `--voice`,
//! `--staff`), and `compile`, `check` and `play` taking a MusicXML or compressed `.mxl` file
//! directly, told by its content. tests/data/musicxml/features.musicxml was written for these
//! tests; the expected times are worked out by hand in the comments (its tempo is 120 quarters
//! a minute: a quarter is 0.5 s).

use std::io::Write as _;
use std::path::{Path, PathBuf};

use servoscore_score::import::{self, Item, musicxml};
use servoscore_tests::{
    Rng, assert_exit, assert_onsets, compiled_notes, run_in, text, workspace_root,
};

fn features() -> PathBuf {
    workspace_root().join("tests/data/musicxml/features.musicxml")
}

fn compiled(args: &[&str]) -> Vec<(String, f64, f64)> {
    compiled_notes(tempfile::tempdir().unwrap().path(), args)
}

/// The flute's first pass through the repeat, from `start`: G A slurred (eighths), a triplet of
/// eighths B C D in a quarter's time, G half.
fn flute_pass(start: f64) -> Vec<(&'static str, f64)> {
    let t = 0.5 / 3.0;
    vec![
        ("G5", start),
        ("A5", start + 0.25),
        ("B5", start + 0.5),
        ("C6", start + 0.5 + t),
        ("D6", start + 0.5 + 2.0 * t),
        ("G5", start + 1.0),
    ]
}

#[test]
fn the_melody_part_plays_with_its_pickup_repeat_endings_triplet_tie_and_grace_note() {
    let file = features().display().to_string();
    // The default part is the flute (a melody instrument), not the piano listed first.
    let notes = compiled(&[&file]);
    // The pickup D5 (0–0.5 s); the repeat comes back to the first full bar, not the pickup.
    let mut want = vec![("D5", 0.0)];
    want.extend(flute_pass(0.5));
    // Ending 1 (from 2.5 s): B quarter tied to B eighth (one note of 0.75 s), the grace note A
    // crushed before the staccato G eighth (3.25 s), a quarter rest, F#.
    want.extend([("B5", 2.5), ("A5", 3.25), ("G5", 3.375), ("F#5", 4.0)]);
    // The second pass (from 4.5 s), then ending 2 (6.5 s): E half, D half with a fermata.
    want.extend(flute_pass(4.5));
    want.extend([("E5", 6.5), ("D5", 7.5)]);
    assert_onsets(&notes, &want);
    let tied = &notes[7];
    assert!((tied.2 - 0.75).abs() < 1e-6, "{tied:?}");
}

#[test]
fn import_keeps_the_structure_and_says_what_it_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    let o = run_in(dir.path(), &["import", &file, "-o", "flute.score"]);
    assert_exit(&o, 0);
    let score = std::fs::read_to_string(dir.path().join("flute.score")).unwrap();
    for kept in [
        "title = \"Features\"",
        "composer = \"The Tests\"",
        "\\key g \\major",
        "\\time 4/4",
        "\\tempo 4=120",
        "\\partial 4",
        "|:",
        "|1",
        ":|2",
        "\\tuplet 3/2 {",
        "\\acciaccatura",
        "\\mf",
        "\\fermata",
        "% Imported from part 2 of features.musicxml (P2: Flute), voice 1.",
        "2 other part(s) (read one with --part)",
    ] {
        assert!(score.contains(kept), "no {kept:?} in:\n{score}");
    }
    // The written score compiles to the same notes as the file.
    assert_eq!(
        compiled_notes(dir.path(), &["flute.score"]),
        compiled(&[&file])
    );
}

#[test]
fn list_names_the_parts_and_part_voice_and_staff_choose_the_music() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    let o = run_in(dir.path(), &["import", &file, "--list"]);
    assert_exit(&o, 0);
    let listing = text(&o.stdout);
    for line in [
        "P1",
        "Piano",
        "P2",
        "Flute",
        "P3",
        "Clarinet in Bb (B♭ Clarinet)",
    ] {
        assert!(listing.contains(line), "{listing}");
    }
    // The piano's voice 1 on staff 1 (a part on two staves is read one at a time, the top one
    // by default): the chord's top note G (half, 0–1 s; the chord written
    // bottom, top, middle), a forward (a rest) and D at 1.5 s.
    let piano = compiled(&[&file, "--part", "Piano"]);
    assert_onsets(&piano, &[("G5", 0.0), ("D5", 1.5)]);
    // --priority keeps another note of the chord: the bottom C, or the one written last, E.
    assert_onsets(
        &compiled(&[&file, "--part", "Piano", "--priority", "lowest"]),
        &[("C5", 0.0), ("D5", 1.5)],
    );
    assert_onsets(
        &compiled(&[&file, "--part", "Piano", "--priority", "last"]),
        &[("E5", 0.0), ("D5", 1.5)],
    );
    // By place and by id, the same; voice 5 (staff 2) is the left hand's C4 whole note.
    assert_eq!(compiled(&[&file, "--part", "1"]), piano);
    assert_eq!(compiled(&[&file, "--part", "P1", "--staff", "1"]), piano);
    assert_onsets(
        &compiled(&[&file, "--part", "P1", "--voice", "5"]),
        &[("C4", 0.0)],
    );
    assert_onsets(
        &compiled(&[&file, "--part", "P1", "--staff", "2"]),
        &[("C4", 0.0)],
    );
    let o = run_in(dir.path(), &["import", &file, "--part", "Piano"]);
    assert_exit(&o, 0);
    assert!(
        text(&o.stdout).contains("2 × chord note(s) below the top note")
            && text(&o.stdout).contains("staff 2 of the part (read one with --staff)"),
        "{}",
        text(&o.stdout)
    );
}

#[test]
fn a_transposing_instrument_sounds_what_it_plays_not_what_is_written() {
    // The B-flat clarinet's written D E F# (in D major) sound C D E, at 60 quarters a minute.
    let notes = compiled(&[&features().display().to_string(), "--part", "clarinet"]);
    assert_onsets(&notes, &[("C5", 0.0), ("D5", 1.0), ("E5", 2.0)]);
    let o = run_in(
        tempfile::tempdir().unwrap().path(),
        &["import", &features().display().to_string(), "--part", "3"],
    );
    assert!(
        text(&o.stdout).contains("\\key c \\major"),
        "{}",
        text(&o.stdout)
    );
}

#[test]
fn a_wrong_part_or_voice_is_refused_with_what_there_is() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    let o = run_in(dir.path(), &["check", &file, "--part", "Oboe"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains(
            "no part \"Oboe\" in features.musicxml: its parts are 1 = P1 (Piano), 2 = P2 (Flute), 3 = P3 (Clarinet in Bb (B♭ Clarinet))"
        ),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(
        dir.path(),
        &["check", &file, "--part", "P1", "--voice", "9"],
    );
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("has no voice \"9\"; its voices are 1, 5"),
        "{}",
        text(&o.stderr)
    );
    // ABC's option on a MusicXML file is said not to apply.
    let o = run_in(dir.path(), &["check", &file, "--tune", "2"]);
    assert_exit(&o, 0);
    assert!(
        text(&o.stderr).contains("is a MusicXML file: --tune do not apply to it"),
        "{}",
        text(&o.stderr)
    );
}

/// `features.musicxml` packed as an `.mxl` (its container naming the score), under a name
/// that does not say what it is.
fn mxl(dir: &Path) -> PathBuf {
    let path = dir.join("features.bin");
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let stored =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let deflated = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("mimetype", stored).unwrap();
    zip.write_all(b"application/vnd.recordare.musicxml")
        .unwrap();
    zip.start_file("META-INF/container.xml", deflated).unwrap();
    zip.write_all(
        br#"<?xml version="1.0" encoding="UTF-8"?>
<container><rootfiles><rootfile full-path="score/features.musicxml" media-type="application/vnd.recordare.musicxml+xml"/></rootfiles></container>"#,
    )
    .unwrap();
    zip.start_file("score/features.musicxml", deflated).unwrap();
    zip.write_all(&std::fs::read(features()).unwrap()).unwrap();
    zip.finish().unwrap();
    path
}

#[test]
fn a_compressed_mxl_and_a_utf16_file_read_as_the_plain_file_and_the_mxl_plays() {
    let dir = tempfile::tempdir().unwrap();
    let plain = compiled(&[&features().display().to_string()]);
    let packed = mxl(dir.path());
    assert_eq!(compiled(&[&packed.display().to_string()]), plain);
    // And it plays on the simulated rig, every note heard.
    let o = run_in(
        dir.path(),
        &["play", &packed.display().to_string(), "--out", "played"],
    );
    assert_exit(&o, 0);
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("played/report.json")).unwrap(),
    )
    .unwrap();
    let notes = report["notes"].as_array().unwrap();
    assert_eq!(notes.len(), plain.len());
    assert!(
        notes.iter().all(|n| n["measured_hz"].as_f64().is_some()),
        "{report}"
    );
    // UTF-16 with its byte-order mark, as Finale writes.
    let utf16 = dir.path().join("features16.xml");
    let mut bytes = vec![0xFF, 0xFE];
    for unit in std::fs::read_to_string(features()).unwrap().encode_utf16() {
        bytes.extend_from_slice(&unit.to_le_bytes());
    }
    std::fs::write(&utf16, bytes).unwrap();
    assert_eq!(compiled(&[&utf16.display().to_string()]), plain);
}

/// The same music as a partwise score with two parts, written timewise by hand.
const TIMEWISE: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE score-timewise PUBLIC "-//Recordare//DTD MusicXML 4.0 Timewise//EN" "http://www.musicxml.org/dtds/timewise.dtd">
<score-timewise version="4.0">
  <part-list>
    <score-part id="A"><part-name>Bass</part-name></score-part>
    <score-part id="B"><part-name>Violin</part-name></score-part>
  </part-list>
  <measure number="1">
    <part id="A"><attributes><divisions>1</divisions><time><beats>2</beats><beat-type>4</beat-type></time></attributes>
      <note><pitch><step>C</step><octave>4</octave></pitch><duration>2</duration><type>half</type></note></part>
    <part id="B"><attributes><divisions>2</divisions><time><beats>2</beats><beat-type>4</beat-type></time></attributes>
      <note><pitch><step>E</step><octave>5</octave></pitch><duration>2</duration><type>quarter</type></note>
      <note><pitch><step>F</step><octave>5</octave></pitch><duration>1</duration><type>eighth</type></note>
      <note><pitch><step>G</step><octave>5</octave></pitch><duration>1</duration><type>eighth</type></note></part>
  </measure>
  <measure number="2">
    <part id="A"><note><pitch><step>G</step><octave>3</octave></pitch><duration>2</duration><type>half</type></note></part>
    <part id="B"><attributes><divisions>4</divisions></attributes>
      <note><pitch><step>A</step><octave>5</octave></pitch><duration>8</duration><type>half</type></note></part>
  </measure>
</score-timewise>"#;

#[test]
fn a_timewise_score_reads_part_by_part_with_divisions_that_change() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("timewise.musicxml"), TIMEWISE).unwrap();
    // The violin (a melody instrument, listed second); divisions 2 then 4 a quarter; the
    // default tempo of the language (120).
    assert_onsets(
        &compiled_notes(dir.path(), &["timewise.musicxml"]),
        &[("E5", 0.0), ("F5", 0.5), ("G5", 0.75), ("A5", 1.0)],
    );
    assert_onsets(
        &compiled_notes(dir.path(), &["timewise.musicxml", "--part", "A"]),
        &[("C4", 0.0), ("G3", 1.0)],
    );
}

/// Metric modulations: `quarter = dotted quarter` makes the new dotted quarter last what the
/// quarter lasted, `dotted quarter = half` the new half what the dotted quarter lasted.
const MODULATION: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<score-partwise version="4.0">
  <part-list><score-part id="P1"><part-name>Voice</part-name></score-part></part-list>
  <part id="P1">
    <measure number="1">
      <attributes><divisions>2</divisions><time><beats>2</beats><beat-type>4</beat-type></time></attributes>
      <direction><direction-type><metronome><beat-unit>quarter</beat-unit><per-minute>60</per-minute></metronome></direction-type></direction>
      <note><pitch><step>C</step><octave>5</octave></pitch><duration>2</duration><type>quarter</type></note>
      <note><pitch><step>D</step><octave>5</octave></pitch><duration>2</duration><type>quarter</type></note>
    </measure>
    <measure number="2">
      <attributes><time><beats>6</beats><beat-type>8</beat-type></time></attributes>
      <direction><direction-type><metronome><beat-unit>quarter</beat-unit><beat-unit>quarter</beat-unit><beat-unit-dot/></metronome></direction-type></direction>
      <note><pitch><step>E</step><octave>5</octave></pitch><duration>3</duration><type>quarter</type><dot/></note>
      <note><pitch><step>F</step><octave>5</octave></pitch><duration>3</duration><type>quarter</type><dot/></note>
    </measure>
    <measure number="3">
      <attributes><time><beats>2</beats><beat-type>4</beat-type></time></attributes>
      <direction><direction-type><metronome><beat-unit>quarter</beat-unit><beat-unit-dot/><beat-unit>half</beat-unit></metronome></direction-type></direction>
      <note><pitch><step>G</step><octave>5</octave></pitch><duration>2</duration><type>quarter</type></note>
      <note><pitch><step>A</step><octave>5</octave></pitch><duration>2</duration><type>quarter</type></note>
    </measure>
  </part>
</score-partwise>"#;

#[test]
fn a_metric_modulation_relates_the_new_beat_to_the_tempo_in_force() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("modulation.musicxml"), MODULATION).unwrap();
    // Bar 1: a quarter is 1 s. Bar 2: a dotted quarter is 1 s (a quarter 2/3 s). Bar 3: a half
    // is what the dotted quarter was, 1 s, so a quarter is 0.5 s.
    assert_onsets(
        &compiled_notes(dir.path(), &["modulation.musicxml"]),
        &[
            ("C5", 0.0),
            ("D5", 1.0),
            ("E5", 2.0),
            ("F5", 3.0),
            ("G5", 4.0),
            ("A5", 4.5),
        ],
    );
    let o = run_in(dir.path(), &["import", "modulation.musicxml"]);
    assert_exit(&o, 0);
    let score = text(&o.stdout);
    for tempo in ["\\tempo 4=60", "\\tempo 4.=60", "\\tempo 2=60"] {
        assert!(score.contains(tempo), "no {tempo} in:\n{score}");
    }
}

/// A tied note whose second half is under a "Fine" that no D.C. uses (the Trecento Sanctus
/// Gratiosus, measure 89): the mark is not written, so it does not part the tie.
const FINE_IN_A_TIE: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<score-partwise version="4.0">
  <part-list><score-part id="P1"><part-name>Voice</part-name></score-part></part-list>
  <part id="P1">
    <measure number="1">
      <attributes><divisions>1</divisions><time><beats>4</beats><beat-type>4</beat-type></time></attributes>
      <note><pitch><step>C</step><octave>5</octave></pitch><duration>4</duration><tie type="start"/><type>whole</type><notations><tied type="start"/></notations></note>
    </measure>
    <measure number="2">
      <direction><direction-type><words>Fine</words></direction-type></direction>
      <note><pitch><step>C</step><octave>5</octave></pitch><duration>4</duration><tie type="stop"/><type>whole</type><notations><tied type="stop"/></notations></note>
    </measure>
    <measure number="3">
      <note><pitch><step>D</step><octave>5</octave></pitch><duration>4</duration><type>whole</type></note>
    </measure>
  </part>
</score-partwise>"#;

#[test]
fn a_navigation_mark_that_is_not_written_does_not_part_a_tie() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("fine.musicxml"), FINE_IN_A_TIE).unwrap();
    let notes = compiled_notes(dir.path(), &["fine.musicxml"]);
    assert_onsets(&notes, &[("C5", 0.0), ("D5", 4.0)]);
    assert!((notes[0].2 - 4.0).abs() < 1e-6, "{notes:?}");
    let o = run_in(dir.path(), &["import", "fine.musicxml"]);
    assert_exit(&o, 0);
    let score = text(&o.stdout);
    assert!(score.contains("\\fine with no D.C. or D.S."), "{score}");
    assert!(!score.contains("tie(s) to no note"), "{score}");
}

#[test]
fn bad_xml_is_an_error_with_its_place_and_bad_notes_are_warnings_naming_the_measure() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("broken.musicxml"),
        "<?xml version=\"1.0\"?>\n<score-partwise>\n  <part-list>\n</score-partwise>\n",
    )
    .unwrap();
    let o = run_in(dir.path(), &["check", "broken.musicxml"]);
    assert_exit(&o, 1);
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains(
            "'broken.musicxml' cannot be imported: line 4, column 1: not well-formed XML: expected 'part-list' tag, not 'score-partwise'"
        ),
        "{stderr}"
    );
    let bad_step = std::fs::read_to_string(features()).unwrap().replacen(
        "<step>A</step><octave>5</octave>",
        "<step>H</step><octave>5</octave>",
        1,
    );
    let melody = musicxml::read(
        &bad_step,
        &musicxml::MusicXmlOptions {
            file_name: "bad.musicxml".into(),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(
        melody.warnings,
        ["measure 1 of part P2: a <pitch> without a step C–B and an octave 0–9; read as a rest"]
    );
    assert_eq!(
        melody
            .items
            .iter()
            .filter(|i| matches!(i, Item::Note { pitch: None, .. }))
            .count(),
        2,
        "the A became a rest beside the written one"
    );
}

/// Mutated MusicXML (characters deleted, duplicated, swapped for XML's own symbols, pieces
/// repeated, the file cut) and the same packed as broken archives: the reader, the writer and
/// the compiler's front end return, never panic.
#[test]
fn mutated_musicxml_and_broken_archives_never_panic() {
    let base = std::fs::read_to_string(features()).unwrap();
    let symbols: Vec<char> = "<>/=\"' -0123456789abcdefgnoprstuvwxyz!?&;#\n"
        .chars()
        .collect();
    let mut rng = Rng(0x5EED_0A1C_2026_1225);
    for case in 0..600 {
        let mut chars: Vec<char> = base.chars().collect();
        for _ in 0..1 + rng.below(8) {
            if chars.is_empty() {
                break;
            }
            let at = rng.below(chars.len());
            match rng.below(5) {
                0 => {
                    chars.remove(at);
                }
                1 => chars.insert(at, chars[at]),
                2 => chars[at] = symbols[rng.below(symbols.len())],
                3 => chars.truncate(at),
                _ => {
                    let end = (at + rng.below(300)).min(chars.len());
                    let piece: Vec<char> = chars[at..end].to_vec();
                    for _ in 0..rng.below(20) {
                        chars.splice(at..at, piece.iter().copied());
                    }
                }
            }
        }
        let text: String = chars.into_iter().collect();
        for part in [None, Some("1"), Some("P3")] {
            let options = musicxml::MusicXmlOptions {
                part: part.map(str::to_string),
                file_name: format!("case{case}.musicxml"),
                ..Default::default()
            };
            if let Ok(melody) = musicxml::read(&text, &options) {
                let score = import::write(&melody);
                let source = servoscore_score::SourceFile::new(format!("case{case}"), score);
                let _ = servoscore_score::notes(&source);
            }
        }
        let _ = musicxml::parts(&text);
    }
    let packed = std::fs::read(mxl(tempfile::tempdir().unwrap().path())).unwrap();
    for case in 0..300 {
        let mut bytes = packed.clone();
        for _ in 0..1 + rng.below(6) {
            let at = rng.below(bytes.len());
            match rng.below(3) {
                0 => bytes[at] = rng.next_u64() as u8,
                1 => bytes.truncate(at.max(4)),
                _ => {
                    bytes.remove(at);
                }
            }
        }
        if let Ok(text) = musicxml::unpack_mxl(&bytes) {
            let _ = musicxml::read(
                &text,
                &musicxml::MusicXmlOptions {
                    file_name: format!("archive{case}.mxl"),
                    ..Default::default()
                },
            );
        }
    }
}

/// Round trip: the imported flute part exported as MIDI (`export`) and read back gives the
/// same notes, pitch and onset within 1 ms.
#[test]
fn the_imported_part_exported_as_midi_reads_back_as_the_same_notes() {
    let dir = tempfile::tempdir().unwrap();
    let file = features().display().to_string();
    let o = run_in(dir.path(), &["export", &file, "-o", "flute.mid"]);
    assert_exit(&o, 0);
    let direct = compiled(&[&file]);
    let back = compiled_notes(dir.path(), &["flute.mid"]);
    assert_eq!(back.len(), direct.len(), "{back:?}\n{direct:?}");
    for (b, d) in back.iter().zip(&direct) {
        assert!(
            b.0 == d.0 && (b.1 - d.1).abs() < 1e-3,
            "{b:?} against {d:?}"
        );
    }
}
