//! The detector's tests: accuracy on the labelled set and on plain tones, octave traps, voicing,
//! the narrowed search, settings errors, streaming state and the no-allocation claim.

use std::f64::consts::PI;

use super::labelled::{self, C4_HZ, Condition, FRAME_HOP, Piece, RATE_HZ, Tally, TruthFrame};
use super::*;

use servoscore_plugin_sdk::pitch::cents;

/// `Σ amp(k) sin(2π k hz t + k)` for the harmonics below 0.45 × the rate, `len` samples.
fn harmonics(hz: f64, len: usize, amp: impl Fn(usize) -> f64) -> Vec<f32> {
    let count = (0.45 * RATE_HZ / hz).floor() as usize;
    let amps: Vec<f64> = (1..=count).map(&amp).collect();
    (0..len)
        .map(|i| {
            let t = i as f64 / RATE_HZ;
            amps.iter()
                .enumerate()
                .map(|(j, a)| {
                    let k = (j + 1) as f64;
                    a * (2.0 * PI * k * hz * t + k).sin()
                })
                .sum::<f64>() as f32
        })
        .collect()
}

fn sine(hz: f64, len: usize) -> Vec<f32> {
    harmonics(hz, len, |k| if k == 1 { 0.3 } else { 0.0 })
}

fn sawtooth(hz: f64, len: usize) -> Vec<f32> {
    harmonics(hz, len, |k| 0.2 / k as f64)
}

/// Pulse wave of duty 0.3 with its fundamental at a fifth of its natural amplitude (−14 dB).
fn weak_pulse(hz: f64, len: usize) -> Vec<f32> {
    harmonics(hz, len, |k| {
        let a = 0.3 * (PI * k as f64 * 0.3).sin() / k as f64;
        if k == 1 { 0.2 * a } else { a }
    })
}

