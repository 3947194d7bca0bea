//! Every syntax element of the score language, checked end to end: the notes it gives (MIDI
//! pitch or Hz, start and length in seconds) and, where the element is about how a note is
//! played, its velocity, gate and keyframes.
//!
//! Every expected value is worked out by hand from the language's rules, not copied from the
//! program's output:
//!
//! * A4 = 440 Hz, equal temperament: `hz = 440 · 2^((midi − 69)/12)`; `o4 c` = MIDI 60;
//! * default tempo 4=120 (a quarter is 0.5 s, a whole note 2 s), meter 4/4, C major, octave 4,
//!   duration 4, gate 90 %, velocity 80 (mf);
//! * dynamics ppp 16, pp 33, p 49, mp 64, mf 80, f 96, ff 112, fff 127; an accent adds 20;
//! * staccato gate 0.5, staccatissimo 0.25, tenuto 1.0;
//! * the otamatone: approach 40 ms, minimum lift 30 ms, legato glide 25 ms.

mod common;

use common::{actions_of, compiled, frames_of, outcome_with, performance};
use servoscore_plugin_sdk::{Instrument, NoteRequest};
use servoscore_score::CompileOptions;
use servoscore_score::eval::{Approach, Note};
use servoscore_score::keyframes::Action;
use servoscore_score::syntax::ast::SlideCurve;

const EPS: f64 = 1e-9;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= EPS
}

/// Equal temperament from A4.
fn hz(midi: f64, a4: f64) -> f64 {
    a4 * ((midi - 69.0) / 12.0).exp2()
}

/// Asserts the notes of `text` as (MIDI, start s, length s).
#[track_caller]
fn assert_notes(text: &str, expected: &[(f64, f64, f64)]) {
    let notes = performance(text).notes;
    assert_notes_are(text, &notes, expected);
}

#[track_caller]
fn assert_notes_are(text: &str, notes: &[Note], expected: &[(f64, f64, f64)]) {
    let got: Vec<(f64, f64, f64)> = notes
        .iter()
        .map(|n| (n.midi, n.start_s, n.duration_s))
        .collect();
    let ok = got.len() == expected.len()
        && got
            .iter()
            .zip(expected)
            .all(|(g, e)| close(g.0, e.0) && close(g.1, e.1) && close(g.2, e.2));
    assert!(
        ok,
        "{text:?}\n  expected (midi, start_s, duration_s): {expected:?}\n  got:      {got:?}"
    );
}

#[track_caller]
fn midis(text: &str) -> Vec<f64> {
    performance(text).notes.iter().map(|n| n.midi).collect()
}

#[track_caller]
fn velocities(text: &str) -> Vec<u8> {
    performance(text).notes.iter().map(|n| n.velocity).collect()
}

#[track_caller]
fn gates(text: &str) -> Vec<f64> {
    performance(text).notes.iter().map(|n| n.gate).collect()
}

/// Quarter notes at 4=120 from time 0: (midi, start, 0.5) for each pitch.
fn quarters(pitches: &[f64]) -> Vec<(f64, f64, f64)> {
    pitches
        .iter()
        .enumerate()
        .map(|(i, &m)| (m, 0.5 * i as f64, 0.5))
        .collect()
}

/// Notes one after another from time 0: (midi, start, length) from (midi, length).
fn in_sequence(notes: &[(f64, f64)]) -> Vec<(f64, f64, f64)> {
    let mut t = 0.0;
    notes
        .iter()
        .map(|&(m, d)| {
            let start = t;
            t += d;
            (m, start, d)
        })
        .collect()
}

// ---------------------------------------------------------------- pitch

#[test]
fn natural_notes_in_the_default_octave() {
    assert_notes(
        "c d e f g a b",
        &quarters(&[60.0, 62.0, 64.0, 65.0, 67.0, 69.0, 71.0]),
    );
    let notes = performance("a c").notes;
    assert!(close(notes[0].hz, 440.0), "{}", notes[0].hz);
    // C4 = 440 · 2^(−9/12)
    assert!(close(notes[1].hz, 261.625_565_300_598_6), "{}", notes[1].hz);
    // Every note keeps the place of its token.
    let notes = performance("c d\n  e").notes;
    assert_eq!((notes[2].line, notes[2].col), (2, 3));
}

#[test]
fn each_accidental() {
    // c# d## eb fbb gn, and bbb is B double flat.
    assert_eq!(
        midis("c# d## eb fbb gn bbb bb"),
        vec![61.0, 64.0, 63.0, 63.0, 67.0, 69.0, 70.0]
    );
    // An explicit accidental applies to that note only.
    assert_eq!(midis("c#4 c d#8 d"), vec![61.0, 60.0, 63.0, 62.0]);
}

#[test]
fn key_signature_is_applied_and_overridden() {
    // G major: F is sharp unless the note says otherwise.
    assert_eq!(
        midis("\\key g \\major f g f# fn fb f"),
        vec![66.0, 67.0, 66.0, 65.0, 64.0, 66.0]
    );
    // B flat major: B and E flat.
    assert_eq!(
        midis("\\key bb \\major b e a bn b"),
        vec![70.0, 63.0, 69.0, 71.0, 70.0]
    );
    // E minor: F sharp.
    assert_eq!(
        midis("\\key e \\minor e f g c"),
        vec![64.0, 66.0, 67.0, 60.0]
    );
    // D dorian: no accidentals.
    assert_eq!(midis("\\key d \\dorian f c b"), vec![65.0, 60.0, 71.0]);
    // A new key replaces the old one.
    assert_eq!(
        midis("\\key d \\major f c \\key c \\major f c"),
        vec![66.0, 61.0, 65.0, 60.0]
    );
    // F sharp minor: F# C# G#; E flat major: Bb Eb Ab; A dorian: F#.
    assert_eq!(
        midis("\\key f# \\minor f c g a"),
        vec![66.0, 61.0, 68.0, 69.0]
    );
    assert_eq!(
        midis("\\key eb \\major b e a d"),
        vec![70.0, 63.0, 68.0, 62.0]
    );
    assert_eq!(midis("\\key a \\dorian f g c"), vec![66.0, 67.0, 60.0]);
}

#[test]
fn every_mode_on_c() {
    // The scale c d e f g a b in each mode on C, from the modes' step patterns.
    let cases: [(&str, [f64; 7]); 9] = [
        ("major", [60.0, 62.0, 64.0, 65.0, 67.0, 69.0, 71.0]),
        ("ionian", [60.0, 62.0, 64.0, 65.0, 67.0, 69.0, 71.0]),
        ("dorian", [60.0, 62.0, 63.0, 65.0, 67.0, 69.0, 70.0]),
        ("phrygian", [60.0, 61.0, 63.0, 65.0, 67.0, 68.0, 70.0]),
        ("lydian", [60.0, 62.0, 64.0, 66.0, 67.0, 69.0, 71.0]),
        ("mixolydian", [60.0, 62.0, 64.0, 65.0, 67.0, 69.0, 70.0]),
        ("minor", [60.0, 62.0, 63.0, 65.0, 67.0, 68.0, 70.0]),
        ("aeolian", [60.0, 62.0, 63.0, 65.0, 67.0, 68.0, 70.0]),
        ("locrian", [60.0, 61.0, 63.0, 65.0, 66.0, 68.0, 70.0]),
    ];
    for (mode, scale) in cases {
        assert_eq!(
            midis(&format!("\\key c \\{mode} c d e f g a b")),
            scale.to_vec(),
            "C {mode}"
        );
    }
    // The white-key modes need no accidentals.
    for (tonic, mode) in [
        ("d", "dorian"),
        ("e", "phrygian"),
        ("f", "lydian"),
        ("g", "mixolydian"),
        ("a", "aeolian"),
        ("b", "locrian"),
        ("a", "minor"),
    ] {
        assert_eq!(
            midis(&format!("\\key {tonic} \\{mode} c d e f g a b")),
            vec![60.0, 62.0, 64.0, 65.0, 67.0, 69.0, 71.0],
            "{tonic} {mode}"
        );
    }
}

