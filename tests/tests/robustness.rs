//! Bad input never panics, hangs or crashes `servoscore_score::compile`, and whatever comes back is
//! consistent: diagnostics point into the text on character boundaries and render, and an
//! error-free result keeps the keyframe invariants (times strictly increase; every note has
//! exactly one press or slide).
//!
//! Property tests run 256 cases each by default (`PROPTEST_CASES` overrides it).

mod common;

use std::time::{Duration, Instant};

use servoscore_tests::PipedChild;

use common::check_keyframe_invariants;
use proptest::prelude::*;
use proptest::test_runner::TestCaseError;
use servoscore_otamatone::Otamatone;
use servoscore_score::{CompileOptions, Outcome, SourceFile, Transpose};

/// Compiles `text` and checks everything that must hold whatever the text is.
fn check_with(text: &str, options: CompileOptions) -> Result<Outcome, String> {
    let source = SourceFile::new("fuzz.score", text);
    let mut instrument = Otamatone::nominal();
    let outcome = servoscore_score::compile(&source, &mut instrument, options);
    // Render them all, or for a flood of them the first and last few (rendering every
    // one of a flood is timed by its own test).
    let n = outcome.diagnostics.len();
    for (i, d) in outcome.diagnostics.iter().enumerate() {
        let s = &d.span;
        if !(s.start <= s.end && s.end <= text.len()) {
            return Err(format!(
                "span {s:?} outside the text (len {}): {d:?}",
                text.len()
            ));
        }
        if !(text.is_char_boundary(s.start) && text.is_char_boundary(s.end)) {
            return Err(format!("span {s:?} not on char boundaries: {d:?}"));
        }
        if n > 1000 && (20..n - 20).contains(&i) {
            continue;
        }
        let rendered = source.render(d);
        if !rendered.contains(&d.message) || !rendered.contains("-->") {
            return Err(format!("bad rendering of {d:?}:\n{rendered}"));
        }
        let short = source.short(d);
        if !short.starts_with("fuzz.score:") {
            return Err(format!("bad short form {short:?}"));
        }
    }
    match (&outcome.compiled, outcome.has_errors()) {
        (Some(c), false) => {
            check_keyframe_invariants(c)?;
            for n in &c.timeline.notes {
                if n.duration_s.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
                    || !n.start_s.is_finite()
                    || !n.hz.is_finite()
                {
                    return Err(format!("note {n:?} has a bad time or pitch"));
                }
            }
        }
        (None, true) => {}
        (compiled, errors) => {
            return Err(format!(
                "compiled is {} but has_errors is {errors}",
                if compiled.is_some() { "Some" } else { "None" }
            ));
        }
    }
    Ok(outcome)
}

fn check(text: &str) -> Result<Outcome, String> {
    check_with(text, CompileOptions::default())
}

// ---------------------------------------------------------------- generated input

/// Pieces of the language and things that are not: glued together at random they make
/// near-miss scores.
const ALPHABET: &[&str] = &[
    "c",
    "d",
    "e",
    "f",
    "g",
    "a",
    "b",
    "r",
    "c4",
    "d8.",
    "e16",
    "f#",
    "gb",
    "a##",
    "bbb",
    "cn",
    "#",
    "b",
    "##",
    "n",
    "0",
    "1",
    "2",
    "3",
    "4",
    "8",
    "9",
    "16",
    "32",
    "64",
    "4.",
    "..",
    ".",
    "'",
    "''",
    ",",
    ",,",
    "~",
    "~>",
    "(",
    ")",
    "{",
    "}",
    "[",
    "]",
    "|",
    ":",
    "\\",
    "%",
    "|:",
    ":|",
    "|]",
    "||",
    "|1",
    "|2",
    ":|2",
    ":|:",
    "\\tempo",
    "\\time",
    "\\key",
    "\\accel",
    "\\rit",
    "\\vel",
    "\\gate",
    "\\vib",
    "\\slide",
    "\\tuplet",
    "\\repeat",
    "\\transpose",
    "\\partial",
    "\\major",
    "\\minor",
    "\\dorian",
    "\\p",
    "\\mf",
    "\\fff",
    "\\<",
    "\\>",
    "\\!",
    "\\depth",
    "\\glide",
    "\\riff",
    "riff",
    "=",
    "4=100",
    "4.=60",
    "3/2",
    "6/8",
    "1/16",
    "30c",
    "5.5Hz",
    "80ms",
    "250ms",
    "1.5s",
    "+15c",
    "-30c",
    "-.",
    "-!",
    "--",
    "->",
    "o",
    "o4",
    "o9",
    "+++",
    "(mm=3mm)",
    "(time=50ms)",
    "(depth=30c, rate=5Hz)",
    "[80ms, start=50%, curve=exp]",
    "[1/16]",
    "off",
    "exp",
    "50%",
    "=",
    "\"",
    "\n",
    "\n",
    " ",
    " ",
    " ",
    "\t",
    "\r\n",
    "é",
    "ß",
    "😀",
    "\u{feff}",
    "\u{2028}",
    "x",
    "C",
    "h",
    "\0",
];

