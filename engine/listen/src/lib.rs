//! A streaming fundamental-frequency (f0) detector for monophonic instrument audio, tuned for
//! the otamatone: what `servoscore play` hears, what the calibration loop listens to, and what
//! `servoscore pitch FILE.wav` prints.
//!
//! # The algorithm, step by step
//!
//! Each call to [`PitchDetector::estimate`] analyses one frame of [`DetectorSettings::window`]
//! samples:
//!
//! 1. **Mean removal and pre-filter.** The frame's mean is removed, then a second-order
//!    Butterworth low-pass ([`DetectorSettings::lowpass_hz`], 3 kHz for the otamatone) runs over
//!    it. An instrument's energy sits in its first few harmonics while white noise (a microphone,
//!    a fan) spreads evenly up to Nyquist, so the low-pass removes most of the noise and little
//!    of the tone: at 44.1 kHz a 3 kHz cut-off keeps about 15 % of white noise's power (+8 dB of
//!    signal-to-noise ratio). The filter starts from rest, so its first
//!    [`warmup`](PitchDetector::warmup) samples (until the start-up transient has decayed to
//!    10⁻³) are dropped; a filter is linear and time-invariant, so it leaves the period alone.
//! 2. **The difference function through the FFT.** On the remaining `L` samples `y`, McLeod's
//!    normalised square difference function is `n(τ) = 1 − d(τ)/m(τ) = 2 r(τ)/m(τ)` with the
//!    difference function `d(τ) = Σ_{j<L−τ} (y_j − y_{j+τ})²`, the autocorrelation
//!    `r(τ) = Σ_{j<L−τ} y_j y_{j+τ}` and `m(τ) = Σ_{j<L−τ} y_j² + y_{j+τ}²`. `r` comes from one
//!    real FFT of the zero-padded frame, its power spectrum and one inverse FFT (Wiener–Khinchin;
//!    the FFT length is a power of two ≥ `L + τ_max + 1`, so no lag wraps around), `m` from a
//!    running sum of `y²`. Every pair `(y_j, y_{j+τ})` is used, so the comparison is centred on
//!    the frame whatever the lag (a fixed-window YIN describes older audio at short lags), and the
//!    shortest lags, the high notes, are compared over almost the whole frame. This search runs
//!    on every other filtered sample when the pre-filter allows (at 44.1 kHz: a 512-point FFT
//!    instead of 1024), since nothing above 11 kHz is left to alias; step 5 returns to the full
//!    rate.
//! 3. **Key maxima and the period.** `n` is 1 at lag 0 and near 1 at every multiple of the
//!    period. After its first falling zero crossing, each positive lobe's highest point inside
//!    the lag range is a *key maximum*. The period is the **first** key maximum that reaches
//!    [`key_max_fraction`](DetectorSettings::key_max_fraction) (0.9) of the highest one
//!    (McLeod & Wyvill 2005): multiples of the period (sub-harmonics, the octave-down error)
//!    score about as high as the period itself, so the rule takes the shortest; half the period
//!    (the octave-up error) scores only `(P_even − P_odd)/P`, far below, unless the odd
//!    harmonics are nearly absent. A weak or missing fundamental does not matter: `n` measures
//!    the waveform's repetition, not the power at `f0`. This is where a plain autocorrelation
//!    peak picker goes wrong: without the normalisation its shorter lags sum more pairs, so with
//!    a weak fundamental its highest peak is often the octave.
//!
//!    The check the other way: when a key maximum *below* the lag range, at about half or a
//!    third of the chosen lag, scores at least 0.97 of it, the sound's own period is that shorter
//!    one and the chosen lag only its multiple; the frame's pitch is above the range, and it is
//!    unvoiced rather than reported an octave (or a twelfth) low. A tone with a strong second
//!    harmonic scores well below that at half its period, so it is not affected.
//! 4. **Streaming octave protection.** In noise the first key maximum can fall just short of the
//!    0.9 line, which would make this frame an octave (or a twelfth) low. When the previous frame
//!    was voiced and a key maximum within ±2 semitones of its pitch reaches
//!    [`track_fraction`](DetectorSettings::track_fraction) of the highest, at a *shorter* lag than
//!    the rule chose, that one is taken instead. The pull only ever goes towards shorter lags, so
//!    an octave-down mistake cannot lock in (its multiples always score as high as it does).
//! 5. **Sub-sample lag.** The coarse key maximum, refined by a parabola, is carried to the
//!    full rate; there the NSDF is computed *directly* (three dot products) at that lag and its
//!    two neighbours, climbed to the local maximum if the coarse one was a sample off, and a
//!    parabola through the three gives the lag to a small fraction of a sample (one sample of
//!    lag is 6 cents at 150 Hz, 47 cents at 1200 Hz). For one harmonic at `ω` rad/sample the
//!    parabola's bias is at most `0.016 ω²` samples, under 0.004 samples below the 3 kHz
//!    cut-off: < 0.2 cent at 1300 Hz, less lower down; the steady-tone tests measure
//!    0.06 cent (sine) to 0.14 cent (sawtooth) at worst, mostly from the window's edges. The
//!    parabola's peak value is the frame's **clarity**, the [`Estimate::confidence`] (0..1,
//!    1 = perfectly periodic).
//! 6. **Voicing.** A frame is voiced when (a) its filtered RMS level reaches
//!    [`min_rms`](DetectorSettings::min_rms), (b) its clarity reaches
//!    [`voicing_threshold`](DetectorSettings::voicing_threshold), or the lower
//!    [`voicing_hold`](DetectorSettings::voicing_hold) when the previous frame was voiced
//!    (hysteresis), and (c) the sound is there at the frame's centre: the energy of one period
//!    around the centre reaches [`centre_level`](DetectorSettings::centre_level)² of the louder of
//!    the first and last periods of the frame. Without (c) a frame whose window has just caught
//!    a note's first (or last) few milliseconds would already (or still) call it voiced, since a
//!    part-filled window is still perfectly periodic where it has sound.
//!
//! The estimate describes the middle of the analysed samples, `warmup/2` samples (a quarter of
//! a millisecond at 44.1 kHz) after the middle of the frame.
//!
//! # Window length
//!
//! The longest lag searched is `τ_max = ⌈rate/min_hz⌉`; the analysed part must hold two such
//! periods (one compared with the next), plus the lag for the interpolation and the pre-filter's
//! warm-up: [`DetectorSettings::for_range`] takes exactly that, 14.9 ms at 44.1 kHz for
//! 140–1300 Hz ([`DetectorSettings::otamatone`]). Searching near a known pitch
//! ([`DetectorSettings::around`], [`PitchDetector::estimate_near`]) removes the octave candidates
//! outright, and `around` also shortens the window: 9.7 ms for ±300 cents around C4.
//!
//! # No allocation per estimate
//!
//! Every buffer (the frame, the filtered signal, its running energy, the FFT input, spectrum,
//! output and scratch, the NSDF and the key-maximum list) is made in [`PitchDetector::new`] and
//! only overwritten afterwards; the FFT plans run with the scratch buffers made for them. The
//! test `estimate_does_not_reallocate` checks every buffer's address and capacity before and
//! after estimates.
//!
//! # The labelled set
//!
//! [`labelled`] synthesises otamatone-like test signals with their ground truth every 10 ms and
//! scores a detector on them; `engine/listen/benches/pitch.rs` prints the table (see
//! `docs/pitch-detection.md`).

