//! A real capture path, not a mock: our own PulseAudio daemon with a null sink, its monitor as
//! the default source, a synthesised WAV played into the sink with `paplay`, captured through
//! cpal's ALSA host (the `default` PCM, ALSA's pulse plugin). The capture's pitch track must
//! equal the file's within a cent on the held notes, and the notes' onsets line up within a
//! few milliseconds once the first onsets are aligned; the offset (the round trip) is printed.
//!
//! Needs: pulseaudio, pulseaudio-utils, libasound2-plugins (see `common::INSTALL`); fails with
//! that list when they are missing.

#![cfg(feature = "cpal")]

mod common;

use std::time::{Duration, Instant};

use common::{Pulse, cents, held_pitch, onsets, synthesise, write_wav};
use servoscore_capture::{CaptureConfig, DeviceSpec, open};
use servoscore_listen::{DetectorSettings, pitch_track};

const RATE: u32 = 44_100;

#[test]
fn the_captured_pitch_track_and_onsets_match_the_played_file() {
    let pulse = Pulse::start();
    eprintln!("pulseaudio running as pid {}", pulse.pid());
    let (reference, notes) = synthesise(RATE, 0.3, 0.5, 0.15, 0.3);
    let wav = write_wav(&pulse.dir.path().join("notes.wav"), &reference, RATE);

    let mut capture = open(&CaptureConfig {
        device: DeviceSpec::Default,
        output_rate: Some(RATE),
        ..CaptureConfig::default()
    })
    .unwrap_or_else(|e| panic!("{e}\npulseaudio's log:\n{}", pulse.log()));
    eprintln!("capturing from {:?}", capture);
    let mut captured = Vec::new();
    // (first output index, time) of every chunk: the time of any captured sample.
    let mut chunks = Vec::new();
    let mut read = |capture: &mut servoscore_capture::Capture, captured: &mut Vec<f32>| {
        if let Some(info) = capture.read(captured).unwrap() {
            chunks.push((info.first_index, info.start));
        }
    };
    let settle = Instant::now() + Duration::from_millis(300);
    while Instant::now() < settle {
        read(&mut capture, &mut captured);
        std::thread::sleep(Duration::from_millis(5));
    }
    let played_at = Instant::now();
    let mut player = pulse.play(&wav);
    let deadline = played_at + Duration::from_secs(20);
    while player.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "paplay did not finish in 20 s");
        read(&mut capture, &mut captured);
        std::thread::sleep(Duration::from_millis(5));
    }
    let tail = Instant::now() + Duration::from_millis(500);
    while Instant::now() < tail {
        read(&mut capture, &mut captured);
        std::thread::sleep(Duration::from_millis(5));
    }
    // How far the chunks' times stray from the sample count (the driver's delay reports).
    let (i0, t0) = chunks[0];
    let stray_ms = chunks
        .iter()
        .map(|(i, t)| {
            let by_count = (i - i0) as f64 / f64::from(RATE) * 1e3;
            let by_time = t.saturating_duration_since(t0).as_secs_f64() * 1e3;
            (by_time - by_count).abs()
        })
        .fold(0.0, f64::max);
    eprintln!("chunk times stray from the sample count by up to {stray_ms:.1} ms");
    let overruns = capture.overruns();
    drop(capture);
    assert_eq!(overruns, 0, "samples were dropped");
    assert!(!captured.is_empty(), "nothing was captured");

    let r = f64::from(RATE);
    let ref_onsets = onsets(&reference, RATE);
    let cap_onsets = onsets(&captured, RATE);
    eprintln!("onsets in the file: {ref_onsets:.1?}\nonsets captured:   {cap_onsets:.1?}");
    assert_eq!(ref_onsets.len(), notes.len());
    assert_eq!(
        cap_onsets.len(),
        notes.len(),
        "the capture's onsets: {cap_onsets:?}"
    );
    let offset = cap_onsets[0] - ref_onsets[0];
    let mut worst_ms = 0.0f64;
    for (a, b) in ref_onsets.iter().zip(&cap_onsets) {
        let ms = (b - a - offset) / r * 1000.0;
        worst_ms = worst_ms.max(ms.abs());
    }
    // The round trip on the monotonic clock: the first onset's capture time against the time
    // paplay was started plus the onset's place in the file.
    let at = offset + ref_onsets[0];
    let (first_index, start) = chunks
        .iter()
        .rev()
        .find(|(i, _)| (*i as f64) <= at)
        .copied()
        .expect("a chunk before the onset");
    let heard = start + Duration::from_secs_f64((at - first_index as f64) / r);
    let sent = played_at + Duration::from_secs_f64(ref_onsets[0] / r);
    let latency_ms = heard.saturating_duration_since(sent).as_secs_f64() * 1000.0
        - sent.saturating_duration_since(heard).as_secs_f64() * 1000.0;
    eprintln!(
        "alignment offset {offset:.1} samples; onsets agree within {worst_ms:.3} ms; round trip (paplay started → onset captured, paplay's start-up included) {latency_ms:.1} ms"
    );
    assert!(
        worst_ms < 3.0,
        "onsets differ by up to {worst_ms:.3} ms after alignment"
    );
    // The round trip is measured and reported, not bounded above: it includes paplay's and the
    // stream's start-up, which a busy machine stretches. PulseAudio's ALSA plugin reports delays
    // that drift by up to ~0.7 s at a stream's start (docs/microphone.md), so a sound can seem
    // heard a little before it was played, never by more than that.
    assert!(
        latency_ms > -1000.0,
        "round trip {latency_ms:.1} ms: the capture's timestamps are off by more than the driver's drift"
    );

    let settings = DetectorSettings::for_instrument(r, 146.8, 1174.7);
    let ref_track = pitch_track(&reference, r, 0.01, &settings).unwrap();
    let cap_track = pitch_track(&captured, r, 0.01, &settings).unwrap();
    let shift = offset / r;
    for (note, onset) in notes.iter().zip(&ref_onsets) {
        let (from, to) = (onset / r + 0.05, onset / r + note.len as f64 / r - 0.05);
        let (played, played_spread, n1) = held_pitch(&ref_track, from, to);
        let (heard, heard_spread, n2) = held_pitch(&cap_track, from + shift, to + shift);
        let agree = cents(heard, played);
        eprintln!(
            "{}: file {played:.3} Hz ({n1} frames, spread {played_spread:.3} cents), captured {heard:.3} Hz ({n2} frames, spread {heard_spread:.3} cents): {agree:+.3} cents",
            note.name
        );
        assert!(
            n2 >= n1 * 9 / 10,
            "{}: only {n2} voiced frames captured",
            note.name
        );
        assert!(agree.abs() < 1.0, "{}: {agree:+.3} cents apart", note.name);
        assert!(
            heard_spread < 1.0,
            "{}: the captured pitch wanders by {heard_spread:.3} cents",
            note.name
        );
        assert!(
            cents(heard, note.hz).abs() < 1.0,
            "{}: {heard} Hz",
            note.name
        );
        // Frame by frame: each captured estimate within a cent of the file's at the same place.
        for e in ref_track
            .iter()
            .filter(|e| e.time_s >= from && e.time_s <= to)
        {
            let c = cap_track
                .iter()
                .min_by(|a, b| {
                    (a.time_s - e.time_s - shift)
                        .abs()
                        .total_cmp(&(b.time_s - e.time_s - shift).abs())
                })
                .unwrap();
            assert!(
                c.hz > 0.0 && cents(c.hz, e.hz).abs() < 1.0,
                "{} at {:.3} s: file {} Hz, captured {} Hz",
                note.name,
                e.time_s,
                e.hz,
                c.hz
            );
        }
    }
    drop(pulse);
}
