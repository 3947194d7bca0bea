//! Audio: WAV files, a level envelope and a *simple* fundamental-frequency estimator.
//!
//! `servoscore play` records (or simulates) what the robot played and reports, note by note,
//! how loud and how in tune it was. This module holds the pieces that report needs:
//!
//! * [`write_wav`] / [`read_wav`]: mono 16-bit PCM out (written atomically, so a crash never
//!   leaves half a file), and any common PCM or float WAV in, mixed down to mono;
//! * [`rms_envelope`]: the RMS level per hop, for onsets and loudness;
//! * [`SimplePitchEstimator`] and [`pitch_track`]: one fundamental estimate per analysis window.
//!
//! The estimator is deliberately simple: the autocorrelation of one unwindowed frame, computed
//! with a real FFT (Wiener–Khinchin: zero-pad to at least twice the window, power spectrum,
//! inverse transform), normalised into McLeod's normalised square difference function (NSDF),
//! then the *first* key maximum that reaches 0.9 of the highest one (which avoids the classic
//! octave-down error), refined between lags. It works frame by frame with no memory between
//! frames. Issue 5 replaces it with a full streaming detector; until then this one is good enough
//! for steady tones and says "unvoiced" (0 Hz) rather than guess on silence or noise.

use std::fmt;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};

/// Frames quieter than this RMS level (full scale = 1) are unvoiced whatever their shape.
const VOICED_MIN_RMS: f64 = 1e-3;
/// A key maximum must reach this NSDF value for the frame to count as voiced.
const VOICED_MIN_CONFIDENCE: f64 = 0.5;
/// The first key maximum at least this fraction of the highest one is the period.
const KEY_MAX_FRACTION: f64 = 0.9;

/// What went wrong reading, writing or analysing audio.
#[derive(Debug, thiserror::Error)]
pub enum AudioError {
    /// The file could not be opened at all (missing, a folder, no permission).
    #[error("cannot open audio file `{}`: {source}; check the path and that the file is readable", path.display())]
    Open {
        /// The file.
        path: PathBuf,
        /// Why the system refused.
        #[source]
        source: std::io::Error,
    },
    /// The file opened but is not a WAV file this module can decode.
    #[error(
        "cannot read `{}` as a WAV file: {source}; use a RIFF/WAVE file with 8/16/24/32-bit integer or 32-bit float samples (e.g. `ffmpeg -i input -c:a pcm_s16le output.wav`)",
        path.display()
    )]
    Decode {
        /// The file.
        path: PathBuf,
        /// What the WAV decoder found wrong.
        #[source]
        source: hound::Error,
    },
    /// The samples could not be encoded as WAV (before anything was written to disk).
    #[error("cannot encode WAV audio for `{}`: {source}", path.display())]
    Encode {
        /// The file that was to be written.
        path: PathBuf,
        /// What the WAV encoder reported.
        #[source]
        source: hound::Error,
    },
    /// The encoded file could not be written; any previous file at the path is untouched.
    #[error("cannot write audio file `{}`: {source}; check that the folder exists, is writable and the disk has space", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why the system refused.
        #[source]
        source: std::io::Error,
    },
    /// A sample rate of zero was asked for.
    #[error("cannot write `{}`: the sample rate must be at least 1 Hz, got {rate_hz} Hz", path.display())]
    BadRate {
        /// The file that was to be written.
        path: PathBuf,
        /// The rate given.
        rate_hz: u32,
    },
    /// Analysis settings that cannot work (window too short, empty or impossible frequency range, …).
    #[error("invalid pitch-analysis settings: {0}")]
    Settings(String),
}