#[test]
fn sticky_octave_command() {
    assert_eq!(midis("o5 c d o3 e f"), vec![72.0, 74.0, 52.0, 53.0]);
    assert_eq!(midis("o0 c o9 g"), vec![12.0, 127.0]);
}

#[test]
fn one_shot_octave_marks() {
    // At o4: c' = C5, then back to o4; several marks; commas go down.
    assert_eq!(
        midis("c' d c'' c, c,, c"),
        vec![72.0, 62.0, 84.0, 48.0, 36.0, 60.0]
    );
    // Marks go between the note name and its duration, with accidentals and dots.
    assert_notes("c#'4. d", &[(73.0, 0.0, 0.75), (62.0, 0.75, 0.75)]);
    assert_eq!(midis("o5 b, c'"), vec![71.0, 84.0]);
}

#[test]
fn microtones() {
    let notes = performance("e4+15c a4-30c c+50c").notes;
    let expected = [64.15, 68.7, 60.5];
    for (n, m) in notes.iter().zip(expected) {
        assert!(close(n.midi, m), "{} vs {m}", n.midi);
        assert!(close(n.hz, hz(m, 440.0)), "{} Hz vs {}", n.hz, hz(m, 440.0));
    }
    assert!(close(notes[2].start_s, 1.0) && close(notes[2].duration_s, 0.5));
}

// ---------------------------------------------------------------- time

#[test]
fn every_note_value() {
    assert_notes(
        "c1 c2 c4 c8 c16 c32 c64",
        &in_sequence(&[
            (60.0, 2.0),
            (60.0, 1.0),
            (60.0, 0.5),
            (60.0, 0.25),
            (60.0, 0.125),
            (60.0, 0.0625),
            (60.0, 0.03125),
        ]),
    );
}

#[test]
fn dotted_values() {
    // A dot adds half, two dots three quarters, three dots seven eighths.
    assert_notes(
        "c4. c4.. c2. c8. c4...",
        &in_sequence(&[
            (60.0, 0.75),
            (60.0, 0.875),
            (60.0, 1.5),
            (60.0, 0.375),
            (60.0, 0.9375),
        ]),
    );
}

#[test]
fn durations_are_sticky() {
    assert_notes(
        "c8 d e4 f g2. a",
        &in_sequence(&[
            (60.0, 0.25),
            (62.0, 0.25),
            (64.0, 0.5),
            (65.0, 0.5),
            (67.0, 1.5),
            (69.0, 1.5),
        ]),
    );
}

#[test]
fn absolute_durations() {
    assert_notes(
        "c250ms d e1.5s f g4",
        &in_sequence(&[
            (60.0, 0.25),
            (62.0, 0.25),
            (64.0, 1.5),
            (65.0, 1.5),
            (67.0, 0.5),
        ]),
    );
    // Seconds do not depend on the tempo.
    assert_notes(
        "\\tempo 4=60 c250ms d4",
        &in_sequence(&[(60.0, 0.25), (62.0, 1.0)]),
    );
}

#[test]
fn ties_merge_notes() {
    // c2~ c8: one note of 1.25 s.
    assert_notes("c2~ c8 d", &in_sequence(&[(60.0, 1.25), (62.0, 0.25)]));
    // A chain of ties, and a standalone ~.
    assert_notes("c4~ c~ c d4 ~ d", &in_sequence(&[(60.0, 1.5), (62.0, 1.0)]));
    // Across a bar line.
    assert_notes(
        "c2. d4~ | d2 e2 |",
        &in_sequence(&[(60.0, 1.5), (62.0, 1.5), (64.0, 1.0)]),
    );
    // A tied note is pressed once and released once.
    let c = compiled("c2~ | c2 d4");
    assert_eq!(c.timeline.notes.len(), 2);
    assert_eq!(
        actions_of(&c.keyframes, 0),
        vec![Action::Move, Action::Press, Action::Release]
    );
    // Released after 90 % of the tied length: 0.9 · 2 s.
    let release = frames_of(&c.keyframes, 0)[2].time_s;
    assert!(close(release, 1.8), "{release}");
}

#[test]
fn rests() {
    // A rest takes its length (sticky like a note's) and the time passes.
    assert_notes(
        "c r d r2 e",
        &[(60.0, 0.0, 0.5), (62.0, 1.0, 0.5), (64.0, 2.5, 1.0)],
    );
    assert_notes("c8 r d", &[(60.0, 0.0, 0.25), (62.0, 0.5, 0.25)]);
    let p = performance("c r2");
    assert!(close(p.duration_s, 1.5), "{}", p.duration_s);
}

#[test]
fn tuplets() {
    // Three eighths in the time of two: each 1/12 of a whole note = 1/6 s.
    let t = 1.0 / 6.0;
    assert_notes(
        "\\tuplet 3/2 { c8 d e } f4",
        &[
            (60.0, 0.0, t),
            (62.0, t, t),
            (64.0, 2.0 * t, t),
            (65.0, 0.5, 0.5),
        ],
    );
    // Five sixteenths in the time of four: 1/16 · 4/5 whole = 0.1 s.
    assert_notes(
        "\\tuplet 5/4 { c16 d e f g } a4",
        &[
            (60.0, 0.0, 0.1),
            (62.0, 0.1, 0.1),
            (64.0, 0.2, 0.1),
            (65.0, 0.3, 0.1),
            (67.0, 0.4, 0.1),
            (69.0, 0.5, 0.5),
        ],
    );
    // Times in seconds are not scaled by a tuplet.
    assert_notes(
        "\\tuplet 3/2 { c300ms d e } f4",
        &in_sequence(&[(60.0, 0.3), (62.0, 0.3), (64.0, 0.3), (65.0, 0.5)]),
    );
    // Bar checks count tuplets exactly.
    performance("\\tuplet 3/2 { c8 d e } f4 g2 | c1 |");
}

#[test]
fn nested_tuplets() {
    // Outer 2/3: c4 = 1/3 s; inner 2/3 · 2/3 on eighths: 1/9 s each; g4 = 1/3 s.
    // After the tuplet the sticky value is 4 again, at full length.
    assert_notes(
        "\\tuplet 3/2 { c4 \\tuplet 3/2 { d8 e f } g4 } a",
        &[
            (60.0, 0.0, 1.0 / 3.0),
            (62.0, 1.0 / 3.0, 1.0 / 9.0),
            (64.0, 4.0 / 9.0, 1.0 / 9.0),
            (65.0, 5.0 / 9.0, 1.0 / 9.0),
            (67.0, 2.0 / 3.0, 1.0 / 3.0),
            (69.0, 1.0, 0.5),
        ],
    );
}

#[test]
fn bar_checks_and_bar_lines() {
    // Full bars, a final bar line and a section bar line: no warnings, and bar lines take no
    // time.
    assert_notes(
        "c4 d e f | g1 || a2 b2 |]",
        &in_sequence(&[
            (60.0, 0.5),
            (62.0, 0.5),
            (64.0, 0.5),
            (65.0, 0.5),
            (67.0, 2.0),
            (69.0, 1.0),
            (71.0, 1.0),
        ]),
    );
    // A short first bar is a pickup; \partial says so explicitly; a final bar after a pickup
    // may be short by the pickup's length.
    performance("g4 | c1 | c2. |]");
    performance("\\partial 4 g4 | c1 |");
    performance("\\time 3/4 \\partial 4 d4 | g2 b8 g | b2 a4 | g2. |]");
    // A pickup before a repeat: the bar ending at :| completes it.
    performance("g4 |: c1 | d2. :|");
}

#[test]
fn final_bar_completes_a_partial_pickup() {
    // As with a pickup found by itself (`g4 | … | c2. |]` above), the final bar after a
    // `\partial` pickup may be short by the pickup's length: 1/8 + 7/8 = one bar.
    performance("\\partial 8 g8 | c1 | c2 c4 c8 |]");
}

