//! Reads and reduces the benchmark file of issue 17 (`build::benchmark_file`) many times and
//! prints the time of each stage, in CPU time of this thread (so that a busy machine
//! inflates it less than wall time) and wall time; for `perf record`, and where criterion
//! cannot run.
//!
//! `cargo run --release -p servoscore-midi --example import_profile [ITERATIONS] [FILE.mid]`
//! (with a file, it writes the benchmark file there and stops).

use std::time::Instant;

use servoscore_midi::{ReadOptions, ReduceOptions, read, reduce::reduce};

/// This thread's time on a CPU so far, in seconds (Linux: /proc/thread-self/schedstat).
fn cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .map_or(f64::NAN, |ns| ns as f64 * 1e-9)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let iterations: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let bytes = servoscore_midi::build::benchmark_file(16, 62_500);
    if let Some(path) = args.next() {
        std::fs::write(&path, &bytes).expect("write the file");
        eprintln!("wrote {} bytes to {path}", bytes.len());
        return;
    }
    let (mut read_cpu, mut reduce_cpu, mut wall) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..iterations {
        let (c0, w0) = (cpu_s(), Instant::now());
        let song = read(&bytes, &ReadOptions::default()).expect("the file reads");
        let c1 = cpu_s();
        let melody = reduce(&song, &ReduceOptions::default()).expect("a melody");
        let c2 = cpu_s();
        wall.push(w0.elapsed().as_secs_f64());
        read_cpu.push(c1 - c0);
        reduce_cpu.push(c2 - c1);
        std::hint::black_box((song, melody));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2] * 1e3
    };
    let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min) * 1e3;
    let total: Vec<f64> = read_cpu
        .iter()
        .zip(&reduce_cpu)
        .map(|(a, b)| a + b)
        .collect();
    println!(
        "{iterations} iterations, CPU ms median (min): read {:.1} ({:.1}), reduce {:.1} ({:.1}), read + reduce {:.1} ({:.1}); wall ms median (min) {:.1} ({:.1})",
        median(&mut read_cpu.clone()),
        min(&read_cpu),
        median(&mut reduce_cpu.clone()),
        min(&reduce_cpu),
        median(&mut total.clone()),
        min(&total),
        median(&mut wall.clone()),
        min(&wall),
    );
}