pub mod front_end;
#[cfg(any(test, feature = "labelled"))]
pub mod labelled;
pub mod onset;

#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::fmt;
use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

/// The pre-filter's start-up transient is considered gone when it has decayed to this fraction.
const WARMUP_DECAY: f64 = 1e-3;
/// At most this many key maxima are considered per frame (more lobes than this in the lag range
/// only happen in noise; the rest are ignored).
const MAX_KEY_MAXIMA: usize = 128;
/// The previous pitch pulls a key maximum within this many cents of it (streaming protection).
const TRACK_CENTS: f64 = 200.0;
/// A key maximum at half or a third of the chosen lag, below the searched range, scoring at
/// least this fraction of the chosen one, means the sound's period is that shorter one: the
/// pitch is above the range, not at the chosen sub-harmonic.
const ABOVE_RANGE_FRACTION: f64 = 0.97;
/// The otamatone's default search range, Hz. The nominal instrument plays D3–D6 (146.8–1174.7
/// Hz); the simulated one 142–1157 Hz, and an uncalibrated robot plays up to ~60 cents off:
/// [`DetectorSettings::for_instrument`] of D3–D6.
pub const OTAMATONE_RANGE_HZ: (f64, f64) = (140.0, 1300.0);
/// The ranges of instrument families a recording may hold (their fundamentals, lowest to
/// highest written note, Hz), for [`DetectorSettings::for_instrument`]: `servoscore pitch
/// --instrument NAME`. Standard ranges; an instrument's own extremes may reach past them, which
/// `--min-hz` and `--max-hz` cover.
pub const INSTRUMENT_FAMILIES: &[(&str, f64, f64, &str)] = &[
    (
        "otamatone",
        146.83,
        1174.66,
        "D3–D6, the built-in nominal instrument",
    ),
    ("voice", 82.41, 1046.50, "E2–C6, bass to soprano"),
    ("violin", 196.00, 2637.02, "G3–E7"),
    ("viola", 130.81, 1396.91, "C3–F6"),
    ("cello", 65.41, 987.77, "C2–B5"),
    ("double-bass", 41.20, 392.00, "E1–G4"),
    ("flute", 261.63, 2093.00, "C4–C7"),
    ("oboe", 233.08, 1760.00, "B♭3–A6"),
    ("clarinet", 146.83, 1568.0, "D3–G6 (B♭ clarinet, sounding)"),
    ("bassoon", 58.27, 622.25, "B♭1–E♭5"),
    (
        "saxophone",
        103.83,
        880.00,
        "A♭2–A5 (tenor and alto, sounding)",
    ),
    ("trumpet", 164.81, 1046.50, "E3–C6 (B♭ trumpet, sounding)"),
];

/// An instrument family of [`INSTRUMENT_FAMILIES`] by name: its lowest and highest
/// fundamentals, Hz.
pub fn instrument_family(name: &str) -> Option<(f64, f64)> {
    INSTRUMENT_FAMILIES
        .iter()
        .find(|(n, ..)| n.eq_ignore_ascii_case(name))
        .map(|&(_, low, high, _)| (low, high))
}

/// How far beyond an instrument's range the detector searches, cents: an uncalibrated robot
/// plays up to ~60 cents off ([`DetectorSettings::for_instrument`]).
pub const INSTRUMENT_MARGIN_CENTS: f64 = 60.0;
/// The default pre-filter cut-off, Hz (raised to twice `max_hz` for higher ranges).
pub const DEFAULT_LOWPASS_HZ: f64 = 3000.0;

/// What a detector is set up to do. Every field is public so that a calibration can record and
/// replay it ([`describe`](Self::describe)); [`PitchDetector::new`] checks them.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorSettings {
    /// Sample rate of the frames, Hz.
    pub rate_hz: f64,
    /// Lowest fundamental searched, Hz (the longest lag, `⌈rate/min_hz⌉`).
    pub min_hz: f64,
    /// Highest fundamental searched, Hz (the shortest lag, `⌊rate/max_hz⌋`).
    pub max_hz: f64,
    /// Samples per analysis frame, pre-filter warm-up included.
    pub window: usize,
    /// Cut-off of the second-order Butterworth low-pass run before the analysis, Hz; 0 = none.
    /// Must be above `max_hz` and below 0.45 × the rate.
    pub lowpass_hz: f64,
    /// A frame becomes voiced when its clarity reaches this (0..1).
    pub voicing_threshold: f64,
    /// A frame stays voiced, after a voiced one, while its clarity reaches this (hysteresis;
    /// at most `voicing_threshold`).
    pub voicing_hold: f64,
    /// Frames whose filtered RMS level (full scale = 1) is below this are unvoiced.
    pub min_rms: f64,
    /// The sound at the frame's centre, as an RMS level over one period, must reach this
    /// fraction of the louder of the frame's first and last periods (0..1; 0 = no check).
    pub centre_level: f64,
    /// The period is the first key maximum reaching this fraction of the highest (0..1].
    pub key_max_fraction: f64,
    /// After a voiced frame, a key maximum near its pitch at a shorter lag is taken when it
    /// reaches this fraction of the highest (0..1]; 1 = no streaming protection.
    pub track_fraction: f64,
}