#[test]
fn tempo_marks() {
    // 4=100: a quarter is 0.6 s.
    assert_notes(
        "\\tempo 4=100 c d",
        &in_sequence(&[(60.0, 0.6), (62.0, 0.6)]),
    );
    // 4.=60: a dotted quarter is 1 s, an eighth 1/3 s, a quarter 2/3 s.
    assert_notes(
        "\\tempo 4.=60 c4. d8 e4",
        &in_sequence(&[(60.0, 1.0), (62.0, 1.0 / 3.0), (64.0, 2.0 / 3.0)]),
    );
    // A tempo change in the middle; 2=60 is a half note per second; 8=132.5.
    assert_notes(
        "c4 \\tempo 4=60 d \\tempo 2=60 e \\tempo 8=132.5 f8",
        &in_sequence(&[(60.0, 0.5), (62.0, 1.0), (64.0, 0.5), (65.0, 60.0 / 132.5)]),
    );
}

#[test]
fn meters() {
    // 6/8: six eighths a bar.
    assert_notes(
        "\\time 6/8 c8 d e f g a | b4. c'4. |",
        &in_sequence(&[
            (60.0, 0.25),
            (62.0, 0.25),
            (64.0, 0.25),
            (65.0, 0.25),
            (67.0, 0.25),
            (69.0, 0.25),
            (71.0, 0.75),
            (72.0, 0.75),
        ]),
    );
    performance("\\time 3/4 c4 d e | f2. | \\time 2/4 g2 | a4 b |");
}

#[test]
fn front_matter_sets_the_starting_state() {
    let text = "+++\n\
                title = \"Front\"\n\
                composer = \"Someone\"\n\
                tempo = \"4.=60\"\n\
                meter = \"6/8\"\n\
                key = \"d major\"\n\
                a4 = 432.0\n\
                [defaults]\n\
                octave = 5\n\
                duration = \"8\"\n\
                gate = \"50%\"\n\
                velocity = 100\n\
                +++\n\
                c d e f g a |\n";
    let p = performance(text);
    assert_eq!(p.title.as_deref(), Some("Front"));
    assert_eq!(p.composer.as_deref(), Some("Someone"));
    assert_eq!(p.a4_hz, 432.0);
    // D major at octave 5: C# D E F# G A; an eighth at 4.=60 is 1/3 s.
    let expected = [73.0, 74.0, 76.0, 78.0, 79.0, 81.0];
    assert_notes_are(
        text,
        &p.notes,
        &expected
            .iter()
            .enumerate()
            .map(|(i, &m)| (m, i as f64 / 3.0, 1.0 / 3.0))
            .collect::<Vec<_>>(),
    );
    for (n, m) in p.notes.iter().zip(expected) {
        assert!(close(n.hz, hz(m, 432.0)), "{} vs {}", n.hz, hz(m, 432.0));
        assert_eq!(n.gate, 0.5);
        assert_eq!(n.velocity, 100);
    }
    // An integer a4, a key with an accidental, a dynamic as the default.
    let p =
        performance("+++\na4 = 415\nkey = \"f# minor\"\n[defaults]\ndynamic = \"pp\"\n+++\na c");
    assert_eq!(p.a4_hz, 415.0);
    assert!(close(p.notes[0].hz, 415.0));
    assert!(close(p.notes[1].midi, 61.0));
    assert_eq!(p.notes[0].velocity, 33);
}

#[test]
fn front_matter_slide_and_vibrato_defaults() {
    let text = "+++\n[defaults.slide]\ntime = \"80ms\"\ncurve = \"exp\"\n\
                [defaults.vibrato]\ndepth = \"20c\"\nrate = \"6Hz\"\ndelay = \"100ms\"\n+++\n\
                c4 ~> e4";
    let p = performance(text);
    let Approach::Slide(shape) = p.notes[1].approach else {
        panic!("{:?}", p.notes[1].approach)
    };
    assert!(close(shape.start_s, 0.42) && close(shape.duration_s, 0.08));
    assert_eq!(shape.curve, SlideCurve::Exp);
    for n in &p.notes {
        let v = n.vibrato.expect("the default vibrato");
        assert!(close(v.depth_cents, 20.0) && close(v.rate_hz, 6.0) && close(v.delay_s, 0.1));
    }
}

/// Seconds to reach musical position `x` (whole notes) from the start of a tempo ramp whose
/// speed (whole notes per second) is linear in position, from `v0` to `v1` over `len` whole
/// notes, and `v1` after it: `t(x) = ∫₀ˣ dx / v(x)`, `v(x) = v0 + (v1 − v0)·x/len`, so
/// `t(x) = len/(v1 − v0) · ln(v(x)/v0)` on the ramp.
fn ramp_time(x: f64, v0: f64, v1: f64, len: f64) -> f64 {
    let on_ramp = x.min(len);
    let k = (v1 - v0) / len;
    let t = if k == 0.0 {
        on_ramp / v0
    } else {
        ((v0 + k * on_ramp) / v0).ln() / k
    };
    t + (x - on_ramp).max(0.0) / v1
}

/// The notes at musical positions `xs` (whole notes), each lasting until the next position.
fn ramp_notes(xs: &[f64], v0: f64, v1: f64, len: f64) -> Vec<(f64, f64, f64)> {
    xs.windows(2)
        .map(|w| {
            let (a, b) = (ramp_time(w[0], v0, v1, len), ramp_time(w[1], v0, v1, len));
            (60.0, a, b - a)
        })
        .collect()
}

#[test]
fn accelerando_follows_the_closed_form() {
    // 4=60 (1/4 whole per second) to 4=120 (1/2) over one 4/4 bar (1 whole note).
    let xs = [0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5];
    assert_notes(
        "\\tempo 4=60 \\accel 4=120 1 c4 c c c | c c",
        &ramp_notes(&xs, 0.25, 0.5, 1.0),
    );
    // By hand: the second note starts at 4·ln(1.25) s.
    let p = performance("\\tempo 4=60 \\accel 4=120 1 c4 c c c | c c");
    assert!(close(p.notes[1].start_s, 4.0 * 1.25_f64.ln()));
    // A ramp that ends inside a note: 4=120 to 4=240 over half a bar; c2. spans its end.
    assert_notes(
        "\\accel 4=240 0.5 c2. c4",
        &ramp_notes(&[0.0, 0.75, 1.0], 0.5, 1.0, 0.5),
    );
    // In 6/8 with a dotted beat: 4.=60 (3/8 whole/s) to 4.=90 (9/16) over a 6/8 bar.
    assert_notes(
        "\\time 6/8 \\tempo 4.=60 \\accel 4.=90 1 c4. c c c",
        &ramp_notes(&[0.0, 0.375, 0.75, 1.125, 1.5], 0.375, 0.5625, 0.75),
    );
}

#[test]
fn ritardando_follows_the_closed_form() {
    // 4=120 (1/2 whole/s) to 4=60 (1/4) over two bars of 4/4.
    let xs = [0.0, 0.5, 1.0, 1.5, 2.0, 2.5];
    assert_notes(
        "\\rit 4=60 2 c2 c | c c | c",
        &ramp_notes(&xs, 0.5, 0.25, 2.0),
    );
    // Over 1.5 bars of 3/4 (1.125 whole notes), 4=120 to 4=80 (1/3 whole/s).
    let xs = [0.0, 0.375, 0.75, 1.125, 1.5];
    assert_notes(
        "\\time 3/4 \\rit 4=80 1.5 c4. c c c",
        &ramp_notes(&xs, 0.5, 1.0 / 3.0, 1.125),
    );
}

// ---------------------------------------------------------------- loudness

#[test]
fn dynamics_on_notes_and_standalone() {
    assert_eq!(
        velocities("c\\ppp d\\pp e\\p f\\mp g\\mf a\\f b\\ff c'\\fff d"),
        vec![16, 33, 49, 64, 80, 96, 112, 127, 127]
    );
    assert_eq!(velocities("c \\p d e \\ff f"), vec![80, 49, 49, 112]);
    assert_eq!(velocities("\\vel 100 c d \\vel 7 e"), vec![100, 100, 7]);
    // An accent is + 20 on its note only.
    assert_eq!(
        velocities("\\mf c4 d-> e f-> | g1 |"),
        vec![80, 100, 80, 100, 80]
    );
}

