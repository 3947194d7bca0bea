//! The pitch detector (`servoscore_listen`) on its labelled set, then timed.
//!
//! First prints the accuracy table: the labelled set (`servoscore_listen::labelled`: six
//! otamatone-like pieces, ground truth every 10 ms) clean and with white noise at 20, 10 and
//! 0 dB SNR, scored with the otamatone settings; the same per piece; the narrowed search around
//! C4; the window lengths; and each target met or missed. Then criterion times one estimate
//! (full range, narrowed settings, `estimate_near`) on one core.
//!
//! `cargo bench -p servoscore-listen --bench pitch` regenerates the table in `docs/pitch-detection.md`.
//! `cargo bench -p servoscore-listen --bench pitch -- --test` prints the tables and runs each timed
//! function once (no timing).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore_listen::labelled::{self, C4_HZ, Condition, Piece, Scores, Tally};
use servoscore_listen::{DetectorSettings, PitchDetector};

fn pct(x: f64) -> String {
    format!("{:.2}", 100.0 * x)
}

fn row(label: &str, s: &Scores) -> String {
    format!(
        "| {label} | {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} |",
        s.frames,
        s.voiced_frames,
        pct(s.rpa50),
        pct(s.rpa50_voiced),
        pct(s.rpa10),
        pct(s.ger20),
        s.median_cents,
        s.p95_cents,
        s.held_median_cents,
        s.held_p95_cents,
        pct(s.voicing_recall),
        pct(s.voicing_false_alarm),
    )
}

fn window_line(name: &str, s: &DetectorSettings) -> String {
    format!(
        "| {name} | {:.1}–{:.1} Hz | {} | {:.2} ms |",
        s.min_hz,
        s.max_hz,
        s.window,
        s.window as f64 * 1000.0 / s.rate_hz
    )
}

fn check(ok: bool, what: String) -> String {
    format!("- {} {what}", if ok { "met:   " } else { "MISSED:" })
}