/// Writes mono `samples` (nominally in −1..1; louder samples are clipped, NaN becomes silence) as
/// a 16-bit PCM WAV file at `rate_hz`.
///
/// The file is encoded in memory and then written atomically (temporary file, then rename), so a
/// failure never leaves a truncated file behind. A sample `x` becomes `round(32768·x)`, clamped to
/// the 16-bit range, which [`read_wav`] maps back to within 1/32768.
pub fn write_wav(path: &Path, samples: &[f32], rate_hz: u32) -> Result<(), AudioError> {
    if rate_hz == 0 {
        return Err(AudioError::BadRate {
            path: path.to_path_buf(),
            rate_hz,
        });
    }
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: rate_hz,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let encode_err = |source| AudioError::Encode {
        path: path.to_path_buf(),
        source,
    };
    let mut bytes = Vec::with_capacity(44 + 2 * samples.len());
    {
        let mut writer =
            hound::WavWriter::new(Cursor::new(&mut bytes), spec).map_err(encode_err)?;
        for &x in samples {
            writer.write_sample(to_i16(x)).map_err(encode_err)?;
        }
        writer.finalize().map_err(encode_err)?;
    }
    crate::fsutil::write_atomic(path, &bytes).map_err(|source| AudioError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// One float sample → 16-bit PCM, clipped; NaN → 0.
fn to_i16(x: f32) -> i16 {
    if x.is_nan() {
        return 0;
    }
    // The clamp keeps the value inside i16, so the cast cannot wrap.
    (f64::from(x) * 32768.0)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

/// Reads a WAV file → (mono samples, sample rate in Hz).
///
/// Integer samples of any width hound supports (8, 16, 24, 32 bits) are scaled by 1/2^(bits−1)
/// into −1..1; 32-bit float samples are taken as they are (non-finite ones become 0). Several
/// channels are mixed down to mono by averaging each frame; a trailing incomplete frame is
/// dropped.
pub fn read_wav(path: &Path) -> Result<(Vec<f32>, u32), AudioError> {
    let file = std::fs::File::open(path).map_err(|source| AudioError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let decode_err = |source| AudioError::Decode {
        path: path.to_path_buf(),
        source,
    };
    let mut reader = hound::WavReader::new(std::io::BufReader::new(file)).map_err(decode_err)?;
    let spec = reader.spec();
    let channels = usize::from(spec.channels.max(1));
    let interleaved: Vec<f32> = match spec.sample_format {
        hound::SampleFormat::Float => reader
            .samples::<f32>()
            .map(|s| s.map(|x| if x.is_finite() { x } else { 0.0 }))
            .collect::<Result<_, _>>()
            .map_err(decode_err)?,
        hound::SampleFormat::Int => {
            let bits = i32::from(spec.bits_per_sample.clamp(1, 32));
            let scale = 1.0 / 2f64.powi(bits - 1);
            reader
                .samples::<i32>()
                .map(|s| s.map(|x| (f64::from(x) * scale) as f32))
                .collect::<Result<_, _>>()
                .map_err(decode_err)?
        }
    };
    let mono = if channels == 1 {
        interleaved
    } else {
        let inv = 1.0 / channels as f64;
        interleaved
            .chunks_exact(channels)
            .map(|frame| (frame.iter().map(|&x| f64::from(x)).sum::<f64>() * inv) as f32)
            .collect()
    };
    Ok((mono, spec.sample_rate))
}

/// RMS level of consecutive hops of `hop` samples: one value per hop, each over its own `hop`
/// samples (no overlap). A final partial hop gets a value over the samples it has. `hop == 0`
/// gives an empty envelope.
pub fn rms_envelope(samples: &[f32], hop: usize) -> Vec<f32> {
    if hop == 0 {
        return Vec::new();
    }
    samples
        .chunks(hop)
        .map(|chunk| {
            let sum: f64 = chunk.iter().map(|&x| f64::from(x) * f64::from(x)).sum();
            (sum / chunk.len() as f64).sqrt() as f32
        })
        .collect()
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

/// A simple fundamental-frequency estimator: FFT autocorrelation normalised to McLeod's NSDF,
/// first key maximum ≥ 0.9 × the highest, parabolic refinement.
///
/// Frame by frame, no memory; the full streaming detector (issue 5) replaces it. All buffers are
/// made in [`new`](Self::new), so [`estimate`](Self::estimate) does not allocate.
pub struct SimplePitchEstimator {
    rate_hz: f64,
    window: usize,
    /// Shortest lag searched, ⌊rate / max_hz⌋ (≥ 2).
    tau_min: usize,
    /// Longest lag searched, ⌈rate / min_hz⌉; `2 · (tau_max + 1) ≤ window`.
    tau_max: usize,
    forward: Arc<dyn RealToComplex<f64>>,
    inverse: Arc<dyn ComplexToReal<f64>>,
    /// The frame, mean removed (kept: the FFT input buffer is overwritten).
    frame: Vec<f64>,
    /// FFT input: the frame, zero-padded to the FFT length.
    padded: Vec<f64>,
    spectrum: Vec<Complex<f64>>,
    /// Unnormalised autocorrelation (FFT length × r(τ)).
    acf: Vec<f64>,
    scratch_forward: Vec<Complex<f64>>,
    scratch_inverse: Vec<Complex<f64>>,
    /// NSDF for lags 0..=tau_max + 1.
    nsdf: Vec<f64>,
}

impl fmt::Debug for SimplePitchEstimator {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("SimplePitchEstimator")
            .field("rate_hz", &self.rate_hz)
            .field("window", &self.window)
            .field("tau_min", &self.tau_min)
            .field("tau_max", &self.tau_max)
            .field("fft_len", &self.padded.len())
            .finish_non_exhaustive()
    }
}

impl SimplePitchEstimator {
    /// An estimator for frames of `window` samples at `rate_hz`, searching `min_hz..=max_hz`
    /// (lags ⌊rate/max_hz⌋ to ⌈rate/min_hz⌉).
    ///
    /// Errors with [`AudioError::Settings`] when the rate or range is not positive and finite,
    /// `max_hz` is not above `min_hz` or not below Nyquist, or the window cannot hold two periods
    /// of `min_hz`.
    pub fn new(rate_hz: f64, window: usize, min_hz: f64, max_hz: f64) -> Result<Self, AudioError> {
        let bad = |msg: String| Err(AudioError::Settings(msg));
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return bad(format!(
                "the sample rate must be a positive number of Hz, got {rate_hz}"
            ));
        }
        if !(min_hz.is_finite() && max_hz.is_finite() && min_hz > 0.0 && max_hz > min_hz) {
            return bad(format!(
                "the pitch range must satisfy 0 < min_hz < max_hz, got {min_hz} Hz to {max_hz} Hz"
            ));
        }
        if max_hz >= rate_hz / 2.0 {
            return bad(format!(
                "max_hz {max_hz} Hz must be below the Nyquist frequency {} Hz of a {rate_hz} Hz signal; lower max_hz",
                rate_hz / 2.0
            ));
        }
        let tau_min_f = (rate_hz / max_hz).floor();
        let tau_max_f = (rate_hz / min_hz).ceil();
        // Two periods of min_hz, plus one lag for the refinement.
        let need_f = 2.0 * (tau_max_f + 1.0);
        if need_f > window as f64 {
            return bad(format!(
                "a window of {window} samples is too short for min_hz {min_hz} Hz at {rate_hz} Hz: it must hold two periods ({need_f} samples); raise min_hz or use a longer window"
            ));
        }
        // need_f ≤ window, so both lags fit in usize.
        let tau_min = tau_min_f as usize;
        let tau_max = tau_max_f as usize;
        let fft_len = window
            .checked_mul(2)
            .and_then(usize::checked_next_power_of_two)
            .ok_or_else(|| {
                AudioError::Settings(format!("a window of {window} samples is too long"))
            })?;
        let mut planner = RealFftPlanner::<f64>::new();
        let forward = planner.plan_fft_forward(fft_len);
        let inverse = planner.plan_fft_inverse(fft_len);
        Ok(Self {
            rate_hz,
            window,
            tau_min,
            tau_max,
            frame: vec![0.0; window],
            padded: forward.make_input_vec(),
            spectrum: forward.make_output_vec(),
            acf: inverse.make_output_vec(),
            scratch_forward: forward.make_scratch_vec(),
            scratch_inverse: inverse.make_scratch_vec(),
            nsdf: vec![0.0; tau_max + 2],
            forward,
            inverse,
        })
    }

    /// Samples per analysis frame.
    pub fn window(&self) -> usize {
        self.window
    }

    /// Estimates the fundamental of `frame` → `(hz, confidence)`.
    ///
    /// `frame` should hold exactly `window` samples: a shorter one is zero-padded, a longer one
    /// is cut to its first `window` samples. The frame's mean is removed first. `hz` is 0 when the
    /// frame is unvoiced: RMS below 1e-3, or no key maximum of at least 0.5. `confidence` is the NSDF value at the chosen peak
    /// (0..1), also reported for unvoiced frames that had one; 0 for silence.
    pub fn estimate(&mut self, frame: &[f32]) -> (f64, f64) {
        let w = self.window;
        let used = frame.len().min(w);
        for (dst, &src) in self.frame.iter_mut().zip(&frame[..used]) {
            *dst = f64::from(src);
        }
        self.frame[used..].fill(0.0);

        // Remove the mean first: a DC offset is neither a tone nor loudness, and it would hide
        // the zero crossings the key-maximum search relies on.
        if used > 0 {
            let mean = self.frame[..used].iter().sum::<f64>() / used as f64;
            for x in &mut self.frame[..used] {
                *x -= mean;
            }
        }
        let energy: f64 = self.frame.iter().map(|x| x * x).sum();
        let rms = (energy / w as f64).sqrt();
        if !rms.is_finite() || rms < VOICED_MIN_RMS {
            return (0.0, 0.0);
        }

        // Autocorrelation by Wiener–Khinchin.
        self.padded[..w].copy_from_slice(&self.frame);
        self.padded[w..].fill(0.0);
        if self
            .forward
            .process_with_scratch(
                &mut self.padded,
                &mut self.spectrum,
                &mut self.scratch_forward,
            )
            .is_err()
        {
            return (0.0, 0.0);
        }
        for c in &mut self.spectrum {
            *c = Complex::new(c.norm_sqr(), 0.0);
        }
        if self
            .inverse
            .process_with_scratch(&mut self.spectrum, &mut self.acf, &mut self.scratch_inverse)
            .is_err()
        {
            return (0.0, 0.0);
        }

        // NSDF: n(τ) = 2 r(τ) / m(τ), m(τ) = Σ_{j<w−τ} x_j² + x_{j+τ}², by a running sum.
        let scale = 1.0 / self.padded.len() as f64; // the inverse FFT is unnormalised
        let mut m = 2.0 * energy;
        for tau in 0..self.nsdf.len() {
            self.nsdf[tau] = if m > 0.0 {
                2.0 * self.acf[tau] * scale / m
            } else {
                0.0
            };
            let head = self.frame[tau];
            let tail = self.frame[w - 1 - tau];
            m -= head * head + tail * tail;
        }

        // Key maxima: the highest point of each positive lobe after the zero-lag lobe.
        let mut highest = f64::NEG_INFINITY;
        self.key_maxima(|_, v| {
            highest = highest.max(v);
            false
        });
        if !highest.is_finite() {
            return (0.0, 0.0);
        }
        let threshold = KEY_MAX_FRACTION * highest;
        let mut chosen = None;
        self.key_maxima(|lag, v| {
            if v >= threshold {
                chosen = Some(lag);
                true
            } else {
                false
            }
        });
        let Some(lag) = chosen else {
            return (0.0, 0.0);
        };

        // Parabolic refinement through the peak and its neighbours.
        let (a, b, c) = (self.nsdf[lag - 1], self.nsdf[lag], self.nsdf[lag + 1]);
        let denom = a - 2.0 * b + c;
        let (delta, peak) = if denom < 0.0 {
            let d = (0.5 * (a - c) / denom).clamp(-0.5, 0.5);
            (d, b - 0.25 * (a - c) * d)
        } else {
            (0.0, b)
        };
        let confidence = peak.clamp(0.0, 1.0);
        let period = lag as f64 + delta;
        if confidence < VOICED_MIN_CONFIDENCE || !period.is_finite() || period <= 0.0 {
            return (0.0, confidence);
        }
        (self.rate_hz / period, confidence)
    }

    /// Calls `visit(lag, value)` for each key maximum of the NSDF in the searched lag range, in
    /// order of lag, until `visit` returns true. A key maximum is the highest point of a positive
    /// lobe (between a rising and a falling zero crossing) after the first falling one, and a
    /// true local maximum (so its neighbours exist for the refinement).
    fn key_maxima(&self, mut visit: impl FnMut(usize, f64) -> bool) {
        let n = &self.nsdf;
        let end = n.len(); // lags 0..end, end = tau_max + 2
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
            let mut best = i;
            while i < end && n[i] > 0.0 {
                if n[i] > n[best] {
                    best = i;
                }
                i += 1;
            }
            let interior = best >= self.tau_min
                && best <= self.tau_max
                && n[best - 1] <= n[best]
                && n[best] >= n[best + 1];
            if interior && visit(best, n[best]) {
                return;
            }
        }
    }
}

/// Estimates the pitch every `hop` samples: frame `k` starts at sample `k·hop` and its estimate
/// is timed at the window's centre, `(k·hop + window/2) / rate_hz`.
///
/// Only whole windows are analysed; a signal shorter than one window (but not empty) gets one
/// zero-padded frame. Errors as [`SimplePitchEstimator::new`] does, or when `hop` is 0.
pub fn pitch_track(
    samples: &[f32],
    rate_hz: f64,
    window: usize,
    hop: usize,
    min_hz: f64,
    max_hz: f64,
) -> Result<Vec<PitchEstimate>, AudioError> {
    if hop == 0 {
        return Err(AudioError::Settings(
            "the hop between pitch estimates must be at least 1 sample".into(),
        ));
    }
    let mut estimator = SimplePitchEstimator::new(rate_hz, window, min_hz, max_hz)?;
    let frames = if samples.len() >= window {
        (samples.len() - window) / hop + 1
    } else {
        usize::from(!samples.is_empty())
    };
    let mut out = Vec::with_capacity(frames);
    for k in 0..frames {
        let start = k * hop;
        let end = (start + window).min(samples.len());
        let (hz, confidence) = estimator.estimate(&samples[start..end]);
        out.push(PitchEstimate {
            time_s: (start as f64 + window as f64 / 2.0) / rate_hz,
            hz,
            confidence,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const RATE: f64 = 44_100.0;
    const WINDOW: usize = 2048;

    fn cents(est: f64, truth: f64) -> f64 {
        1200.0 * (est / truth).log2()
    }

    /// Sum of harmonics `k·hz` below Nyquist with amplitude `amp(k)`, `len` samples.
    fn harmonics(hz: f64, len: usize, amp: impl Fn(usize) -> f64) -> Vec<f32> {
        let count = ((RATE / 2.0) / hz).ceil() as usize;
        (0..len)
            .map(|i| {
                let t = i as f64 / RATE;
                (1..count)
                    .filter(|&k| k as f64 * hz < RATE / 2.0)
                    .map(|k| amp(k) * (2.0 * PI * k as f64 * hz * t).sin())
                    .sum::<f64>() as f32
            })
            .collect()
    }

    fn sine(hz: f64, len: usize) -> Vec<f32> {
        harmonics(hz, len, |k| if k == 1 { 0.5 } else { 0.0 })
    }

    fn sawtooth(hz: f64, len: usize) -> Vec<f32> {
        harmonics(hz, len, |k| 0.3 / k as f64)
    }

    /// Pulse wave of duty 0.3 with its fundamental scaled to 0.2 of its natural amplitude.
    fn weak_pulse(hz: f64, len: usize) -> Vec<f32> {
        harmonics(hz, len, |k| {
            let a = 0.5 * (PI * k as f64 * 0.3).sin() / k as f64;
            if k == 1 { 0.2 * a } else { a }
        })
    }

    fn estimator() -> SimplePitchEstimator {
        SimplePitchEstimator::new(RATE, WINDOW, 60.0, 1500.0).expect("valid settings")
    }

    /// 150 Hz to 1200 Hz in 24 steps (an eighth of an octave each), so the period's fractional
    /// part, which decides how well the peak refinement does, takes many values.
    fn test_freqs() -> impl Iterator<Item = f64> {
        (0..=24).map(|i| 150.0 * 2f64.powf(f64::from(i) / 8.0))
    }

    fn check_within_5_cents(name: &str, make: impl Fn(f64, usize) -> Vec<f32>) {
        let mut est = estimator();
        for hz in test_freqs() {
            let (got, conf) = est.estimate(&make(hz, WINDOW));
            let err = cents(got, hz);
            println!("{name} {hz} Hz → {got:.3} Hz ({err:+.3} cents, confidence {conf:.3})");
            assert!(
                got > 0.0,
                "{name} at {hz} Hz judged unvoiced (confidence {conf})"
            );
            assert!(
                err.abs() < 5.0,
                "{name} at {hz} Hz: {got} Hz is {err:+.2} cents off"
            );
            assert!(conf > 0.9, "{name} at {hz} Hz: confidence {conf}");
        }
    }

    #[test]
    fn sine_within_5_cents() {
        check_within_5_cents("sine", sine);
    }

    #[test]
    fn sawtooth_within_5_cents() {
        check_within_5_cents("sawtooth", sawtooth);
    }

    #[test]
    fn weak_fundamental_pulse_has_no_octave_error() {
        check_within_5_cents("pulse", weak_pulse);
    }

    #[test]
    fn silence_is_unvoiced() {
        let mut est = estimator();
        assert_eq!(est.estimate(&vec![0.0; WINDOW]), (0.0, 0.0));
        assert_eq!(est.estimate(&[]), (0.0, 0.0));
        // A tiny tone below the level threshold is silence too, even on a DC offset.
        let quiet: Vec<f32> = sine(440.0, WINDOW).iter().map(|x| 0.3 + x * 1e-4).collect();
        assert_eq!(est.estimate(&quiet).0, 0.0);
    }

    #[test]
    fn white_noise_is_unvoiced() {
        let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut est = estimator();
        for _ in 0..20 {
            let noise: Vec<f32> = (0..WINDOW).map(|_| (0.5 * next()) as f32).collect();
            let (hz, conf) = est.estimate(&noise);
            assert_eq!(
                hz, 0.0,
                "noise judged voiced at {hz} Hz (confidence {conf})"
            );
        }
    }

    #[test]
    fn dc_offset_and_long_frames_do_not_matter() {
        let mut est = estimator();
        let offset: Vec<f32> = sawtooth(330.0, WINDOW).iter().map(|x| x + 0.4).collect();
        let (hz, _) = est.estimate(&offset);
        assert!(cents(hz, 330.0).abs() < 5.0, "got {hz} Hz");
        let (hz, _) = est.estimate(&sine(330.0, WINDOW * 2));
        assert!(cents(hz, 330.0).abs() < 5.0, "got {hz} Hz");
    }

    #[test]
    fn short_frame_is_zero_padded() {
        let mut est = estimator();
        let (hz, _) = est.estimate(&sine(440.0, WINDOW * 3 / 4));
        assert!(cents(hz, 440.0).abs() < 5.0, "got {hz} Hz");
    }

    #[test]
    fn pitch_track_follows_a_step() {
        let len = RATE as usize; // one second
        let switch = len / 2;
        let samples: Vec<f32> = (0..len)
            .map(|i| {
                let t = i as f64 / RATE;
                let hz = if i < switch { 220.0 } else { 330.0 };
                (0.5 * (2.0 * PI * hz * t).sin()) as f32
            })
            .collect();
        let hop = 512;
        let track = pitch_track(&samples, RATE, WINDOW, hop, 60.0, 1500.0).expect("valid settings");
        assert_eq!(track.len(), (len - WINDOW) / hop + 1);
        assert!((track[0].time_s - WINDOW as f64 / 2.0 / RATE).abs() < 1e-12);
        assert!((track[1].time_s - track[0].time_s - hop as f64 / RATE).abs() < 1e-12);
        let mut before = 0;
        let mut after = 0;
        for e in &track {
            if e.time_s < 0.45 {
                before += 1;
                assert!(cents(e.hz, 220.0).abs() < 5.0, "{e:?} should be 220 Hz");
            } else if e.time_s > 0.55 {
                after += 1;
                assert!(cents(e.hz, 330.0).abs() < 5.0, "{e:?} should be 330 Hz");
            }
        }
        assert!(
            before > 30 && after > 30,
            "{before} estimates before, {after} after"
        );
    }

    #[test]
    fn bad_settings_are_errors() {
        assert!(matches!(
            SimplePitchEstimator::new(RATE, 1024, 40.0, 1000.0),
            Err(AudioError::Settings(_))
        ));
        assert!(SimplePitchEstimator::new(RATE, WINDOW, 500.0, 400.0).is_err());
        assert!(SimplePitchEstimator::new(RATE, WINDOW, 0.0, 400.0).is_err());
        assert!(SimplePitchEstimator::new(RATE, WINDOW, 100.0, f64::NAN).is_err());
        assert!(SimplePitchEstimator::new(RATE, WINDOW, 100.0, 30_000.0).is_err());
        assert!(SimplePitchEstimator::new(0.0, WINDOW, 100.0, 400.0).is_err());
        assert!(pitch_track(&[0.0; 4096], RATE, WINDOW, 0, 100.0, 400.0).is_err());
        assert!(
            pitch_track(&[], RATE, WINDOW, 256, 100.0, 400.0)
                .expect("ok")
                .is_empty()
        );
    }

    #[test]
    fn wav_round_trip() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("tone.wav");
        let mut samples = sawtooth(440.0, 4000);
        samples.extend([1.0, -1.0, 0.0, 1.5, -2.0, f32::NAN]);
        write_wav(&path, &samples, 48_000).expect("write");
        let (back, rate) = read_wav(&path).expect("read");
        assert_eq!(rate, 48_000);
        assert_eq!(back.len(), samples.len());
        for (i, (&a, &b)) in samples.iter().zip(&back).enumerate() {
            let want = if a.is_nan() { 0.0 } else { a.clamp(-1.0, 1.0) };
            assert!(
                (want - b).abs() <= 1.0 / 32768.0,
                "sample {i}: wrote {a}, read {b}"
            );
        }
    }

    #[test]
    fn stereo_float_is_mixed_to_mono() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("stereo.wav");
        let spec = hound::WavSpec {
            channels: 2,
            sample_rate: 22_050,
            bits_per_sample: 32,
            sample_format: hound::SampleFormat::Float,
        };
        let mut w = hound::WavWriter::create(&path, spec).expect("create");
        for (l, r) in [(0.5f32, -0.5f32), (1.0, 0.0), (0.25, 0.75)] {
            w.write_sample(l).expect("write");
            w.write_sample(r).expect("write");
        }
        w.finalize().expect("finalize");
        let (mono, rate) = read_wav(&path).expect("read");
        assert_eq!(rate, 22_050);
        assert_eq!(mono, vec![0.0, 0.5, 0.5]);
    }

    #[test]
    fn read_errors_name_the_path() {
        let dir = tempfile::tempdir().expect("temp dir");
        let missing = dir.path().join("no-such-take.wav");
        let err = read_wav(&missing).expect_err("missing file");
        assert!(matches!(err, AudioError::Open { .. }), "{err:?}");
        assert!(
            err.to_string().contains(&missing.display().to_string()),
            "{err}"
        );

        let text = dir.path().join("notes.wav");
        std::fs::write(&text, "this is not audio at all, just some text").expect("write");
        let err = read_wav(&text).expect_err("not a WAV");
        assert!(matches!(err, AudioError::Decode { .. }), "{err:?}");
        assert!(
            err.to_string().contains(&text.display().to_string()),
            "{err}"
        );
    }

    #[test]
    fn write_error_names_the_path() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("missing-folder").join("take.wav");
        let err = write_wav(&path, &[0.0; 16], 44_100).expect_err("no folder");
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );
        let err = write_wav(&dir.path().join("x.wav"), &[0.0], 0).expect_err("zero rate");
        assert!(matches!(err, AudioError::BadRate { .. }), "{err:?}");
    }

    #[test]
    fn rms_of_constant_is_its_level() {
        let env = rms_envelope(&[0.5; 1000], 256);
        assert_eq!(env.len(), 4);
        for v in env {
            assert!((v - 0.5).abs() < 1e-6, "{v}");
        }
        assert!(rms_envelope(&[0.5; 10], 0).is_empty());
        // 441 Hz at 44.1 kHz: 100 samples a period, so each 400-sample hop holds 4 periods.
        let env = rms_envelope(&sine(441.0, 4000), 400);
        assert_eq!(env.len(), 10);
        for v in env {
            assert!((f64::from(v) - 0.5 / 2f64.sqrt()).abs() < 1e-3, "{v}");
        }
    }
}
