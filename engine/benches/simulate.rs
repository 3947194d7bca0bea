//! Playing Mary Had a Little Lamb end to end on the built-in rig, as `servoscore play` does:
//! compile, plan the joint trajectory, run it on the `sim` hardware plugin (the arm, the
//! otamatone's contact and its 44.1 kHz sound) and analyse the audio into the report. The figure
//! to quote is simulated seconds per wall second (Mary's run is about 26 s of simulated time).
//!
//! `cargo bench -p servoscore --bench simulate`

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore::SourceFile;
use servoscore::perform::{PerformOptions, perform};
use servoscore::rig::Rig;

fn play_mary(source: &SourceFile, rig: &Rig) -> f64 {
    let performed = perform(source, rig, &PerformOptions::default()).expect("Mary plays");
    assert_eq!(performed.report.summary.heard, 26);
    performed.report.duration_s
}

fn bench(c: &mut Criterion) {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scores/mary.score"))
            .expect("mary");
    let source = SourceFile::new("mary.score", text);
    let rig = Rig::builtin();
    let simulated_s = play_mary(&source, &rig);
    let started = std::time::Instant::now();
    play_mary(&source, &rig);
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "Mary: {simulated_s:.1} s simulated in {wall:.3} s wall = {:.0}x real time (one run)",
        simulated_s / wall
    );
    let mut group = c.benchmark_group("simulate");
    group.sample_size(10);
    group.bench_function(
        "Mary end to end on the sim rig, with audio and report",
        |b| b.iter(|| play_mary(&source, &rig)),
    );
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
