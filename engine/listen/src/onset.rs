//! Where notes begin: a spectral-flux onset detector, note changes from the pitch track, and
//! how a list of onsets is scored against the truth (mir_eval's convention).
//!
//! # The detection function
//!
//! The signal is scaled by its own loud level (the 99th percentile of |x|), so the detector does
//! not depend on the microphone's gain. Every [`ONSET_HOP_S`] a Hann-windowed frame of
//! [`ONSET_WINDOW`] samples (46 ms at 44.1 kHz) gives a magnitude spectrum, compressed as
//! `Y = log(1 + γ|X|)`. The flux at frame `t` is the sum, over the bins from 60 Hz to 6 kHz, of
//! the rise `max(0, Y_t(k) − max(Y_{t−2}(k−1..=k+1)))`: comparing with the frame two hops back
//! and with the strongest of each bin's neighbours (Böck and Widmer's SuperFlux) ignores the
//! slow changes of a vibrato or of a reverberant tail, while a new note's partials, which appear
//! where there was none, count in full. In a room the previous note rings on, but its partials
//! are where they were; the new note's appear elsewhere, or (the same pitch struck again) rise
//! from the tail's level to the direct sound's.
//!
//! # Peak picking
//!
//! A frame is an onset where the flux is the largest within ±[`PEAK_S`], at least the mean of
//! the flux over the previous [`MEAN_S`] plus [`DELTA`] × the flux's overall scale (its 95th
//! percentile), and at least [`MIN_GAP_S`] after the previous onset. The onset's time is the
//! frame's centre plus [`FLUX_LEAD_S`] (the flux peaks while the new sound is still under
//! the window's rising flank).
//!
//! # Note changes
//!
//! A slurred change of pitch has no attack to see. [`note_changes`] adds to the flux onsets the
//! frames where the pitch track moves by at least a given interval and stays there, where no
//! flux onset lies within [`MATCH_WINDOW_S`].
//!
//! # Scoring
//!
//! [`score_onsets`] matches detections to true onsets one to one within ±[`MATCH_WINDOW_S`]
//! (50 ms, mir_eval's `onset.f_measure` default), closest pairs first, and gives precision,
//! recall and F-measure.

use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};

/// Samples in an analysis frame.
pub const ONSET_WINDOW: usize = 2048;
/// How far before an onset the flux peaks, s: the new sound is under the window's rising
/// flank when the frame-to-frame rise is largest. Measured on the labelled set (dry, the 35
/// attacks of its three struck pieces: the frame centres were 3.1 ms early on average).
pub const FLUX_LEAD_S: f64 = 0.0031;
/// Time between frames, s.
pub const ONSET_HOP_S: f64 = 0.005;
/// Compression of the magnitudes (with the signal at unit loud level).
const GAMMA: f64 = 100.0;
/// How long before and after a peak the sound is compared, s.
const ENDING_S: f64 = 0.040;
/// A peak with less than this fraction of the energy after it that it has before it is a
/// sound ending (−2.2 dB: a note struck again in a room may start a little below the
/// previous note's held level, its tail included).
const ENDED: f64 = 0.6;
/// The bins that count, Hz.
const BAND_HZ: (f64, f64) = (60.0, 6000.0);
/// A frame whose newer half holds less than this fraction of its older half's energy is a
/// sound ending, not beginning (−1 dB).
const FALLING: f64 = 0.8;
/// Half the neighbourhood a peak must top, s.
pub const PEAK_S: f64 = 0.030;
/// How far back the running mean of the flux reaches, s.
pub const MEAN_S: f64 = 0.100;
/// How far above the running mean a peak must be, as a fraction of the flux's scale.
pub const DELTA: f64 = 0.3;
/// The shortest time between two onsets, s.
pub const MIN_GAP_S: f64 = 0.050;
/// Onsets within this of the truth count as found, s (mir_eval's default window).
pub const MATCH_WINDOW_S: f64 = 0.050;
/// How long a slurred change's new pitch must hold to count as a note change ([`note_changes`]), s.
pub const NOTE_CHANGE_HOLD_S: f64 = 0.050;
/// How long after an onset or a note change the pitch may still move (overshoot, settle)
/// without that being a change of note, s.
pub const GLIDE_SETTLE_S: f64 = 0.250;

