//! The control loop under load: Mary through `servoscore emulate` in wall-clock mode while N
//! busy processes run (N = 0, the cores, twice the cores), with and without real-time priority
//! for the control thread. Prints a table of the loop's lateness (p50, p99, max), missed
//! periods and the onset errors heard.
//!
//! `cargo bench -p servoscore-cli --bench load` (about 30 s per run, six runs). A measurement,
//! not a test: nothing here passes or fails on a figure. Real-time priority needs the
//! permission to use SCHED_FIFO (root, or an rtprio limit); without it both columns are the
//! normal scheduler, and the table says so.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_servoscore");

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Busy processes, ended when dropped.
struct Busy(Vec<Child>);

impl Busy {
    fn start(n: usize) -> Busy {
        Busy(
            (0..n)
                .map(|_| {
                    Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .stdout(Stdio::null())
                        .spawn()
                        .expect("sh runs")
                })
                .collect(),
        )
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `servoscore emulate` on its own bus file, stopped when dropped.
struct Emulator(Child);

impl Emulator {
    fn start(bus_file: &Path) -> Emulator {
        let _ = std::fs::remove_file(bus_file);
        let child = Command::new(BIN)
            .args([
                "emulate",
                "--rig",
                "rigs/sciurus17-dynamixel.toml",
                "--bus-file",
            ])
            .arg(bus_file)
            .current_dir(root())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("servoscore emulate starts");
        let deadline = Instant::now() + Duration::from_secs(60);
        while !bus_file.exists() {
            assert!(Instant::now() < deadline, "the emulator did not start");
            std::thread::sleep(Duration::from_millis(50));
        }
        Emulator(child)
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = Command::new("kill").arg(self.0.id().to_string()).status();
        let _ = self.0.wait();
    }
}

fn main() {
    // `cargo bench` passes `--bench`; nothing else is taken.
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    let dir = tempfile::tempdir().expect("a temporary folder");
    let bus_file = dir.path().join("bus.toml");
    println!(
        "| busy processes | control thread | cycles | late p50 ms | p99 ms | max ms | missed periods | onset mean ms | onset max ms |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for load in [0, cores, 2 * cores] {
        for realtime in [true, false] {
            let _emulator = Emulator::start(&bus_file);
            let _busy = Busy::start(load);
            let out = dir.path().join(format!("run-{load}-{realtime}"));
            let status = Command::new(BIN)
                .args([
                    "play",
                    "scores/mary.score",
                    "--rig",
                    "rigs/sciurus17-dynamixel.toml",
                    "--out",
                ])
                .arg(&out)
                .env("SERVOSCORE_EMULATOR", &bus_file)
                .env("SERVOSCORE_REALTIME", if realtime { "on" } else { "off" })
                .current_dir(root())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .expect("servoscore play runs");
            let report: serde_json::Value = match std::fs::read_to_string(out.join("report.json")) {
                Ok(text) => serde_json::from_str(&text).expect("report.json is JSON"),
                Err(e) => {
                    println!("| {load} | {realtime} | run failed ({status}): {e} | | | | | | |");
                    continue;
                }
            };
            let t = &report["timing"];
            let s = &report["summary"];
            println!(
                "| {load} | {} | {} | {:.2} | {:.2} | {:.1} | {} | {:.1} | {:.1} |{}",
                t["priority"].as_str().unwrap_or("?"),
                t["cycles"],
                t["p50_ms"].as_f64().unwrap_or(f64::NAN),
                t["p99_ms"].as_f64().unwrap_or(f64::NAN),
                t["max_ms"].as_f64().unwrap_or(f64::NAN),
                t["missed_periods"],
                s["mean_abs_onset_ms"].as_f64().unwrap_or(f64::NAN),
                s["max_abs_onset_ms"].as_f64().unwrap_or(f64::NAN),
                if status.success() {
                    ""
                } else {
                    " (stopped early)"
                }
            );
        }
    }
}