impl DetectorSettings {
    /// Settings for `min_hz..max_hz` at `rate_hz` with the shortest window that meets the
    /// targets: the pre-filter's warm-up plus two periods of `min_hz` (one compared with the
    /// next) plus the two lags the interpolation needs. The pre-filter cuts at 3 kHz, or at
    /// twice `max_hz` if that is higher, and is left out when the rate is too low for it.
    ///
    /// Nothing is checked here; [`PitchDetector::new`] says what is wrong with impossible values.
    pub fn for_range(rate_hz: f64, min_hz: f64, max_hz: f64) -> DetectorSettings {
        let mut lowpass_hz = DEFAULT_LOWPASS_HZ.max(2.0 * max_hz);
        if lowpass_hz.is_nan() || lowpass_hz >= 0.45 * rate_hz {
            lowpass_hz = 0.0;
        }
        let mut settings = DetectorSettings {
            rate_hz,
            min_hz,
            max_hz,
            window: 0,
            lowpass_hz,
            voicing_threshold: 0.6,
            voicing_hold: 0.45,
            min_rms: 1e-3,
            centre_level: 0.3,
            key_max_fraction: 0.9,
            track_fraction: 0.75,
        };
        settings.window = settings.shortest_window().unwrap_or(0);
        settings
    }

    /// Settings for an instrument that plays `min_hz`…`max_hz` (its pitch map's range): that
    /// range widened by [`INSTRUMENT_MARGIN_CENTS`] either way, rounded out to 10 Hz below and
    /// 100 Hz above (round figures: the window follows the lowest pitch, and a few Hz more
    /// range change nothing a listener hears). For the otamatone's D3–D6 this is
    /// [`OTAMATONE_RANGE_HZ`].
    pub fn for_instrument(rate_hz: f64, min_hz: f64, max_hz: f64) -> DetectorSettings {
        let margin = 2f64.powf(INSTRUMENT_MARGIN_CENTS / 1200.0);
        let low = (min_hz / margin / 10.0).floor() * 10.0;
        let high = (max_hz * margin / 100.0).ceil() * 100.0;
        Self::for_range(rate_hz, low, high)
    }

    /// The default for the otamatone: 140–1300 Hz ([`OTAMATONE_RANGE_HZ`]: D3–D6 with a margin
    /// for an instrument or a robot that plays flat or sharp), 655 samples (14.9 ms) at 44.1 kHz.
    pub fn otamatone(rate_hz: f64) -> DetectorSettings {
        Self::for_range(rate_hz, OTAMATONE_RANGE_HZ.0, OTAMATONE_RANGE_HZ.1)
    }

    /// Settings for a search narrowed to ±`cents` around `expected_hz`, with the shorter window
    /// that range needs (427 samples, 9.7 ms, for ±300 cents around C4 at 44.1 kHz). Within less
    /// than an octave either way there is no octave candidate left to confuse.
    pub fn around(rate_hz: f64, expected_hz: f64, cents: f64) -> DetectorSettings {
        let ratio = 2f64.powf(cents.abs() / 1200.0);
        Self::for_range(rate_hz, expected_hz / ratio, expected_hz * ratio)
    }