fn token_soup() -> impl Strategy<Value = String> {
    prop::collection::vec(prop::sample::select(ALPHABET), 0..60).prop_map(|v| v.concat())
}

fn any_options() -> impl Strategy<Value = CompileOptions> {
    (any::<bool>(), 0..3u8, -24..24i32).prop_map(|(strict, t, n)| CompileOptions {
        strict,
        transpose: match t {
            0 => Transpose::None,
            1 => Transpose::Auto,
            _ => Transpose::Semitones(n),
        },
    })
}

#[derive(Debug, Clone)]
enum Mutation {
    Insert(prop::sample::Index, &'static str),
    InsertByte(prop::sample::Index, char),
    Delete(prop::sample::Index, usize),
    Replace(prop::sample::Index, usize, &'static str),
    DuplicateLine(prop::sample::Index),
    DropLine(prop::sample::Index),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<prop::sample::Index>(), prop::sample::select(ALPHABET))
            .prop_map(|(i, t)| Mutation::Insert(i, t)),
        (any::<prop::sample::Index>(), any::<char>()).prop_map(|(i, c)| Mutation::InsertByte(i, c)),
        (any::<prop::sample::Index>(), 1..8usize).prop_map(|(i, n)| Mutation::Delete(i, n)),
        (
            any::<prop::sample::Index>(),
            1..4usize,
            prop::sample::select(ALPHABET)
        )
            .prop_map(|(i, n, t)| Mutation::Replace(i, n, t)),
        any::<prop::sample::Index>().prop_map(Mutation::DuplicateLine),
        any::<prop::sample::Index>().prop_map(Mutation::DropLine),
    ]
}

/// The byte offset of the `index`-th character boundary of `text` (the end included).
fn boundary(text: &str, index: &prop::sample::Index) -> usize {
    let boundaries: Vec<usize> = text
        .char_indices()
        .map(|(i, _)| i)
        .chain(std::iter::once(text.len()))
        .collect();
    boundaries[index.index(boundaries.len())]
}

/// `n` characters from byte `at` on.
fn char_span(text: &str, at: usize, n: usize) -> std::ops::Range<usize> {
    let end = text[at..]
        .char_indices()
        .nth(n)
        .map_or(text.len(), |(i, _)| at + i);
    at..end
}

fn apply(text: &str, m: &Mutation) -> String {
    let mut t = text.to_string();
    match m {
        Mutation::Insert(i, s) => t.insert_str(boundary(text, i), s),
        Mutation::InsertByte(i, c) => t.insert(boundary(text, i), *c),
        Mutation::Delete(i, n) => {
            t.replace_range(char_span(text, boundary(text, i), *n), "");
        }
        Mutation::Replace(i, n, s) => {
            t.replace_range(char_span(text, boundary(text, i), *n), s);
        }
        Mutation::DuplicateLine(i) | Mutation::DropLine(i) => {
            let mut lines: Vec<&str> = text.split_inclusive('\n').collect();
            if lines.is_empty() {
                return t;
            }
            let k = i.index(lines.len());
            if matches!(m, Mutation::DuplicateLine(_)) {
                lines.insert(k, lines[k]);
            } else {
                lines.remove(k);
            }
            t = lines.concat();
        }
    }
    t
}

fn example_texts() -> Vec<String> {
    let texts: Vec<String> = servoscore_tests::example_scores()
        .iter()
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect();
    assert!(!texts.is_empty(), "no example scores in scores/");
    texts
}