/// A seeded white-noise source in −1..1.
fn noise_source(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed | 1;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

fn otamatone() -> PitchDetector {
    PitchDetector::new(DetectorSettings::otamatone(RATE_HZ)).expect("valid settings")
}

/// 142 Hz to 1275 Hz in 39 semitone steps, so the period's fractional part, which decides how
/// well the refinement does, takes many values.
fn test_freqs() -> impl Iterator<Item = f64> {
    (0..=38).map(|i| 142.0 * 2f64.powf(f64::from(i) / 12.0))
}

fn check_tones(name: &str, make: impl Fn(f64, usize) -> Vec<f32>, max_cents: f64) {
    let mut detector = otamatone();
    let mut worst: f64 = 0.0;
    for hz in test_freqs() {
        detector.reset();
        let e = detector.estimate(&make(hz, detector.window()));
        let err = cents(e.hz, hz);
        assert!(
            e.voiced() && e.confidence > 0.95,
            "{name} at {hz:.1} Hz: {e:?}"
        );
        assert!(
            err.abs() < max_cents,
            "{name} at {hz:.1} Hz: {:.3} Hz is {err:+.3} cents off",
            e.hz
        );
        worst = worst.max(err.abs());
    }
    println!("{name}: worst {worst:.4} cents");
}

#[test]
fn steady_tones_across_the_range_are_within_a_quarter_of_a_cent() {
    // Measured worst cases: 0.06 (sine), 0.14 (sawtooth) cents; what remains is the finite
    // window's edges, not the interpolation (a cosine fit instead of the parabola does no better).
    check_tones("sine", sine, 0.25);
    check_tones("sawtooth", sawtooth, 0.25);
    check_tones("weak-fundamental pulse", weak_pulse, 0.25);
}

#[test]
fn a_strong_second_harmonic_is_not_taken_for_the_pitch() {
    // The second harmonic 10 dB above the fundamental, little else: half the period scores
    // (P2 − P1 − P3)/P ≈ 0.8 against 1.0 at the period.
    let mut detector = otamatone();
    for hz in [150.0, 220.0, 330.0, 500.0, 640.0] {
        let x = harmonics(hz, detector.window(), |k| match k {
            1 => 0.1,
            2 => 0.316,
            3 => 0.03,
            _ => 0.0,
        });
        detector.reset();
        let e = detector.estimate(&x);
        assert!(cents(e.hz, hz).abs() < 1.0, "{hz} Hz: {e:?}");
    }
}

#[test]
fn a_missing_fundamental_is_still_the_pitch() {
    // Harmonics 2–8 only: the ear (and the period) says f0, the spectrum's peaks say 2 f0.
    let mut detector = otamatone();
    for hz in [150.0, 196.0, 262.0, 392.0, 523.0] {
        let x = harmonics(hz, detector.window(), |k| {
            if (2..=8).contains(&k) { 0.1 } else { 0.0 }
        });
        detector.reset();
        let e = detector.estimate(&x);
        assert!(e.voiced() && cents(e.hz, hz).abs() < 1.0, "{hz} Hz: {e:?}");
    }
}

/// The highest peak of the plain (unnormalised, biased) autocorrelation in the lag range.
fn plain_autocorrelation_pitch(x: &[f32], lo: usize, hi: usize) -> f64 {
    let r = |tau: usize| -> f64 {
        (0..x.len() - tau)
            .map(|j| f64::from(x[j]) * f64::from(x[j + tau]))
            .sum()
    };
    let best = (lo..=hi).max_by(|&a, &b| r(a).total_cmp(&r(b))).unwrap();
    RATE_HZ / best as f64
}

#[test]
fn a_weak_fundamental_fools_plain_autocorrelation_but_not_the_detector() {
    // 150 Hz as from a small speaker: the fundamental 20 dB below the second harmonic, the third
    // 10 dB below it. Half the period correlates at (P_even − P_odd)/P = 0.84 of the period's
    // value, and the plain autocorrelation's sum over more pairs at that shorter lag
    // (655 − 147 against 655 − 294) makes it the highest peak: an octave up. The NSDF
    // normalises the overlap away and takes the first key maximum ≥ 0.9 of the highest.
    let hz = 150.0;
    let mut detector = otamatone();
    let x = harmonics(hz, detector.window(), |k| match k {
        1 => 0.01,
        2 => 0.1,
        3 => 0.03,
        4 => 0.05,
        5 => 0.01,
        _ => 0.0,
    });
    let (lo, hi) = detector.lag_range();
    let plain = plain_autocorrelation_pitch(&x, lo, hi);
    assert!(
        cents(plain, 2.0 * hz).abs() < 50.0,
        "plain autocorrelation says {plain:.1} Hz: the trap no longer catches it"
    );
    let e = detector.estimate(&x);
    assert!(cents(e.hz, hz).abs() < 0.5, "{e:?}");
}

#[test]
fn a_high_note_is_not_taken_an_octave_or_a_twelfth_down() {
    // Sub-harmonics (2τ, 3τ) score as high as the period; the shortest lag wins.
    let mut detector = otamatone();
    for hz in [300.0, 450.0, 600.0, 900.0] {
        detector.reset();
        let e = detector.estimate(&sawtooth(hz, detector.window()));
        assert!(cents(e.hz, hz).abs() < 0.5, "{hz} Hz: {e:?}");
    }
}

#[test]
fn a_tone_above_the_range_is_unvoiced_not_its_sub_harmonic() {
    // 1500 and 2000 Hz are above the otamatone's 1300 Hz: their sub-harmonics 750 / 667 Hz are in
    // range and as periodic, but the sound's own period is shorter.
    let mut detector = otamatone();
    for hz in [1500.0, 2000.0] {
        detector.reset();
        let e = detector.estimate(&sawtooth(hz, detector.window()));
        assert!(!e.voiced(), "{hz} Hz: {e:?}");
        assert!(cents(e.candidate_hz, hz).abs() < 5.0, "{hz} Hz: {e:?}");
    }
}

#[test]
fn silence_and_quiet_frames_are_unvoiced() {
    let mut detector = otamatone();
    let w = detector.window();
    assert_eq!(detector.estimate(&vec![0.0; w]), Estimate::default());
    assert_eq!(detector.estimate(&[]), Estimate::default());
    // A DC offset alone is silence.
    assert_eq!(detector.estimate(&vec![0.4; w]), Estimate::default());
    // A tiny tone below min_rms (−60 dBFS) is unvoiced, even on a DC offset, though its pitch
    // is still guessed.
    let quiet: Vec<f32> = sine(440.0, w).iter().map(|x| 0.3 + x * 1e-3).collect();
    let e = detector.estimate(&quiet);
    assert!(!e.voiced(), "{e:?}");
    assert!(cents(e.candidate_hz, 440.0).abs() < 1.0, "{e:?}");
    // A NaN frame gives nothing rather than garbage.
    let mut broken = sine(440.0, w);
    broken[10] = f32::NAN;
    assert_eq!(detector.estimate(&broken), Estimate::default());
}

#[test]
fn white_noise_is_unvoiced() {
    let mut detector = otamatone();
    let w = detector.window();
    let mut next = noise_source(0x9E37_79B9_7F4A_7C15);
    let mut worst: f64 = 0.0;
    for i in 0..200 {
        let level = [0.01, 0.1, 0.5][i % 3];
        let noise: Vec<f32> = (0..w).map(|_| (level * next()) as f32).collect();
        let e = detector.estimate(&noise);
        assert!(!e.voiced(), "noise frame {i} judged voiced: {e:?}");
        worst = worst.max(e.confidence);
    }
    println!("highest clarity of white noise: {worst:.3}");
}

#[test]
fn the_labelled_set_meets_the_targets() {
    // Every piece under every condition (about 2,500 frames each), otamatone settings; the
    // targets with no margin taken off, so a regression shows. A detector answering 2×, ½× or
    // "unvoiced" fails every line (see `the_scores_catch_broken_detectors`).
    let settings = DetectorSettings::otamatone(RATE_HZ);
    let signals: Vec<_> = Piece::ALL.iter().map(|p| p.render()).collect();
    for condition in Condition::ALL {
        let mut tally = Tally::default();
        for signal in &signals {
            tally.merge(&labelled::score(&settings, signal, condition, None).unwrap());
        }
        let s = tally.scores();
        let label = condition.label();
        println!("{label}: {s:?}");
        assert!(s.voiced_frames > 1900 && s.frames > 2400, "{label}: {s:?}");
        let rpa_target = if condition == Condition::Snr(0.0) {
            0.97
        } else {
            0.995
        };
        assert!(s.rpa50 >= rpa_target, "{label}: RPA50 {}", s.rpa50);
        if condition != Condition::Snr(0.0) {
            assert!(s.voicing_recall >= 0.98, "{label}: VR {}", s.voicing_recall);
            assert!(
                s.voicing_false_alarm <= 0.05,
                "{label}: VFA {}",
                s.voicing_false_alarm
            );
            assert!(s.ger20 <= 0.003, "{label}: GER20 {}", s.ger20);
        }
        if matches!(condition, Condition::Clean | Condition::Snr(20.0)) {
            assert!(
                s.held_median_cents <= 0.5,
                "{label}: held median {}",
                s.held_median_cents
            );
            assert!(
                s.held_p95_cents <= 5.0,
                "{label}: held p95 {}",
                s.held_p95_cents
            );
        }
    }
}

#[test]
fn the_scores_catch_broken_detectors() {
    // The scoring itself: perfect answers score perfectly; an octave up, an octave down and
    // "always unvoiced" fail the targets by far.
    let signal = Piece::Notes.render();
    let score = |answer: &dyn Fn(&TruthFrame) -> Estimate| {
        let mut tally = Tally::default();
        for t in &signal.truth {
            tally.add(t, &answer(t));
        }
        tally.scores()
    };
    let voiced = |hz: f64| Estimate {
        hz,
        confidence: 1.0,
        candidate_hz: hz,
    };
    let perfect = score(&|t| {
        if t.hz > 0.0 {
            voiced(t.hz)
        } else {
            Estimate::default()
        }
    });
    assert_eq!((perfect.rpa50, perfect.ger20), (1.0, 0.0));
    assert_eq!(
        (perfect.voicing_recall, perfect.voicing_false_alarm),
        (1.0, 0.0)
    );
    assert_eq!(perfect.held_median_cents, 0.0);
    assert!(perfect.held_frames > 200, "{perfect:?}");
    for factor in [2.0, 0.5] {
        let s = score(&|t| voiced(if t.hz > 0.0 { t.hz * factor } else { 300.0 }));
        assert!(s.rpa50 == 0.0 && s.ger20 == 1.0, "×{factor}: {s:?}");
        assert!(s.voicing_false_alarm == 1.0, "×{factor}: {s:?}");
    }
    let silent = score(&|_| Estimate::default());
    assert!(
        silent.rpa50 == 0.0 && silent.voicing_recall == 0.0,
        "{silent:?}"
    );
    // A guess given on an unvoiced call still counts for RPA (mir_eval), not for RPA50v or VR.
    let shy = score(&|t| Estimate {
        hz: 0.0,
        confidence: 0.3,
        candidate_hz: t.hz,
    });
    assert!(shy.rpa50 == 1.0 && shy.rpa50_voiced == 0.0 && shy.voicing_recall == 0.0);
}

#[test]
fn the_narrowed_search_needs_under_10_ms_around_c4_and_finds_it() {
    let settings = DetectorSettings::around(RATE_HZ, C4_HZ, 300.0);
    assert!(settings.window <= 441, "window {}", settings.window);
    let mut narrow = PitchDetector::new(settings.clone()).unwrap();
    let signal = labelled::c4_hold();
    // Clean: sub-cent; at 10 dB the 9.7 ms window is near its noise floor (Cramér–Rao ≈ 1.4
    // cents standard deviation for a sawtooth at 8.7 ms), so only within 10 cents is asked.
    for (condition, median) in [(Condition::Clean, 0.1), (Condition::Snr(10.0), 2.0)] {
        let s = labelled::score(&settings, &signal, condition, None)
            .unwrap()
            .scores();
        assert!(s.held_frames > 150, "{s:?}");
        assert!(s.rpa10 >= 0.99, "{}: {s:?}", condition.label());
        assert!(
            s.held_median_cents <= median,
            "{}: {s:?}",
            condition.label()
        );
    }
    // On a plain tone.
    let e = narrow.estimate(&sawtooth(C4_HZ * 1.01, narrow.window()));
    assert!(cents(e.hz, C4_HZ * 1.01).abs() < 0.2, "{e:?}");
    // A note outside the narrowed range is unvoiced, never folded into it.
    narrow.reset();
    let e = narrow.estimate(&sawtooth(2.0 * C4_HZ, narrow.window()));
    assert!(!e.voiced(), "{e:?}");
}

#[test]
fn estimate_near_keeps_to_its_range() {
    let mut detector = otamatone();
    let w = detector.window();
    // A second harmonic 15 dB above the fundamental: near the expected pitch there is no octave
    // to take.
    let tone = harmonics(262.0, w, |k| match k {
        1 => 0.05,
        2 => 0.3,
        3 => 0.02,
        _ => 0.0,
    });
    let e = detector.estimate_near(&tone, C4_HZ, 300.0);
    assert!(cents(e.hz, 262.0).abs() < 0.5, "{e:?}");
    // Expecting G4 (±100 cents) where C4 sounds: nothing is heard there.
    detector.reset();
    let e = detector.estimate_near(&sawtooth(C4_HZ, w), 392.0, 100.0);
    assert!(!e.voiced(), "{e:?}");
    // C5 sounds while C4 ±300 cents is expected: C5 repeats at C4's period too, but its own,
    // shorter period scores as high, so it is not folded into the range.
    detector.reset();
    let e = detector.estimate_near(&sawtooth(2.0 * C4_HZ, w), C4_HZ, 300.0);
    assert!(
        !e.voiced() && cents(e.candidate_hz, 2.0 * C4_HZ).abs() < 1.0,
        "{e:?}"
    );
    // Nonsense expectations give unvoiced, not a panic.
    for (hz, c) in [
        (0.0, 100.0),
        (f64::NAN, 100.0),
        (261.0, f64::INFINITY),
        (1e9, 10.0),
    ] {
        assert!(!detector.estimate_near(&sawtooth(C4_HZ, w), hz, c).voiced());
    }
    // The same pitch as the full search on an ordinary tone.
    detector.reset();
    let full = detector.estimate(&sawtooth(300.0, w));
    detector.reset();
    let near = detector.estimate_near(&sawtooth(300.0, w), 310.0, 200.0);
    assert!((full.hz - near.hz).abs() < 1e-9, "{full:?} {near:?}");
}

#[test]
fn windows_meet_the_targets() {
    let full = DetectorSettings::otamatone(RATE_HZ);
    assert!(full.window <= 705, "{full:?}");
    assert_eq!((full.min_hz, full.max_hz), OTAMATONE_RANGE_HZ);
    let range = DetectorSettings::for_range(RATE_HZ, 150.0, 1200.0);
    assert!(
        range.window <= 705 && range.window < full.window,
        "{range:?}"
    );
    assert_eq!(range.shortest_window(), Ok(range.window));
    let c4 = DetectorSettings::around(RATE_HZ, C4_HZ, 300.0);
    assert!(c4.window <= 441, "{c4:?}");
    // At 48 kHz the windows scale with the rate.
    let at48 = DetectorSettings::otamatone(48_000.0);
    assert!((at48.window as f64 / 48_000.0 - full.window as f64 / RATE_HZ).abs() < 0.0005);
    PitchDetector::new(at48).unwrap();
}

#[test]
fn other_rates_work() {
    for rate in [8_000.0, 16_000.0, 22_050.0, 48_000.0, 96_000.0] {
        let settings = DetectorSettings::for_range(rate, 140.0, 1000.0);
        let mut detector = PitchDetector::new(settings).unwrap();
        let w = detector.window();
        let x: Vec<f32> = (0..w)
            .map(|i| {
                let t = i as f64 / rate;
                (1..=5)
                    .map(|k| (2.0 * PI * f64::from(k) * 330.0 * t).sin() * 0.2 / f64::from(k))
                    .sum::<f64>() as f32
            })
            .collect();
        let e = detector.estimate(&x);
        assert!(cents(e.hz, 330.0).abs() < 1.0, "{rate} Hz: {e:?}");
    }
}

#[test]
fn settings_errors_say_what_to_change() {
    let ok = DetectorSettings::otamatone(RATE_HZ);
    let err = |change: &dyn Fn(&mut DetectorSettings)| {
        let mut s = ok.clone();
        change(&mut s);
        PitchDetector::new(s).expect_err("invalid settings")
    };
    let e = err(&|s| s.window = 400);
    assert!(matches!(e, DetectorError::WindowTooShort { .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains(&ok.window.to_string()) && text.contains("raise min_hz"),
        "{text}"
    );
    assert!(matches!(
        err(&|s| s.rate_hz = 0.0),
        DetectorError::Rate { .. }
    ));
    assert!(matches!(
        err(&|s| s.rate_hz = f64::NAN),
        DetectorError::Rate { .. }
    ));
    assert!(matches!(
        err(&|s| s.min_hz = 1500.0),
        DetectorError::Range { .. }
    ));
    assert!(matches!(
        err(&|s| s.min_hz = 0.0),
        DetectorError::Range { .. }
    ));
    assert!(matches!(
        err(&|s| s.max_hz = f64::INFINITY),
        DetectorError::Range { .. }
    ));
    let e = err(&|s| s.max_hz = 30_000.0);
    assert!(matches!(e, DetectorError::TooHigh { .. }), "{e}");
    assert!(e.to_string().contains("lower max_hz"), "{e}");
    let e = err(&|s| s.lowpass_hz = 1000.0);
    assert!(matches!(e, DetectorError::Lowpass { .. }), "{e}");
    assert!(matches!(
        err(&|s| s.lowpass_hz = 21_000.0),
        DetectorError::Lowpass { .. }
    ));
    let e = err(&|s| s.voicing_threshold = 1.5);
    assert!(e.to_string().contains("voicing_threshold"), "{e}");
    assert!(matches!(
        err(&|s| s.key_max_fraction = 0.0),
        DetectorError::Fraction { .. }
    ));
    assert!(matches!(
        err(&|s| s.centre_level = 1.0),
        DetectorError::Fraction { .. }
    ));
    assert!(matches!(
        err(&|s| s.track_fraction = -0.1),
        DetectorError::Fraction { .. }
    ));
    let e = err(&|s| s.voicing_hold = 0.9);
    assert!(matches!(e, DetectorError::Hysteresis { .. }), "{e}");
    assert!(matches!(
        err(&|s| s.min_rms = -1.0),
        DetectorError::MinRms { .. }
    ));
    assert!(matches!(
        err(&|s| s.window = usize::MAX),
        DetectorError::WindowTooLong { .. }
    ));
    assert!(matches!(
        err(&|s| s.min_hz = 1e-9),
        DetectorError::TooLow { .. }
    ));
    // for_range never panics on nonsense; new says what is wrong.
    for (min, max) in [
        (0.0, 100.0),
        (f64::NAN, 100.0),
        (500.0, 400.0),
        (-1.0, -2.0),
    ] {
        let s = DetectorSettings::for_range(RATE_HZ, min, max);
        assert!(matches!(
            PitchDetector::new(s),
            Err(DetectorError::Range { .. })
        ));
    }
    // A longer window than needed is fine, and so is no pre-filter.
    PitchDetector::new(DetectorSettings {
        window: 2048,
        lowpass_hz: 0.0,
        ..ok.clone()
    })
    .unwrap();
    // pitch_track's own errors.
    let e = pitch_track(&[0.0; 100], 48_000.0, 0.01, &ok).unwrap_err();
    assert!(matches!(e, DetectorError::RateMismatch { .. }), "{e}");
    assert!(e.to_string().contains("otamatone(48000)"), "{e}");
    let e = pitch_track(&[0.0; 100], RATE_HZ, 1e-6, &ok).unwrap_err();
    assert!(matches!(e, DetectorError::Hop { .. }), "{e}");
    assert!(matches!(
        pitch_track(&[0.0; 100], RATE_HZ, f64::NAN, &ok),
        Err(DetectorError::Hop { .. })
    ));
}

#[test]
fn describe_lists_every_setting() {
    let s = DetectorSettings::otamatone(RATE_HZ);
    let d = s.describe();
    for (name, value) in [
        ("rate_hz", s.rate_hz),
        ("min_hz", s.min_hz),
        ("max_hz", s.max_hz),
        ("window", s.window as f64),
        ("lowpass_hz", s.lowpass_hz),
        ("voicing_threshold", s.voicing_threshold),
        ("voicing_hold", s.voicing_hold),
        ("min_rms", s.min_rms),
        ("centre_level", s.centre_level),
        ("key_max_fraction", s.key_max_fraction),
        ("track_fraction", s.track_fraction),
    ] {
        assert_eq!(d.get(name), Some(&value), "{name}");
    }
    let detector = PitchDetector::new(s).unwrap();
    assert_eq!(d["warmup_samples"], detector.warmup() as f64);
    assert_eq!(d["lag_max"], detector.lag_range().1 as f64);
    assert!((d["window_ms"] - 14.85).abs() < 0.01, "{d:?}");
}

#[test]
fn estimate_does_not_reallocate() {
    let mut detector = otamatone();
    let before = detector.buffers();
    let w = detector.window();
    let mut next = noise_source(7);
    let noise: Vec<f32> = (0..w).map(|_| (0.2 * next()) as f32).collect();
    let frames: Vec<Vec<f32>> = vec![
        sawtooth(220.0, w),
        weak_pulse(150.0, w),
        sine(1250.0, w),
        vec![0.0; w],
        noise,
        sawtooth(440.0, w / 2),
        sawtooth(440.0, 3 * w),
        Vec::new(),
    ];
    for _ in 0..5 {
        for f in &frames {
            detector.estimate(f);
            detector.estimate_near(f, 300.0, 700.0);
        }
    }
    assert_eq!(detector.buffers(), before);
}

#[test]
fn voicing_holds_after_a_voiced_frame_and_reset_forgets() {
    // Raise the threshold so that a moderately noisy tone sits between hold and threshold.
    let settings = DetectorSettings {
        voicing_threshold: 0.95,
        voicing_hold: 0.5,
        ..DetectorSettings::otamatone(RATE_HZ)
    };
    let mut detector = PitchDetector::new(settings).unwrap();
    let w = detector.window();
    let mut next = noise_source(11);
    let clean = sawtooth(330.0, w);
    let noisy: Vec<f32> = clean.iter().map(|&x| x + (0.6 * next()) as f32).collect();
    let alone = detector.estimate(&noisy);
    assert!(
        alone.confidence > 0.5 && alone.confidence < 0.95 && !alone.voiced(),
        "the noisy frame must sit between hold and threshold: {alone:?}"
    );
    assert!(detector.estimate(&clean).voiced());
    let held = detector.estimate(&noisy);
    assert!(
        held.voiced() && cents(held.hz, 330.0).abs() < 20.0,
        "{held:?}"
    );
    detector.reset();
    assert!(!detector.estimate(&noisy).voiced());
}

#[test]
fn the_centre_must_sound() {
    // The centre is judged over one period (100 samples at 441 Hz): a frame whose note begins a
    // period after its centre (or ended a period before it) is unvoiced; one whose note has
    // sounded over the centre period is voiced.
    let mut detector = otamatone();
    let w = detector.window();
    let centre = detector.centre();
    let p = 100;
    let tone = sawtooth(441.0, w);
    let gated = |from: usize, to: usize| -> Vec<f32> {
        tone.iter()
            .enumerate()
            .map(|(i, &x)| if (from..to).contains(&i) { x } else { 0.0 })
            .collect()
    };
    for (from, to, voiced) in [
        (centre + p, w, false),
        (0, centre - p, false),
        (centre - p, w, true),
        (0, centre + p, true),
        (0, w, true),
    ] {
        detector.reset();
        let e = detector.estimate(&gated(from, to));
        assert_eq!(
            e.voiced(),
            voiced,
            "sound in {from}..{to}, centre {centre}: {e:?}"
        );
        assert!(
            cents(e.candidate_hz, 441.0).abs() < 5.0,
            "{from}..{to}: {e:?}"
        );
    }
}

#[test]
fn dc_offsets_and_odd_frame_lengths_do_not_matter() {
    let mut detector = otamatone();
    let w = detector.window();
    let offset: Vec<f32> = sawtooth(330.0, w).iter().map(|x| x + 0.4).collect();
    assert!(cents(detector.estimate(&offset).hz, 330.0).abs() < 0.2);
    // Longer: cut to the window, so the same as the first `window` samples.
    let long = sawtooth(330.0, 3 * w);
    let a = detector.estimate(&long);
    let b = detector.estimate(&long[..w]);
    assert_eq!(a, b);
    // Shorter: zero-padded; still the pitch (the end is silent, so not necessarily voiced),
    // a few cents off (the silent part's pairs are not symmetric about the period).
    let e = detector.estimate(&sawtooth(440.0, w * 3 / 4));
    assert!(cents(e.candidate_hz, 440.0).abs() < 5.0, "{e:?}");
}

#[test]
fn pitch_track_follows_a_step_at_the_right_times() {
    let len = RATE_HZ as usize; // one second
    let switch = len / 2;
    let mut phase = 0.0f64;
    let samples: Vec<f32> = (0..len)
        .map(|i| {
            let hz = if i < switch { 220.0 } else { 330.0 };
            let v: f64 = (1..=4)
                .map(|k| (f64::from(k) * phase).sin() / f64::from(k))
                .sum();
            phase += 2.0 * PI * hz / RATE_HZ;
            (0.2 * v) as f32
        })
        .collect();
    let settings = DetectorSettings::otamatone(RATE_HZ);
    let track = pitch_track(&samples, RATE_HZ, 0.010, &settings).unwrap();
    assert_eq!(track.len(), len.div_ceil(FRAME_HOP));
    for (k, e) in track.iter().enumerate() {
        assert!((e.time_s - k as f64 * 0.010).abs() < 1e-12, "{k}: {e:?}");
    }
    let (mut before, mut after) = (0, 0);
    for e in &track {
        // 10 ms from the switch and from the ends, the window sees one tone.
        if e.time_s > 0.01 && e.time_s < 0.49 {
            before += 1;
            assert!(cents(e.hz, 220.0).abs() < 0.5, "{e:?} should be 220 Hz");
        } else if e.time_s > 0.51 && e.time_s < 0.99 {
            after += 1;
            assert!(cents(e.hz, 330.0).abs() < 0.5, "{e:?} should be 330 Hz");
        }
    }
    assert!(
        before >= 47 && after >= 47,
        "{before} before, {after} after"
    );
    assert!(
        pitch_track(&[], RATE_HZ, 0.01, &settings)
            .unwrap()
            .is_empty()
    );
}

#[test]
fn frames_are_placed_on_their_centres() {
    let samples: Vec<f32> = (0..100).map(|i| i as f32).collect();
    let mut seen = Vec::new();
    frames(&samples, 10, 4, 30, |centre, frame| {
        assert_eq!(frame.len(), 10);
        assert_eq!(frame[4], centre as f32, "centre {centre}");
        seen.push((centre, frame[0], frame[9]));
    });
    assert_eq!(
        seen,
        vec![
            (0, 0.0, 5.0),
            (30, 26.0, 35.0),
            (60, 56.0, 65.0),
            (90, 86.0, 95.0)
        ]
    );
    // Outside the signal is silence.
    let mut last = Vec::new();
    frames(&samples, 10, 4, 97, |_, frame| last = frame.to_vec());
    assert_eq!(&last[..7], &[93.0, 94.0, 95.0, 96.0, 97.0, 98.0, 99.0]);
    assert_eq!(&last[7..], &[0.0, 0.0, 0.0]);
}

#[test]
fn the_streaming_detector_follows_a_glide_through_noise() {
    // The glide at 0 dB SNR: every frame within 50 cents, frame after frame.
    let settings = DetectorSettings::otamatone(RATE_HZ);
    let signal = Piece::Glide.render();
    let s = labelled::score(&settings, &signal, Condition::Snr(0.0), None)
        .unwrap()
        .scores();
    assert!(s.rpa50 >= 0.99 && s.voicing_recall >= 0.97, "{s:?}");
}

#[test]
fn an_instruments_settings_are_its_range_widened_and_rounded_out() {
    // The otamatone's D3–D6 gives exactly its default settings.
    assert_eq!(
        DetectorSettings::for_instrument(44_100.0, 146.832_383_98, 1_174.659_071_67),
        DetectorSettings::otamatone(44_100.0)
    );
    // A higher instrument (C5–C7, the example xylophone) searches 500–2200 Hz.
    let s = DetectorSettings::for_instrument(44_100.0, 523.25, 2093.0);
    assert_eq!((s.min_hz, s.max_hz), (500.0, 2200.0));
}

/// The onsets (and, for the slurred `pid_steps`, the note changes) of the pieces with notes,
/// pooled: mir_eval's F-measure with its 50 ms window.
fn onset_scores(room: Option<f64>, condition: Condition) -> onset::OnsetScores {
    let settings = DetectorSettings::otamatone(RATE_HZ);
    let (mut found, mut truth) = (Vec::new(), Vec::new());
    // Each piece's times shifted apart so that pooling keeps them separate.
    for (k, piece) in [
        Piece::Notes,
        Piece::RangeSteps,
        Piece::Onsets,
        Piece::PidSteps,
    ]
    .into_iter()
    .enumerate()
    {
        let signal = piece.render();
        let mut samples = signal.with(condition);
        if let Some(rt60) = room {
            samples = labelled::in_room(&samples, rt60, 1.0, k as u64);
        }
        let track: Vec<(f64, f64)> = pitch_track(&samples, RATE_HZ, 0.010, &settings)
            .unwrap()
            .iter()
            .map(|e| (e.time_s, e.hz))
            .collect();
        let detected = onset::note_changes(
            &onset::onsets(&samples, RATE_HZ),
            &track,
            50.0,
            onset::NOTE_CHANGE_HOLD_S,
        );
        let offset = 100.0 * k as f64;
        found.extend(detected.iter().map(|t| t + offset));
        truth.extend(signal.onsets_s.iter().map(|t| t + offset));
    }
    onset::score_onsets(&found, &truth, onset::MATCH_WINDOW_S)
}

#[test]
fn onsets_and_note_changes_are_found_dry_in_noise_and_in_a_room() {
    // Measured: 1.000, 0.956, 0.915, 0.956, 0.887 (docs/pitch-detection.md, "Onsets").
    for (room, condition, goal) in [
        (None, Condition::Clean, 0.97),
        (Some(0.8), Condition::Clean, 0.92),
        (Some(1.5), Condition::Clean, 0.88),
        (None, Condition::Snr(20.0), 0.92),
        (None, Condition::Snr(10.0), 0.83),
    ] {
        let s = onset_scores(room, condition);
        println!("room {room:?}, {}: {s:?}", condition.label());
        assert!(
            s.f_measure >= goal,
            "room {room:?}, {}: F {:.3} < {goal} ({s:?})",
            condition.label(),
            s.f_measure
        );
    }
}

#[test]
fn the_room_rings_on_with_the_energy_asked_for() {
    let signal = Piece::Notes.render();
    let wet = labelled::in_room(&signal.samples, 0.8, 1.0, 3);
    assert_eq!(wet.len(), signal.samples.len());
    let energy = |x: &[f32]| x.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>();
    // The last note has ended 0.2 s before the signal does: dry, its last 0.15 s are
    // silent; in the room they still ring.
    let tail = signal.samples.len() - (0.15 * RATE_HZ) as usize;
    assert!(energy(&signal.samples[tail..]) < 1e-9);
    assert!(energy(&wet[tail..]) > 1e-4, "{}", energy(&wet[tail..]));
    // Over the whole piece, reverberation and direct sound carry about equal energy.
    let ratio = energy(&wet) / energy(&signal.samples);
    assert!((1.5..2.6).contains(&ratio), "{ratio}");
}
