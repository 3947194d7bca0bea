//! A labelled set of otamatone-like signals with their ground truth, and how a detector is
//! scored on it. The unit tests and `engine/listen/benches/pitch.rs` share it; every signal and every
//! noise sample is seeded, so each run gives the same numbers.
//!
//! # The signals
//!
//! Each [`Piece`] is a 44.1 kHz mono signal of about 4 s, made like this:
//!
//! 1. a band-limited sawtooth or pulse wave (duty 0.35 or 0.3), by additive synthesis with
//!    continuous phase: every harmonic up to 0.40 × the rate, fading out smoothly by 0.45 × the
//!    rate (so a glide never aliases or clicks);
//! 2. the pitch wanders slowly by up to ±3 cents (two slow sines, seeded phases), as a real
//!    instrument's does; the ground truth includes the wander;
//! 3. the "mouth": a resonant low-pass (Q 3) at 700–3000 Hz, moving in the vibrato piece ("wah");
//! 4. two formant peaks, +6 dB at 1.0 kHz (Q 2) and +5 dB at 2.7 kHz (Q 3);
//! 5. the small speaker: a 4th-order Butterworth high-pass at 280 Hz, 22 dB down at 150 Hz.
//!    Measured on the clean signals: `range_steps`' 150 Hz note has its fundamental 14 dB below
//!    the second harmonic and 19 dB below the fourth; at C4 (`notes`) the fundamental is level
//!    with the second harmonic and 6 dB below the fourth;
//! 6. the note's amplitude envelope: a raised-cosine attack, sustain at 1, a raised-cosine
//!    release after the note ends;
//! 7. the whole signal scaled so that its RMS level over the *sounding* samples (envelope ≥ 0.3)
//!    is 0.1 (−20 dBFS).
//!
//! | piece | what |
//! | --- | --- |
//! | `notes` | C4 D4 E4 G4 G4 E4 D4 C4 (the study's notes), sawtooth, 0.4 s notes, 0.1 s gaps, 10 ms attacks (held) |
//! | `range_steps` | 150 → 1200 Hz in minor thirds (13 notes), pulse 0.35, 0.25 s notes, 60 ms gaps (held) |
//! | `glide` | 150 → 1200 → 150 Hz, exponential at 2000 cents/s, sawtooth |
//! | `vibrato` | 196 / 330 / 784 Hz with ±25 / 50 / 80 cents at 4.5 / 5.5 / 6.5 Hz, pulse 0.3, wah |
//! | `pid_steps` | C4 E4 G4 D4 C4 G4 E4 D4, 0.5 s each, approached as an under-damped PID loop would (2nd order, ζ 0.45, 5 Hz), sawtooth, one continuous sound |
//! | `onsets` | 14 short notes of 60–250 ms at seeded pitches in 150–1200 Hz, attacks 2–30 ms, gaps 50–150 ms |
//!
//! # Noise
//!
//! [`Condition::Snr`] adds white Gaussian noise over the whole signal (the silences too) with a
//! power `P_signal / 10^(SNR/10)`, where `P_signal` is the mean square over the sounding samples,
//! i.e. 0.01; so 0 dB means noise of RMS 0.1, as loud as the tone. The noise is seeded per piece
//! and per condition.
//!
//! # Truth and scoring
//!
//! The truth is one frame every 10 ms, at `t = k · 10 ms` from the first sample while `t` is
//! inside the signal: its f0 is the instantaneous fundamental at that sample (wander included)
//! when the envelope there is ≥ 0.3, else 0 (unvoiced). A *held* frame is a frame of `notes` or
//! `range_steps` at least 20 ms after the note's attack has ended and 20 ms before its release
//! begins, so a 16 ms window sees only the steady note. The detector's estimate for frame `k`
//! comes from the frame whose [`super::PitchDetector::centre`] is that sample ([`super::frames`]), one detector per piece and
//! condition, frames in order (the streaming state carries from frame to frame).
//!
//! Every frame counts. With `e = 1200 log2(f_est / f_true)` on a truth-voiced frame, using the
//! detector's pitch guess ([`super::Estimate::candidate_hz`]; a frame with no guess counts as
//! wrong by infinitely many cents):
//! * **RPA50** / **RPA10**: fraction of truth-voiced frames with `|e| ≤ 50` / `≤ 10` cents
//!   (mir_eval's raw pitch accuracy: the guess counts even where the detector says unvoiced);
//!   **RPA50v**: the same, counting only frames the detector also calls voiced;
//! * **GER20**: fraction of truth-voiced frames whose guess is more than 20 % off in frequency
//!   (or missing);
//! * **median / p95**: of `|e|` over the truth-voiced frames (nearest rank), and over the held
//!   frames;
//! * **VR**: fraction of truth-voiced frames the detector calls voiced; **VFA**: fraction of
//!   truth-unvoiced frames it calls voiced.