fn mutated_score() -> impl Strategy<Value = String> {
    let texts = example_texts();
    (
        prop::sample::select(texts),
        prop::collection::vec(mutation(), 1..8),
    )
        .prop_map(|(text, ms)| ms.iter().fold(text, |t, m| apply(&t, m)))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(
        std::env::var("PROPTEST_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(256)
    ))]

    #[test]
    fn token_soup_never_breaks_the_engine(text in token_soup(), options in any_options()) {
        check_with(&text, options).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn mutated_example_scores_never_break_the_engine(text in mutated_score(), options in any_options()) {
        check_with(&text, options).map_err(TestCaseError::fail)?;
    }
}

// ---------------------------------------------------------------- extreme input
//
// Input that could hang or crash the engine runs in a child process (this test executable,
// running only the ignored `child` test below), which is killed when it runs over its time.
// A crash there (a stack overflow aborts the process) is a failure here, not the end of the
// test run; a hang does not leave a thread spinning behind.

const CHILD_INPUT: &str = "SERVOSCORE_TESTS_CHILD_INPUT";
const CHILD_MODE: &str = "SERVOSCORE_TESTS_CHILD_MODE";

/// The child's side: compiles the input named by the environment and prints `RESULT …` lines.
#[test]
#[ignore = "helper of the extreme-input tests: runs one input in a child process"]
fn child() {
    let Ok(path) = std::env::var(CHILD_INPUT) else {
        return;
    };
    let text = std::fs::read_to_string(path).unwrap();
    let started = Instant::now();
    if std::env::var(CHILD_MODE).as_deref() == Ok("render") {
        let source = SourceFile::new("big.score", text.as_str());
        let (_, diags) = servoscore_score::notes(&source);
        let compiled_in = started.elapsed();
        let bytes: usize = diags.iter().map(|d| source.render(d).len()).sum();
        println!(
            "\nRESULT rendered={} bytes={bytes} compile={compiled_in:?} total={:?}",
            diags.len(),
            started.elapsed()
        );
        return;
    }
    match check(&text) {
        Ok(o) => {
            let errors = o.diagnostics.iter().filter(|d| d.is_error()).count();
            let notes = o.compiled.as_ref().map_or(0, |c| c.timeline.notes.len());
            println!(
                "\nRESULT ok errors={errors} diagnostics={} notes={notes} time={:?}",
                o.diagnostics.len(),
                started.elapsed()
            );
            for d in o.diagnostics.iter().take(5) {
                println!("MESSAGE {}", d.message);
            }
        }
        Err(e) => println!("\nRESULT broken {e}"),
    }
}

#[derive(Debug)]
struct ChildRun {
    /// `None` when it was killed for running over its time.
    status: Option<std::process::ExitStatus>,
    elapsed: Duration,
    result: String,
    messages: Vec<String>,
    stderr: String,
}

impl ChildRun {
    fn summary(&self, what: &str) -> String {
        match self.status {
            None => format!(
                "{what}: still running after {:?}, killed (a hang)",
                self.elapsed
            ),
            Some(s) if !s.success() => format!(
                "{what}: the child failed ({s}) after {:?}:\n{}",
                self.elapsed,
                self.stderr
                    .lines()
                    .rev()
                    .take(12)
                    .collect::<Vec<_>>()
                    .join("\n")
            ),
            Some(_) if !self.result.starts_with("ok") && !self.result.starts_with("rendered") => {
                format!("{what}: {}", self.result)
            }
            Some(_) => String::new(),
        }
    }

    fn ok(&self) -> bool {
        self.summary("").is_empty()
    }

    fn number(&self, key: &str) -> usize {
        self.result
            .split_whitespace()
            .find_map(|w| w.strip_prefix(key)?.strip_prefix('=')?.parse().ok())
            .unwrap_or_else(|| panic!("no {key} in {:?}", self.result))
    }
}

/// Starts the child on `text`; its output is read as it comes (a chatty child never blocks
/// on a full pipe).
fn spawn_child(text: &str, mode: &str) -> (PipedChild, tempfile::NamedTempFile) {
    let mut input = tempfile::NamedTempFile::new().unwrap();
    std::io::Write::write_all(&mut input, text.as_bytes()).unwrap();
    let child = PipedChild::spawn(
        std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "child",
                "--exact",
                "--ignored",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_INPUT, input.path())
            .env(CHILD_MODE, mode)
            .env("RUST_BACKTRACE", "0"),
    );
    (child, input)
}

