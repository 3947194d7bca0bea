//! Simulating Mary Had a Little Lamb end to end on the built-in rig: compile, plan the joint
//! trajectory, and run it on the `sim` hardware plugin. The figure to quote is simulated seconds
//! per wall second (Mary's run is about 26 s of simulated time).
//!
//! `cargo bench -p servoscore --bench simulate`

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use servoscore::executor::{Clock, execute};
use servoscore::plugins::rig::Rig;
use servoscore::robot::RobotModel;
use servoscore::stem::Stem;
use servoscore::trajectory::{TrajectoryOptions, plan};
use servoscore::{CompileOptions, SourceFile};

fn simulate_mary(text: &str) -> f64 {
    let rig = Rig::builtin();
    let mut instrument = rig.instrument(None).expect("instrument");
    let compiled = servoscore::compile(
        &SourceFile::new("mary", text),
        &mut *instrument,
        CompileOptions::default(),
    )
    .compiled
    .expect("Mary compiles");
    let stem =
        Stem::from_placement(rig.instrument.placement.as_ref().expect("placement")).expect("stem");
    let arm = RobotModel::sciurus17_left_arm();
    let trajectory = plan(
        &compiled.keyframes,
        &compiled.performance.notes,
        &stem,
        &arm,
        &Vector3::zeros(),
        &TrajectoryOptions::default(),
    )
    .expect("Mary is playable");
    let hardware = rig.hardware.expect("hardware");
    let mut sim =
        servoscore::plugins::hardware(&hardware.source, &hardware.config_toml).expect("sim");
    let log = execute(&trajectory, &mut *sim, Clock::Simulated).expect("runs");
    log.commanded.len() as f64 / log.rate_hz
}

fn bench(c: &mut Criterion) {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scores/mary.score"))
            .expect("mary");
    let simulated_s = simulate_mary(&text);
    let started = std::time::Instant::now();
    simulate_mary(&text);
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "Mary: {simulated_s:.1} s simulated in {wall:.3} s wall = {:.0}x real time (one run)",
        simulated_s / wall
    );
    let mut group = c.benchmark_group("simulate");
    group.sample_size(10);
    group.bench_function("Mary end to end on the sim rig", |b| {
        b.iter(|| simulate_mary(&text))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