#[test]
fn crescendo_interpolates_in_time() {
    // p (49) to f (96) over 2 s: 49 + 47·t/2 rounded: 60.75 → 61, 72.5 → 73, 84.25 → 84.
    assert_eq!(
        velocities("c4\\p\\< d e f g\\f a"),
        vec![49, 61, 73, 84, 96, 96]
    );
    // Interpolation follows time, not note count: the half note lasts twice as long.
    // t = 0, 1, 1.5 of 2 s: 49, 49 + 47/2 = 72.5 → 73, 49 + 47·0.75 = 84.25 → 84.
    assert_eq!(velocities("c2\\p\\< d4 e f\\f"), vec![49, 73, 84, 96]);
}

#[test]
fn standalone_decrescendo_and_hairpin_end() {
    // A standalone hairpin starts at the note after it, like a standalone dynamic: the
    // decrescendo runs from d (still f, 96) to e (p, 49).
    assert_eq!(velocities("c4\\f \\> d e\\p"), vec![96, 96, 49]);
    // The reference's example: from d at p (49, t = 0.5 s) to g at f (96, t = 2 s):
    // e = 49 + 47/3 = 64.67 → 65, f = 49 + 94/3 = 80.33 → 80.
    assert_eq!(
        velocities("c4 \\p \\< d e f | g1\\f |"),
        vec![80, 49, 65, 80, 96]
    );
    // \! ends a crescendo one dynamic step (16) up: p 49 → 65, d halfway: 57.
    assert_eq!(velocities("c4\\p\\< d e\\! f"), vec![49, 57, 65, 65]);
    // The reference's example: mf (80) to 96 on f over 1.5 s: d 85.33 → 85, e 90.67 → 91.
    assert_eq!(
        velocities("\\mf c4\\< d e f\\! | g1 |"),
        vec![80, 85, 91, 96, 96]
    );
    // Standalone \< starts at d; a standalone \! ends on the note before it (e).
    assert_eq!(velocities("c4\\mf \\< d e \\! f"), vec![80, 80, 96, 96]);
}