    /// Name → value pairs describing the settings, for a calibration file to record; also the
    /// derived figures (`window_ms`, `warmup_samples`, `lag_min`, `lag_max`) when the settings are
    /// valid.
    pub fn describe(&self) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        let mut put = |k: &str, v: f64| {
            out.insert(k.to_string(), v);
        };
        put("rate_hz", self.rate_hz);
        put("min_hz", self.min_hz);
        put("max_hz", self.max_hz);
        put("window", self.window as f64);
        put("window_ms", self.window as f64 * 1000.0 / self.rate_hz);
        put("lowpass_hz", self.lowpass_hz);
        put("voicing_threshold", self.voicing_threshold);
        put("voicing_hold", self.voicing_hold);
        put("min_rms", self.min_rms);
        put("centre_level", self.centre_level);
        put("key_max_fraction", self.key_max_fraction);
        put("track_fraction", self.track_fraction);
        if let Ok(lags) = self.lags() {
            put("warmup_samples", lags.warmup as f64);
            put("lag_min", lags.lo as f64);
            put("lag_max", lags.hi as f64);
        }
        out
    }

    /// The shortest window for these settings' range and pre-filter, or why there is none.
    pub fn shortest_window(&self) -> Result<usize, DetectorError> {
        let lags = self.lags()?;
        Ok(lags.warmup + 2 * (lags.hi + 1))
    }

    /// Checks everything but the window and derives the lag range and the warm-up.
    fn lags(&self) -> Result<Lags, DetectorError> {
        let rate = self.rate_hz;
        if !(rate.is_finite() && rate > 0.0) {
            return Err(DetectorError::Rate { rate_hz: rate });
        }
        let (min_hz, max_hz) = (self.min_hz, self.max_hz);
        if !(min_hz.is_finite() && max_hz.is_finite() && min_hz > 0.0 && max_hz > min_hz) {
            return Err(DetectorError::Range { min_hz, max_hz });
        }
        let lo = (rate / max_hz).floor();
        if lo < 2.0 {
            return Err(DetectorError::TooHigh {
                max_hz,
                rate_hz: rate,
                limit_hz: rate / 2.0,
            });
        }
        let hi = (rate / min_hz).ceil();
        if hi > (1u64 << 24) as f64 {
            return Err(DetectorError::TooLow {
                min_hz,
                rate_hz: rate,
            });
        }
        let lowpass = self.lowpass_hz;
        let warmup = if lowpass == 0.0 {
            0
        } else if lowpass.is_finite() && lowpass > max_hz && lowpass < 0.45 * rate {
            let (_, _, _, _, a2) = lowpass_coefficients(lowpass, rate);
            // Complex poles of radius √a2: the transient decays as √a2ⁿ.
            let radius = a2.sqrt();
            (WARMUP_DECAY.ln() / radius.ln()).ceil().max(1.0) as usize
        } else {
            return Err(DetectorError::Lowpass {
                lowpass_hz: lowpass,
                max_hz,
                limit_hz: 0.45 * rate,
            });
        };
        let fraction = |name: &'static str, value: f64, zero_ok: bool| {
            let ok =
                value.is_finite() && value <= 1.0 && (value > 0.0 || (zero_ok && value == 0.0));
            if ok {
                Ok(())
            } else {
                Err(DetectorError::Fraction { name, value })
            }
        };
        fraction("voicing_threshold", self.voicing_threshold, true)?;
        fraction("voicing_hold", self.voicing_hold, true)?;
        fraction("key_max_fraction", self.key_max_fraction, false)?;
        fraction("track_fraction", self.track_fraction, false)?;
        if !(self.centre_level.is_finite() && (0.0..1.0).contains(&self.centre_level)) {
            return Err(DetectorError::Fraction {
                name: "centre_level",
                value: self.centre_level,
            });
        }
        if self.voicing_hold > self.voicing_threshold {
            return Err(DetectorError::Hysteresis {
                hold: self.voicing_hold,
                threshold: self.voicing_threshold,
            });
        }
        if !(self.min_rms.is_finite() && self.min_rms >= 0.0) {
            return Err(DetectorError::MinRms {
                min_rms: self.min_rms,
            });
        }
        Ok(Lags {
            lo: lo as usize,
            hi: hi as usize,
            warmup,
        })
    }
}

/// Derived from valid settings.
#[derive(Debug, Clone, Copy)]
struct Lags {
    /// Shortest lag searched, ⌊rate/max_hz⌋ ≥ 2.
    lo: usize,
    /// Longest lag searched, ⌈rate/min_hz⌉.
    hi: usize,
    /// Samples dropped at the frame's start while the pre-filter settles.
    warmup: usize,
}

/// RBJ-cookbook Butterworth (Q = 1/√2) low-pass → (b0, b1, b2, a1, a2), normalised by a0.
fn lowpass_coefficients(cutoff_hz: f64, rate_hz: f64) -> (f64, f64, f64, f64, f64) {
    let w0 = std::f64::consts::TAU * cutoff_hz / rate_hz;
    let (sin, cos) = w0.sin_cos();
    let alpha = sin / std::f64::consts::SQRT_2;
    let a0 = 1.0 + alpha;
    let b0 = (1.0 - cos) / 2.0 / a0;
    (b0, 2.0 * b0, b0, -2.0 * cos / a0, (1.0 - alpha) / a0)
}

/// Settings a detector cannot work with, or a pitch track that cannot be made; each message
/// says what to change.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectorError {
    #[error("the sample rate must be a positive number of Hz, got {rate_hz}")]
    Rate { rate_hz: f64 },
    #[error(
        "the pitch range must satisfy 0 < min_hz < max_hz, got {min_hz} Hz to {max_hz} Hz; give a lowest and a highest pitch in Hz, lowest first"
    )]
    Range { min_hz: f64, max_hz: f64 },
    #[error(
        "max_hz {max_hz} Hz is too high for a {rate_hz} Hz signal: the period must be at least 2 samples; lower max_hz below {limit_hz} Hz"
    )]
    TooHigh {
        max_hz: f64,
        rate_hz: f64,
        limit_hz: f64,
    },
    #[error(
        "min_hz {min_hz} Hz is too low for a {rate_hz} Hz signal: its period would be over 16 million samples; raise min_hz"
    )]
    TooLow { min_hz: f64, rate_hz: f64 },
    #[error(
        "lowpass_hz {lowpass_hz} Hz must be 0 (no pre-filter) or above max_hz ({max_hz} Hz) and below {limit_hz} Hz (0.45 × the rate)"
    )]
    Lowpass {
        lowpass_hz: f64,
        max_hz: f64,
        limit_hz: f64,
    },
    #[error(
        "a window of {window} samples is too short for min_hz {min_hz} Hz at {rate_hz} Hz: it must hold the pre-filter's {warmup}-sample warm-up and two periods of min_hz, {needed} samples in all; use a window of at least {needed} samples (DetectorSettings::for_range picks it) or raise min_hz"
    )]
    WindowTooShort {
        window: usize,
        needed: usize,
        warmup: usize,
        min_hz: f64,
        rate_hz: f64,
    },
    #[error(
        "a window of {window} samples is too long; use at most {limit} samples (a few periods of min_hz are enough)"
    )]
    WindowTooLong { window: usize, limit: usize },
    #[error("{name} must be a fraction in 0..1, got {value}")]
    Fraction { name: &'static str, value: f64 },
    #[error(
        "voicing_hold ({hold}) must not exceed voicing_threshold ({threshold}): it is the lower level that keeps a voiced note voiced"
    )]
    Hysteresis { hold: f64, threshold: f64 },
    #[error("min_rms must be a level ≥ 0 (full scale = 1), got {min_rms}")]
    MinRms { min_rms: f64 },
    #[error(
        "the settings are for {settings_hz} Hz audio but the signal is at {signal_hz} Hz; make them for the signal's rate (e.g. DetectorSettings::otamatone({signal_hz}))"
    )]
    RateMismatch { settings_hz: f64, signal_hz: f64 },
    #[error(
        "the time between pitch estimates must be at least one sample ({min_s} s at this rate), got {hop_s} s"
    )]
    Hop { hop_s: f64, min_s: f64 },
}