/// Prints the tables; returns whether every target was met.
fn accuracy() -> bool {
    let rate = labelled::RATE_HZ;
    let settings = DetectorSettings::otamatone(rate);
    let signals: Vec<_> = Piece::ALL.iter().map(|p| p.render()).collect();
    let seconds: f64 = signals.iter().map(|s| s.samples.len() as f64 / rate).sum();

    println!("\n## Pitch detector on the labelled set\n");
    println!(
        "{} pieces, {seconds:.1} s at {rate} Hz, one truth frame every 10 ms; otamatone settings:",
        signals.len()
    );
    let described: Vec<String> = settings
        .describe()
        .iter()
        .map(|(k, v)| format!("{k} = {v}"))
        .collect();
    println!("{}\n", described.join(", "));

    println!(
        "| condition | frames | voiced | RPA50 % | RPA50v % | RPA10 % | GER20 % | median c | p95 c | held median c | held p95 c | VR % | VFA % |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut by_condition = Vec::new();
    let mut by_piece = vec![Vec::new(); signals.len()];
    for condition in Condition::ALL {
        let mut all = Tally::default();
        for (i, signal) in signals.iter().enumerate() {
            let tally = labelled::score(&settings, signal, condition, None).expect("valid");
            by_piece[i].push(tally.scores());
            all.merge(&tally);
        }
        let s = all.scores();
        println!("{}", row(&condition.label(), &s));
        by_condition.push((condition, s));
    }

    println!("\nBy piece: RPA50 % / median cents / VFA %\n");
    let labels: Vec<String> = Condition::ALL.iter().map(Condition::label).collect();
    println!("| piece | {} |", labels.join(" | "));
    println!("|---|{}", "---|".repeat(labels.len()));
    for (signal, scores) in signals.iter().zip(&by_piece) {
        let cells: Vec<String> = scores
            .iter()
            .map(|s| {
                format!(
                    "{} / {:.2} / {}",
                    pct(s.rpa50),
                    s.median_cents,
                    pct(s.voicing_false_alarm)
                )
            })
            .collect();
        println!("| {} | {} |", signal.name, cells.join(" | "));
    }

    let around = DetectorSettings::around(rate, C4_HZ, 300.0);
    let c4 = labelled::c4_hold();
    println!(
        "\nNarrowed search on a held C4 (2.2 s sawtooth through the mouth, {} frames):\n",
        c4.truth.len()
    );
    println!("| search | condition | RPA50 % | RPA10 % | held median c | held p95 c | VR % |");
    println!("|---|---|---|---|---|---|---|");
    let mut narrow_ok = true;
    for (name, s, near) in [
        ("around(C4, ±300 c), its own window", &around, None),
        (
            "otamatone + estimate_near(C4, ±300 c)",
            &settings,
            Some((C4_HZ, 300.0)),
        ),
    ] {
        for condition in Condition::ALL {
            let r = labelled::score(s, &c4, condition, near)
                .expect("valid")
                .scores();
            println!(
                "| {name} | {} | {} | {} | {:.2} | {:.2} | {} |",
                condition.label(),
                pct(r.rpa50),
                pct(r.rpa10),
                r.held_median_cents,
                r.held_p95_cents,
                pct(r.voicing_recall)
            );
            if near.is_none() && condition != Condition::Snr(0.0) {
                narrow_ok &= r.rpa50 >= 0.995;
            }
        }
    }

    println!("\nWindows:\n");
    println!("| settings | range | samples | ms |");
    println!("|---|---|---|---|");
    println!("{}", window_line("otamatone", &settings));
    println!(
        "{}",
        window_line(
            "for_range(150, 1200)",
            &DetectorSettings::for_range(rate, 150.0, 1200.0)
        )
    );
    println!("{}", window_line("around(C4, ±300 c)", &around));
    println!(
        "{}",
        window_line(
            "around(C4, ±600 c)",
            &DetectorSettings::around(rate, C4_HZ, 600.0)
        )
    );

    println!("\nTargets:\n");
    let get = |c: Condition| {
        by_condition
            .iter()
            .find(|(k, _)| *k == c)
            .map(|(_, s)| *s)
            .unwrap()
    };
    let mut lines = Vec::new();
    for c in [Condition::Clean, Condition::Snr(20.0), Condition::Snr(10.0)] {
        let s = get(c);
        lines.push((
            s.rpa50 >= 0.995,
            format!("RPA50 ≥ 99.5 % at {}: {} %", c.label(), pct(s.rpa50)),
        ));
        lines.push((
            s.voicing_recall >= 0.98 && s.voicing_false_alarm <= 0.05,
            format!(
                "VR ≥ 98 % and VFA ≤ 5 % at {}: {} % / {} %",
                c.label(),
                pct(s.voicing_recall),
                pct(s.voicing_false_alarm)
            ),
        ));
    }
    let zero = get(Condition::Snr(0.0));
    lines.push((
        zero.rpa50 >= 0.97,
        format!("RPA50 ≥ 97 % at 0 dB: {} %", pct(zero.rpa50)),
    ));
    let twenty = get(Condition::Snr(20.0));
    lines.push((
        twenty.ger20 <= 0.003,
        format!("GER20 ≤ 0.3 % at 20 dB: {} %", pct(twenty.ger20)),
    ));
    for c in [Condition::Clean, Condition::Snr(20.0)] {
        let s = get(c);
        lines.push((
            s.held_median_cents <= 0.5 && s.held_p95_cents <= 5.0,
            format!(
                "held notes at {}: median ≤ 0.5 c, p95 ≤ 5 c: {:.2} / {:.2} c",
                c.label(),
                s.held_median_cents,
                s.held_p95_cents
            ),
        ));
    }
    lines.push((
        settings.window <= 705,
        format!("full-range window ≤ 705 samples: {}", settings.window),
    ));
    lines.push((
        around.window <= 441 && narrow_ok,
        format!(
            "narrowed around C4: window ≤ 441 samples: {} (RPA50 ≥ 99.5 % clean to 10 dB: {narrow_ok})",
            around.window
        ),
    ));
    let mut all_ok = true;
    for (ok, text) in lines {
        all_ok &= ok;
        println!("{}", check(ok, text));
    }
    println!("- timing (≤ 10 µs per estimate): see criterion below\n");
    all_ok
}

fn bench(c: &mut Criterion) {
    let all_ok = accuracy();
    if !all_ok {
        println!("SOME TARGETS MISSED (see above)");
    }
    let rate = labelled::RATE_HZ;
    // A noisy held C4 (10 dB), frames taken from the middle of the second note.
    let signal = Piece::Notes.render();
    let samples = signal.with(Condition::Snr(10.0));
    let start = (0.8 * rate) as usize;

    let mut group = c.benchmark_group("pitch");
    for (name, settings, near) in [
        (
            "estimate, otamatone settings (140-1300 Hz)",
            DetectorSettings::otamatone(rate),
            None,
        ),
        (
            "estimate, around(C4, 300 cents) settings",
            DetectorSettings::around(rate, C4_HZ, 300.0),
            None,
        ),
        (
            "estimate_near(C4, 300 cents), otamatone settings",
            DetectorSettings::otamatone(rate),
            Some((C4_HZ, 300.0)),
        ),
    ] {
        let mut detector = PitchDetector::new(settings).expect("valid");
        let w = detector.window();
        let mut k = 0usize;
        group.bench_function(format!("{name}, window {w}"), |b| {
            b.iter(|| {
                // Step through 64 different frames so that no branch is learnt by heart.
                k = (k + 1) % 64;
                let frame = &samples[start + 37 * k..start + 37 * k + w];
                let e = match near {
                    Some((hz, cents)) => detector.estimate_near(black_box(frame), hz, cents),
                    None => detector.estimate(black_box(frame)),
                };
                black_box(e)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