#[test]
fn accents_ride_on_top_of_hairpins() {
    // The hairpin runs between the dynamics; an accent adds 20 to its own note only, so an
    // accent on either end neither shifts the ramp nor gets lost.
    let cases: [(&str, &str, [u8; 4]); 4] = [
        // The ramp still starts at p (49); c sounds 69; d halfway to f: 72.5 → 73.
        (
            "accented start of a crescendo",
            "c4\\p->\\< d e\\f f",
            [69, 73, 96, 96],
        ),
        // The ramp ends at f (96); e sounds 116.
        (
            "accented end of a crescendo",
            "c4\\p\\< d e\\f-> f",
            [49, 73, 116, 96],
        ),
        // \! ends one step above p whatever the accents: 65, and f goes on at 65.
        (
            "accented start, ended by \\!",
            "c4\\p->\\< d e\\! f",
            [69, 57, 65, 65],
        ),
        // The note that carries \! and an accent sounds 65 + 20.
        (
            "accented note carrying \\!",
            "c4\\p\\< d e->\\! f",
            [49, 57, 85, 65],
        ),
    ];
    let failures: Vec<String> = cases
        .iter()
        .filter_map(|(what, text, expected)| {
            let got = velocities(text);
            (got != expected.to_vec())
                .then(|| format!("{what}: {text:?} expected {expected:?}, got {got:?}"))
        })
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

// ---------------------------------------------------------------- articulation

#[test]
fn articulations_set_gate_and_velocity() {
    let p = performance("c4-. d-! e-- f-> g c\\fff-> d-.->");
    let got: Vec<(f64, u8, String)> = p
        .notes
        .iter()
        .map(|n| (n.gate, n.velocity, n.articulation.to_string()))
        .collect();
    let expected: Vec<(f64, u8, String)> = [
        (0.5, 80, "staccato"),
        (0.25, 80, "staccatissimo"),
        (1.0, 80, "tenuto"),
        (0.9, 100, "accent"),
        (0.9, 80, "normal"),
        (0.9, 127, "accent"),
        (0.5, 127, "staccato+accent"),
    ]
    .iter()
    .map(|(g, v, a)| (*g, *v, a.to_string()))
    .collect();
    assert_eq!(got, expected);
}

#[test]
fn articulations_set_the_release_time() {
    // Several length marks: the shortest wins.
    assert_eq!(gates("c4---. d-.-! e---! f--"), vec![0.5, 0.25, 0.25, 1.0]);
    let c = compiled("c4-. d-! e-- f-> g");
    let release = |i: usize| {
        let f = frames_of(&c.keyframes, i);
        assert_eq!(f.last().unwrap().action, Action::Release, "note {i}");
        f.last().unwrap().time_s
    };
    // Staccato: half of 0.5 s; staccatissimo: a quarter; tenuto: the whole note but the 30 ms
    // lift before the next press; an accent keeps the 90 % gate; the last note is not cut.
    assert!(close(release(0), 0.25), "{}", release(0));
    assert!(close(release(1), 0.625), "{}", release(1));
    assert!(close(release(2), 1.47), "{}", release(2));
    assert!(close(release(3), 1.95), "{}", release(3));
    assert!(close(release(4), 2.45), "{}", release(4));
    // The accent presses harder: the otamatone scales depth by velocity and accent.
    let press = |i: usize| frames_of(&c.keyframes, i)[1].depth_mm;
    assert!(close(press(4), 3.0 * (0.8 + 0.4 * 80.0 / 127.0)));
    assert!(close(press(3), 3.0 * (0.8 + 0.4 * 100.0 / 127.0) * 1.25));
}

#[test]
fn gate_command() {
    assert_eq!(
        gates("\\gate 50% c d \\gate 100% e \\gate 12.5% f-- g"),
        vec![0.5, 0.5, 1.0, 1.0, 0.125]
    );
    let c = compiled("\\gate 50% c d");
    let last = c.keyframes.last().unwrap();
    assert_eq!(last.action, Action::Release);
    assert!(close(last.time_s, 0.75));
}

#[test]
fn slurs_glide_without_lifting() {
    let c = compiled("( c d e ) f");
    let notes = &c.timeline.notes;
    assert_eq!(notes[0].approach, Approach::Detached);
    assert_eq!(notes[1].approach, Approach::Legato);
    assert_eq!(notes[2].approach, Approach::Legato);
    assert_eq!(notes[3].approach, Approach::Detached);
    assert_eq!(notes[1].articulation.to_string(), "legato");
    assert_eq!(
        actions_of(&c.keyframes, 0),
        vec![Action::Move, Action::Press]
    );
    assert_eq!(actions_of(&c.keyframes, 1), vec![Action::Slide]);
    assert_eq!(
        actions_of(&c.keyframes, 2),
        vec![Action::Slide, Action::Release]
    );
    // Each slide arrives at its note's onset after the 25 ms legato glide, from the previous
    // note's position.
    for (i, onset) in [(1, 0.5), (2, 1.0)] {
        let k = frames_of(&c.keyframes, i)[0];
        let path = *k.slide.as_deref().expect("a slide path");
        assert!(close(k.time_s, onset), "{}", k.time_s);
        assert!(close(path.start_s, onset - 0.025), "{}", path.start_s);
        let prev = frames_of(&c.keyframes, i - 1)
            .into_iter()
            .rfind(|f| matches!(f.action, Action::Press | Action::Slide))
            .unwrap();
        assert!(close(path.from_mm, prev.position_mm));
    }
    // A repeated pitch inside a slur is struck again; the next note is slurred from it.
    let r = compiled("( c4 c d )");
    let approaches: Vec<Approach> = r.timeline.notes.iter().map(|n| n.approach).collect();
    assert_eq!(
        approaches,
        vec![Approach::Detached, Approach::Detached, Approach::Legato]
    );
    assert_eq!(
        actions_of(&r.keyframes, 0),
        vec![Action::Move, Action::Press, Action::Release]
    );
    assert_eq!(
        actions_of(&r.keyframes, 1),
        vec![Action::Move, Action::Press]
    );
    assert_eq!(
        actions_of(&r.keyframes, 2),
        vec![Action::Slide, Action::Release]
    );
    // The detached f: the slurred e lifts at 90 % (1.45 s); f hovers halfway between the lift
    // and its press (the 40 ms approach does not fit).
    let e_release = frames_of(&c.keyframes, 2)[1].time_s;
    assert!(close(e_release, 1.45));
    let f = frames_of(&c.keyframes, 3);
    assert!(close(f[0].time_s, 1.475) && close(f[1].time_s, 1.5));
}

#[test]
fn slides() {
    let c = compiled(
        "c4 ~> e4 c4 ~>[1/8] e4 c4~>[1/16] e4 c4 ~>[80ms, start=50%, curve=exp] e4 \
         \\slide 80ms exp c4~> e4 \\slide 1/8 c4 ~> e4",
    );
    let notes = &c.timeline.notes;
    // (note index, slide start, slide length, curve)
    let expected = [
        // The default: a 1/16 note at 4=120 = 0.125 s, ending at the onset.
        (1, 0.375, 0.125, SlideCurve::Linear),
        (3, 1.25, 0.25, SlideCurve::Linear),
        (5, 2.375, 0.125, SlideCurve::Linear),
        // From the middle of the first note, 80 ms, exponential.
        (7, 3.25, 0.08, SlideCurve::Exp),
        // \slide sets the default for ~> without arguments.
        (9, 4.42, 0.08, SlideCurve::Exp),
        // \slide 1/8 changes the time and keeps the curve.
        (11, 5.25, 0.25, SlideCurve::Exp),
    ];
    for (i, start, length, curve) in expected {
        let Approach::Slide(shape) = notes[i].approach else {
            panic!("note {i}: {:?}", notes[i].approach)
        };
        assert!(
            close(shape.start_s, start) && close(shape.duration_s, length) && shape.curve == curve,
            "note {i}: {shape:?}"
        );
        assert!(notes[i].articulation.to_string().contains("slide"));
        // One slide keyframe, no release of the note slid from.
        assert_eq!(
            actions_of(&c.keyframes, i - 1),
            vec![Action::Move, Action::Press]
        );
        let k = frames_of(&c.keyframes, i)[0];
        assert_eq!(k.action, Action::Slide);
        let path = *k.slide.as_deref().unwrap();
        assert!(close(path.start_s, start) && close(path.duration_s, length));
        assert!(close(k.time_s, start + length));
        assert_eq!(path.curve, curve);
    }
    // The slide time in note values follows the tempo: 1/16 at 4=60 is 0.25 s.
    let p = performance("\\tempo 4=60 c4 ~> e4");
    let Approach::Slide(shape) = p.notes[1].approach else {
        panic!()
    };
    assert!(close(shape.start_s, 0.75) && close(shape.duration_s, 0.25));
}

#[test]
fn vibrato_sticky_off_and_per_note() {
    let p = performance(
        "\\vib 30c 5.5Hz c d \\vib off e \\vib(depth=40c, rate=6Hz, delay=0.2s) f \
         \\vib 25c 5Hz 150ms g a\\vib(10c, 4Hz) b \\vib off c\\vib(20c, 3Hz, 50ms) d",
    );
    let v: Vec<Option<(f64, f64, f64)>> = p
        .notes
        .iter()
        .map(|n| n.vibrato.map(|v| (v.depth_cents, v.rate_hz, v.delay_s)))
        .collect();
    assert_eq!(
        v,
        vec![
            Some((30.0, 5.5, 0.0)),
            Some((30.0, 5.5, 0.0)),
            None,
            Some((40.0, 6.0, 0.2)),
            Some((25.0, 5.0, 0.15)),
            Some((10.0, 4.0, 0.0)),
            Some((25.0, 5.0, 0.15)),
            Some((20.0, 3.0, 0.05)),
            None,
        ]
    );
    // A per-note depth of 0 turns it off for that note only.
    let p = performance("\\vib 30c 5Hz c d\\vib(0c, 5Hz) e");
    assert!(p.notes[0].vibrato.is_some() && p.notes[1].vibrato.is_none());
    assert!(p.notes[2].vibrato.is_some());
}

#[test]
fn vibrato_reaches_the_keyframes() {
    let c = compiled("\\vib 30c 5.5Hz a4");
    let press = frames_of(&c.keyframes, 0)[1];
    let v = *press.vibrato.as_deref().expect("vibrato on the press");
    // Half the stem distance between A4 ± 30 cents, through the instrument's pitch map.
    let o = servoscore_otamatone::Otamatone::nominal();
    let at = |cents: f64| {
        o.press_target(&NoteRequest {
            hz: 440.0 * (cents / 1200.0).exp2(),
            midi: 69.0 + cents / 100.0,
            velocity: 80,
            articulation: Default::default(),
        })
        .unwrap()
        .position_mm
    };
    assert!(close(v.amplitude_mm, 0.5 * (at(30.0) - at(-30.0))));
    assert!(close(v.depth_cents, 30.0) && close(v.rate_hz, 5.5));
}

// ---------------------------------------------------------------- structure

#[test]
fn repeat_signs() {
    // |: A :| plays A twice.
    assert_notes(
        "|: c2 d2 :| e1 |]",
        &in_sequence(&[
            (60.0, 1.0),
            (62.0, 1.0),
            (60.0, 1.0),
            (62.0, 1.0),
            (64.0, 2.0),
        ]),
    );
    // :| without |: repeats from the start.
    assert_notes(
        "c1 :| d1",
        &in_sequence(&[(60.0, 2.0), (60.0, 2.0), (62.0, 2.0)]),
    );
    // :|: ends one repeat and starts the next.
    assert_notes(
        "|: c2 d2 :|: e2 f2 :|",
        &in_sequence(&[
            (60.0, 1.0),
            (62.0, 1.0),
            (60.0, 1.0),
            (62.0, 1.0),
            (64.0, 1.0),
            (65.0, 1.0),
            (64.0, 1.0),
            (65.0, 1.0),
        ]),
    );
    // :| after || repeats from the ||.
    assert_notes(
        "c1 || d1 :| e1",
        &in_sequence(&[(60.0, 2.0), (62.0, 2.0), (62.0, 2.0), (64.0, 2.0)]),
    );
}

#[test]
fn volta_endings() {
    // |: A |1 B :|2 C |] plays A B A C.
    assert_notes(
        "|: c1 |1 d1 :|2 e1 |]",
        &in_sequence(&[(60.0, 2.0), (62.0, 2.0), (60.0, 2.0), (64.0, 2.0)]),
    );
    // Three endings.
    assert_eq!(
        midis("|: c1 |1 d1 :|2 e1 :|3 f1 |] g1"),
        vec![60.0, 62.0, 60.0, 64.0, 60.0, 65.0, 67.0]
    );
    // A first ending closed by :| alone: skip it on the way on (C D C E).
    assert_eq!(midis("|: c1 |1 d1 :| e1 |]"), vec![60.0, 62.0, 60.0, 64.0]);
    // :| followed by |2, and endings without |: (from the start).
    assert_eq!(
        midis("|: c4 d e f |1 g1 :| |2 c'1 |]"),
        vec![60.0, 62.0, 64.0, 65.0, 67.0, 60.0, 62.0, 64.0, 65.0, 72.0]
    );
    assert_eq!(midis("c1 |1 d1 :|2 e1 |]"), vec![60.0, 62.0, 60.0, 64.0]);
    // A :| that closes the last of several endings just closes it; the music after follows.
    assert_eq!(
        midis("|: c1 |1 d1 :|2 e1 :| f1 |]"),
        vec![60.0, 62.0, 60.0, 64.0, 65.0]
    );
    // The last ending may be closed by || too.
    assert_eq!(
        midis("|: c1 |1 d1 :|2 e1 || g1"),
        vec![60.0, 62.0, 60.0, 64.0, 67.0]
    );
}

#[test]
fn repeat_command() {
    assert_notes(
        "\\repeat 3 { c4 d } e",
        &quarters(&[60.0, 62.0, 60.0, 62.0, 60.0, 62.0, 64.0]),
    );
    assert_eq!(
        midis("\\repeat 2 { c \\repeat 2 { d } }"),
        vec![60.0, 62.0, 62.0, 60.0, 62.0, 62.0]
    );
}

#[test]
fn variables_and_transpose() {
    assert_notes(
        "riff = { c4 d } \\riff e \\transpose +2 \\riff \\transpose -12 { f } \\riff",
        &quarters(&[60.0, 62.0, 64.0, 62.0, 64.0, 53.0, 60.0, 62.0]),
    );
    // A definition plays nothing; transpositions add up.
    assert_eq!(
        midis("x = { c } \\transpose 3 { \\transpose +4 { \\x } e }"),
        vec![67.0, 67.0]
    );
    // A variable used inside \repeat.
    assert_eq!(
        midis("m = { e8 g } \\repeat 2 { \\m }"),
        vec![64.0, 67.0, 64.0, 67.0]
    );
}

#[test]
fn comments() {
    assert_notes(
        "% a whole line\nc % d e f\n  g4%right after a note\n%\na",
        &quarters(&[60.0, 67.0, 69.0]),
    );
}

#[test]
fn instrument_commands() {
    let c = compiled(
        "c4 \\depth(mm=5mm) d \\depth(mm=1.5) e \\glide(time=50ms) ( f g ) \\glide(time=0.1s) ( a b )",
    );
    let depth = |i: usize| frames_of(&c.keyframes, i)[1].depth_mm;
    // Depth · (0.8 + 0.4 · velocity/127), velocity 80; a bare number is millimetres.
    let scale = 0.8 + 0.4 * 80.0 / 127.0;
    assert!(close(depth(0), 3.0 * scale), "{}", depth(0));
    assert!(close(depth(1), 5.0 * scale), "{}", depth(1));
    assert!(close(depth(2), 1.5 * scale), "{}", depth(2));
    // The glide of a slur: g at 2.0 s starts moving 50 ms before, b at 3.0 s 100 ms before.
    let g = frames_of(&c.keyframes, 4)[0];
    assert_eq!(g.action, Action::Slide);
    assert!(
        close(g.slide.as_deref().unwrap().start_s, 1.95),
        "{:?}",
        g.slide
    );
    let b = frames_of(&c.keyframes, 6)[0];
    assert!(
        close(b.slide.as_deref().unwrap().start_s, 2.9),
        "{:?}",
        b.slide
    );
    // Commands take no time.
    assert_notes_are(
        "instrument commands",
        &c.timeline.notes,
        &quarters(&[60.0, 62.0, 64.0, 65.0, 67.0, 69.0, 71.0]),
    );
}

// ---------------------------------------------------------------- pickups and repeats (issue 19)

#[test]
fn a_partial_pickup_is_played_once_when_the_repeat_goes_back_to_the_start() {
    // 2/4 at 4=120: an eighth 0.25 s, a quarter 0.5 s. The repeat without |: goes back to the
    // first full bar: g c d, then c d again.
    assert_notes(
        "\\time 2/4 \\partial 8 g8 | c4 d4 :|",
        &in_sequence(&[
            (67.0, 0.25),
            (60.0, 0.5),
            (62.0, 0.5),
            (60.0, 0.5),
            (62.0, 0.5),
        ]),
    );
    // The same with endings: g, c, d (ending 1), c, e (ending 2).
    assert_notes(
        "\\partial 4 g4 | c1 |1 d1 :|2 e1 |]",
        &in_sequence(&[
            (67.0, 0.5),
            (60.0, 2.0),
            (62.0, 2.0),
            (60.0, 2.0),
            (64.0, 2.0),
        ]),
    );
    // A |: before the pickup repeats it too; the last bar (3 eighths) completes it.
    assert_eq!(
        midis("\\time 2/4 |: \\partial 8 g8 | c4 d4 | e4 f8 :|"),
        vec![67.0, 60.0, 62.0, 64.0, 65.0, 67.0, 60.0, 62.0, 64.0, 65.0]
    );
    // After a double bar, a section's \partial pickup is played once too.
    assert_notes(
        "\\time 2/4 c2 || \\partial 8 g8 | c'4 d'4 | e'4. :|",
        &in_sequence(&[
            (60.0, 1.0),
            (67.0, 0.25),
            (72.0, 0.5),
            (74.0, 0.5),
            (76.0, 0.75),
            (72.0, 0.5),
            (74.0, 0.5),
            (76.0, 0.75),
        ]),
    );
}

#[test]
fn pickups_in_mid_piece_are_not_bar_check_warnings() {
    // A section that starts with a pickup after :|: the A part's last bar (3 eighths) and the
    // B part's pickup (1 eighth) make one bar, as printed. Playing order: d, g a b, g a b
    // (back to the first full bar), then b c' d' e' twice (back to the B part's start).
    assert_notes(
        "\\time 2/4 \\partial 8 d8 | g4 a4 | b4. :| b8 | c'4 d'4 | e'4. :|",
        &in_sequence(&[
            (62.0, 0.25),
            (67.0, 0.5),
            (69.0, 0.5),
            (71.0, 0.75),
            (67.0, 0.5),
            (69.0, 0.5),
            (71.0, 0.75),
            (71.0, 0.25),
            (72.0, 0.5),
            (74.0, 0.5),
            (76.0, 0.75),
            (71.0, 0.25),
            (72.0, 0.5),
            (74.0, 0.5),
            (76.0, 0.75),
        ]),
    );
    // Endings that start in the middle of a bar: g2 + a4 and g2 + c'4 are bars of 3/4.
    assert_notes(
        "\\time 3/4 c4 |: e2 f4 | g2 |1 f4 :|2 c'4 |]",
        &in_sequence(&[
            (60.0, 0.5),
            (64.0, 1.0),
            (65.0, 0.5),
            (67.0, 1.0),
            (65.0, 0.5),
            (64.0, 1.0),
            (65.0, 0.5),
            (67.0, 1.0),
            (72.0, 0.5),
        ]),
    );
}

#[test]
fn strict_accepts_mid_piece_pickups_and_still_refuses_a_wrong_bar() {
    let strict = CompileOptions {
        strict: true,
        ..CompileOptions::default()
    };
    let tune = "\\time 2/4 \\partial 8 d8 | g4 a4 | b4. :| b8 | c'4 d'4 | e'4. :|";
    let (source, outcome) = outcome_with(tune, strict);
    assert!(
        outcome.diagnostics.is_empty(),
        "{}",
        common::render_all(&source, &outcome.diagnostics)
    );
    // The same tune with one eighth too many in the B part's first full bar.
    let wrong = "\\time 2/4 \\partial 8 d8 | g4 a4 | b4. :| b8 | c'4 d'4 e8 | e'4. :|";
    let (_, outcome) = outcome_with(wrong, strict);
    assert!(outcome.compiled.is_none());
    let messages: Vec<&str> = outcome
        .diagnostics
        .iter()
        .map(|d| d.message.as_str())
        .collect();
    assert_eq!(
        messages,
        ["this bar has 2 1/2 beats, but the meter 2/4 needs 2 beats"],
        "{messages:?}"
    );
}

#[test]
fn the_octave_still_follows_the_playing_order_across_a_repeat() {
    // The second pass starts in o5 (a warning says so; tests/diagnostics/repeat_state.score).
    let (_, outcome) = outcome_with("o4 |: c4 d e f | o5 g1 :|", CompileOptions::default());
    let midis: Vec<f64> = outcome
        .compiled
        .expect("a warning only")
        .timeline
        .notes
        .iter()
        .map(|n| n.midi)
        .collect();
    assert_eq!(
        midis,
        [60.0, 62.0, 64.0, 65.0, 79.0, 72.0, 74.0, 76.0, 77.0, 79.0]
    );
}

#[test]
fn unicode_accidentals_are_synonyms() {
    // ♯ ♭ ♮ and their doubles mean # b n ## bb, on notes and in \key.
    assert_eq!(
        midis("f♯4 b♭ e♭♭ c♯♯ \\key f \\major b b♮"),
        vec![66.0, 70.0, 62.0, 62.0, 70.0, 71.0]
    );
    assert_eq!(midis("\\key e♭ \\major e a b"), vec![63.0, 68.0, 70.0]);
}

#[test]
fn notes_are_named_by_the_key_they_are_written_in() {
    // E flat major: e b a are Eb Bb Ab, both in the notes and in the JSON `name`; a note
    // written with a sharp stays sharp; a transposed note keeps the key's flats.
    let c = compiled("\\key eb \\major e b a d# \\transpose +1 { d } \\key d \\major f c");
    let names: Vec<String> = c.timeline.notes.iter().map(|n| n.name()).collect();
    assert_eq!(names, ["Eb4", "Bb4", "Ab4", "D#4", "Eb4", "F#4", "C#4"]);
    let json: serde_json::Value =
        serde_json::from_str(&servoscore_score::output::to_json(&c)).unwrap();
    let json_names: Vec<&str> = json["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["name"].as_str().unwrap())
        .collect();
    assert_eq!(json_names, names);
}

// ---------------------------------------------------------------- navigation

#[test]
fn da_capo_al_fine_goes_back_to_the_start_and_ends_at_fine() {
    // First pass C D E F G, A B C' D' E'; the return from the start ends at \fine after G.
    assert_notes(
        "c4 d e f | g1 || \\fine a4 b c' d' | e'1 |] \\dc-al-fine",
        &in_sequence(&[
            (60.0, 0.5),
            (62.0, 0.5),
            (64.0, 0.5),
            (65.0, 0.5),
            (67.0, 2.0),
            (69.0, 0.5),
            (71.0, 0.5),
            (72.0, 0.5),
            (74.0, 0.5),
            (76.0, 2.0),
            (60.0, 0.5),
            (62.0, 0.5),
            (64.0, 0.5),
            (65.0, 0.5),
            (67.0, 2.0),
        ]),
    );
}

#[test]
fn dal_segno_al_coda_takes_the_repeats_once_on_the_return() {
    // First pass: C, D E F G twice, A B, C'; back to the segno: D E F G once, A B; at \tocoda
    // on to the coda: E'.
    assert_notes(
        "c1 | \\segno |: d4 e f g :| a2 b2 | \\tocoda c'1 |] \\ds-al-coda \\coda e'1 |]",
        &in_sequence(&[
            (60.0, 2.0),
            (62.0, 0.5),
            (64.0, 0.5),
            (65.0, 0.5),
            (67.0, 0.5),
            (62.0, 0.5),
            (64.0, 0.5),
            (65.0, 0.5),
            (67.0, 0.5),
            (69.0, 1.0),
            (71.0, 1.0),
            (72.0, 2.0),
            (62.0, 0.5),
            (64.0, 0.5),
            (65.0, 0.5),
            (67.0, 0.5),
            (69.0, 1.0),
            (71.0, 1.0),
            (76.0, 2.0),
        ]),
    );
}

#[test]
fn a_plain_da_capo_plays_the_last_ending_on_the_return() {
    // C D C E, then from the start once: C and the last ending E.
    assert_notes(
        "|: c1 |1 d1 :|2 e1 |] \\dc",
        &in_sequence(&[
            (60.0, 2.0),
            (62.0, 2.0),
            (60.0, 2.0),
            (64.0, 2.0),
            (60.0, 2.0),
            (64.0, 2.0),
        ]),
    );
    // A plain \dc stops at a \fine when there is one, and \ds goes back to the \segno.
    assert_eq!(midis("c1 | \\fine d1 |] \\dc"), vec![60.0, 62.0, 60.0]);
    assert_eq!(
        midis("c1 | \\segno d1 | e1 |] \\ds"),
        vec![60.0, 62.0, 64.0, 62.0, 64.0]
    );
}

// ---------------------------------------------------------------- fermata

#[test]
fn fermatas_hold_notes_and_rests_without_changing_the_bar_count() {
    // \fermata doubles the note (d4: 1 s), (3x) triples it (d2: 3 s), (1.5s) and (500ms) set
    // the whole length; the bars still count the written lengths (no warnings).
    let text = "c4 d4\\fermata e f | d2\\fermata(3x) c4\\fermata(1.5s) r4\\fermata(500ms) | e1 |]";
    let timeline = performance(text);
    assert_notes_are(
        text,
        &timeline.notes,
        &[
            (60.0, 0.0, 0.5),
            (62.0, 0.5, 1.0),
            (64.0, 1.5, 0.5),
            (65.0, 2.0, 0.5),
            (62.0, 2.5, 3.0),
            (60.0, 5.5, 1.5),
            (64.0, 7.5, 2.0),
        ],
    );
    // The tempo map plays the held notes slower: over the 9.5 s it still covers three bars
    // (three whole notes), so MIDI export keeps the bar lines where they are.
    let points = &timeline.tempo;
    let wholes: f64 = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let until = points.get(i + 1).map_or(timeline.duration_s, |q| q.time_s);
            p.whole_per_s * (until - p.time_s)
        })
        .sum();
    assert!(close(timeline.duration_s, 9.5), "{}", timeline.duration_s);
    assert!((wholes - 3.0).abs() < 1e-9, "{wholes} {points:?}");
    // A fermata on the last note of a tie holds the tied note.
    assert_notes(
        "c2~ c4\\fermata d4",
        &in_sequence(&[(60.0, 2.0), (62.0, 0.5)]),
    );
}

