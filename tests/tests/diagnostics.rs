//! The data-driven diagnostics suite, in the style of typst's tests.
//!
//! Every `tests/diagnostics/*.score` file is compiled with the nominal otamatone, and the set of
//! diagnostics it produces must equal exactly the set annotated in the file:
//!
//! ```text
//! %! error 7: expected a duration      an error whose span starts at column 7 of the next
//! c4 d4 ex                             non-annotation line, with this in its message
//! %! help: note values are             …and this in one of its help lines
//! %! warning 3:12: this bar has         explicit line:column, for lines nothing can be put
//!                                      above (line 1 of a front matter)
//! #! error 9: front matter tempo       `#!` inside the TOML front matter (a TOML comment)
//! %! transpose: auto                   compile with --transpose auto (or a number)
//! %! strict                            compile with --strict
//! ```
//!
//! On a mismatch the test prints, per file, the annotations nothing matched and the diagnostics
//! no annotation expected, with their full text.

use std::path::Path;

use servoscore_otamatone::Otamatone;
use servoscore_score::{CompileOptions, Diagnostic, Severity, SourceFile, Transpose};
use servoscore_tests::{Annotations, Expected, Level, parse_annotations, score_files_in};

fn diagnostics_dir() -> std::path::PathBuf {
    servoscore_tests::workspace_root().join("tests/diagnostics")
}

fn options(annotations: &Annotations) -> CompileOptions {
    let transpose = match annotations.directives.transpose.as_deref() {
        None => Transpose::None,
        Some("auto") => Transpose::Auto,
        Some(n) => Transpose::Semitones(
            n.trim_start_matches('+')
                .parse()
                .unwrap_or_else(|_| panic!("bad transpose directive {n:?}")),
        ),
    };
    CompileOptions {
        transpose,
        strict: annotations.directives.strict,
    }
}

fn level(d: &Diagnostic) -> Level {
    match d.severity {
        Severity::Error => Level::Error,
        Severity::Warning => Level::Warning,
    }
}

fn matches(source: &SourceFile, e: &Expected, d: &Diagnostic) -> bool {
    let (line, col) = source.line_col(d.span.start);
    e.level == level(d)
        && e.line == line
        && e.col == col
        && d.message.contains(&e.message)
        && e.help
            .iter()
            .all(|h| d.help.iter().any(|dh| dh.contains(h)))
}

fn describe_expected(e: &Expected) -> String {
    let mut s = format!("{} {}:{}: {}", e.level.as_str(), e.line, e.col, e.message);
    for h in &e.help {
        s.push_str(&format!("\n        help contains: {h}"));
    }
    s.push_str(&format!("   (annotation on line {})", e.annotation_line));
    s
}

fn describe_produced(source: &SourceFile, d: &Diagnostic) -> String {
    let (line, col) = source.line_col(d.span.start);
    let mut s = format!("{} {line}:{col}: {}", d.severity.as_str(), d.message);
    for h in &d.help {
        s.push_str(&format!("\n        help: {h}"));
    }
    s
}

/// Compiles one annotated file; `Err` holds a readable diff.
fn check_file(path: &Path) -> Result<usize, String> {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let annotations = parse_annotations(&text);
    let name = path
        .strip_prefix(servoscore_tests::workspace_root())
        .unwrap_or(path)
        .display()
        .to_string();
    let source = SourceFile::new(name.clone(), text);
    let mut instrument = Otamatone::nominal();
    let outcome = servoscore_score::compile(&source, &mut instrument, options(&annotations));
    // Every diagnostic must render.
    for d in &outcome.diagnostics {
        let _ = source.render(d);
    }
    let mut unmatched: Vec<&Diagnostic> = outcome.diagnostics.iter().collect();
    let mut missing = Vec::new();
    for e in &annotations.expected {
        match unmatched.iter().position(|d| matches(&source, e, d)) {
            Some(i) => {
                unmatched.remove(i);
            }
            None => missing.push(e),
        }
    }
    if missing.is_empty() && unmatched.is_empty() {
        if annotations.expected.is_empty() {
            return Err(format!("{name}: has no annotations"));
        }
        return Ok(annotations.expected.len());
    }
    let mut report = format!("{name}:\n");
    for e in missing {
        report.push_str(&format!("  - missing    {}\n", describe_expected(e)));
    }
    for d in unmatched {
        report.push_str(&format!(
            "  + unexpected {}\n",
            describe_produced(&source, d)
        ));
    }
    report.push_str("  all produced diagnostics:\n");
    for d in &outcome.diagnostics {
        report.push_str(&format!("      {}\n", describe_produced(&source, d)));
    }
    Err(report)
}

