//! Parse and compile a generated 10,000-note score (goal: under 10 ms in release).
//!
//! `cargo bench -p servoscore-score --bench compile`

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore_otamatone::Otamatone;
use servoscore_score::{CompileOptions, SourceFile};
use std::hint::black_box;

/// A generated score of at least `notes` notes, built by repeating `bars`, four to a line.
fn generated_score(notes: usize, bars: &[&str]) -> String {
    let mut text = String::from("+++\ntitle = \"bench\"\ntempo = \"4=120\"\n+++\n");
    let mut count = 0;
    let mut i = 0;
    while count < notes {
        let bar = bars[i % bars.len()];
        count += bar
            .split_whitespace()
            .filter(|t| t.starts_with(|c: char| ('a'..='g').contains(&c)))
            .count();
        text.push_str(bar);
        text.push(if i % 4 == 3 { '\n' } else { ' ' });
        i += 1;
    }
    text
}

/// A plain melody, written the way people write tunes (Mary Had a Little Lamb).
const MELODY: [&str; 8] = [
    "o4 e4 d c d |",
    "e e e2 |",
    "d4 d d2 |",
    "e4 g g2 |",
    "e4 d c d |",
    "e e e e |",
    "d d e d |",
    "c1 |",
];

/// Every note carries something: articulations, dynamics, hairpins, slurs, slides, vibrato,
/// tuplets, accidentals, octave marks and cents.
const DENSE: [&str; 5] = [
    "o4 e4 d c d |",
    "e8-. e-. e4-- d8\\mf ( c d e ) |",
    "\\tuplet 3/2 { g8 a b } c'4 ~> a4 \\vib 20c 5Hz g4 \\vib off |",
    "f#4 bb, c# e+15c |",
    "a4.-> g8 f4\\p \\< e\\f |",
];

/// Ornaments played as notes (a trill on a quarter is seven), `\sfz` and `\fp`, in D major.
const ORNAMENTED: [&str; 4] = [
    "\\key d \\major o4 d4\\fp e8 f# g4\\prall a |",
    "b4\\mordent a g\\sfz f |",
    "e4\\turn f#8 g a4 b |",
    "a4\\trill g f e |",
];

fn bench_compile(c: &mut Criterion) {
    for (name, bars) in [
        ("melody", &MELODY[..]),
        ("dense", &DENSE[..]),
        ("ornamented", &ORNAMENTED[..]),
    ] {
        let source = SourceFile::new("bench.score", generated_score(10_000, bars));
        let mut instrument = Otamatone::nominal();
        let outcome =
            servoscore_score::compile(&source, &mut instrument, CompileOptions::default());
        assert!(!outcome.has_errors(), "{:?}", outcome.diagnostics.first());
        let notes = outcome
            .compiled
            .as_ref()
            .map_or(0, |c| c.timeline.notes.len());
        assert!(notes >= 10_000, "generated {notes} notes");

        c.bench_function(&format!("parse 10k notes ({name})"), |b| {
            b.iter(|| servoscore_score::syntax::parse(black_box(source.text())))
        });
        c.bench_function(&format!("compile 10k notes to keyframes ({name})"), |b| {
            b.iter(|| {
                let mut instrument = Otamatone::nominal();
                servoscore_score::compile(
                    black_box(&source),
                    &mut instrument,
                    CompileOptions::default(),
                )
            })
        });
    }
}

/// The compiled melody written as JSON and as a table, as `compile` writes them (through a
/// buffer, into a sink: the cost of making the text, not of storing it).
fn bench_output(c: &mut Criterion) {
    let source = SourceFile::new("bench.score", generated_score(10_000, &MELODY));
    let mut instrument = Otamatone::nominal();
    let outcome = servoscore_score::compile(&source, &mut instrument, CompileOptions::default());
    let compiled = outcome.compiled.expect("the melody compiles");
    c.bench_function("write 10k notes as JSON (melody)", |b| {
        b.iter(|| {
            let mut out = std::io::BufWriter::new(std::io::sink());
            servoscore_score::output::write_json(black_box(&compiled), &mut out)
        })
    });
    c.bench_function("write 10k notes as a table (melody)", |b| {
        b.iter(|| {
            let mut out = std::io::BufWriter::new(std::io::sink());
            servoscore_score::output::write_table(black_box(&compiled), &mut out)
        })
    });
}

criterion_group!(benches, bench_compile, bench_output);
criterion_main!(benches);