use super::{DetectorError, DetectorSettings, Estimate, PitchDetector, frames};

/// Sample rate of the set, Hz.
pub const RATE_HZ: f64 = 44_100.0;
/// Time between truth frames, s.
pub const FRAME_S: f64 = 0.010;
/// Samples between truth frames.
pub const FRAME_HOP: usize = 441;
/// RMS level of the sounding part of every signal.
pub const LEVEL_RMS: f64 = 0.1;
/// A frame is voiced where the envelope is at least this.
pub const VOICED_ENVELOPE: f64 = 0.3;
/// Held frames keep this far from the attack's end and the release's start, s.
pub const HELD_MARGIN_S: f64 = 0.020;
/// C4, Hz.
pub const C4_HZ: f64 = 261.625_565_300_598_6;

/// Clean, or white noise at a signal-to-noise ratio in dB.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Condition {
    Clean,
    Snr(f64),
}

impl Condition {
    /// The conditions the targets are stated for.
    pub const ALL: [Condition; 4] = [
        Condition::Clean,
        Condition::Snr(20.0),
        Condition::Snr(10.0),
        Condition::Snr(0.0),
    ];

    /// "clean" or "20 dB".
    pub fn label(&self) -> String {
        match self {
            Condition::Clean => "clean".into(),
            Condition::Snr(db) => format!("{db} dB"),
        }
    }
}

/// One of the labelled signals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Piece {
    Notes,
    RangeSteps,
    Glide,
    Vibrato,
    PidSteps,
    Onsets,
}

impl Piece {
    /// Every piece, in the table's order.
    pub const ALL: [Piece; 6] = [
        Piece::Notes,
        Piece::RangeSteps,
        Piece::Glide,
        Piece::Vibrato,
        Piece::PidSteps,
        Piece::Onsets,
    ];