#[test]
fn every_annotated_file_produces_exactly_its_diagnostics() {
    let files = score_files_in(&diagnostics_dir());
    assert!(
        files.len() >= 20,
        "expected the diagnostics suite in {}, found {} files",
        diagnostics_dir().display(),
        files.len()
    );
    let mut failures = Vec::new();
    let mut checked = 0;
    for file in &files {
        match check_file(file) {
            Ok(n) => checked += n,
            Err(report) => failures.push(report),
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} diagnostics files do not match their annotations ({checked} annotations \
         matched in the others):\n\n{}",
        failures.len(),
        files.len(),
        failures.join("\n")
    );
}

/// One message per kind of diagnostic the engine can produce (from `Diagnostic::error`,
/// `Diagnostic::warning`, `self.error(`, `self.warning(` and the front matter's `bad_value` in
/// engine/src): each must be annotated in some file of the suite.
const KINDS: &[&str] = &[
    // syntax
    "nest more than 64 deep here",
    "the front matter opened here is never closed",
    "is never closed",
    "has no matching {",
    "note names are lower case",
    "there is no note",
    "a duration must be written onto its note",
    "expected a command name after \\",
    "expected a repeat sign like",
    "expected a note (c d e f g a b), a rest (r)",
    "needs a tempo like 4=100 or 4.=60 after it",
    "after \\tempo, found",
    "a cents offset must lie between",
    "cannot be written onto a note",
    "expected a space before the next note",
    "octave marks ' and , go between",
    "expected a duration like 4 or 8., found",
    "dots lengthen note values",
    "expected a cents offset like +15c",
    "expected an articulation (-. -! -- ->)",
    "separate notes with a space",
    "a fermata holds a note by a factor",
    "a tempo is written without spaces",
    "after the rest r, found",
    "expected the end of the rest",
    "a time must be longer than 0",
    "o needs an octave number",
    "expected an octave number 0–9 after o",
    "expected a space after the bar line",
    "endings are numbered from 1",
    "beats per minute is out of range",
    "is not a meter servoscore can count",
    "a tempo change lasts more than 0",
    "a velocity must be 1–127, found",
    "must be more than 0% and at most 100%",
    "vibrato depth must be a depth",
    "vibrato has no setting",
    "vibrato needs a depth",
    "vibrato needs a rate",
    "vibrato depth must be 0c–1200c",
    "vibrato rate must be 0.1Hz–30Hz",
    "vibrato delay must be 0–60s",
    "needs numbers 1–64 on both sides of /",
    "slide start must be",
    "slide curve must be",
    "a slide takes a time",
    "could not read the arguments",
    "the argument list is never closed",
    "a repeat count must be 1–1000",
    "\\transpose moves at most 48 semitones",
    "expected a mode like \\major",
    "expected a key note like",
    "after \\partial, found",
    "after \\repeat, found",
    "\\tuplet needs a ratio",
    "after \\transpose, found",
    "after \\slide, found",
    // front matter
    "front matter: ",
    "front matter: unknown field",
    "front matter tempo = ",
    "front matter meter = ",
    "front matter key = ",
    "is not a usable tuning",
    "defaults.octave = ",
    "front matter defaults.duration",
    "front matter defaults.gate",
    "defaults.velocity = ",
    "front matter defaults.dynamic",
    "front matter defaults.slide.time",
    "front matter defaults.slide.curve",
    "front matter defaults.vibrato.depth",
    "front matter defaults.vibrato.rate",
    "front matter defaults.vibrato.delay",
    // evaluation
    "endings are numbered in order",
    "has no ending 1 before it",
    "to end ending 1 here",
    "is never followed by :|2",
    "\\time changes the meter in the middle of a bar",
    "\\partial must come before the first note",
    "a slur is already open",
    "closes a slur that was never opened",
    "tuplets nest too deeply to count",
    "the music nests too deeply here",
    "is the name of a built-in command",
    "this replaces the variable",
    "unknown command or variable",
    "uses itself, which would never end",
    "\\accel goes to a slower tempo",
    "\\rit goes to a faster tempo",
    "this bar has",
    "the pickup bar has",
    "the instrument plays one note at a time",
    "expected a chord like <c e g>4",
    "has no note right before it to take the breath from",
    "takes notes only",
    "have no note after them to take their time from",
    "needs a grace note like d16",
    "grace notes cannot stand between a tie or slide",
    "goes back to the \\segno, but there is no \\segno",
    "plays the return up to the \\fine, but there is no",
    "leaves the return for the coda, but there is no",
    "a second \\fine: the first is at",
    "a second jump: servoscore plays one",
    "does nothing without a \\dc or \\ds",
    "is never played",
    "this repeat goes back to line",
    "this score plays no notes",
    "a slide ~> must be followed by a note, not a rest",
    "a tie ~ must be followed by a note of the same pitch, not a rest",
    "this note is outside the MIDI range",
    "a tie ~ joins two notes of the same pitch",
    "the score plays more than 1000000 notes",
    "a tie ~ must come right after a note",
    "a slide ~> must stand between two notes",
    "ends a hairpin, but none is open",
    "a new hairpin starts before",
    "this crescendo \\< ends on a softer dynamic",
    "this decrescendo \\> ends on a louder dynamic",
    "this slur ( is never closed",
    "a tie ~ must be followed by a note of the same pitch",
    "a slide ~> must be followed by the note it slides to",
    "this hairpin never reaches a dynamic",
    // compile and keyframes
    "--transpose auto cannot fit this melody",
    "is outside the otamatone's playable range",
    "reaches outside the playable range",
    "unknown instrument command",
    "has no parameter",
    "is out of range for \\",
    "\\depth mm must be",
    "\\depth needs mm=…",
    "this mark is on the second note of a tie and is ignored",
    "the slide into this note would last",
];
// Not reachable with the otamatone or through the grammar, so not in the suite:
// "internal: unexpected grammar rule" (every rule is handled), "the otamatone cannot play
// note" (the otamatone only refuses with OutOfRange), "… is not one of …" (it has no word
// parameters), "the otamatone refused …" (the engine checks names, kinds and ranges before
// the otamatone sees a command, and the otamatone checks no more than that), and
// `missing_or_bad` with no argument pair (bad_arg always yields one).

