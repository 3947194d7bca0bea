//! Reading notation into score text: a generated 10,000-note MusicXML part (with a chord, a
//! second voice and a triplet in every fourth measure) and a generated file of 1,000 ABC tunes,
//! each read and written as a score.
//!
//! `cargo bench -p servoscore-score --bench import`

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore_score::import::{self, abc, musicxml};
use std::hint::black_box;

/// A one-part score of at least `notes` notes of voice 1, four quarters a measure.
fn musicxml_score(notes: usize) -> String {
    let mut text = String::from(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<score-partwise version="4.0"><part-list><score-part id="P1"><part-name>Flute</part-name></score-part></part-list><part id="P1">
"#,
    );
    let note = |step: &str, octave: u32, duration: u32, kind: &str, extra: &str| {
        format!(
            "<note><pitch><step>{step}</step><octave>{octave}</octave></pitch><duration>{duration}</duration><voice>1</voice><type>{kind}</type>{extra}</note>"
        )
    };
    let steps = ["C", "D", "E", "F", "G", "A", "B"];
    let (mut count, mut measure) = (0, 0);
    while count < notes {
        measure += 1;
        text.push_str(&format!("<measure number=\"{measure}\">"));
        if measure == 1 {
            text.push_str("<attributes><divisions>6</divisions><key><fifths>1</fifths></key><time><beats>4</beats><beat-type>4</beat-type></time></attributes><sound tempo=\"120\"/>");
        }
        if measure % 4 == 0 {
            // A chord, a triplet, and a second voice under them.
            text.push_str(&note("C", 5, 6, "quarter", ""));
            text.push_str("<note><chord/><pitch><step>E</step><octave>5</octave></pitch><duration>6</duration><voice>1</voice><type>quarter</type></note>");
            for s in ["D", "E", "F"] {
                text.push_str(&note(s, 5, 2, "eighth", "<time-modification><actual-notes>3</actual-notes><normal-notes>2</normal-notes></time-modification>"));
            }
            text.push_str(&note("G", 4, 12, "half", ""));
            text.push_str("<backup><duration>24</duration></backup>");
            text.push_str("<note><pitch><step>C</step><octave>4</octave></pitch><duration>24</duration><voice>2</voice><type>whole</type></note>");
            count += 5;
        } else {
            for k in 0..4 {
                text.push_str(&note(
                    steps[(measure + k) % 7],
                    4 + (k as u32 % 2),
                    6,
                    "quarter",
                    "",
                ));
            }
            count += 4;
        }
        text.push_str("</measure>\n");
    }
    text.push_str("</part></score-partwise>\n");
    text
}

/// `tunes` ABC tunes, each eight bars with a repeat, a triplet, a chord and a grace note.
fn abc_file(tunes: usize) -> String {
    let mut text = String::new();
    for x in 1..=tunes {
        text.push_str(&format!(
            "X:{x}\nT:Tune {x}\nM:6/8\nL:1/8\nK:D\n|:dAF DFA|(3BcB A2 F|{{g}}fed [Ace]2 c|d3 d2 A:|\n|:fef gfg|afd d2 e|fdB AFA|d3 d3:|\n\n"
        ));
    }
    text
}

fn bench_import(c: &mut Criterion) {
    let xml = musicxml_score(10_000);
    let options = musicxml::MusicXmlOptions {
        file_name: "bench.musicxml".into(),
        ..Default::default()
    };
    c.bench_function("musicxml 10,000 notes: read + write", |b| {
        b.iter(|| {
            let melody = musicxml::read(black_box(&xml), &options).unwrap();
            black_box(import::write(&melody))
        })
    });
    let abc_text = abc_file(1000);
    c.bench_function("abc 1,000 tunes: read + write each", |b| {
        b.iter(|| {
            for tune in abc::tunes(black_box(&abc_text)) {
                let options = abc::AbcOptions {
                    tune: Some(tune.number.clone()),
                    voice: None,
                    file_name: "bench.abc".into(),
                    priority: Default::default(),
                };
                let melody = abc::read(&abc_text, &options).unwrap();
                black_box(import::write(&melody));
            }
        })
    });
}

criterion_group!(benches, bench_import);
criterion_main!(benches);