/// The spectral flux of `samples` (at `rate_hz`), one value every [`ONSET_HOP_S`]; value `t`
/// describes the frame centred on `t · hop` samples.
pub fn spectral_flux(samples: &[f32], rate_hz: f64) -> Vec<f64> {
    let hop = flux_hop(rate_hz);
    let n = ONSET_WINDOW;
    if samples.is_empty() || rate_hz.is_nan() || rate_hz <= 0.0 {
        return Vec::new();
    }
    let mut magnitudes: Vec<f64> = samples.iter().map(|x| f64::from(x.abs())).collect();
    let rank = (magnitudes.len() * 99 / 100).min(magnitudes.len() - 1);
    let loud = (*magnitudes.select_nth_unstable_by(rank, f64::total_cmp).1).max(1e-6);
    let scale = 1.0 / loud;
    let mut planner = RealFftPlanner::<f64>::new();
    let fft: Arc<dyn RealToComplex<f64>> = planner.plan_fft_forward(n);
    let mut input = fft.make_input_vec();
    let mut spectrum: Vec<Complex<f64>> = fft.make_output_vec();
    let mut scratch = fft.make_scratch_vec();
    let hann: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (std::f64::consts::TAU * i as f64 / n as f64).cos())
        .collect();
    let bin_hz = rate_hz / n as f64;
    let lo = ((BAND_HZ.0 / bin_hz).floor() as usize).max(1);
    let hi = ((BAND_HZ.1 / bin_hz).ceil() as usize).min(n / 2 - 1);
    let frames = samples.len().div_ceil(hop);
    let mut history: Vec<Vec<f64>> = vec![vec![0.0; n / 2 + 1]; 2];
    // Running sums of the squared samples, for the energy of any stretch.
    let mut squares = Vec::with_capacity(samples.len() + 1);
    squares.push(0.0f64);
    for &x in samples {
        let last = squares[squares.len() - 1];
        squares.push(last + f64::from(x) * f64::from(x));
    }
    let mut flux = Vec::with_capacity(frames);
    for t in 0..frames {
        let centre = (t * hop) as isize;
        for (i, x) in input.iter_mut().enumerate() {
            let k = centre - (n / 2) as isize + i as isize;
            let s = if k >= 0 && (k as usize) < samples.len() {
                f64::from(samples[k as usize]) * scale
            } else {
                0.0
            };
            *x = s * hann[i];
        }
        if fft
            .process_with_scratch(&mut input, &mut spectrum, &mut scratch)
            .is_err()
        {
            flux.push(0.0);
            continue;
        }
        let now: Vec<f64> = spectrum
            .iter()
            .map(|c| (1.0 + GAMMA * c.norm() * 2.0 / n as f64).ln())
            .collect();
        let before = &history[t % 2];
        let rise: f64 = (lo..=hi)
            .map(|k| {
                let reference = before[k - 1].max(before[k]).max(before[k + 1]);
                (now[k] - reference).max(0.0)
            })
            .sum();
        // A sound that stops within the window spreads its energy over many bins, a rise the
        // flux sees as much as an attack; but then the window's newer half holds less energy
        // than its older half. Only a frame whose newer half holds as much is an onset (a
        // note struck again in a room rises out of the previous one's tail; a slurred change
        // keeps its level). A stop at the window's very edge passes this: see `onsets`.
        let energy = |from: isize, to: isize| {
            let clamp = |k: isize| k.clamp(0, samples.len() as isize) as usize;
            squares[clamp(to)] - squares[clamp(from)]
        };
        let half = (n / 2) as isize;
        let falling = energy(centre, centre + half) < FALLING * energy(centre - half, centre);
        flux.push(if t >= 2 && !falling { rise } else { 0.0 });
        history[t % 2] = now;
    }
    flux
}