/// The longest window accepted (2^22 samples, 95 s at 44.1 kHz).
const MAX_WINDOW: usize = 1 << 22;

/// One frame's estimate.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// Fundamental frequency, Hz; 0 when the frame is unvoiced.
    pub hz: f64,
    /// The frame's clarity, 0..1: the NSDF's value at the chosen period (1 = perfectly
    /// periodic); also given for unvoiced frames that had a candidate, 0 for silence.
    pub confidence: f64,
    /// The best period found, as Hz, even when the frame is judged unvoiced (0 when there was
    /// none: silence, or no key maximum in range). Equal to `hz` for voiced frames. This is the
    /// "pitch guess" that raw pitch accuracy scores (mir_eval's convention).
    pub candidate_hz: f64,
}

impl Estimate {
    /// Whether the frame is voiced (a pitch was heard).
    pub fn voiced(&self) -> bool {
        self.hz > 0.0
    }
}

/// One pitch estimate of a [`pitch_track`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchEstimate {
    /// Centre of the analysis window, in seconds from the start of the signal.
    pub time_s: f64,
    /// Fundamental frequency in Hz; 0 when the frame is unvoiced (silent, noisy or out of range).
    pub hz: f64,
    /// How periodic the frame is: the NSDF value at the chosen peak, 0..1 (1 = perfectly periodic).
    pub confidence: f64,
}

/// The streaming f0 detector (see the [module documentation](self) for the algorithm).
///
/// Keeps between calls only the last frame's pitch when it was voiced (for the voicing
/// hysteresis and the octave protection); [`reset`](Self::reset) forgets it.
pub struct PitchDetector {
    settings: DetectorSettings,
    lags: Lags,
    /// Samples analysed after the warm-up, `window − warmup`.
    len: usize,
    /// Decimation of the coarse search (1 or 2): every `step`-th filtered sample.
    step: usize,
    /// Samples in the coarse search, `len / step`.
    coarse_len: usize,
    /// The frame index the estimate describes (middle of the analysed part, less the
    /// pre-filter's group delay).
    centre: usize,
    /// Low-pass coefficients (b0, b1, b2, a1, a2); `None` without a pre-filter.
    lowpass: Option<(f64, f64, f64, f64, f64)>,
    forward: Arc<dyn RealToComplex<f64>>,
    inverse: Arc<dyn ComplexToReal<f64>>,
    /// The frame as f64, mean removed, then filtered in place.
    frame: Vec<f64>,
    /// `cum[i] = Σ_{k<i} z_k²` over the coarse samples `z` (coarse_len + 1).
    cum: Vec<f64>,
    /// FFT input: the coarse samples, zero-padded to the FFT length.
    padded: Vec<f64>,
    spectrum: Vec<Complex<f64>>,
    /// Inverse FFT output: FFT length × r(τ) of the coarse samples.
    acf: Vec<f64>,
    scratch_forward: Vec<Complex<f64>>,
    scratch_inverse: Vec<Complex<f64>>,
    /// Coarse NSDF for coarse lags 0..=hi/step + 1.
    nsdf: Vec<f64>,
    /// Key maxima of the current frame: (coarse lag, value).
    keys: Vec<(usize, f64)>,
    /// The last frame's pitch when it was voiced, else 0.
    previous_hz: f64,
}

impl fmt::Debug for PitchDetector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PitchDetector")
            .field("settings", &self.settings)
            .field("lag_min", &self.lags.lo)
            .field("lag_max", &self.lags.hi)
            .field("warmup", &self.lags.warmup)
            .field("step", &self.step)
            .field("fft_len", &self.padded.len())
            .field("previous_hz", &self.previous_hz)
            .finish_non_exhaustive()
    }
}

impl PitchDetector {
    /// A detector with these settings; every buffer it needs is made here.
    ///
    /// Errors say what to change: a rate or range that is not positive and finite, `max_hz` too
    /// close to Nyquist, a pre-filter cut-off at or below `max_hz`, fractions outside 0..1, or a
    /// window too short for two periods of `min_hz` after the pre-filter's warm-up.
    pub fn new(settings: DetectorSettings) -> Result<PitchDetector, DetectorError> {
        let lags = settings.lags()?;
        let needed = lags.warmup + 2 * (lags.hi + 1);
        let window = settings.window;
        if window > MAX_WINDOW {
            return Err(DetectorError::WindowTooLong {
                window,
                limit: MAX_WINDOW,
            });
        }
        if window < needed {
            return Err(DetectorError::WindowTooShort {
                window,
                needed,
                warmup: lags.warmup,
                min_hz: settings.min_hz,
                rate_hz: settings.rate_hz,
            });
        }
        let len = window - lags.warmup;
        // The coarse search may take every other filtered sample when the pre-filter leaves
        // nothing worth mentioning above the halved Nyquist frequency (≥ 20 dB down there) and
        // the shortest period is still ≥ 4 coarse samples.
        let halved_nyquist = settings.rate_hz / 4.0;
        let step = if settings.lowpass_hz > 0.0
            && halved_nyquist >= 3.0 * settings.lowpass_hz
            && lags.lo >= 8
        {
            2
        } else {
            1
        };
        let coarse_len = len / step;
        let coarse_hi = lags.hi.div_ceil(step);
        let fft_len = (coarse_len + coarse_hi + 2).next_power_of_two();
        let mut planner = RealFftPlanner::<f64>::new();
        let forward = planner.plan_fft_forward(fft_len);
        let inverse = planner.plan_fft_inverse(fft_len);
        let lowpass = (settings.lowpass_hz > 0.0)
            .then(|| lowpass_coefficients(settings.lowpass_hz, settings.rate_hz));
        // A 2nd-order Butterworth low-pass delays its pass band by about √2 / ω_c.
        let delay = if settings.lowpass_hz > 0.0 {
            std::f64::consts::SQRT_2 * settings.rate_hz
                / (std::f64::consts::TAU * settings.lowpass_hz)
        } else {
            0.0
        };
        let centre = (lags.warmup as f64 + (len as f64 - 1.0) / 2.0 - delay)
            .round()
            .clamp(0.0, (window - 1) as f64) as usize;
        Ok(PitchDetector {
            lags,
            len,
            step,
            coarse_len,
            centre,
            lowpass,
            frame: vec![0.0; window],
            cum: vec![0.0; coarse_len + 1],
            padded: forward.make_input_vec(),
            spectrum: forward.make_output_vec(),
            acf: inverse.make_output_vec(),
            scratch_forward: forward.make_scratch_vec(),
            scratch_inverse: inverse.make_scratch_vec(),
            nsdf: vec![0.0; coarse_hi + 2],
            keys: Vec::with_capacity(MAX_KEY_MAXIMA),
            previous_hz: 0.0,
            forward,
            inverse,
            settings,
        })
    }