#[test]
fn the_suite_covers_every_kind_of_diagnostic() {
    let mut annotated = Vec::new();
    for file in score_files_in(&diagnostics_dir()) {
        let text = std::fs::read_to_string(&file).unwrap();
        annotated.extend(
            parse_annotations(&text)
                .expected
                .into_iter()
                .map(|e| e.message),
        );
    }
    let uncovered: Vec<&&str> = KINDS
        .iter()
        .filter(|k| !annotated.iter().any(|m| m.contains(**k)))
        .collect();
    assert!(
        uncovered.is_empty(),
        "no annotation in tests/diagnostics expects these kinds: {uncovered:#?}"
    );
}

#[test]
fn one_run_reports_every_error() {
    // Errors from every stage of one file come back together.
    let path = diagnostics_dir().join("several_errors.score");
    let text = std::fs::read_to_string(&path).unwrap();
    let source = SourceFile::new("several_errors.score", text);
    let mut instrument = Otamatone::nominal();
    let outcome = servoscore_score::compile(&source, &mut instrument, CompileOptions::default());
    assert!(outcome.compiled.is_none());
    let messages: Vec<&str> = outcome
        .diagnostics
        .iter()
        .map(|d| d.message.as_str())
        .collect();
    for part in [
        "front matter tempo",               // front matter
        "expected a duration",              // syntax
        "note names are lower case",        // syntax
        "unknown command or variable",      // evaluation
        "a tie ~ joins two notes",          // evaluation
        "this slur ( is never closed",      // evaluation, at the end
        "outside the otamatone's playable", // keyframes
        "unknown instrument command",       // keyframes
        "this bar has",                     // warning
    ] {
        assert!(
            messages.iter().any(|m| m.contains(part)),
            "{part:?} missing from {messages:#?}"
        );
    }
    assert!(outcome.diagnostics.iter().filter(|d| d.is_error()).count() >= 8);
    // Sorted by position.
    let starts: Vec<usize> = outcome.diagnostics.iter().map(|d| d.span.start).collect();
    let mut sorted = starts.clone();
    sorted.sort_unstable();
    assert_eq!(starts, sorted);
}

#[test]
fn nesting_hidden_from_the_depth_check_is_still_reported_as_nesting() {
    // The nesting limit is checked on the raw text before parsing. A `%` that is part of a
    // token (`\gate 50%`) is not a comment, and a `}` inside an unreadable argument list does
    // not close a block, so these nest 100 000 deep just like 100 000 plain `{`: the error
    // should say so, as it does for plain `{`, and point at the first `{` past the limit.
    let cases = [
        (
            "\\gate 50% c4 ".to_string() + &"{".repeat(100_000),
            "\\gate 50% c4 ".len() + 64,
        ),
        ("{ \\x(}\n".repeat(100_000), 7 * 64),
    ];
    let mut failures = Vec::new();
    for (text, first_too_deep) in cases {
        let source = SourceFile::new("deep.score", text.clone());
        let mut instrument = Otamatone::nominal();
        let outcome =
            servoscore_score::compile(&source, &mut instrument, CompileOptions::default());
        assert!(outcome.has_errors());
        let nesting = outcome
            .diagnostics
            .iter()
            .find(|d| d.message.contains("nest"));
        match nesting {
            Some(d) if d.span.start == first_too_deep => {}
            _ => failures.push(format!(
                "{:?}…: expected a nesting error at byte {first_too_deep}, got {:?}",
                &text[..20],
                outcome
                    .diagnostics
                    .iter()
                    .map(|d| (d.span.start, d.message.chars().take(80).collect::<String>()))
                    .collect::<Vec<_>>()
            )),
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