/// The onsets of `samples` at `rate_hz`, s from the first sample (see the module documentation).
pub fn onsets(samples: &[f32], rate_hz: f64) -> Vec<f64> {
    let flux = spectral_flux(samples, rate_hz);
    // The hop is a whole number of samples: its own length, not ONSET_HOP_S, times the frames.
    let peaks = pick_peaks(&flux, flux_hop(rate_hz) as f64 / rate_hz, -FLUX_LEAD_S);
    // A sound that stops just past a frame's newest edge splatters it before the frame's own
    // energy has fallen: the sound after the peak, against before it, tells.
    let energy = |from_s: f64, to_s: f64| -> f64 {
        let index = |t: f64| ((t * rate_hz).round().max(0.0) as usize).min(samples.len());
        samples[index(from_s)..index(to_s)]
            .iter()
            .map(|&x| f64::from(x) * f64::from(x))
            .sum()
    };
    peaks
        .into_iter()
        .filter(|&t| energy(t, t + ENDING_S) >= ENDED * energy(t - ENDING_S, t))
        .collect()
}

/// The samples between two frames of [`spectral_flux`].
fn flux_hop(rate_hz: f64) -> usize {
    ((ONSET_HOP_S * rate_hz).round() as usize).max(1)
}

/// The peaks of a detection function sampled every `hop_s`, as times (each less `lead_s`).
fn pick_peaks(function: &[f64], hop_s: f64, lead_s: f64) -> Vec<f64> {
    if function.is_empty() {
        return Vec::new();
    }
    let mut sorted = function.to_vec();
    sorted.sort_by(f64::total_cmp);
    // The flux's scale: its 95th percentile, but not below a twentieth of its largest value
    // (in a clean recording most frames have no flux at all, and their rounding noise must
    // not count as onsets).
    let largest = sorted[sorted.len() - 1];
    let scale = sorted[(sorted.len() * 95 / 100).min(sorted.len() - 1)]
        .max(0.05 * largest)
        .max(1e-9);
    let half = ((PEAK_S / hop_s).round() as usize).max(1);
    let back = ((MEAN_S / hop_s).round() as usize).max(1);
    let gap = (MIN_GAP_S / hop_s).round() as usize;
    let mut out = Vec::new();
    let mut last: Option<usize> = None;
    for t in 0..function.len() {
        let v = function[t];
        let from = t.saturating_sub(half);
        let to = (t + half + 1).min(function.len());
        let is_max =
            function[from..to].iter().all(|&w| w <= v) && function[from..t].iter().all(|&w| w < v);
        if !is_max {
            continue;
        }
        let start = t.saturating_sub(back);
        let mean = if start < t {
            function[start..t].iter().sum::<f64>() / (t - start) as f64
        } else {
            0.0
        };
        if v < mean + DELTA * scale || v < 0.5 * DELTA * scale {
            continue;
        }
        if last.is_some_and(|l| t - l < gap) {
            continue;
        }
        last = Some(t);
        out.push((t as f64 * hop_s - lead_s).max(0.0));
    }
    out
}