    /// The settings this detector was made with.
    pub fn settings(&self) -> &DetectorSettings {
        &self.settings
    }

    /// Samples per frame.
    pub fn window(&self) -> usize {
        self.settings.window
    }

    /// Samples dropped at the start of each frame while the pre-filter settles.
    pub fn warmup(&self) -> usize {
        self.lags.warmup
    }

    /// The lags searched, samples: `⌊rate/max_hz⌋..=⌈rate/min_hz⌉`.
    pub fn lag_range(&self) -> (usize, usize) {
        (self.lags.lo, self.lags.hi)
    }

    /// The index within a frame of the sample whose instant an estimate describes: the middle
    /// of the analysed samples, less the pre-filter's delay (8 samples after the frame's middle
    /// with the otamatone settings). [`pitch_track`] places its frames so.
    pub fn centre(&self) -> usize {
        self.centre
    }

    /// Forget the streaming state (between unrelated signals).
    pub fn reset(&mut self) {
        self.previous_hz = 0.0;
    }

    /// One estimate from `frame` (exactly `window` samples; a shorter one is zero-padded at its
    /// end, a longer one cut to its first `window` samples).
    pub fn estimate(&mut self, frame: &[f32]) -> Estimate {
        let (lo, hi) = (self.lags.lo, self.lags.hi);
        self.analyse(frame, lo, hi)
    }

    /// Same, with the lag search narrowed to ±`cents` around `expected_hz` (and to the settings'
    /// range). Within less than an octave either way, no octave error is possible; a frame whose
    /// period lies outside the narrowed range is unvoiced.
    pub fn estimate_near(&mut self, frame: &[f32], expected_hz: f64, cents: f64) -> Estimate {
        let rate = self.settings.rate_hz;
        let ratio = 2f64.powf(cents.abs() / 1200.0);
        let lo = (rate / (expected_hz * ratio)).floor();
        let hi = (rate / (expected_hz / ratio)).ceil();
        if !(lo.is_finite() && hi.is_finite() && expected_hz > 0.0) {
            self.previous_hz = 0.0;
            return Estimate::default();
        }
        let lo = (lo.max(0.0) as usize).max(self.lags.lo);
        let hi = hi.min(self.lags.hi as f64) as usize;
        if lo > hi {
            self.previous_hz = 0.0;
            return Estimate::default();
        }
        self.analyse(frame, lo, hi)
    }

    /// The whole analysis of one frame, searching lags `lo..=hi` (within the settings' range).
    fn analyse(&mut self, input: &[f32], lo: usize, hi: usize) -> Estimate {
        let estimate = self.period(input, lo, hi);
        self.previous_hz = estimate.hz;
        estimate
    }

