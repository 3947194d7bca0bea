//! One control cycle of the Sciurus17 rig through the emulator on a pseudo-terminal: the
//! `dynamixel` plugin's `write_goals` (a Sync Write of Goal Position to 7 servos) and
//! `read_states` (a Sync Read of addresses 126–135 from 7 servos), and the same two packets
//! sent with `dynamixel2` alone. Printed beside the time those bytes take on a 3 Mbps bus.
//!
//! `cargo bench -p servoscore-dynamixel-emulator --bench control_cycle`

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use servoscore_dynamixel::model::{cycle_bytes, wire_time_s};
use servoscore_dynamixel::{Dynamixel, DynamixelConfig};
use servoscore_dynamixel_emulator::{Emulator, options_for_rig};
use servoscore_plugin_sdk::{Hardware, JointGoal, JointState};

fn emulator(dir: &Path) -> (Emulator, DynamixelConfig) {
    let rigs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../rigs");
    let rig = std::fs::read_to_string(rigs.join("sciurus17-dynamixel.toml")).unwrap();
    let table: toml::Table = toml::from_str(&rig).unwrap();
    let hardware = toml::to_string(&table["hardware"]["config"]).unwrap();
    let sim = std::fs::read_to_string(rigs.join("sim.toml")).unwrap();
    let options = options_for_rig(&hardware, &rigs, &sim, dir.join("bus.toml")).unwrap();
    let emulator = Emulator::start(options).unwrap();
    let mut config: DynamixelConfig = toml::from_str(&hardware).unwrap();
    config.port = emulator.port().display().to_string();
    config.audio_socket = None;
    (emulator, config)
}

fn control_cycle(c: &mut Criterion) {
    let wire = wire_time_s(cycle_bytes(7), 3_000_000);
    println!(
        "a cycle of 7 servos is {} bytes: {:.3} ms on a 3 Mbps bus (no return delay, no USB latency)",
        cycle_bytes(7),
        wire * 1000.0
    );
    let dir = tempfile::tempdir().unwrap();
    let (emulator, config) = emulator(dir.path());
    let mut plugin = Dynamixel::new(config).unwrap();
    plugin.open().unwrap();
    let mut states = vec![JointState::default(); 7];
    plugin.read_states(&mut states).unwrap();
    let goals: Vec<JointGoal> = states
        .iter()
        .map(|s| JointGoal {
            position: s.position,
            ..JointGoal::default()
        })
        .collect();
    c.bench_function(
        "dynamixel plugin: write_goals + read_states, 7 servos (emulator, pty)",
        |b| {
            b.iter(|| {
                plugin.write_goals(black_box(&goals)).unwrap();
                plugin.read_states(black_box(&mut states)).unwrap()
            })
        },
    );
    plugin.close().unwrap();
    drop(plugin);

    let mut bus = dynamixel2::Bus::open(emulator.port(), 3_000_000).unwrap();
    let ids = [10u8, 11, 12, 13, 14, 15, 16];
    let writes: Vec<dynamixel2::instructions::SyncWriteData<[u8; 4]>> = ids
        .iter()
        .zip([2048i32, 3072, 2048, 271, 2048, 3413, 2048])
        .map(
            |(&motor_id, tick)| dynamixel2::instructions::SyncWriteData {
                motor_id,
                data: tick.to_le_bytes(),
            },
        )
        .collect();
    c.bench_function(
        "dynamixel2 alone: sync write + sync read, 7 servos (emulator, pty)",
        |b| {
            b.iter(|| {
                bus.sync_write(116, 4, &writes).unwrap();
                bus.sync_read(&ids, 126, 10).unwrap().len()
            })
        },
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(std::time::Duration::from_secs(4));
    targets = control_cycle
}
criterion_main!(benches);
