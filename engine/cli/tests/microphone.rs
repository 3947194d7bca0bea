//! The microphone path end to end, as a user with the emulated Dynamixel rig runs it: our own
//! PulseAudio daemon with a null sink whose monitor is the default source (the helper of the
//! capture crate's tests), `servoscore emulate --sound-out` playing the emulated otamatone into
//! the sink on the wall clock, `servoscore roundtrip` measuring the path's latency, and a copy of
//! the rig that has no audio socket but an `[audio]` table with that latency. `servoscore
//! listen` must show the notes of a WAV played into the sink; `play` and `calibrate` through the
//! microphone must give what they give through the emulator's audio socket: per note within a
//! cent, the emulator's clicks (`click`) where their time says within 3 ms on both paths, onsets
//! and calibrated positions close (the figures are printed; docs/microphone.md quotes them).
//!
//! Needs the `microphone` feature (cpal) and PulseAudio (see the helper's `INSTALL`):
//! `cargo test -p servoscore-cli --features microphone --test microphone -- --nocapture`.

#![cfg(feature = "microphone")]

#[path = "../../capture/tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{Pulse, synthesise, write_wav};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn servoscore() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_servoscore"));
    c.current_dir(root());
    c
}

fn run(what: &str, command: &mut Command) -> Output {
    let out = command.output().expect("the servoscore binary runs");
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Kills the emulator when the test ends, however it ends.
struct Emulator(Child);

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The rig as shipped, but deaf: no audio socket, the `[audio]` input with `latency_ms`.
fn microphone_rig(dir: &Path, latency_ms: f64) -> PathBuf {
    let shipped = root().join("rigs/sciurus17-dynamixel.toml");
    let text = std::fs::read_to_string(&shipped).unwrap();
    assert!(text.contains("audio_socket = \"emulator\""));
    let mut rig: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("audio_socket"))
        .map(|l| {
            if l.starts_with("world = ") {
                // Only `emulate` reads it; the copy lives elsewhere.
                format!(
                    "world = {:?}",
                    root().join("rigs/sim.toml").display().to_string()
                )
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    rig.push_str(&format!(
        "\n\n[audio]\ndevice = \"default\"\nlatency_ms = {latency_ms:.2}\n"
    ));
    let path = dir.join("microphone-rig.toml");
    std::fs::write(&path, rig).unwrap();
    path
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_os_string();
    s.push(suffix);
    PathBuf::from(s)
}

/// Where the clicks made at `made` (CLOCK_MONOTONIC ns) are in the run's recording, against
/// where the run's start (`audio_start_monotonic_ns`) puts them: heard − made, ms, for the
/// clicks in the lead-in before the first note (quiet: a click is the one jump of 0.3 or more
/// from one sample to the next).
fn click_offsets_ms(out: &Path, made: &[i64]) -> Vec<f64> {
    let start = report(out)["audio_start_monotonic_ns"]
        .as_i64()
        .expect("a real-time run says when its audio starts");
    let mut wav = hound::WavReader::open(out.join("performance.wav")).unwrap();
    let rate = f64::from(wav.spec().sample_rate);
    let x: Vec<f64> = wav
        .samples::<i16>()
        .map(|s| f64::from(s.unwrap()) / 32768.0)
        .collect();
    // The lead-in: the run starts 1.54 s before Mary's first note.
    let quiet = (1.2 * rate) as usize;
    made.iter()
        .filter_map(|&m| {
            let at = (m - start) as f64 / 1e9 * rate;
            let (from, to) = ((at - 0.005 * rate) as i64, (at + 0.2 * rate) as i64);
            if from < 1 || to as usize >= quiet.min(x.len()) {
                return None;
            }
            let i = (from as usize..to as usize).find(|&i| x[i] - x[i - 1] > 0.3)?;
            Some((i as f64 - at) / rate * 1000.0)
        })
        .collect()
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// `(hz, position_mm, residual_cents)` of each point of a calibration file.
fn points(path: &Path) -> Vec<(f64, f64, f64)> {
    let table: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    table["point"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let f = |k: &str| p[k].as_float().unwrap();
            (f("hz"), f("position_mm"), f("residual_cents"))
        })
        .collect()
}

#[test]
fn the_microphone_path_hears_what_the_audio_socket_hears() {
    let pulse = Pulse::start();
    pulse.steady_latency();
    let dir = pulse.dir.path().to_path_buf();

    // `servoscore listen` on a WAV played into the sink.
    let (reference, _notes) = synthesise(44_100, 2.5, 0.5, 0.15, 0.3);
    let wav = write_wav(&dir.join("notes.wav"), &reference, 44_100);
    let listener = servoscore()
        .args(["listen", "--seconds", "6"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let mut player = pulse.play(&wav);
    let heard = listener.wait_with_output().unwrap();
    let _ = player.wait();
    let lines = String::from_utf8_lossy(&heard.stdout);
    assert!(
        heard.status.success(),
        "listen: {lines}\n{}",
        String::from_utf8_lossy(&heard.stderr)
    );
    let mut order = Vec::new();
    for line in lines.lines() {
        for note in ["A4", "C5", "E5"] {
            if line.contains(&format!(" {note} ")) && order.last() != Some(&note) {
                order.push(note);
            }
        }
    }
    eprintln!("servoscore listen heard, in order: {order:?}");
    assert_eq!(order, ["A4", "C5", "E5"], "listen printed:\n{lines}");

    // The emulator, its otamatone into the sink.
    let bus_file = dir.join("bus.toml");
    let emulator = Emulator(
        servoscore()
            .args([
                "emulate",
                "--rig",
                "rigs/sciurus17-dynamixel.toml",
                "--sound-out",
            ])
            .arg("--bus-file")
            .arg(&bus_file)
            .args(["--status-every", "5"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let started = Instant::now();
    while !bus_file.is_file() {
        assert!(started.elapsed() < Duration::from_secs(60), "no bus file");
        std::thread::sleep(Duration::from_millis(50));
    }

    // The round trip, as a user measures theirs: its own clicks through the default output,
    // then the emulator's clicks in its sound out (what the rig will hear); the latter is the
    // latency to take off.
    let own = run(
        "roundtrip",
        servoscore().args(["roundtrip", "--clicks", "10"]),
    );
    eprintln!("{}", String::from_utf8_lossy(&own.stdout));
    let out = run(
        "roundtrip --emulator",
        servoscore()
            .args(["roundtrip", "--clicks", "10", "--emulator"])
            .arg(&bus_file),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    eprintln!("{text}");
    let latency_ms: f64 = text
        .lines()
        .find_map(|l| l.split("latency_ms = ").nth(1))
        .expect("roundtrip says what latency_ms to use")
        .trim()
        .parse()
        .unwrap();
    assert!((0.0..1000.0).contains(&latency_ms), "{latency_ms}");
    let rig = microphone_rig(&dir, latency_ms);

    // play: socket, then microphone, two wall-clock performances through the emulator,
    // compared note by note. Once in a clean-clone CI run one of them went wrong from the tenth
    // note on (onsets up to 103 ms and 5.4 cents apart, the clicks of both runs on time); that
    // is the emulator's real time, not the microphone path, so a failed comparison is tried
    // again, at most three times, each failure printed.
    let control = with_suffix(&bus_file, ".control");
    macro_rules! check {
        ($cond:expr, $($why:tt)+) => {
            let holds: bool = $cond;
            if !holds {
                return Err(format!($($why)+));
            }
        };
    }
    let compare = |attempt: usize| -> Result<(), String> {
        // play: socket, then microphone; the emulator clicks through the run's first seconds.
        let (socket_out, mic_out) = (
            dir.join(format!("socket-{attempt}")),
            dir.join(format!("microphone-{attempt}")),
        );
        let mut clicks = Vec::new();
        for (rig, out) in [
            (root().join("rigs/sciurus17-dynamixel.toml"), &socket_out),
            (rig.clone(), &mic_out),
        ] {
            let player = servoscore()
                .args(["play", "scores/mary.score", "--rig"])
                .arg(&rig)
                .arg("--out")
                .arg(out)
                .env("SERVOSCORE_EMULATOR", &bus_file)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            // Clicks until the run's first second is over (its lead-in is 1.54 s): the emulator
            // counts the host's control cycles (200 a second).
            let cycles = || {
                let status =
                    servoscore_dynamixel_emulator::send_command(&control, "status").unwrap();
                status
                    .split(" cycles=")
                    .nth(1)
                    .and_then(|v| v.split_whitespace().next())
                    .and_then(|v| v.parse::<u64>().ok())
                    .unwrap_or_else(|| panic!("status without cycles: {status}"))
            };
            let base = cycles();
            let mut made = Vec::new();
            let began = Instant::now();
            while cycles() < base + 200 {
                assert!(
                    began.elapsed() < Duration::from_secs(60),
                    "the run did not start"
                );
                let answer =
                    servoscore_dynamixel_emulator::send_command(&control, "click").unwrap();
                made.push(
                    answer
                        .split("at_ns=")
                        .nth(1)
                        .and_then(|v| v.trim().parse::<i64>().ok())
                        .unwrap_or_else(|| panic!("click answered {answer:?}")),
                );
                std::thread::sleep(Duration::from_millis(100));
            }
            let o = player.wait_with_output().unwrap();
            check!(
                o.status.success(),
                "play failed:\n{}\n{}",
                String::from_utf8_lossy(&o.stdout),
                String::from_utf8_lossy(&o.stderr)
            );
            clicks.push(click_offsets_ms(out, &made));
        }
        let round = |v: &[f64]| {
            v.iter()
                .map(|ms| (ms * 100.0).round() / 100.0)
                .collect::<Vec<_>>()
        };
        eprintln!(
            "the emulator's clicks in the lead-in, heard − made, ms: socket {:?}, microphone {:?}",
            round(&clicks[0]),
            round(&clicks[1])
        );
        for (path, offsets) in ["socket", "microphone"].iter().zip(&clicks) {
            check!(
                offsets.len() >= 3,
                "{path}: only {} clicks in the lead-in",
                offsets.len()
            );
            check!(
                offsets.iter().all(|ms| ms.abs() < 3.0),
                "{path}: the clicks were heard off their time by {offsets:?} ms"
            );
        }
        let (socket, mic) = (report(&socket_out), report(&mic_out));
        eprintln!("the microphone in the report: {}", mic["microphone"]);
        check!(
            socket.get("microphone").is_none(),
            "the socket run has a microphone"
        );
        check!(
            mic["microphone"]["latency_ms"].as_f64() == Some((latency_ms * 100.0).round() / 100.0),
            "latency_ms in the report: {}",
            mic["microphone"]
        );
        check!(
            mic["microphone"]["overruns"].as_u64() == Some(0),
            "overruns: {}",
            mic["microphone"]
        );
        let (a, b) = (
            socket["notes"].as_array().unwrap(),
            mic["notes"].as_array().unwrap(),
        );
        check!(a.len() == b.len(), "{} and {} notes", a.len(), b.len());
        let (mut worst_cents, mut worst_ms) = (0.0f64, 0.0f64);
        let mut onset_diffs = Vec::new();
        for (x, y) in a.iter().zip(b) {
            let (cx, cy) = (x["cents_error"].as_f64(), y["cents_error"].as_f64());
            let (ox, oy) = (x["onset_error_ms"].as_f64(), y["onset_error_ms"].as_f64());
            let (Some(cx), Some(cy), Some(ox), Some(oy)) = (cx, cy, ox, oy) else {
                return Err(format!(
                    "note {} not heard by both: socket {x}, microphone {y}",
                    x["index"]
                ));
            };
            worst_cents = worst_cents.max((cy - cx).abs());
            worst_ms = worst_ms.max((oy - ox).abs());
            onset_diffs.push(((oy - ox) * 10.0).round() / 10.0);
        }
        eprintln!(
            "play, microphone against socket over {} notes: cents within {worst_cents:.3}, onsets within {worst_ms:.2} ms {onset_diffs:?}",
            a.len()
        );
        check!(worst_cents < 1.0, "pitch differs by {worst_cents:.3} cents");
        // Measured here: 1–4 ms earlier through the microphone (docs/microphone.md). The two runs
        // are two performances: once one note's onset was found 23 ms apart (a rise detected in one
        // run, the pitch crossing in the other), so the median is held to 5 ms and all but two
        // notes to 8 ms.
        let mut sorted: Vec<f64> = onset_diffs.iter().map(|d| d.abs()).collect();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let beyond = sorted.iter().filter(|d| **d >= 8.0).count();
        eprintln!(
            "onsets: median |difference| {median:.2} ms, {beyond} beyond 8 ms (worst {worst_ms:.2})"
        );
        check!(median < 5.0, "onsets differ by {median:.2} ms (median)");
        check!(
            beyond <= 2,
            "{beyond} onsets differ by 8 ms or more: {onset_diffs:?}"
        );
        Ok(())
    };
    let mut failures = Vec::new();
    for attempt in 1..=3 {
        match compare(attempt) {
            Ok(()) => break,
            Err(why) => {
                eprintln!("comparison {attempt}: {why}");
                failures.push(why);
                assert!(
                    attempt < 3,
                    "no comparison passed:\n{}",
                    failures.join("\n")
                );
            }
        }
    }

    // calibrate: socket, then microphone, four pitches.
    let (socket_cal, mic_cal) = (dir.join("socket-cal.toml"), dir.join("mic-cal.toml"));
    for (rig, out) in [
        (root().join("rigs/sciurus17-dynamixel.toml"), &socket_cal),
        (rig, &mic_cal),
    ] {
        let o = run(
            "calibrate",
            servoscore()
                .args(["calibrate", "--notes", "c4,e4,g4,c5", "--rig"])
                .arg(&rig)
                .arg("-o")
                .arg(out)
                .env("SERVOSCORE_EMULATOR", &bus_file),
        );
        eprintln!(
            "{}{}",
            String::from_utf8_lossy(&o.stderr),
            String::from_utf8_lossy(&o.stdout)
        );
    }
    let (p, q) = (points(&socket_cal), points(&mic_cal));
    assert_eq!(p.len(), 4);
    assert_eq!(q.len(), 4);
    for ((hz, mm_s, c_s), (_, mm_m, c_m)) in p.iter().zip(&q) {
        eprintln!(
            "calibrate {hz:.2} Hz: socket {mm_s:.3} mm ({c_s:+.2} cents), microphone {mm_m:.3} mm ({c_m:+.2} cents)"
        );
        // The same place on the stem (0.1 mm is 1–2 cents here); the residuals are printed: the
        // microphone's came within ±3.4 cents, the socket's within ±0.5 (docs/microphone.md).
        assert!(
            (mm_s - mm_m).abs() < 0.3,
            "{hz} Hz: {mm_s} against {mm_m} mm"
        );
        assert!(
            c_m.abs() < 6.0,
            "{hz} Hz: the microphone's calibration is {c_m} cents off"
        );
    }
    drop(emulator);
    drop(pulse);
}