    fn period(&mut self, input: &[f32], lo: usize, hi: usize) -> Estimate {
        let window = self.settings.window;
        let used = input.len().min(window);
        for (dst, &src) in self.frame.iter_mut().zip(&input[..used]) {
            *dst = f64::from(src);
        }
        self.frame[used..].fill(0.0);
        if used > 0 {
            let mean = sum(&self.frame[..used]) / used as f64;
            if !mean.is_finite() {
                return Estimate::default();
            }
            for x in &mut self.frame[..used] {
                *x -= mean;
            }
        }
        if let Some(coefficients) = self.lowpass {
            lowpass_in_place(&mut self.frame, coefficients);
        }
        let len = self.len;
        let y = &self.frame[self.lags.warmup..];
        let energy = dot(y, y);
        let rms = (energy / len as f64).sqrt();
        // Digital silence (or a broken frame) has no candidate at all.
        if !rms.is_finite() || rms < 1e-9 {
            return Estimate::default();
        }

        // The coarse search: r(τ) of every `step`-th sample by Wiener–Khinchin.
        let (step, coarse_len) = (self.step, self.coarse_len);
        let mut total = 0.0;
        self.cum[0] = 0.0;
        for (i, (dst, &v)) in self.padded[..coarse_len]
            .iter_mut()
            .zip(y.iter().step_by(step))
            .enumerate()
        {
            *dst = v;
            total += v * v;
            self.cum[i + 1] = total;
        }
        self.padded[coarse_len..].fill(0.0);
        if self
            .forward
            .process_with_scratch(
                &mut self.padded,
                &mut self.spectrum,
                &mut self.scratch_forward,
            )
            .is_err()
        {
            return Estimate::default();
        }
        for c in &mut self.spectrum {
            *c = Complex::new(c.norm_sqr(), 0.0);
        }
        if self
            .inverse
            .process_with_scratch(&mut self.spectrum, &mut self.acf, &mut self.scratch_inverse)
            .is_err()
        {
            return Estimate::default();
        }
        // n(τ) = 2 r(τ) / m(τ), m(τ) = Σ_{i<n−τ} z_i² + z_{i+τ}².
        let scale = 2.0 / self.padded.len() as f64;
        let floor = total * 1e-12;
        let (coarse_lo, coarse_hi) = (lo / step, hi.div_ceil(step));
        for tau in 0..=coarse_hi + 1 {
            let m = self.cum[coarse_len - tau] + (total - self.cum[tau]);
            self.nsdf[tau] = if m > floor {
                scale * self.acf[tau] / m
            } else {
                0.0
            };
        }
        self.find_key_maxima(coarse_hi);
        let Some(coarse_lag) = self.choose(coarse_lo.max(1)) else {
            return Estimate::default();
        };
        let above = self.above_range(coarse_lag, coarse_lo);
        let n = &self.nsdf;
        let (delta, _) = parabola(n[coarse_lag - 1], n[coarse_lag], n[coarse_lag + 1]);
        let y = &self.frame[self.lags.warmup..];

        // The fine lag: the full-rate NSDF computed directly around the coarse one, climbed to
        // its local maximum, then a parabola through it and its neighbours.
        let mut lag = ((coarse_lag as f64 + delta) * step as f64).round() as usize;
        lag = lag.clamp(lo.max(2), hi);
        let mut values = [
            nsdf_at(y, energy, lag - 1),
            nsdf_at(y, energy, lag),
            nsdf_at(y, energy, lag + 1),
        ];
        for _ in 0..2 * step {
            if values[0] > values[1] && lag > lo.max(2) {
                lag -= 1;
                values = [nsdf_at(y, energy, lag - 1), values[0], values[1]];
            } else if values[2] > values[1] && lag < hi {
                lag += 1;
                values = [values[1], values[2], nsdf_at(y, energy, lag + 1)];
            } else {
                break;
            }
        }
        // Still rising at the range's edge: the period lies outside the range.
        let edge = values[0] > values[1] || values[2] > values[1];
        let (delta, peak) = parabola(values[0], values[1], values[2]);
        let period = lag as f64 + delta;
        let confidence = peak.clamp(0.0, 1.0);
        if !(period.is_finite() && period > 0.0) {
            return Estimate::default();
        }
        let candidate_hz = self.settings.rate_hz / period;
        let unvoiced = Estimate {
            hz: 0.0,
            confidence,
            candidate_hz,
        };

        // Voicing: the pitch in range, level, clarity with hysteresis, and sound at the centre.
        if edge {
            return unvoiced;
        }
        if let Some(shorter) = above {
            let n = &self.nsdf;
            let (d, _) = parabola(n[shorter - 1], n[shorter], n[shorter + 1]);
            return Estimate {
                candidate_hz: self.settings.rate_hz / ((shorter as f64 + d) * step as f64),
                ..unvoiced
            };
        }
        if rms < self.settings.min_rms {
            return unvoiced;
        }
        let threshold = if self.previous_hz > 0.0 {
            self.settings.voicing_hold
        } else {
            self.settings.voicing_threshold
        };
        if confidence < threshold {
            return unvoiced;
        }
        if self.settings.centre_level > 0.0 {
            let p = lag.min(len);
            let energy_from = |from: usize| dot(&y[from..from + p], &y[from..from + p]);
            let first = energy_from(0);
            let last = energy_from(len - p);
            let centre = energy_from((len - p) / 2);
            let level = self.settings.centre_level;
            if centre < level * level * first.max(last) {
                return unvoiced;
            }
        }
        Estimate {
            hz: candidate_hz,
            confidence,
            candidate_hz,
        }
    }

    /// Fills `keys` with the key maxima in coarse lags `1..=hi`: after the NSDF's first falling
    /// zero crossing, the highest point of each positive lobe that is a true local maximum (its
    /// neighbours exist for the refinement: `nsdf` runs to `hi + 1`).
    fn find_key_maxima(&mut self, hi: usize) {
        self.keys.clear();
        let n = &self.nsdf;
        let end = hi + 2;
        let mut i = 1;
        while i < end && n[i] > 0.0 {
            i += 1;
        }
        loop {
            while i < end && n[i] <= 0.0 {
                i += 1;
            }
            if i >= end {
                return;
            }
            let mut best: Option<usize> = None;
            while i < end && n[i] > 0.0 {
                if i <= hi
                    && n[i - 1] <= n[i]
                    && n[i] >= n[i + 1]
                    && best.is_none_or(|b| n[i] > n[b])
                {
                    best = Some(i);
                }
                i += 1;
            }
            if let Some(b) = best {
                if self.keys.len() == MAX_KEY_MAXIMA {
                    return;
                }
                self.keys.push((b, n[b]));
            }
        }
    }

    /// The key maximum at coarse lag `lo` or more taken as the period (see steps 3 and 4 of the
    /// module documentation).
    fn choose(&self, lo: usize) -> Option<usize> {
        let keys = || self.keys.iter().filter(|k| k.0 >= lo);
        let highest = keys().map(|k| k.1).fold(f64::NEG_INFINITY, f64::max);
        if highest.is_nan() || highest <= 0.0 {
            return None;
        }
        let rule = highest * self.settings.key_max_fraction;
        let chosen = keys().find(|k| k.1 >= rule)?.0;
        if self.previous_hz > 0.0 && self.settings.track_fraction < self.settings.key_max_fraction {
            let previous_lag = self.settings.rate_hz / self.previous_hz / self.step as f64;
            let ratio = 2f64.powf(TRACK_CENTS / 1200.0);
            let pull = highest * self.settings.track_fraction;
            if let Some(&(lag, _)) = keys().find(|&&(lag, value)| {
                let lag_f = lag as f64;
                lag < chosen
                    && value >= pull
                    && lag_f > previous_lag / ratio
                    && lag_f < previous_lag * ratio
            }) {
                return Some(lag);
            }
        }
        Some(chosen)
    }