// ---------------------------------------------------------------- grace notes

#[test]
fn grace_notes_take_their_time_from_the_principal_note() {
    // An acciaccatura plays at its written length (d16: 0.125 s at 4=120) from the principal
    // note's start; the principal note C keeps the rest of its quarter (0.375 s). Grace notes
    // are not counted in the bar, nor do they change the sticky length.
    assert_notes(
        "\\acciaccatura d16 c4 e f g |",
        &[
            (62.0, 0.0, 0.125),
            (60.0, 0.125, 0.375),
            (64.0, 0.5, 0.5),
            (65.0, 1.0, 0.5),
            (67.0, 1.5, 0.5),
        ],
    );
    // An appoggiatura takes half the principal note (c2: 0.5 of 1 s), two thirds of a dotted
    // one (c2.: 1 s of 1.5 s).
    assert_notes(
        "\\appoggiatura d8 c2 \\appoggiatura d8 c2.",
        &[
            (62.0, 0.0, 0.5),
            (60.0, 0.5, 0.5),
            (62.0, 1.0, 1.0),
            (60.0, 2.0, 0.5),
        ],
    );
    // \grace with four 16ths (0.5 s as written, the ones without a length are 16ths) before an
    // eighth (0.25 s): squeezed into half of it, 1/32 s each.
    assert_notes(
        "\\grace { d16 e f g } c8",
        &[
            (62.0, 0.0, 0.031_25),
            (64.0, 0.031_25, 0.031_25),
            (65.0, 0.0625, 0.031_25),
            (67.0, 0.093_75, 0.031_25),
            (60.0, 0.125, 0.125),
        ],
    );
    // On the instrument the grace notes are slurred into the principal note: the finger
    // presses once and glides.
    let notes = performance("\\acciaccatura { d16 e } c4").notes;
    let approaches: Vec<Approach> = notes.iter().map(|n| n.approach).collect();
    assert_eq!(
        approaches,
        [Approach::Detached, Approach::Legato, Approach::Legato]
    );
}