    /// The piece's name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Piece::Notes => "notes",
            Piece::RangeSteps => "range_steps",
            Piece::Glide => "glide",
            Piece::Vibrato => "vibrato",
            Piece::PidSteps => "pid_steps",
            Piece::Onsets => "onsets",
        }
    }

    fn seed(self) -> u64 {
        Piece::ALL.iter().position(|&p| p == self).unwrap_or(0) as u64 + 1
    }

    /// The clean signal and its truth.
    pub fn render(self) -> Signal {
        let seed = self.seed();
        let notes = self.notes();
        let mut signal = render(self.name(), seed, &notes);
        if self == Piece::PidSteps {
            // One sound, a new target every 0.5 s.
            signal.onsets_s = (0..8).map(|k| 0.2 + 0.5 * f64::from(k)).collect();
        }
        signal
    }

    fn notes(self) -> Vec<Note> {
        let fixed = |hz: f64| Pitch::Fixed(hz);
        let mouth_for = |hz: f64| Mouth::Fixed((3.0 * hz).clamp(700.0, 3000.0));
        match self {
            Piece::Notes => {
                let midis = [60, 62, 64, 67, 67, 64, 62, 60];
                midis
                    .iter()
                    .enumerate()
                    .map(|(i, &m)| Note {
                        start_s: 0.2 + 0.5 * i as f64,
                        gate_s: 0.4,
                        attack_s: 0.010,
                        release_s: 0.015,
                        wave: Wave::Saw,
                        pitch: fixed(midi_hz(m)),
                        mouth: Mouth::Fixed(1200.0),
                        held: true,
                    })
                    .collect()
            }
            Piece::RangeSteps => (0..13)
                .map(|k| {
                    let hz = 150.0 * 2f64.powf(k as f64 / 4.0);
                    Note {
                        start_s: 0.15 + 0.31 * k as f64,
                        gate_s: 0.25,
                        attack_s: 0.005,
                        release_s: 0.015,
                        wave: Wave::Pulse35,
                        pitch: fixed(hz),
                        mouth: mouth_for(hz),
                        held: true,
                    }
                })
                .collect(),
            Piece::Glide => vec![Note {
                start_s: 0.2,
                gate_s: 3.6,
                attack_s: 0.020,
                release_s: 0.020,
                wave: Wave::Saw,
                pitch: Pitch::Glide {
                    from_hz: 150.0,
                    cents_per_s: 2000.0,
                    turn_s: 1.8,
                },
                mouth: Mouth::Fixed(1500.0),
                held: false,
            }],
            Piece::Vibrato => [(196.0, 25.0, 4.5), (330.0, 50.0, 5.5), (784.0, 80.0, 6.5)]
                .iter()
                .enumerate()
                .map(|(i, &(hz, depth, rate))| Note {
                    start_s: 0.15 + 1.35 * i as f64,
                    gate_s: 1.2,
                    attack_s: 0.015,
                    release_s: 0.020,
                    wave: Wave::Pulse30,
                    pitch: Pitch::Vibrato {
                        hz,
                        cents: depth,
                        rate_hz: rate,
                    },
                    mouth: Mouth::Wah {
                        low_hz: 700.0,
                        high_hz: 3000.0,
                        rate_hz: 1.3,
                    },
                    held: false,
                })
                .collect(),
            Piece::PidSteps => {
                let targets = [60, 64, 67, 62, 60, 67, 64, 62].map(|m| f64::from(m) * 100.0);
                vec![Note {
                    start_s: 0.2,
                    gate_s: 4.0,
                    attack_s: 0.010,
                    release_s: 0.020,
                    wave: Wave::Saw,
                    pitch: Pitch::Pid(pid_track(&targets, 0.5, 0.45, 5.0, 4.0)),
                    mouth: Mouth::Fixed(1800.0),
                    held: false,
                }]
            }
            Piece::Onsets => {
                let mut rng = Rng::new(0x5EED_0000 + self.seed());
                let attacks = [0.002, 0.005, 0.010, 0.020, 0.030];
                let mut t = 0.15;
                (0..14)
                    .map(|i| {
                        let hz = 150.0 * 8f64.powf(rng.uniform());
                        let gate = 0.060 + 0.190 * rng.uniform();
                        let gap = 0.050 + 0.100 * rng.uniform();
                        let note = Note {
                            start_s: t,
                            gate_s: gate,
                            attack_s: attacks[i % attacks.len()],
                            release_s: 0.010,
                            wave: if i % 2 == 0 { Wave::Saw } else { Wave::Pulse35 },
                            pitch: fixed(hz),
                            mouth: mouth_for(hz),
                            held: false,
                        };
                        t += gate + gap;
                        note
                    })
                    .collect()
            }
        }
    }
}

/// A steady C4 for 2.2 s (sawtooth through the mouth at 1200 Hz), for the narrowed search; its
/// held frames are those 20 ms inside the sustain.
pub fn c4_hold() -> Signal {
    let note = Note {
        start_s: 0.1,
        gate_s: 2.2,
        attack_s: 0.010,
        release_s: 0.015,
        wave: Wave::Saw,
        pitch: Pitch::Fixed(C4_HZ),
        mouth: Mouth::Fixed(1200.0),
        held: true,
    };
    render("c4_hold", 99, &[note])
}

/// MIDI note number → Hz (A4 = 440 Hz).
pub fn midi_hz(midi: i32) -> f64 {
    440.0 * 2f64.powf(f64::from(midi - 69) / 12.0)
}