    /// A key maximum below coarse lag `lo` near half or a third of `chosen` that scores nearly
    /// as high ([`ABOVE_RANGE_FRACTION`]): the sound's own period, above the searched range.
    fn above_range(&self, chosen: usize, lo: usize) -> Option<usize> {
        let value = self.nsdf[chosen];
        let c = chosen as f64;
        self.keys.iter().find_map(|&(lag, v)| {
            let l = lag as f64;
            let near = (2..=3).any(|m| (l - c / f64::from(m)).abs() <= 1.0 + 0.03 * c);
            (lag < lo && near && v >= ABOVE_RANGE_FRACTION * value).then_some(lag)
        })
    }

    /// Address and capacity of every buffer, for the no-allocation test.
    #[cfg(test)]
    fn buffers(&self) -> Vec<(usize, usize)> {
        vec![
            (self.frame.as_ptr() as usize, self.frame.capacity()),
            (self.cum.as_ptr() as usize, self.cum.capacity()),
            (self.padded.as_ptr() as usize, self.padded.capacity()),
            (self.spectrum.as_ptr() as usize, self.spectrum.capacity()),
            (self.acf.as_ptr() as usize, self.acf.capacity()),
            (
                self.scratch_forward.as_ptr() as usize,
                self.scratch_forward.capacity(),
            ),
            (
                self.scratch_inverse.as_ptr() as usize,
                self.scratch_inverse.capacity(),
            ),
            (self.nsdf.as_ptr() as usize, self.nsdf.capacity()),
            (self.keys.as_ptr() as usize, self.keys.capacity()),
        ]
    }
}

/// Runs the low-pass over `x` in place (direct form I), from rest.
fn lowpass_in_place(x: &mut [f64], (b0, b1, b2, a1, a2): (f64, f64, f64, f64, f64)) {
    let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
    for v in x.iter_mut() {
        let input = *v;
        let y = (b0 * input + b1 * x1 + b2 * x2 - a2 * y2) - a1 * y1;
        (x2, x1, y2, y1) = (x1, input, y1, y);
        *v = y;
    }
}

/// Vertex of the parabola through `(−1, a)`, `(0, b)`, `(1, c)` → (offset in −½..½, value); no
/// offset when the three points do not bend downwards.
fn parabola(a: f64, b: f64, c: f64) -> (f64, f64) {
    let denom = a - 2.0 * b + c;
    if denom < 0.0 {
        let d = (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
        (d, b - 0.25 * (a - c) * d)
    } else {
        (0.0, b)
    }
}

/// The full-rate NSDF of `y` (whose `Σ y²` is `energy`) at one lag, computed directly.
fn nsdf_at(y: &[f64], energy: f64, tau: usize) -> f64 {
    let n = y.len();
    if tau >= n {
        return 0.0;
    }
    let r = dot(&y[..n - tau], &y[tau..]);
    let m = 2.0 * energy - dot(&y[..tau], &y[..tau]) - dot(&y[n - tau..], &y[n - tau..]);
    if m > energy * 1e-12 { 2.0 * r / m } else { 0.0 }
}

/// `Σ a_i b_i` in four interleaved sums (which the compiler can vectorise).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let chunks = n / 4;
    for (x, y) in a.chunks_exact(4).zip(b.chunks_exact(4)) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut tail = 0.0;
    for i in chunks * 4..n {
        tail += a[i] * b[i];
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// `Σ a_i` in four interleaved sums.
fn sum(a: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    for x in a.chunks_exact(4) {
        for k in 0..4 {
            acc[k] += x[k];
        }
    }
    let tail: f64 = a.chunks_exact(4).remainder().iter().sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// One estimate every `hop_s`: estimate `k` is of the frame whose [`PitchDetector::centre`] is
/// sample `k · round(hop_s · rate)` (samples before the start or after the end count as silence), and
/// its `time_s` is that sample's time. Centres run from the first sample to the last; an empty
/// signal gives an empty track.
///
/// Errors as [`PitchDetector::new`] does, when the settings are for another rate than
/// `rate_hz`, or when `hop_s` is shorter than one sample.
pub fn pitch_track(
    samples: &[f32],
    rate_hz: f64,
    hop_s: f64,
    settings: &DetectorSettings,
) -> Result<Vec<PitchEstimate>, DetectorError> {
    let mut detector = PitchDetector::new(settings.clone())?;
    if settings.rate_hz != rate_hz {
        return Err(DetectorError::RateMismatch {
            settings_hz: settings.rate_hz,
            signal_hz: rate_hz,
        });
    }
    let hop = (hop_s * rate_hz).round();
    if !(hop >= 1.0 && hop.is_finite()) {
        return Err(DetectorError::Hop {
            hop_s,
            min_s: 1.0 / rate_hz,
        });
    }
    let hop = hop as usize;
    let mut out = Vec::with_capacity(samples.len().div_ceil(hop));
    let (window, centre) = (detector.window(), detector.centre());
    frames(samples, window, centre, hop, |centre, frame| {
        let e = detector.estimate(frame);
        out.push(PitchEstimate {
            time_s: centre as f64 / rate_hz,
            hz: e.hz,
            confidence: e.confidence,
        });
    });
    Ok(out)
}

/// Calls `visit(centre, frame)` for the frames of `window` samples whose sample `at` falls on
/// samples `0, hop, 2·hop, …` of `samples` (while inside the signal). Parts of a frame outside
/// the signal are zeros.
pub fn frames(
    samples: &[f32],
    window: usize,
    at: usize,
    hop: usize,
    mut visit: impl FnMut(usize, &[f32]),
) {
    if hop == 0 || window == 0 {
        return;
    }
    let mut buffer = vec![0.0f32; window];
    let mut centre = 0;
    while centre < samples.len() {
        let start = centre as isize - at as isize;
        if start >= 0 && start as usize + window <= samples.len() {
            let s = start as usize;
            visit(centre, &samples[s..s + window]);
        } else {
            for (i, b) in buffer.iter_mut().enumerate() {
                let k = start + i as isize;
                *b = if k >= 0 && (k as usize) < samples.len() {
                    samples[k as usize]
                } else {
                    0.0
                };
            }
            visit(centre, &buffer);
        }
        centre += hop;
    }
}