/// Waits for children started together, killing those still running after `limit`.
fn wait_children(
    children: Vec<(PipedChild, tempfile::NamedTempFile)>,
    limit: Duration,
) -> Vec<ChildRun> {
    let started = Instant::now();
    let mut children: Vec<_> = children.into_iter().map(|(c, f)| (c, f, None)).collect();
    while started.elapsed() <= limit {
        let mut running = false;
        for (child, _, done) in &mut children {
            if done.is_none() {
                if child.has_exited() {
                    *done = Some(started.elapsed());
                } else {
                    running = true;
                }
            }
        }
        if !running {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    children
        .into_iter()
        .map(|(child, _input, done)| {
            // Done: its output at once; still running: killed, with what it wrote.
            let (status, out) = match child.output_within(Duration::ZERO) {
                Ok(out) => (Some(out.status), out),
                Err(out) => (None, out),
            };
            let elapsed = done.unwrap_or_else(|| started.elapsed());
            let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
            ChildRun {
                status,
                elapsed,
                result: stdout
                    .lines()
                    .find_map(|l| l.find("RESULT ").map(|i| &l[i + "RESULT ".len()..]))
                    .unwrap_or("")
                    .to_string(),
                messages: stdout
                    .lines()
                    .filter_map(|l| l.strip_prefix("MESSAGE "))
                    .map(str::to_string)
                    .collect(),
                stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
            }
        })
        .collect()
}

fn in_child(text: &str, mode: &str, limit: Duration) -> ChildRun {
    wait_children(vec![spawn_child(text, mode)], limit)
        .pop()
        .unwrap()
}

#[test]
fn deep_nesting_is_an_error_not_a_crash() {
    let cases = [
        "{".repeat(100_000),
        "{".repeat(100_000) + &"}".repeat(100_000),
        // Nesting the textual pre-scan does not see: a `%` that is not a comment, `}` inside
        // an unreadable argument list.
        "\\gate 50% ".to_string() + &"{".repeat(100_000),
        "{ \\x(}\n".repeat(100_000),
        "c4 ~>[start=50%] ".to_string() + &"{ ".repeat(50_000) + &"} ".repeat(50_000),
    ];
    let children = cases.iter().map(|t| spawn_child(t, "check")).collect();
    let runs = wait_children(children, Duration::from_secs(60));
    let mut failures = Vec::new();
    for (text, run) in cases.iter().zip(&runs) {
        let what = format!("{:?}…", text.chars().take(16).collect::<String>());
        if !run.ok() {
            failures.push(run.summary(&what));
        } else if run.number("errors") == 0 {
            failures.push(format!("{what}: no error"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        runs[0]
            .messages
            .iter()
            .any(|m| m.contains("nest more than 64 deep")),
        "{:?}",
        runs[0]
    );
}

#[test]
fn a_billion_notes_is_an_error_not_a_hang() {
    let run = in_child(
        "\\repeat 1000 { \\repeat 1000 { \\repeat 1000 { c } } }",
        "check",
        Duration::from_secs(90),
    );
    assert!(run.ok(), "{}", run.summary("a billion notes"));
    assert!(run.number("errors") >= 1);
    assert!(
        run.messages
            .iter()
            .any(|m| m.contains("more than 1000000 notes")),
        "{run:?}"
    );
}

#[test]
fn a_billion_rests_or_empty_passes_is_an_error_not_a_hang() {
    // The note limit does not count rests, bar lines, dynamics or empty bodies, but these
    // expand to a billion items all the same: the engine must refuse them (or finish) in
    // reasonable time, as it does for a billion notes.
    let bodies = ["r", "", "|", "\\p"];
    let texts: Vec<String> = bodies
        .iter()
        .map(|b| format!("c4 \\repeat 1000 {{ \\repeat 1000 {{ \\repeat 1000 {{ {b} }} }} }}"))
        .collect();
    let children = texts.iter().map(|t| spawn_child(t, "check")).collect();
    let runs = wait_children(children, Duration::from_secs(20));
    let failures: Vec<String> = texts
        .iter()
        .zip(&runs)
        .filter(|(_, r)| !r.ok())
        .map(|(t, r)| r.summary(&format!("{t:?}")))
        .collect();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_megabyte_of_music_compiles() {
    let mary =
        std::fs::read_to_string(servoscore_tests::workspace_root().join("scores/mary.score"))
            .unwrap();
    let music: String = mary
        .lines()
        .skip_while(|l| !l.starts_with("o4"))
        .collect::<Vec<_>>()
        .join("\n")
        + "\n";
    let reps = 1_000_000 / music.len() + 1;
    let text = music.repeat(reps);
    assert!(text.len() >= 1_000_000);
    let o = check(&text).unwrap();
    assert!(o.diagnostics.is_empty(), "{:?}", o.diagnostics.first());
    let c = o.compiled.unwrap();
    assert_eq!(c.timeline.notes.len(), 26 * reps);
    assert_eq!(c.keyframes.len(), 3 * 26 * reps);
    assert!((c.timeline.duration_s - 16.0 * reps as f64).abs() < 1e-6 * reps as f64);
}

#[test]
fn a_megabyte_of_garbage_is_reported_briefly() {
    for text in [
        "x".repeat(1_000_000),
        "é".repeat(500_000),
        "c4 C4 ".repeat(170_000),
        "{".repeat(1_000_000),
        "%".repeat(1_000_000),
    ] {
        let first = text.chars().next().unwrap();
        let o = check(&text).unwrap_or_else(|e| panic!("{first:?}…: {e}"));
        if first != '%' {
            assert!(o.has_errors(), "{first:?}…: no error");
        }
        // A diagnostic on a huge line renders as a short window of it.
        let source = SourceFile::new("big.score", text.as_str());
        for d in o.diagnostics.iter().take(3) {
            let r = source.render(d);
            assert!(r.len() < 2_000, "{first:?}…: a {}-byte diagnostic", r.len());
        }
    }
}

#[test]
fn rendering_every_diagnostic_of_a_one_line_megabyte_is_fast() {
    // 340 000 errors on one 1 MB line, rendered one by one as `servoscore check` prints them.
    // Each rendering shows a short window of the line, so it should not cost a pass over the
    // whole line (that makes the whole report quadratic).
    let run = in_child(&"C4 ".repeat(340_000), "render", Duration::from_secs(30));
    assert!(
        run.ok(),
        "{}",
        run.summary("rendering 340 000 diagnostics of one line")
    );
    assert_eq!(run.number("rendered"), 340_000);
}

// ---------------------------------------------------------------- found by the properties

#[test]
fn notes_too_short_to_time_are_refused_or_still_ordered() {
    // A note so short that adding its length to the clock changes nothing (1e-17 s after
    // 0.5 s) compiles without a word, and its keyframes land on the same instant as the next
    // note's: an error-free result must keep keyframe times strictly increasing.
    for text in [
        "c4 d0.00000000000000001s e4",
        "c4 \\tuplet 64/1 { \\tuplet 64/1 { \\tuplet 64/1 { \\tuplet 64/1 { \\tuplet 64/1 { \
         \\tuplet 64/1 { \\tuplet 64/1 { \\tuplet 64/1 { \\tuplet 64/1 { \\tuplet 64/1 { d64 e } } } } } } } } } } f4",
    ] {
        check(text).unwrap_or_else(|e| panic!("{text:?}: {e}"));
    }
}

#[test]
fn deeply_nested_tuplets_never_give_zero_length_notes() {
    // (59/61)^k of a 64th note is a perfectly representable length; when the exact fraction
    // overflows, the note must still get its length (or the score an error), not 0 s.
    let mut failures = Vec::new();
    for depth in 1..=30 {
        let text = format!(
            "c4 {}c64 d64{} e4",
            "\\tuplet 61/59 { ".repeat(depth),
            " }".repeat(depth)
        );
        let source = SourceFile::new("t.score", text.as_str());
        let (performance, diags) = servoscore_score::notes(&source);
        if diags.iter().any(|d| d.is_error()) {
            continue;
        }
        // A 64th at 4=120 is 2 s / 64.
        let expected = 0.03125 * (59.0_f64 / 61.0).powi(depth as i32);
        for n in &performance.notes[1..3] {
            if (n.duration_s - expected).abs() > 1e-9 {
                failures.push(format!(
                    "{depth} nested tuplets: note {} lasts {} s, expected {expected} s",
                    n.index, n.duration_s
                ));
            }
        }
        if let Err(e) = check(&text) {
            failures.push(format!("{depth} nested tuplets: {e}"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
