//! The whole `servoscore` process on generated melodies, as a user runs it: `check` and
//! `compile --format json` of 10,000 notes (median wall time of 21 runs, after 3 to warm the
//! caches; goals 12 ms and 25 ms), and the peak memory of `compile` of 1,000,000 notes in
//! JSON and as a table, its output streamed into /dev/null (goal: under 400 MB).
//!
//! `cargo bench -p servoscore-cli --bench process` (about 15 s). A measurement, not a test:
//! nothing here passes or fails on a figure. The peak is the process's VmHWM, read from
//! /proc while it runs (Linux only; elsewhere it prints "n/a").

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_servoscore");

/// Mary Had a Little Lamb, bar after bar, four bars a line, until it has `notes` notes.
fn melody(notes: usize) -> String {
    const BARS: [(&str, usize); 8] = [
        ("o4 e4 d c d |", 4),
        ("e e e2 |", 3),
        ("d4 d d2 |", 3),
        ("e4 g g2 |", 3),
        ("e4 d c d |", 4),
        ("e e e e |", 4),
        ("d d e d |", 4),
        ("c1 |", 1),
    ];
    let mut text = String::from("+++\ntitle = \"bench\"\ntempo = \"4=120\"\n+++\n");
    let (mut count, mut i) = (0, 0);
    while count < notes {
        let (bar, n) = BARS[i % BARS.len()];
        text.push_str(bar);
        text.push(if i % 4 == 3 { '\n' } else { ' ' });
        count += n;
        i += 1;
    }
    text
}

fn servoscore(args: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.args(args).stdout(Stdio::null()).stderr(Stdio::null());
    c
}

/// The median and the fastest of `runs` runs of `args`, after three unmeasured ones.
fn time(args: &[&str], runs: usize) -> (Duration, Duration) {
    for _ in 0..3 {
        servoscore(args).status().expect("servoscore runs");
    }
    let mut times: Vec<Duration> = (0..runs)
        .map(|_| {
            let start = Instant::now();
            let status = servoscore(args).status().expect("servoscore runs");
            let took = start.elapsed();
            assert!(status.success(), "servoscore {args:?} failed");
            took
        })
        .collect();
    times.sort();
    (times[runs / 2], times[0])
}

/// The peak resident memory of one run of `args`, in MB, and its wall time.
fn peak_memory(args: &[&str]) -> (Option<f64>, Duration) {
    let start = Instant::now();
    let mut child = servoscore(args).spawn().expect("servoscore runs");
    let status_file = format!("/proc/{}/status", child.id());
    let mut peak_kb: Option<u64> = None;
    loop {
        // The high-water mark only grows: the last reading before the process ends is the
        // peak, or within 5 ms of its end of it.
        if let Ok(status) = std::fs::read_to_string(&status_file)
            && let Some(kb) = status
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        {
            peak_kb = Some(peak_kb.map_or(kb, |p| p.max(kb)));
        }
        if let Some(status) = child.try_wait().expect("servoscore is waited for") {
            assert!(status.success(), "servoscore {args:?} failed");
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    (peak_kb.map(|kb| kb as f64 / 1024.0), start.elapsed())
}

fn ms(d: Duration) -> String {
    format!("{:.1} ms", d.as_secs_f64() * 1e3)
}

fn main() {
    let dir = tempfile::tempdir().expect("a temporary folder");
    let write = |name: &str, text: String| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).expect("the score is written");
        path.to_str().expect("a UTF-8 path").to_string()
    };
    let small = write("melody-10k.score", melody(10_000));
    let big = write(
        "melody-1m.score",
        "o4 \\repeat 1000 { \\repeat 250 { c16 d e f } }\n".to_string(),
    );
    println!(
        "servoscore, the whole process ({})",
        Path::new(BIN).display()
    );
    println!("{:<42} {:>10} {:>10}", "10,000 notes", "median", "fastest");
    for (what, args) in [
        ("check", vec!["check", small.as_str()]),
        (
            "compile --format json > /dev/null",
            vec!["compile", "--format", "json", small.as_str()],
        ),
        (
            "compile --format table > /dev/null",
            vec!["compile", "--format", "table", small.as_str()],
        ),
    ] {
        let (median, fastest) = time(&args, 21);
        println!("{what:<42} {:>10} {:>10}", ms(median), ms(fastest));
    }
    println!("\n{:<42} {:>10} {:>10}", "1,000,000 notes", "peak", "wall");
    for (what, args) in [
        ("check", vec!["check", big.as_str()]),
        (
            "compile --format json > /dev/null",
            vec!["compile", "--format", "json", big.as_str()],
        ),
        (
            "compile --format table > /dev/null",
            vec!["compile", "--format", "table", big.as_str()],
        ),
    ] {
        let (peak, wall) = peak_memory(&args);
        let peak = peak.map_or("n/a".to_string(), |mb| format!("{mb:.0} MB"));
        println!("{what:<42} {peak:>10} {:>10}", ms(wall));
    }
}