// ---------------------------------------------------------------- chords and breath marks

#[test]
fn a_chord_plays_its_top_note_with_a_warning() {
    // The top notes G4, E4 and E5 (the ' raises the e); the chord's length sticks as a note's.
    let (_, outcome) = outcome_with("<c e g>4 <g, c e>2 d <c e' g>4", CompileOptions::default());
    let warnings: Vec<&str> = outcome
        .diagnostics
        .iter()
        .map(|d| d.message.as_str())
        .collect();
    assert_eq!(
        warnings,
        [
            "the instrument plays one note at a time: this chord of 3 notes plays its top note, G4",
            "the instrument plays one note at a time: this chord of 3 notes plays its top note, E4",
            "the instrument plays one note at a time: this chord of 3 notes plays its top note, E5",
        ]
    );
    let compiled = outcome.compiled.expect("warnings only");
    assert_notes_are(
        "chords",
        &compiled.timeline.notes,
        &[
            (67.0, 0.0, 0.5),
            (64.0, 0.5, 1.0),
            (62.0, 1.5, 1.0),
            (76.0, 2.5, 0.5),
        ],
    );
}

#[test]
fn a_breath_mark_lets_the_note_before_go_early() {
    // The breath takes a quarter of the note before, at most 250 ms: c2 (1 s) and d4 (0.5 s)
    // are pressed for 75 %, e1 (2 s) for 1 − 0.25/2 = 87.5 %; no note moves.
    let text = "c2 \\breathe d4 \\breathe e1 \\breathe";
    assert_eq!(gates(text), vec![0.75, 0.75, 0.875]);
    assert_notes(text, &in_sequence(&[(60.0, 1.0), (62.0, 0.5), (64.0, 2.0)]));
    // In a slur the note after the breath is pressed anew.
    let notes = performance("( c4 d \\breathe e )").notes;
    let approaches: Vec<Approach> = notes.iter().map(|n| n.approach).collect();
    assert_eq!(
        approaches,
        [Approach::Detached, Approach::Legato, Approach::Detached]
    );
    assert_eq!(notes[1].gate, 0.75);
}

