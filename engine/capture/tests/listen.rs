//! `servoscore listen --seconds 2 --record take.wav` end to end through the same real path as
//! `roundtrip.rs` (own PulseAudio daemon, null sink, `paplay`, cpal's ALSA host), by the library
//! function the command calls (`tuner::listen`) with the command's settings: the device asked
//! for 48 kHz (so the capture's resampler runs, to the detector's 44.1 kHz), readings 20 times a
//! second. The played notes must appear in the printed lines in order, and the recording's
//! pitch track must match the file's.

#![cfg(feature = "cpal")]

mod common;

use common::{Pulse, cents, held_pitch, onsets, synthesise, write_wav};
use servoscore_capture::tuner::{ListenOptions, listen};
use servoscore_capture::{CaptureConfig, open};
use servoscore_listen::{DetectorSettings, pitch_track};

#[test]
fn listen_for_two_seconds_shows_the_played_notes_and_records_them() {
    let pulse = Pulse::start();
    let (reference, notes) = synthesise(44_100, 0.1, 0.45, 0.1, 0.3);
    let wav = write_wav(&pulse.dir.path().join("notes.wav"), &reference, 44_100);
    let mut capture = open(&CaptureConfig {
        sample_rate: Some(48_000),
        output_rate: Some(44_100),
        ..CaptureConfig::default()
    })
    .unwrap_or_else(|e| panic!("{e}\npulseaudio's log:\n{}", pulse.log()));
    assert_eq!(capture.format().sample_rate, 48_000);
    assert_eq!(capture.rate(), 44_100);
    let mut player = pulse.play(&wav);
    // The command's settings: the built-in rig's otamatone, D3–D6.
    let settings = DetectorSettings::for_instrument(44_100.0, 146.83, 1174.66);
    let options = ListenOptions {
        seconds: Some(2.0),
        keep_audio: true,
        ..ListenOptions::default()
    };
    let mut lines = Vec::new();
    let started = std::time::Instant::now();
    let heard = listen(
        &mut capture,
        settings.clone(),
        &options,
        || false,
        |r| lines.push(r.line()),
    )
    .unwrap();
    let wall = started.elapsed().as_secs_f64();
    let _ = player.wait();
    eprintln!(
        "driver errors recovered from: {:?}",
        capture.recovered_errors()
    );
    drop(capture);
    eprintln!("{}", lines.join("\n"));
    eprintln!(
        "{} readings in {wall:.2} s, {:.2} s heard, {} overruns",
        lines.len(),
        heard.seconds,
        heard.overruns
    );
    assert!(
        (heard.seconds - 2.0).abs() < 1e-3,
        "{} s heard",
        heard.seconds
    );
    assert_eq!(heard.audio.len(), 88_200);
    assert!(
        (30..=50).contains(&lines.len()),
        "{} readings for 2 s at 20 a second",
        lines.len()
    );
    // The notes, in order, each in several lines within a few cents.
    let mut order = Vec::new();
    for line in &lines {
        for note in &notes {
            if line.contains(&format!(" {:<4} ", note.name)) && order.last() != Some(&note.name) {
                order.push(note.name);
            }
        }
    }
    assert_eq!(
        order,
        vec!["A4", "C5", "E5"],
        "the lines:\n{}",
        lines.join("\n")
    );
    for note in &notes {
        let n = lines
            .iter()
            .filter(|l| l.contains(&format!(" {:<4} ", note.name)))
            .count();
        assert!(n >= 4, "{} in only {n} lines", note.name);
    }

    // The recording: the same pitches, and the same onset spacing as the file.
    let track = pitch_track(&heard.audio, 44_100.0, 0.01, &settings).unwrap();
    let (ref_on, rec_on) = (onsets(&reference, 44_100), onsets(&heard.audio, 44_100));
    eprintln!("onsets in the file {ref_on:.1?}, recorded {rec_on:.1?}");
    assert_eq!(rec_on.len(), 3, "recorded onsets {rec_on:?}");
    let offset = rec_on[0] - ref_on[0];
    for (note, (a, b)) in notes.iter().zip(ref_on.iter().zip(&rec_on)) {
        let ms = (b - a - offset) / 44.1;
        assert!(
            ms.abs() < 3.0,
            "{}: onset {ms:+.2} ms off after alignment",
            note.name
        );
        let from = b / 44_100.0 + 0.05;
        let to = from + note.len as f64 / 44_100.0 - 0.1;
        let (hz, spread, n) = held_pitch(&track, from, to);
        eprintln!(
            "{}: recorded {hz:.3} Hz ({n} frames, spread {spread:.3} cents), {:+.3} cents from {:.3} Hz; onset {ms:+.2} ms",
            note.name,
            cents(hz, note.hz),
            note.hz
        );
        assert!(n >= 20, "{}: {n} voiced frames", note.name);
        assert!(cents(hz, note.hz).abs() < 1.0, "{}: {hz} Hz", note.name);
        assert!(spread < 1.0, "{}: spread {spread} cents", note.name);
    }
    drop(pulse);
}