/// The flux onsets, and the note changes of a pitch track (`(time_s, hz)`, 0 Hz unvoiced) by at
/// least `min_cents` that hold for `hold_s`, where no onset is within [`MATCH_WINDOW_S`]; sorted.
pub fn note_changes(onsets: &[f64], track: &[(f64, f64)], min_cents: f64, hold_s: f64) -> Vec<f64> {
    let mut out = onsets.to_vec();
    let cents = |a: f64, b: f64| 1200.0 * (a / b).log2();
    let mut settled: Option<f64> = None;
    for (i, &(t, hz)) in track.iter().enumerate() {
        if hz <= 0.0 {
            continue;
        }
        let Some(before) = settled else {
            settled = Some(hz);
            continue;
        };
        if cents(hz, before).abs() < min_cents {
            continue;
        }
        // It must stay near the new pitch for hold_s.
        let held = track[i..]
            .iter()
            .take_while(|(u, _)| *u <= t + hold_s)
            .all(|&(_, h)| h > 0.0 && cents(h, hz).abs() < min_cents / 2.0);
        if held {
            settled = Some(hz);
            // A glide into a note overshoots and settles (a servo's step response): within
            // GLIDE_SETTLE_S of an onset or change the pitch is still arriving, not changing.
            let arriving = onsets
                .iter()
                .chain(&out[onsets.len()..])
                .any(|&o| o <= t + MATCH_WINDOW_S && t - o <= GLIDE_SETTLE_S);
            if !arriving {
                out.push(t);
            }
        }
    }
    out.sort_by(f64::total_cmp);
    out
}

/// How a list of detected onsets compares with the true ones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnsetScores {
    pub precision: f64,
    pub recall: f64,
    pub f_measure: f64,
    pub matched: usize,
    pub detected: usize,
    pub truth: usize,
}

/// Detections matched one to one with the truth within ±`window_s` (closest pairs first).
pub fn score_onsets(detected: &[f64], truth: &[f64], window_s: f64) -> OnsetScores {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, d) in detected.iter().enumerate() {
        for (j, t) in truth.iter().enumerate() {
            let distance = (d - t).abs();
            if distance <= window_s {
                pairs.push((distance, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut used_detected = vec![false; detected.len()];
    let mut used_truth = vec![false; truth.len()];
    let mut matched = 0;
    for (_, i, j) in pairs {
        if !used_detected[i] && !used_truth[j] {
            used_detected[i] = true;
            used_truth[j] = true;
            matched += 1;
        }
    }
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    let precision = ratio(matched, detected.len());
    let recall = ratio(matched, truth.len());
    let f_measure = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    OnsetScores {
        precision,
        recall,
        f_measure,
        matched,
        detected: detected.len(),
        truth: truth.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scoring_matches_one_to_one_within_the_window() {
        let s = score_onsets(&[0.10, 0.12, 0.50, 0.90], &[0.11, 0.52, 1.5], 0.05);
        assert_eq!((s.matched, s.detected, s.truth), (2, 4, 3));
        assert!((s.precision - 0.5).abs() < 1e-12);
        assert!((s.recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.f_measure - 4.0 / 7.0).abs() < 1e-12);
        assert_eq!(score_onsets(&[], &[1.0], 0.05).f_measure, 0.0);
    }

    #[test]
    fn a_tone_struck_twice_has_two_onsets_and_silence_none() {
        let rate = 44_100.0;
        let tone = |i: usize| (std::f64::consts::TAU * 330.0 * i as f64 / rate).sin() * 0.3;
        let samples: Vec<f32> = (0..(1.5 * rate) as usize)
            .map(|i| {
                let t = i as f64 / rate;
                let on = (0.2..0.6).contains(&t) || (0.8..1.2).contains(&t);
                if on { tone(i) as f32 } else { 0.0 }
            })
            .collect();
        let found = onsets(&samples, rate);
        let s = score_onsets(&found, &[0.2, 0.8], MATCH_WINDOW_S);
        assert_eq!(s.f_measure, 1.0, "{found:?}");
        assert!(onsets(&vec![0.0; 44_100], rate).is_empty());
    }

    #[test]
    fn a_slurred_change_is_a_note_change() {
        let track: Vec<(f64, f64)> = (0..100)
            .map(|k| (k as f64 * 0.01, if k < 50 { 262.0 } else { 294.0 }))
            .collect();
        assert_eq!(note_changes(&[0.0], &track, 50.0, 0.05), vec![0.0, 0.5]);
        // Already an onset there: not counted twice.
        assert_eq!(
            note_changes(&[0.0, 0.49], &track, 50.0, 0.05),
            vec![0.0, 0.49]
        );
    }
}