// ---------------------------------------------------------------- ornaments

#[test]
fn ornaments_are_played_as_32nd_notes_by_the_key() {
    // At 4=120 a 32nd lasts 2 s / 32 = 0.0625 s. A trill on c4 (0.5 s) alternates C and D
    // while a pair and the last C fit: (0.5 − 0.0625) / 0.125 = 3.5, so three pairs, and the
    // last C takes the 0.125 s left. The D after it keeps its time.
    assert_notes(
        "c4\\trill d4",
        &[
            (60.0, 0.0, 0.0625),
            (62.0, 0.0625, 0.0625),
            (60.0, 0.125, 0.0625),
            (62.0, 0.1875, 0.0625),
            (60.0, 0.25, 0.0625),
            (62.0, 0.3125, 0.0625),
            (60.0, 0.375, 0.125),
            (62.0, 0.5, 0.5),
        ],
    );
    // \prall: C D C; \mordent: C B3 C; \turn: D C B3 C, the last note taking the rest.
    assert_notes(
        "c4\\prall",
        &[
            (60.0, 0.0, 0.0625),
            (62.0, 0.0625, 0.0625),
            (60.0, 0.125, 0.375),
        ],
    );
    assert_notes(
        "c4\\mordent",
        &[
            (60.0, 0.0, 0.0625),
            (59.0, 0.0625, 0.0625),
            (60.0, 0.125, 0.375),
        ],
    );
    assert_notes(
        "c4\\turn",
        &[
            (62.0, 0.0, 0.0625),
            (60.0, 0.0625, 0.0625),
            (59.0, 0.125, 0.0625),
            (60.0, 0.1875, 0.3125),
        ],
    );
    // The neighbours are the key's: in D major above E is F#4 (66), above B is C#5 (73), and
    // below D is C#4 (61). An accidental in parentheses names the auxiliary note's own.
    assert_eq!(
        midis("\\key d \\major e4\\prall b\\prall d\\mordent"),
        vec![64.0, 66.0, 64.0, 71.0, 73.0, 71.0, 62.0, 61.0, 62.0]
    );
    assert_eq!(
        midis("c4\\prall(#) c\\mordent(b) \\key f \\major a\\prall(n)"),
        vec![60.0, 63.0, 60.0, 60.0, 58.0, 60.0, 69.0, 71.0, 69.0]
    );
    // A note too short for 32nds plays its ornament in shorter notes: c32 (0.0625 s) as three
    // thirds.
    let third = 0.0625 / 3.0;
    assert_notes(
        "c32\\prall",
        &[
            (60.0, 0.0, third),
            (62.0, third, third),
            (60.0, 2.0 * third, 0.0625 - 2.0 * third),
        ],
    );
    // The bar check counts the written note only.
    assert_eq!(
        performance("c4\\trill d\\mordent e\\turn f\\prall |")
            .notes
            .len(),
        17
    );
}

#[test]
fn the_ornament_speed_is_set_in_the_front_matter() {
    // 16ths at 4=120: 0.125 s; a trill on c4 fits one pair: (0.5 − 0.125) / 0.25 = 1.5.
    assert_notes(
        "+++\n[defaults]\nornament = \"16\"\n+++\nc4\\trill",
        &[(60.0, 0.0, 0.125), (62.0, 0.125, 0.125), (60.0, 0.25, 0.25)],
    );
    // At 4=60 a 32nd is twice as long (0.125 s).
    assert_notes(
        "\\tempo 4=60 c4\\prall",
        &[(60.0, 0.0, 0.125), (62.0, 0.125, 0.125), (60.0, 0.25, 0.75)],
    );
}

#[test]
fn an_ornament_is_played_as_pitch_alternations_without_lifting() {
    // The first note is pressed as the note would be; the others are slurred to (the finger
    // stays down and glides), pressed for their whole length except the last, which keeps the
    // note's gate (90 %) and its marks; all at the note's velocity.
    let c = compiled("c4\\prall\\f-> d4");
    let notes = &c.timeline.notes;
    let approaches: Vec<Approach> = notes.iter().map(|n| n.approach).collect();
    assert_eq!(
        approaches,
        [
            Approach::Detached,
            Approach::Legato,
            Approach::Legato,
            Approach::Detached
        ]
    );
    let gates: Vec<f64> = notes.iter().map(|n| n.gate).collect();
    assert_eq!(gates, [1.0, 1.0, 0.9, 0.9]);
    let velocities: Vec<u8> = notes.iter().map(|n| n.velocity).collect();
    assert_eq!(velocities, [116, 116, 116, 96]);
    assert_eq!(
        actions_of(&c.keyframes, 0),
        vec![Action::Move, Action::Press]
    );
    assert_eq!(actions_of(&c.keyframes, 1), vec![Action::Slide]);
    assert_eq!(
        actions_of(&c.keyframes, 2),
        vec![Action::Slide, Action::Release]
    );
    // A tie from the ornamented note holds its last note.
    assert_notes(
        "c4\\prall~ c4",
        &[
            (60.0, 0.0, 0.0625),
            (62.0, 0.0625, 0.0625),
            (60.0, 0.125, 0.875),
        ],
    );
}

// ---------------------------------------------------------------- sfz and fp

#[test]
fn sforzando_is_its_note_only_and_fp_falls_to_piano() {
    // \sfz: 112 on its note, and the level before it (mf, 80) goes on; \fp: 96 on its note,
    // then p (49). Standalone, as other dynamics, they apply to the next note.
    assert_eq!(
        velocities("c d\\sfz e f\\fp g a"),
        vec![80, 112, 80, 96, 49, 49]
    );
    assert_eq!(
        velocities("c \\sfz d e \\fp f g"),
        vec![80, 112, 80, 96, 49]
    );
    // An accent on a sforzando adds its 20.
    assert_eq!(velocities("c\\p d\\sfz-> e"), vec![49, 127, 49]);
    // A crescendo from an \fp starts at its piano: p (49) at t = 0 to f (96) at t = 1.5 s,
    // d at 0.5 s: 49 + 47/3 = 64.67 → 65; e: 80.33 → 80.
    assert_eq!(velocities("c4\\fp\\< d e f\\f"), vec![96, 65, 80, 96]);
    // A sforzando inside a hairpin neither ends it nor is ramped over: p to f over 2 s, d at
    // 0.5 s: 49 + 47/4 = 60.75 → 61, f: 84.25 → 84.
    assert_eq!(
        velocities("c4\\p\\< d e\\sfz f g\\f"),
        vec![49, 61, 112, 84, 96]
    );
}

#[test]
fn a_sforzando_on_an_ornament_is_on_all_its_notes() {
    // p (49) at t = 0 to f (96) at t = 1.5 s. The \prall on d (0.5 s) is three notes, at 0.5,
    // 0.5625 and 0.625 s, all sforzando (112) and not ramped over; e at 1.0 s:
    // 49 + 47 · 2/3 = 80.33 → 80.
    assert_eq!(
        velocities("c4\\p\\< d\\sfz\\prall e f\\f"),
        vec![49, 112, 112, 112, 80, 96]
    );
}