/// One truth frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthFrame {
    /// Time of the frame's centre, s.
    pub time_s: f64,
    /// Instantaneous f0 there, Hz; 0 when unvoiced.
    pub hz: f64,
    /// Inside a held note's steady part (see the module documentation).
    pub held: bool,
}

/// A clean labelled signal.
#[derive(Debug, Clone)]
pub struct Signal {
    pub name: &'static str,
    pub samples: Vec<f32>,
    /// One frame every [`FRAME_S`], frame `k` centred on sample `k · FRAME_HOP`.
    pub truth: Vec<TruthFrame>,
    /// Where each note begins, s: every note's start, and in `pid_steps` every new target
    /// (slurred changes, no attack).
    pub onsets_s: Vec<f64>,
    /// Seeds the noise.
    pub seed: u64,
}

impl Signal {
    /// The signal under `condition`: clean, or with white Gaussian noise at that SNR.
    pub fn with(&self, condition: Condition) -> Vec<f32> {
        match condition {
            Condition::Clean => self.samples.clone(),
            Condition::Snr(db) => {
                let sigma = LEVEL_RMS * 10f64.powf(-db / 20.0);
                let mut rng = Rng::new(self.seed.wrapping_mul(0x9E37_79B9) ^ db.to_bits());
                self.samples
                    .iter()
                    .map(|&x| (f64::from(x) + sigma * rng.gaussian()) as f32)
                    .collect()
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Wave {
    Saw,
    Pulse35,
    Pulse30,
}

#[derive(Debug, Clone)]
enum Pitch {
    Fixed(f64),
    /// Exponential up for `turn_s`, then back down at the same rate.
    Glide {
        from_hz: f64,
        cents_per_s: f64,
        turn_s: f64,
    },
    Vibrato {
        hz: f64,
        cents: f64,
        rate_hz: f64,
    },
    /// Cents (MIDI × 100) at every sample from the note's start.
    Pid(Vec<f64>),
}

#[derive(Debug, Clone, Copy)]
enum Mouth {
    Fixed(f64),
    /// Log sweep between the two, sinusoidal in time.
    Wah {
        low_hz: f64,
        high_hz: f64,
        rate_hz: f64,
    },
}

#[derive(Debug, Clone)]
struct Note {
    start_s: f64,
    /// Sounding time before the release begins, s.
    gate_s: f64,
    attack_s: f64,
    release_s: f64,
    wave: Wave,
    pitch: Pitch,
    mouth: Mouth,
    held: bool,
}

impl Note {
    fn end_s(&self) -> f64 {
        self.start_s + self.gate_s + self.release_s
    }

    /// f0 at `rel` seconds after the start, before the wander.
    fn hz(&self, rel: f64) -> f64 {
        match &self.pitch {
            Pitch::Fixed(hz) => *hz,
            Pitch::Glide {
                from_hz,
                cents_per_s,
                turn_s,
            } => {
                let up = rel.clamp(0.0, *turn_s);
                let down = (rel - turn_s).clamp(0.0, *turn_s);
                from_hz * 2f64.powf((up - down) * cents_per_s / 1200.0)
            }
            Pitch::Vibrato { hz, cents, rate_hz } => {
                hz * 2f64.powf(cents * (std::f64::consts::TAU * rate_hz * rel).sin() / 1200.0)
            }
            Pitch::Pid(cents) => {
                let i = ((rel * RATE_HZ).round().max(0.0) as usize).min(cents.len() - 1);
                440.0 * 2f64.powf((cents[i] - 6900.0) / 1200.0)
            }
        }
    }

    fn mouth_hz(&self, t: f64) -> f64 {
        match self.mouth {
            Mouth::Fixed(hz) => hz,
            Mouth::Wah {
                low_hz,
                high_hz,
                rate_hz,
            } => {
                let x = 0.5 + 0.5 * (std::f64::consts::TAU * rate_hz * t).sin();
                low_hz * (high_hz / low_hz).powf(x)
            }
        }
    }

    fn envelope(&self, t: f64) -> f64 {
        let rel = t - self.start_s;
        if rel < 0.0 || t >= self.end_s() {
            0.0
        } else if rel < self.attack_s {
            0.5 - 0.5 * (std::f64::consts::PI * rel / self.attack_s).cos()
        } else if rel < self.gate_s {
            1.0
        } else {
            let r = (rel - self.gate_s) / self.release_s;
            0.5 + 0.5 * (std::f64::consts::PI * r).cos()
        }
    }

    fn is_held_at(&self, t: f64) -> bool {
        self.held
            && t >= self.start_s + self.attack_s + HELD_MARGIN_S
            && t <= self.start_s + self.gate_s - HELD_MARGIN_S
    }
}

/// Cents at every sample of an under-damped 2nd-order approach (ζ, natural frequency `fn_hz`) to
/// `targets`, each held for `step_s`, starting at rest on the first; `total_s` long.
fn pid_track(targets: &[f64], step_s: f64, zeta: f64, fn_hz: f64, total_s: f64) -> Vec<f64> {
    let n = (total_s * RATE_HZ).ceil() as usize + 1;
    let dt = 1.0 / RATE_HZ;
    let wn = std::f64::consts::TAU * fn_hz;
    let (mut c, mut v) = (targets[0], 0.0);
    (0..n)
        .map(|i| {
            let t = i as f64 * dt;
            let k = ((t / step_s) as usize).min(targets.len() - 1);
            let a = wn * wn * (targets[k] - c) - 2.0 * zeta * wn * v;
            v += a * dt;
            c += v * dt;
            c
        })
        .collect()
}

/// A biquad in direct form I (safe under time-varying coefficients).
#[derive(Debug, Clone, Copy, Default)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
}

impl Biquad {
    fn set(&mut self, b0: f64, b1: f64, b2: f64, a0: f64, a1: f64, a2: f64) {
        self.b = [b0 / a0, b1 / a0, b2 / a0];
        self.a = [a1 / a0, a2 / a0];
    }

    /// RBJ low-pass.
    fn lowpass(&mut self, hz: f64, q: f64) {
        let w = std::f64::consts::TAU * hz / RATE_HZ;
        let (s, c) = w.sin_cos();
        let alpha = s / (2.0 * q);
        self.set(
            (1.0 - c) / 2.0,
            1.0 - c,
            (1.0 - c) / 2.0,
            1.0 + alpha,
            -2.0 * c,
            1.0 - alpha,
        );
    }

    /// RBJ high-pass.
    fn highpass(&mut self, hz: f64, q: f64) {
        let w = std::f64::consts::TAU * hz / RATE_HZ;
        let (s, c) = w.sin_cos();
        let alpha = s / (2.0 * q);
        self.set(
            (1.0 + c) / 2.0,
            -(1.0 + c),
            (1.0 + c) / 2.0,
            1.0 + alpha,
            -2.0 * c,
            1.0 - alpha,
        );
    }

    /// RBJ peaking equaliser.
    fn peak(&mut self, hz: f64, q: f64, gain_db: f64) {
        let a = 10f64.powf(gain_db / 40.0);
        let w = std::f64::consts::TAU * hz / RATE_HZ;
        let (s, c) = w.sin_cos();
        let alpha = s / (2.0 * q);
        self.set(
            1.0 + alpha * a,
            -2.0 * c,
            1.0 - alpha * a,
            1.0 + alpha / a,
            -2.0 * c,
            1.0 - alpha / a,
        );
    }

    fn next(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        y
    }
}

/// Highest harmonic count of any wave (150 Hz → 0.45 × 44.1 kHz is 132; lower notes use the
/// same table, truncated).
const MAX_HARMONICS: usize = 200;

/// Fourier coefficients `c_k` (k = 1..) with `wave(φ) = Re Σ c_k e^{ikφ}`.
fn coefficients(wave: Wave) -> Vec<(f64, f64)> {
    let pi = std::f64::consts::PI;
    (1..=MAX_HARMONICS)
        .map(|k| {
            let k = k as f64;
            match wave {
                // sin(kφ)/k, scaled to a peak of about 1: Re(−i/k · e^{ikφ}).
                Wave::Saw => (0.0, -2.0 / (pi * k)),
                Wave::Pulse35 | Wave::Pulse30 => {
                    let d = if matches!(wave, Wave::Pulse35) {
                        0.35
                    } else {
                        0.30
                    };
                    // +1 on [0, 2πD), −1 elsewhere, mean removed.
                    let a = 2.0 / (pi * k) * (2.0 * pi * k * d).sin();
                    let b = 2.0 / (pi * k) * (1.0 - (2.0 * pi * k * d).cos());
                    (a, -b)
                }
            }
        })
        .collect()
}

fn render(name: &'static str, seed: u64, notes: &[Note]) -> Signal {
    let end_s = notes.iter().map(Note::end_s).fold(0.0, f64::max) + 0.2;
    let n = (end_s * RATE_HZ).ceil() as usize;
    let mut rng = Rng::new(seed);
    let phases = [rng.uniform(), rng.uniform()].map(|u| u * std::f64::consts::TAU);
    let wander = |t: f64| {
        let tau = std::f64::consts::TAU;
        3.0 * (0.6 * (tau * 0.7 * t + phases[0]).sin() + 0.4 * (tau * 1.9 * t + phases[1]).sin())
    };
    // Which note governs each instant: the one sounding, else the last one begun (or the first).
    let note_at = |t: f64| -> &Note {
        notes
            .iter()
            .rev()
            .find(|note| note.start_s <= t)
            .unwrap_or(&notes[0])
    };
    let hz_at = |t: f64| {
        let note = note_at(t);
        note.hz(t - note.start_s) * 2f64.powf(wander(t) / 1200.0)
    };
    let tables = [Wave::Saw, Wave::Pulse35, Wave::Pulse30].map(coefficients);
    let table = |w: Wave| match w {
        Wave::Saw => &tables[0],
        Wave::Pulse35 => &tables[1],
        Wave::Pulse30 => &tables[2],
    };

    let mut mouth = Biquad::default();
    let mut formants = [Biquad::default(); 2];
    formants[0].peak(1000.0, 2.0, 6.0);
    formants[1].peak(2700.0, 3.0, 5.0);
    let mut speaker = [Biquad::default(); 2];
    // 4th-order Butterworth: Q = 1/(2 cos(π/8)), 1/(2 cos(3π/8)).
    speaker[0].highpass(280.0, 0.541_196_1);
    speaker[1].highpass(280.0, 1.306_563);
    let mut mouth_hz = f64::NAN;

    let mut samples = vec![0.0f64; n];
    let mut envelope = vec![0.0f64; n];
    let mut phase = 0.0f64;
    let nyquist_fade = (0.40 * RATE_HZ, 0.45 * RATE_HZ);
    for (i, out) in samples.iter_mut().enumerate() {
        let t = i as f64 / RATE_HZ;
        let note = note_at(t);
        let hz = hz_at(t);
        let coeffs = table(note.wave);
        let (s, c) = phase.sin_cos();
        let (mut zr, mut zi) = (c, s);
        let mut acc = 0.0;
        for (k, &(cr, ci)) in coeffs.iter().enumerate() {
            let f = (k + 1) as f64 * hz;
            if f >= nyquist_fade.1 {
                break;
            }
            let gain = if f <= nyquist_fade.0 {
                1.0
            } else {
                let x = (nyquist_fade.1 - f) / (nyquist_fade.1 - nyquist_fade.0);
                x * x * (3.0 - 2.0 * x)
            };
            acc += gain * (cr * zr - ci * zi);
            (zr, zi) = (zr * c - zi * s, zr * s + zi * c);
        }
        phase = (phase + std::f64::consts::TAU * hz / RATE_HZ) % std::f64::consts::TAU;
        let m = note.mouth_hz(t);
        if m != mouth_hz {
            mouth.lowpass(m, 3.0);
            mouth_hz = m;
        }
        let mut x = mouth.next(acc);
        for f in &mut formants {
            x = f.next(x);
        }
        for f in &mut speaker {
            x = f.next(x);
        }
        let env = notes
            .iter()
            .map(|note| note.envelope(t))
            .fold(0.0, f64::max);
        envelope[i] = env;
        *out = x * env;
    }
    let (sum, count) = samples
        .iter()
        .zip(&envelope)
        .filter(|(_, e)| **e >= VOICED_ENVELOPE)
        .fold((0.0, 0usize), |(s, c), (x, _)| (s + x * x, c + 1));
    let gain = LEVEL_RMS / (sum / count.max(1) as f64).sqrt();
    let truth = (0..)
        .map(|k| k * FRAME_HOP)
        .take_while(|&i| i < n)
        .map(|i| {
            let t = i as f64 / RATE_HZ;
            let voiced = envelope[i] >= VOICED_ENVELOPE;
            TruthFrame {
                time_s: t,
                hz: if voiced { hz_at(t) } else { 0.0 },
                held: voiced && notes.iter().any(|note| note.is_held_at(t)),
            }
        })
        .collect();
    Signal {
        name,
        samples: samples.iter().map(|&x| (x * gain) as f32).collect(),
        truth,
        onsets_s: notes.iter().map(|note| note.start_s).collect(),
        seed,
    }
}

/// `samples` as heard in a room: convolved with a seeded impulse response, the direct sound
/// (1) then, after 8 ms, Gaussian noise decaying by 60 dB in `rt60_s`, scaled to carry `wet²`
/// times the direct sound's energy (the same meaning as the simulator's `reverb.wet`). Cut
/// where it has decayed by 60 dB; the result is as long as the input.
pub fn in_room(samples: &[f32], rt60_s: f64, wet: f64, seed: u64) -> Vec<f32> {
    let predelay = (0.008 * RATE_HZ).round() as usize;
    let tail = (rt60_s * RATE_HZ).round() as usize;
    let mut rng = Rng::new(seed ^ 0x0000_7007_0000_0000);
    let mut response = vec![0.0f64; predelay + tail];
    response[0] = 1.0;
    let decay = (-6.907_755_278_982_137 / (rt60_s * RATE_HZ)).exp(); // 10^-3 in amplitude
    let mut amplitude = 1.0;
    for r in &mut response[predelay..] {
        *r = amplitude * rng.gaussian();
        amplitude *= decay;
    }
    let energy: f64 = response[predelay..].iter().map(|r| r * r).sum();
    let scale = wet / energy.max(1e-300).sqrt();
    for r in &mut response[predelay..] {
        *r *= scale;
    }
    let n = (samples.len() + response.len()).next_power_of_two();
    let mut planner = realfft::RealFftPlanner::<f64>::new();
    let forward = planner.plan_fft_forward(n);
    let inverse = planner.plan_fft_inverse(n);
    let spectrum_of = |x: &mut Vec<f64>| {
        x.resize(n, 0.0);
        let mut spectrum = forward.make_output_vec();
        forward
            .process(x, &mut spectrum)
            .expect("buffers made for this plan");
        spectrum
    };
    let mut signal: Vec<f64> = samples.iter().map(|&x| f64::from(x)).collect();
    let a = spectrum_of(&mut signal);
    let b = spectrum_of(&mut response);
    let mut product: Vec<_> = a.iter().zip(&b).map(|(x, y)| x * y).collect();
    // Real signals: the DC and Nyquist bins are real (rounding leaves a trace of imaginary).
    for bin in [0, product.len() - 1] {
        product[bin].im = 0.0;
    }
    let mut out = inverse.make_output_vec();
    inverse
        .process(&mut product, &mut out)
        .expect("buffers made for this plan");
    out[..samples.len()]
        .iter()
        .map(|&x| (x / n as f64) as f32)
        .collect()
}

/// A small seeded generator (splitmix64), so the set needs no dependency.
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x853C_49E6_748F_EA9B)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    fn gaussian(&mut self) -> f64 {
        let u = 1.0 - self.uniform();
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Frames and errors gathered over one or more signals.
#[derive(Debug, Clone, Default)]
pub struct Tally {
    /// |cents| of the guess on every truth-voiced frame (∞ without a guess).
    errors: Vec<f64>,
    /// Same, held frames only.
    held: Vec<f64>,
    /// Truth-voiced frames the detector called voiced, and those also within 50 cents.
    voiced_hits: usize,
    voiced_within_50: usize,
    /// Truth-voiced frames whose guess is more than 20 % off.
    gross: usize,
    unvoiced: usize,
    false_alarms: usize,
}

impl Tally {
    /// Scores one frame.
    pub fn add(&mut self, truth: &TruthFrame, estimate: &Estimate) {
        if truth.hz > 0.0 {
            let guess = estimate.candidate_hz;
            let cents = if guess > 0.0 {
                (1200.0 * (guess / truth.hz).log2()).abs()
            } else {
                f64::INFINITY
            };
            self.errors.push(cents);
            if truth.held {
                self.held.push(cents);
            }
            if !(guess > 0.0 && (guess / truth.hz - 1.0).abs() <= 0.2) {
                self.gross += 1;
            }
            if estimate.voiced() {
                self.voiced_hits += 1;
                if cents <= 50.0 {
                    self.voiced_within_50 += 1;
                }
            }
        } else {
            self.unvoiced += 1;
            if estimate.voiced() {
                self.false_alarms += 1;
            }
        }
    }

    /// Adds another tally's frames.
    pub fn merge(&mut self, other: &Tally) {
        self.errors.extend_from_slice(&other.errors);
        self.held.extend_from_slice(&other.held);
        self.voiced_hits += other.voiced_hits;
        self.voiced_within_50 += other.voiced_within_50;
        self.gross += other.gross;
        self.unvoiced += other.unvoiced;
        self.false_alarms += other.false_alarms;
    }

    /// The scores (see the module documentation).
    pub fn scores(&self) -> Scores {
        let voiced = self.errors.len();
        let frac = |count: usize, of: usize| {
            if of == 0 {
                f64::NAN
            } else {
                count as f64 / of as f64
            }
        };
        let within = |limit: f64| self.errors.iter().filter(|&&e| e <= limit).count();
        Scores {
            frames: voiced + self.unvoiced,
            voiced_frames: voiced,
            held_frames: self.held.len(),
            rpa50: frac(within(50.0), voiced),
            rpa50_voiced: frac(self.voiced_within_50, voiced),
            rpa10: frac(within(10.0), voiced),
            ger20: frac(self.gross, voiced),
            median_cents: percentile(&self.errors, 0.5),
            p95_cents: percentile(&self.errors, 0.95),
            held_median_cents: percentile(&self.held, 0.5),
            held_p95_cents: percentile(&self.held, 0.95),
            voicing_recall: frac(self.voiced_hits, voiced),
            voicing_false_alarm: frac(self.false_alarms, self.unvoiced),
        }
    }
}

/// Nearest-rank percentile (NaN when empty).
fn percentile(values: &[f64], q: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

/// The scores of a [`Tally`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scores {
    pub frames: usize,
    pub voiced_frames: usize,
    pub held_frames: usize,
    pub rpa50: f64,
    pub rpa50_voiced: f64,
    pub rpa10: f64,
    pub ger20: f64,
    pub median_cents: f64,
    pub p95_cents: f64,
    pub held_median_cents: f64,
    pub held_p95_cents: f64,
    pub voicing_recall: f64,
    pub voicing_false_alarm: f64,
}

/// Runs a fresh detector with `settings` over `signal` under `condition`, one estimate per
/// truth frame, and scores it. With `near = Some((hz, cents))` every estimate is
/// [`PitchDetector::estimate_near`] that pitch.
pub fn score(
    settings: &DetectorSettings,
    signal: &Signal,
    condition: Condition,
    near: Option<(f64, f64)>,
) -> Result<Tally, DetectorError> {
    let mut detector = PitchDetector::new(settings.clone())?;
    let samples = signal.with(condition);
    let mut tally = Tally::default();
    let mut k = 0;
    let (window, centre) = (detector.window(), detector.centre());
    frames(&samples, window, centre, FRAME_HOP, |_, frame| {
        let estimate = match near {
            Some((hz, cents)) => detector.estimate_near(frame, hz, cents),
            None => detector.estimate(frame),
        };
        if let Some(truth) = signal.truth.get(k) {
            tally.add(truth, &estimate);
        }
        k += 1;
    });
    Ok(tally)
}
