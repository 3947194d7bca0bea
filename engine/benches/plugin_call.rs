//! The cost of one control cycle (write 7 joint goals, read 7 joint states) through the plugin
//! ABI, against the same hardware plugin linked statically.
//!
//! `cargo bench -p servoscore --bench plugin_call`

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore::plugins::{self, PluginSource};
use servoscore_plugin_sdk::guest::{HardwarePlugin, parse_config};
use servoscore_plugin_sdk::hardware::{Hardware, JointGoal, JointState};
use servoscore_test_plugin_counter_hardware::CounterHardware;
use std::hint::black_box;
use std::path::PathBuf;

/// The counter-hardware `cdylib` that cargo built beside this benchmark (a dev-dependency with
/// crate-type cdylib is built as a library file in `deps/`).
fn library() -> PathBuf {
    let name = format!(
        "{}servoscore_test_plugin_counter_hardware{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    );
    let deps = std::env::current_exe()
        .expect("the benchmark's path")
        .parent()
        .expect("its folder")
        .to_path_buf();
    for dir in [
        deps.clone(),
        deps.parent().expect("target/<profile>").to_path_buf(),
    ] {
        let path = dir.join(&name);
        if path.is_file() {
            return path;
        }
    }
    panic!(
        "{name} was not built beside the benchmark in {}",
        deps.display()
    )
}

fn cycle(hardware: &mut dyn Hardware, goals: &[JointGoal], states: &mut [JointState]) -> usize {
    hardware.write_goals(goals).expect("write");
    hardware.read_states(states).expect("read")
}

fn bench_calls(c: &mut Criterion) {
    let config = "joints = 7";
    let mut statically: Box<dyn Hardware> =
        Box::new(CounterHardware::new(parse_config(config).expect("config")).expect("create"));
    let mut dynamically = plugins::hardware(&PluginSource::Path(library()), config).expect("load");
    let goals: Vec<JointGoal> = (0..7)
        .map(|i| JointGoal {
            position: 0.1 * i as f64,
            ..JointGoal::default()
        })
        .collect();
    let mut states = vec![JointState::default(); 7];
    assert_eq!(cycle(&mut *statically, &goals, &mut states), 7);
    assert_eq!(cycle(&mut *dynamically, &goals, &mut states), 7);
    assert_eq!(states[3].position, 0.30000000000000004);

    c.bench_function("write+read 7 joints, statically linked", |b| {
        b.iter(|| cycle(&mut *statically, black_box(&goals), black_box(&mut states)))
    });
    c.bench_function("write+read 7 joints, through the plugin ABI", |b| {
        b.iter(|| cycle(&mut *dynamically, black_box(&goals), black_box(&mut states)))
    });
}

criterion_group!(benches, bench_calls);
criterion_main!(benches);
