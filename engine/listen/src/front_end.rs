//! The microphone front end: what a real room adds to the instrument's sound, taken off
//! before anything listens.
//!
//! A microphone in a lab hears more than the instrument. Its interface may add a **DC offset**,
//! which raises every level measured in silence. Ground loops and lights add **mains hum**:
//! 50 Hz (60 Hz in the Americas) and its harmonics, stationary, a few tenths of a hertz off
//! nominal. The 3rd harmonic at 150 Hz sits beside the otamatone's lowest note (D3, 146.8 Hz):
//! in the silences between notes the detector hears it as a pitch. The **level** is wherever
//! someone last left the gain knob, and when that was too high, the loud notes **clip**. The
//! simulator's sound has none of this; a recording made in a room has all of it.
//!
//! * [`measure_room`] looks at audio in which the instrument is silent: the longest quiet
//!   stretch of a recording ([`quiet_stretch`]; a run's lead-in). It returns the DC offset, the
//!   noise floor, and the hum. For 50 and for 60 Hz, the mains frequency is refined within
//!   ±[`MAINS_DRIFT_HZ`] by the summed power of its first [`HUM_HARMONICS`] harmonics. A
//!   harmonic is hum when it stands [`HUM_PROMINENCE_DB`] above the spectrum 3–8 Hz either side
//!   of it.
//! * [`FrontEnd`] filters a stream, sample by sample, without allocating: each hum harmonic
//!   found is subtracted (a sinusoid that follows the room while it is quiet, held while music
//!   plays), then a DC blocker (a one-pole high-pass at [`DC_CUTOFF_HZ`]) takes what is left of
//!   the offset. Nothing else is touched: a note 2 Hz from a hum harmonic keeps its level.
//! * [`clipping`] finds runs of samples at full scale, with their times.
//! * [`level_gain`] is the gain that brings a quiet recording's loud notes up to
//!   [`TARGET_LEVEL`]. The detector's silence gate (`min_rms`) is absolute, so a microphone
//!   turned low would otherwise sound like silence. A loud recording is never turned down.
//! * [`condition_recording`] applies all of them to a whole recording.

use std::f64::consts::TAU;

/// Mains frequencies in use, Hz.
pub const MAINS_HZ: [f64; 2] = [50.0, 60.0];
/// How far the mains may run from nominal, Hz. Grids hold ±0.2 Hz; a generator may drift
/// further.
pub const MAINS_DRIFT_HZ: f64 = 0.5;
/// How many harmonics of the mains are looked at: up to 600 Hz (50 Hz) or 720 Hz (60 Hz),
/// where a transformer's or a dimmer's hum still has energy.
pub const HUM_HARMONICS: u32 = 12;
/// How far a harmonic must stand above the spectrum beside it to count as hum, dB. Hum stands
/// 30–50 dB above a microphone's noise in a second of audio. At 12 dB against the median beside
/// it, white noise alone passed at one harmonic in one of six test seeds; at 20 dB against the
/// mean power beside it, in none.
pub const HUM_PROMINENCE_DB: f64 = 20.0;
/// Quieter than this a hum harmonic is below any microphone's own noise, and is left alone.
pub const HUM_FLOOR_DBFS: f64 = -100.0;
/// The shortest silent audio that the hum is measured on, s. One second resolves the
/// harmonics a hertz apart; half a second is the least that tells hum from noise.
pub const MIN_QUIET_S: f64 = 0.5;
/// The DC blocker's corner, Hz: far below any instrument's lowest note (a double bass's E1 is
/// 41 Hz). The blocker's group delay at 140 Hz is 0.2 ms.
pub const DC_CUTOFF_HZ: f64 = 20.0;
/// A sample this close to full scale is taken as clipped when its neighbour is too.
pub const CLIP_LEVEL: f32 = 0.999;
/// Clipped samples closer together than this are one clipping event, s.
pub const CLIP_GAP_S: f64 = 0.1;
/// The loud level a quiet recording is brought up to, RMS (−20 dBFS).
pub const TARGET_LEVEL: f64 = 0.1;
/// How far above what is left of the room (its conditioned quiet stretch) the detector's
/// silence gate is set, dB: above the level a quiet frame reaches (a 15 ms frame of steady
/// noise varies by a few tenths of a dB), below most frames of notes 10 dB over a steady noise
/// floor (on average 10.4 dB above it, noise included; softer at their starts and ends). On
/// the SoundFont set at 10 dB SNR (docs/pitch-detection.md) RPA50 was 11.9 % with this at 12 dB,
/// 83.9 % at 6 dB and 90.2 % at 3 dB, against 92.6 % without the front end.
pub const GATE_ABOVE_ROOM_DB: f64 = 3.0;
/// The most a recording is amplified by (+60 dB): beyond that it is noise, not a quiet
/// instrument.
pub const MAX_GAIN: f64 = 1000.0;

/// One harmonic of the mains hum, as measured.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HumHarmonic {
    /// 1 is the mains frequency itself.
    pub harmonic: u32,
    /// Its level: the amplitude of its sine against full scale, dBFS.
    pub dbfs: f64,
    /// Its phase at the first sample of the audio it was measured on, rad (a cosine's).
    pub phase_rad: f64,
}

/// Mains hum found in a room.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Hum {
    /// The mains frequency as measured, Hz (50 or 60 Hz nominal).
    pub mains_hz: f64,
    /// The harmonics found.
    pub harmonics: Vec<HumHarmonic>,
}

/// What a room adds while the instrument is silent.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RoomNoise {
    /// The mean of the audio, full scale = 1.
    pub dc: f64,
    /// The RMS level about that mean, dBFS (−∞ for digital silence).
    pub noise_dbfs: f64,
    /// The mains hum, if there is any.
    pub hum: Option<Hum>,
    /// How much audio this was measured on, s.
    pub measured_s: f64,
}

impl RoomNoise {
    /// The room's noise without its hum, RMS.
    pub fn floor_rms(&self) -> f64 {
        let total = 10f64.powf(self.noise_dbfs / 10.0);
        let hum: f64 = self.hum.as_ref().map_or(0.0, |hum| {
            hum.harmonics
                .iter()
                .map(|h| 10f64.powf(h.dbfs / 10.0) / 2.0)
                .sum()
        });
        (total - hum).max(total * 1e-6).sqrt()
    }
}

/// The DC offset, noise floor and mains hum of `quiet` (audio in which the instrument is
/// silent) at `rate` Hz. Hum is looked for only in at least [`MIN_QUIET_S`] of audio.
pub fn measure_room(quiet: &[f32], rate: f64) -> RoomNoise {
    let n = quiet.len();
    let measured_s = n as f64 / rate;
    if n == 0 {
        return RoomNoise {
            dc: 0.0,
            noise_dbfs: f64::NEG_INFINITY,
            hum: None,
            measured_s,
        };
    }
    let dc = quiet.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
    let power = quiet
        .iter()
        .map(|&x| (f64::from(x) - dc).powi(2))
        .sum::<f64>()
        / n as f64;
    let hum = (measured_s >= MIN_QUIET_S)
        .then(|| find_hum(quiet, dc, rate))
        .flatten();
    RoomNoise {
        dc,
        noise_dbfs: 10.0 * power.log10(),
        hum,
        measured_s,
    }
}

/// `x` with its mean `dc` taken off, through a Hann window: the signal whose sines the hum
/// search measures, at a thousand frequencies or so, made once.
struct Windowed {
    samples: Vec<f64>,
    window_sum: f64,
}

/// Frequencies measured together in one pass over the audio (a vector register's worth).
const LANES: usize = 4;
/// The rotations are renormalised after each block of this many samples: their length drifts
/// by ε a step.
const RENORMALISE_EVERY: usize = 1024;

impl Windowed {
    fn new(x: &[f32], dc: f64) -> Windowed {
        let n = x.len();
        let hann_step = (TAU / n as f64).cos();
        // cos(2πi/n) by the recurrence c[i+1] = 2 cos(2π/n) c[i] − c[i−1].
        let (mut c_prev, mut c) = (hann_step, 1.0f64);
        let mut window_sum = 0.0;
        let samples = x
            .iter()
            .map(|&v| {
                let hann = 0.5 - 0.5 * c;
                let next = 2.0 * hann_step * c - c_prev;
                (c_prev, c) = (c, next);
                window_sum += hann;
                (f64::from(v) - dc) * hann
            })
            .collect();
        Windowed {
            samples,
            window_sum,
        }
    }

    /// The sine at each of `hz`: its amplitude and its (cosine) phase at the first sample. A
    /// single-bin DFT, exact at any frequency, not only at the FFT's bins; [`LANES`]
    /// frequencies a pass.
    fn phasors(&self, hz: &[f64], rate: f64) -> Vec<(f64, f64)> {
        let scale = 2.0 / self.window_sum.max(f64::MIN_POSITIVE);
        let mut out = Vec::with_capacity(hz.len());
        for group in hz.chunks(LANES) {
            // e^{−jωi} by rotation; lanes past the group's end turn at 0 Hz, unread.
            let (mut step_re, mut step_im) = ([1.0f64; LANES], [0.0f64; LANES]);
            for (k, &f) in group.iter().enumerate() {
                let w = TAU * f / rate;
                (step_re[k], step_im[k]) = (w.cos(), -w.sin());
            }
            let (mut rot_re, mut rot_im) = ([1.0f64; LANES], [0.0f64; LANES]);
            let (mut re, mut im) = ([0.0f64; LANES], [0.0f64; LANES]);
            for block in self.samples.chunks(RENORMALISE_EVERY) {
                for &v in block {
                    for k in 0..LANES {
                        re[k] += v * rot_re[k];
                        im[k] += v * rot_im[k];
                        (rot_re[k], rot_im[k]) = (
                            rot_re[k] * step_re[k] - rot_im[k] * step_im[k],
                            rot_re[k] * step_im[k] + rot_im[k] * step_re[k],
                        );
                    }
                }
                if block.len() == RENORMALISE_EVERY {
                    for k in 0..LANES {
                        let length = rot_re[k].hypot(rot_im[k]);
                        (rot_re[k], rot_im[k]) = (rot_re[k] / length, rot_im[k] / length);
                    }
                }
            }
            out.extend(
                (0..group.len())
                    .map(|k| ((re[k] * scale).hypot(im[k] * scale), im[k].atan2(re[k]))),
            );
        }
        out
    }

    fn amplitudes(&self, hz: &[f64], rate: f64) -> impl Iterator<Item = f64> {
        self.phasors(hz, rate)
            .into_iter()
            .map(|(amplitude, _)| amplitude)
    }
}

/// The amplitude of the sine at `hz` in `x` (its mean `dc` taken off), through a Hann window.
#[cfg(test)]
fn amplitude_at(x: &[f32], dc: f64, hz: f64, rate: f64) -> f64 {
    Windowed::new(x, dc).phasors(&[hz], rate)[0].0
}

/// The hum of one mains frequency: the frequency refined by the summed power of its harmonics,
/// then the harmonics that stand out.
fn hum_near(x: &Windowed, nominal: f64, rate: f64) -> Option<Hum> {
    let nyquist = rate / 2.0;
    let harmonics: Vec<u32> = (1..=HUM_HARMONICS)
        .filter(|&h| f64::from(h) * (nominal + MAINS_DRIFT_HZ) + 6.0 < nyquist)
        .collect();
    let power_at = |f: f64| -> f64 {
        let at: Vec<f64> = harmonics.iter().map(|&h| f64::from(h) * f).collect();
        x.amplitudes(&at, rate).map(|a| a.powi(2)).sum()
    };
    // A grid 0.05 Hz apart, then three parabolas through the log power about the best point
    // (each a step five times finer): a hum harmonic's model must sit within a few hundredths
    // of a hertz of it, and the 12th harmonic moves twelve times as far as the mains.
    let mut step = 0.05;
    let points = (2.0 * MAINS_DRIFT_HZ / step).round() as usize;
    let mut best = (nominal, f64::NEG_INFINITY);
    for k in 0..=points {
        let f = nominal - MAINS_DRIFT_HZ + k as f64 * step;
        let power = power_at(f);
        if power > best.1 {
            best = (f, power);
        }
    }
    for _ in 0..3 {
        let (f, p0) = best;
        let (below, above) = (power_at(f - step), power_at(f + step));
        let (l, c, r) = (
            below.max(1e-300).ln(),
            p0.max(1e-300).ln(),
            above.max(1e-300).ln(),
        );
        let curvature = l - 2.0 * c + r;
        let shift = if curvature < 0.0 {
            (0.5 * (l - r) / curvature).clamp(-1.0, 1.0) * step
        } else {
            0.0
        };
        let f = (f + shift).clamp(nominal - MAINS_DRIFT_HZ, nominal + MAINS_DRIFT_HZ);
        best = (f, power_at(f));
        step /= 5.0;
    }
    let mains_hz = best.0;
    let prominence = 10f64.powf(HUM_PROMINENCE_DB / 10.0);
    let at: Vec<f64> = harmonics.iter().map(|&h| f64::from(h) * mains_hz).collect();
    let levels = x.phasors(&at, rate);
    let found: Vec<HumHarmonic> = harmonics
        .iter()
        .zip(at)
        .zip(levels)
        .filter_map(|((&h, f), (level, phase_rad))| {
            // The mean power 3–8 Hz either side: steadier than a median of so few.
            let beside: Vec<f64> = [3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
                .iter()
                .flat_map(|d| [f - d, f + d])
                .collect();
            let beside = x.amplitudes(&beside, rate).map(|a| a.powi(2)).sum::<f64>() / 12.0;
            let dbfs = 20.0 * level.log10();
            (level.powi(2) >= prominence * beside && dbfs >= HUM_FLOOR_DBFS).then_some(
                HumHarmonic {
                    harmonic: h,
                    dbfs,
                    phase_rad,
                },
            )
        })
        .collect();
    (!found.is_empty()).then_some(Hum {
        mains_hz,
        harmonics: found,
    })
}

/// The mains hum in `x`: the one of 50 and 60 Hz whose harmonics found carry more power.
fn find_hum(x: &[f32], dc: f64, rate: f64) -> Option<Hum> {
    let power = |hum: &Hum| -> f64 {
        hum.harmonics
            .iter()
            .map(|h| 10f64.powf(h.dbfs / 10.0))
            .sum()
    };
    let windowed = Windowed::new(x, dc);
    MAINS_HZ
        .iter()
        .filter_map(|&nominal| hum_near(&windowed, nominal, rate))
        .max_by(|a, b| power(a).total_cmp(&power(b)))
}

/// One harmonic of the hum, cancelled: its model's amplitude and phase (as the weights of a
/// cosine and a sine at its frequency) and the oscillator that follows the audio's sample
/// index.
#[derive(Debug, Clone)]
struct Canceller {
    /// e^{jωn} at the next sample, and e^{±jω} a sample (the sign: the direction).
    phasor: (f64, f64),
    step: (f64, f64),
    /// ±ω, rad a sample.
    w: f64,
    /// The hum is `weights.0 · cos ωn + weights.1 · sin ωn`.
    weights: (f64, f64),
}

/// The streaming front end: the mains hum subtracted, then a DC blocker. `[any]`, one thread
/// at a time; [`process`](Self::process) does not allocate.
///
/// The hum is *subtracted*, harmonic by harmonic, as a sinusoid of the measured frequency whose
/// amplitude and phase follow the room while it is quiet and are held while anything louder
/// plays (a gated adaptive canceller, as Widrow's with a sinusoidal reference). A notch filter
/// would take the hum out too, but it rings at its frequency after every note that comes near
/// it: in this module's room test a notch 1 Hz wide at 150.4 Hz left a pure tone after each D3
/// (146.8 Hz) that the detector heard as a note for up to 0.6 s. The canceller starts from the
/// measured hum, so it is hum-free from the first sample; the DC blocker starts at the room's
/// offset.
#[derive(Debug, Clone)]
pub struct FrontEnd {
    cancellers: Vec<Canceller>,
    /// The adaptation's gain per sample: the weights follow the room in [`ADAPT_S`].
    rate_of_adaptation: f64,
    /// Quiet enough to follow the room: a block's output RMS at most this.
    quiet_rms: f64,
    block: usize,
    /// How far into the current block the audio is.
    block_len: usize,
    /// The room's offset, taken off first.
    dc: f64,
    /// The DC blocker y[n] = x[n] − x[n−1] + r·y[n−1]: its pole and its state.
    pole: f64,
    previous_in: f64,
    previous_out: f64,
}

/// How fast the hum's model follows the room while it is quiet, s (its time constant). The
/// model runs at the measured frequency, so a mains that has drifted since by δ turns against
/// it, and the model lags by about 2π · h · δ · ADAPT_S of harmonic h: 6 % for the 3rd harmonic
/// of a mains 0.03 Hz off. Slower (0.5 s) left a quarter of it.
pub const ADAPT_S: f64 = 0.1;
/// The blocks over which quiet is judged, s.
const BLOCK_S: f64 = 0.010;
/// At most this many harmonics are cancelled (all that [`HUM_HARMONICS`] finds).
const MAX_CANCELLERS: usize = HUM_HARMONICS as usize;

impl FrontEnd {
    /// The front end for audio at `rate` Hz from `room`, whose first sample is sample `at` of
    /// the audio `room` was measured on (0: the same start; negative: before it). With
    /// `backward` it filters time-reversed audio: its first sample is `at`, its next `at − 1`.
    pub fn new(rate: f64, room: &RoomNoise, at: i64, backward: bool) -> FrontEnd {
        let cancellers: Vec<Canceller> = room
            .hum
            .iter()
            .flat_map(|hum| {
                hum.harmonics.iter().map(move |h| {
                    let w = TAU * f64::from(h.harmonic) * hum.mains_hz / rate;
                    let amplitude = 10f64.powf(h.dbfs / 20.0);
                    let start = w * at as f64;
                    Canceller {
                        phasor: (start.cos(), start.sin()),
                        step: (w.cos(), if backward { -w.sin() } else { w.sin() }),
                        w: if backward { -w } else { w },
                        // A cos(ωn + φ) = A cos φ · cos ωn − A sin φ · sin ωn.
                        weights: (
                            amplitude * h.phase_rad.cos(),
                            -amplitude * h.phase_rad.sin(),
                        ),
                    }
                })
            })
            .collect();
        let hum_rms = room.hum.as_ref().map_or(0.0, |hum| {
            hum.harmonics
                .iter()
                .map(|h| 10f64.powf(h.dbfs / 10.0) / 2.0)
                .sum::<f64>()
                .sqrt()
        });
        FrontEnd {
            cancellers,
            // LMS on a cosine and a sine of amplitude 1 (power 1/2 each): the error falls
            // as (1 − μ/2)ⁿ.
            rate_of_adaptation: 2.0 / (ADAPT_S * rate),
            quiet_rms: (4.0 * room.floor_rms()).max(0.3 * hum_rms),
            block: ((BLOCK_S * rate).round() as usize).max(1),
            block_len: 0,
            dc: room.dc,
            pole: (-TAU * DC_CUTOFF_HZ / rate).exp(),
            previous_in: 0.0,
            previous_out: 0.0,
        }
    }

    /// Filters `samples` in place, continuing from the previous call.
    pub fn process(&mut self, samples: &mut [f32]) {
        let mut rest = samples;
        while !rest.is_empty() {
            let n = (self.block - self.block_len).min(rest.len());
            let (now, later) = rest.split_at_mut(n);
            // The weights follow the room only through a block that is quiet once the hum is
            // taken out: judged on the block itself before it is filtered, so that a note's
            // first milliseconds never reach them.
            let adapt = self.rms_without_hum(now) <= self.quiet_rms;
            self.run(now, adapt);
            self.block_len = (self.block_len + n) % self.block;
            rest = later;
        }
    }

    /// Moves on by `samples` that will not be filtered (a gap put into the audio in their
    /// place): the hum went on meanwhile, and its model must be where the hum is.
    pub fn skip(&mut self, samples: u64) {
        for c in &mut self.cancellers {
            let turn = c.w * samples as f64;
            let (re, im) = c.phasor;
            let (cos, sin) = (turn.cos(), turn.sin());
            c.phasor = (re * cos - im * sin, re * sin + im * cos);
        }
    }

    /// The RMS of `samples` less the hum, the weights held.
    fn rms_without_hum(&self, samples: &[f32]) -> f64 {
        let mut energy = 0.0;
        let mut at = [(0.0f64, 0.0f64); MAX_CANCELLERS];
        for (slot, c) in at.iter_mut().zip(&self.cancellers) {
            *slot = c.phasor;
        }
        for &sample in samples {
            let mut e = f64::from(sample) - self.dc;
            for (p, c) in at.iter_mut().zip(&self.cancellers) {
                e -= c.weights.0 * p.0 + c.weights.1 * p.1;
                *p = (
                    p.0 * c.step.0 - p.1 * c.step.1,
                    p.0 * c.step.1 + p.1 * c.step.0,
                );
            }
            energy += e * e;
        }
        (energy / samples.len().max(1) as f64).sqrt()
    }

    fn run(&mut self, samples: &mut [f32], adapt: bool) {
        for sample in samples {
            let x = f64::from(*sample) - self.dc;
            let mut hum = 0.0;
            for c in &self.cancellers {
                hum += c.weights.0 * c.phasor.0 + c.weights.1 * c.phasor.1;
            }
            let e = x - hum;
            for c in &mut self.cancellers {
                if adapt {
                    c.weights.0 += self.rate_of_adaptation * e * c.phasor.0;
                    c.weights.1 += self.rate_of_adaptation * e * c.phasor.1;
                }
                let (re, im) = c.phasor;
                c.phasor = (re * c.step.0 - im * c.step.1, re * c.step.1 + im * c.step.0);
            }
            // The DC blocker takes what the room's offset did not (an offset that drifts).
            let y = e - self.previous_in + self.pole * self.previous_out;
            self.previous_in = e;
            self.previous_out = y;
            *sample = y as f32;
        }
        // The oscillators' length drifts by ε a step: put it right once a block.
        for c in &mut self.cancellers {
            let length = c.phasor.0.hypot(c.phasor.1);
            c.phasor = (c.phasor.0 / length, c.phasor.1 / length);
        }
    }
}

/// A stretch of audio that clipped.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Clip {
    /// From the first to the last clipped sample, s from the start of the audio.
    pub start_s: f64,
    pub end_s: f64,
    /// How many samples were at full scale.
    pub samples: usize,
}

/// Where `samples` clipped: runs of two or more samples at [`CLIP_LEVEL`] or beyond, those
/// within [`CLIP_GAP_S`] of each other taken together.
pub fn clipping(samples: &[f32], rate: f64) -> Vec<Clip> {
    let gap = (CLIP_GAP_S * rate) as usize;
    let mut clips: Vec<Clip> = Vec::new();
    let mut last: Option<usize> = None;
    let at_full_scale = |i: usize| samples.get(i).is_some_and(|x| x.abs() >= CLIP_LEVEL);
    for i in 0..samples.len() {
        if !(at_full_scale(i) && (at_full_scale(i + 1) || (i > 0 && at_full_scale(i - 1)))) {
            continue;
        }
        let time = i as f64 / rate;
        match (clips.last_mut(), last) {
            (Some(clip), Some(l)) if i - l <= gap => {
                clip.end_s = time;
                clip.samples += 1;
            }
            _ => clips.push(Clip {
                start_s: time,
                end_s: time,
                samples: 1,
            }),
        }
        last = Some(i);
    }
    clips
}

/// The loud level of `samples`: the 95th percentile of their RMS over 10 ms stretches (a
/// recording's loud notes, not its one loudest click).
pub fn loud_level(samples: &[f32], rate: f64) -> f64 {
    let mut levels = levels(samples, ((0.010 * rate).round() as usize).max(1));
    if levels.is_empty() {
        return 0.0;
    }
    levels.sort_by(f64::total_cmp);
    levels[((levels.len() - 1) as f64 * 0.95).round() as usize]
}

/// The RMS of `samples` about their mean (0 for none).
fn deviation(samples: &[f32]) -> f64 {
    if samples.is_empty() {
        return 0.0;
    }
    let n = samples.len() as f64;
    let mean = samples.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    (samples
        .iter()
        .map(|&x| (f64::from(x) - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

/// The level of each `hop` samples: their RMS about their own mean (a DC offset is not sound).
fn levels(samples: &[f32], hop: usize) -> Vec<f64> {
    samples.chunks(hop).map(deviation).collect()
}

/// The gain that brings the loud level of `samples` to [`TARGET_LEVEL`]: at least 1 (a loud
/// recording is left as it is), at most [`MAX_GAIN`].
pub fn level_gain(samples: &[f32], rate: f64) -> f64 {
    let loud = loud_level(samples, rate);
    if loud > 0.0 {
        (TARGET_LEVEL / loud).clamp(1.0, MAX_GAIN)
    } else {
        1.0
    }
}

/// The longest stretch of `samples` in which the instrument is silent: consecutive 50 ms
/// stretches whose level (RMS about their own mean: a DC offset is not sound) stays within 6 dB
/// of the quietest tenth of them, and 10 dB below the loud level, so that a recording that
/// never pauses yields nothing. A sample range.
pub fn quiet_stretch(samples: &[f32], rate: f64) -> std::ops::Range<usize> {
    let hop = ((0.050 * rate).round() as usize).max(1);
    let levels = levels(samples, hop);
    if levels.is_empty() {
        return 0..0;
    }
    let mut sorted = levels.clone();
    sorted.sort_by(f64::total_cmp);
    let quiet = sorted[(sorted.len() - 1) / 10];
    let loud = sorted[((sorted.len() - 1) as f64 * 0.95).round() as usize];
    let limit = (2.0 * quiet).min(0.3 * loud);
    let (mut best, mut run_start) = (0..0, None);
    for (i, &level) in levels
        .iter()
        .chain(std::iter::once(&f64::INFINITY))
        .enumerate()
    {
        match (level <= limit, run_start) {
            (true, None) => run_start = Some(i),
            (false, Some(s)) => {
                if i - s > best.len() {
                    best = s..i;
                }
                run_start = None;
            }
            _ => {}
        }
    }
    (best.start * hop).min(samples.len())..(best.end * hop).min(samples.len())
}

/// What the front end found in a recording and did to it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Findings {
    /// What the room added, measured on the recording's longest quiet stretch (its DC on the
    /// whole recording).
    pub room: RoomNoise,
    /// The gain applied, dB.
    pub gain_db: f64,
    /// Where the recording clipped (before any gain).
    pub clips: Vec<Clip>,
    /// The level of the conditioned quiet stretch, RMS: what is left of the room.
    pub residual_rms: f64,
}

/// A recording made ready to listen to.
#[derive(Debug, Clone, PartialEq)]
pub struct Conditioned {
    /// The hum-free, DC-free, levelled samples.
    pub samples: Vec<f32>,
    pub findings: Findings,
}

impl Findings {
    /// The detector's silence gate for this recording: `default`, or [`GATE_ABOVE_ROOM_DB`]
    /// above what is left of the room where that is higher (the gain raised the room too).
    pub fn min_rms(&self, default: f64) -> f64 {
        default.max(self.residual_rms * 10f64.powf(GATE_ABOVE_ROOM_DB / 20.0))
    }

    /// What was done, in one line (for a command's summary).
    pub fn summary(&self) -> String {
        let mut parts = vec![self.room.summary()];
        if self.gain_db > 0.0 {
            parts.push(format!("level raised {:.1} dB", self.gain_db));
        }
        format!("front end: {}", parts.join("; "))
    }

    /// A warning for the clipping, naming its times, or `None`.
    pub fn clipping_warning(&self) -> Option<String> {
        clipping_warning(&self.clips)
    }
}

impl RoomNoise {
    /// What the front end takes out of the room's audio, in a few words: the DC offset and the
    /// hum (or why none).
    pub fn summary(&self) -> String {
        let mut parts = vec![format!("DC {:+.4} removed", self.dc)];
        match &self.hum {
            Some(hum) => parts.push(format!(
                "mains hum at {:.2} Hz subtracted (harmonic{} {})",
                hum.mains_hz,
                if hum.harmonics.len() == 1 { "" } else { "s" },
                hum.harmonics
                    .iter()
                    .map(|h| format!("{}: {:.0} dBFS", h.harmonic, h.dbfs))
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
            None if self.measured_s < MIN_QUIET_S => parts.push(format!(
                "no hum measured (the longest quiet stretch is {:.2} s, under {MIN_QUIET_S} s)",
                self.measured_s
            )),
            None => parts.push(format!(
                "no mains hum (measured on {:.1} s)",
                self.measured_s
            )),
        }
        parts.join("; ")
    }
}

/// "the audio clipped at 3.21 s (and 4 more times, up to 7.80 s): …", or `None` for no clips.
pub fn clipping_warning(clips: &[Clip]) -> Option<String> {
    let first = clips.first()?;
    let last = clips.last()?;
    let more = match clips.len() {
        1 => String::new(),
        n => format!(
            " and {} more time{}, up to {:.2} s",
            n - 1,
            if n == 2 { "" } else { "s" },
            last.end_s
        ),
    };
    Some(format!(
        "the audio clipped (samples at full scale) at {:.2} s{more}: pitch and level there are unreliable; turn the microphone's input gain down until the loudest notes stay below full scale",
        first.start_s
    ))
}

/// [`measure_room`] on the longest quiet stretch of `samples` (the DC on all of them), the
/// [`FrontEnd`] over all of them, [`clipping`] and [`level_gain`].
pub fn condition_recording(samples: &[f32], rate: f64) -> Conditioned {
    let clips = clipping(samples, rate);
    let quiet = quiet_stretch(samples, rate);
    let mut room = measure_room(&samples[quiet.clone()], rate);
    room.dc = if samples.is_empty() {
        0.0
    } else {
        samples.iter().map(|&x| f64::from(x)).sum::<f64>() / samples.len() as f64
    };
    // From the quiet stretch's start, where the hum was measured, both ways: its phase is
    // known best there (a frequency a hundredth of a hertz off turns it further the further
    // from it, until the next quiet stretch puts it right).
    let mut filtered = samples.to_vec();
    let (before, after) = filtered.split_at_mut(quiet.start);
    FrontEnd::new(rate, &room, 0, false).process(after);
    before.reverse();
    FrontEnd::new(rate, &room, -1, true).process(before);
    before.reverse();
    let gain = level_gain(&filtered, rate);
    if gain != 1.0 {
        for x in &mut filtered {
            *x = (f64::from(*x) * gain) as f32;
        }
    }
    let left = &filtered[quiet];
    let residual_rms = deviation(left);
    Conditioned {
        samples: filtered,
        findings: Findings {
            room,
            gain_db: 20.0 * gain.log10(),
            clips,
            residual_rms,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DetectorSettings, pitch_track};

    const RATE: f64 = 44_100.0;

    /// Seeded white noise in −1..1 (xorshift).
    fn noise(seed: u64, len: usize, amplitude: f64) -> Vec<f32> {
        let mut state = seed | 1;
        (0..len)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32 * amplitude as f32
            })
            .collect()
    }

    /// Adds hum: each `(harmonic, dBFS)` of `mains` Hz, with a phase of its own.
    fn add_hum(x: &mut [f32], mains: f64, harmonics: &[(u32, f64)]) {
        for (i, v) in x.iter_mut().enumerate() {
            let t = i as f64 / RATE;
            for &(h, dbfs) in harmonics {
                let a = 10f64.powf(dbfs / 20.0);
                *v += (a * (TAU * f64::from(h) * mains * t + f64::from(h)).sin()) as f32;
            }
        }
    }

    fn sine(hz: f64, amplitude: f64, len: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (amplitude * (TAU * hz * i as f64 / RATE).sin()) as f32)
            .collect()
    }

    #[test]
    fn hum_is_found_at_its_measured_frequency_with_its_harmonics() {
        let harmonics = [(1, -40.0), (2, -46.0), (3, -50.0), (5, -60.0)];
        let mut quiet = noise(1, (2.0 * RATE) as usize, 3e-4);
        add_hum(&mut quiet, 50.13, &harmonics);
        let room = measure_room(&quiet, RATE);
        let hum = room.hum.expect("hum found");
        assert!((hum.mains_hz - 50.13).abs() < 0.03, "{hum:?}");
        let found: Vec<u32> = hum.harmonics.iter().map(|h| h.harmonic).collect();
        assert_eq!(found, [1, 2, 3, 5], "{hum:?}");
        for (measured, &(h, put)) in hum.harmonics.iter().zip(&harmonics) {
            assert!((measured.dbfs - put).abs() < 1.0, "{hum:?}");
            // add_hum's phase: a sine of phase h, a cosine of phase h − π/2.
            let want = f64::from(h) - std::f64::consts::FRAC_PI_2;
            let off = (measured.phase_rad - want + std::f64::consts::PI).rem_euclid(TAU)
                - std::f64::consts::PI;
            assert!(off.abs() < 0.05, "harmonic {h}: phase off by {off} rad");
        }
        // 60 Hz mains is told from 50 Hz mains.
        let mut american = noise(2, (2.0 * RATE) as usize, 3e-4);
        add_hum(&mut american, 59.9, &[(1, -45.0), (3, -50.0)]);
        let hum = measure_room(&american, RATE).hum.expect("hum found");
        assert!((hum.mains_hz - 59.9).abs() < 0.03, "{hum:?}");
    }

    #[test]
    fn the_phasors_taken_together_are_each_frequency_s_windowed_dft() {
        // Direct sums with cos and sin at every sample, against the rotations taken four
        // frequencies a pass (here 7: a group of four, then a group of three).
        let x: Vec<f32> = noise(7, 5000, 0.3)
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.2 * (TAU * 150.3 * i as f64 / RATE + 0.4).cos() as f32 + 0.1)
            .collect();
        let dc = 0.1;
        let hz = [50.0, 150.3, 151.0, 433.3, 1000.0, 2.5, 7000.0];
        let windowed = Windowed::new(&x, dc);
        let n = x.len() as f64;
        for (&f, (amplitude, phase)) in hz.iter().zip(windowed.phasors(&hz, RATE)) {
            let (mut re, mut im, mut window_sum) = (0.0, 0.0, 0.0);
            for (i, &v) in x.iter().enumerate() {
                let hann = 0.5 - 0.5 * (TAU * i as f64 / n).cos();
                let w = TAU * f * i as f64 / RATE;
                re += (f64::from(v) - dc) * hann * w.cos();
                im -= (f64::from(v) - dc) * hann * w.sin();
                window_sum += hann;
            }
            let want = 2.0 * re.hypot(im) / window_sum;
            assert!(
                (amplitude - want).abs() <= 1e-9 * want.max(1e-3),
                "{f} Hz: {amplitude} against {want}"
            );
            assert!(
                (phase - im.atan2(re)).abs() <= 1e-7,
                "{f} Hz: phase {phase}"
            );
        }
        // The tone itself, at its amplitude and phase.
        let (amplitude, phase) = windowed.phasors(&[150.3], RATE)[0];
        assert!((amplitude - 0.2).abs() < 0.01, "{amplitude}");
        assert!((phase - 0.4).abs() < 0.05, "{phase}");
    }

    #[test]
    fn noise_alone_has_no_hum_and_short_audio_is_not_looked_at() {
        for seed in 0..6 {
            let quiet = noise(seed, RATE as usize, 1e-3);
            let room = measure_room(&quiet, RATE);
            assert_eq!(room.hum, None, "seed {seed}");
            assert!((room.noise_dbfs - (-64.8)).abs() < 0.5, "{room:?}");
        }
        let mut short = noise(9, (0.3 * RATE) as usize, 3e-4);
        add_hum(&mut short, 50.0, &[(1, -30.0)]);
        assert_eq!(measure_room(&short, RATE).hum, None);
    }

    #[test]
    fn the_hum_is_taken_out_and_a_note_beside_it_left_alone() {
        let mut quiet = noise(3, (2.0 * RATE) as usize, 3e-4);
        add_hum(&mut quiet, 50.13, &[(1, -40.0), (3, -40.0)]);
        let room = measure_room(&quiet, RATE);
        let len = (3.0 * RATE) as usize;
        // After a second, the 3rd harmonic is 30 dB down or more.
        let mut hum = vec![0.0f32; len];
        add_hum(&mut hum, 50.13, &[(1, -40.0), (3, -40.0)]);
        FrontEnd::new(RATE, &room, 0, false).process(&mut hum);
        let settled = &hum[RATE as usize..];
        let left = amplitude_at(settled, 0.0, 3.0 * 50.13, RATE);
        assert!(20.0 * left.log10() < -70.0, "{}", 20.0 * left.log10());
        // Started in its steady state, the front end takes the hum out from the first sample.
        let first = &hum[..(0.2 * RATE) as usize];
        let rms =
            (first.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / first.len() as f64).sqrt();
        assert!(20.0 * rms.log10() < -65.0, "{}", 20.0 * rms.log10());
        // A note 2 Hz above a hum harmonic keeps its level.
        let mut note = sine(3.0 * 50.13 + 2.0, 0.1, len);
        FrontEnd::new(RATE, &room, 0, false).process(&mut note);
        let kept = amplitude_at(&note[RATE as usize..], 0.0, 3.0 * 50.13 + 2.0, RATE);
        assert!((kept - 0.1).abs() < 0.002, "{kept}");
        // Without hum, the front end is a DC blocker only: a note keeps its level.
        let clean = measure_room(&noise(4, RATE as usize, 3e-4), RATE);
        let mut note = sine(146.83, 0.1, len);
        FrontEnd::new(RATE, &clean, 0, false).process(&mut note);
        let kept = amplitude_at(&note[RATE as usize..], 0.0, 146.83, RATE);
        assert!((kept - 0.1).abs() < 0.002, "{kept}");
    }

    #[test]
    fn the_hum_s_model_follows_a_mains_that_drifts_while_the_room_is_quiet() {
        // Measured at 50.00 Hz; ten seconds later the grid runs at 50.03 Hz: a model that
        // stood still would be a quarter turn out of phase after 8 s and cancel nothing.
        let mut measured = noise(10, (2.0 * RATE) as usize, 3e-4);
        add_hum(&mut measured, 50.0, &[(1, -40.0), (3, -46.0)]);
        let room = measure_room(&measured, RATE);
        let len = (10.0 * RATE) as usize;
        let mut later = noise(11, len, 3e-4);
        for (i, v) in later.iter_mut().enumerate() {
            // The frequency moves from 50.00 to 50.03 Hz: the phase is its integral.
            let t = i as f64 / RATE;
            let phase = TAU * (50.0 * t + 0.03 * t * t / 20.0);
            *v += (0.01 * (phase + 1.0).sin() + 0.005 * (3.0 * phase + 3.0).sin()) as f32;
        }
        let (input_rms, input) = {
            let last = &later[len - RATE as usize..];
            let rms = |x: &[f32]| {
                (x.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
            };
            (rms(last), last.to_vec())
        };
        FrontEnd::new(RATE, &room, (2.0 * RATE) as i64, false).process(&mut later);
        let last = &later[len - RATE as usize..];
        let left = amplitude_at(last, 0.0, 3.0 * 50.03, RATE);
        assert!(left < 0.1 * 0.005, "3rd harmonic left: {left}");
        let rms =
            (last.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / last.len() as f64).sqrt();
        assert!(rms < 0.2 * input_rms, "{rms} of {input_rms}");
        assert!(!input.is_empty());
    }

    #[test]
    fn after_a_gap_the_hum_s_model_is_where_the_hum_is() {
        let mut quiet = noise(12, (2.0 * RATE) as usize, 3e-4);
        add_hum(&mut quiet, 50.13, &[(3, -40.0)]);
        let room = measure_room(&quiet, RATE);
        let mut hum = vec![0.0f32; (2.0 * RATE) as usize];
        add_hum(&mut hum, 50.13, &[(3, -40.0)]);
        let (before, after) = hum.split_at_mut(RATE as usize);
        // 1,000 samples never came between the two halves (a device's gap).
        let after = &mut after[1000..];
        let mut front_end = FrontEnd::new(RATE, &room, 0, false);
        front_end.process(before);
        front_end.skip(1000);
        front_end.process(after);
        let first = &after[..(0.1 * RATE) as usize];
        assert!(
            20.0 * deviation(first).log10() < -60.0,
            "{}",
            20.0 * deviation(first).log10()
        );
        // Without the skip the model is 1,000 samples out of phase, and the hum comes through.
        let mut again = vec![0.0f32; (2.0 * RATE) as usize];
        add_hum(&mut again, 50.13, &[(3, -40.0)]);
        let (before, after) = again.split_at_mut(RATE as usize);
        let after = &mut after[1000..];
        let mut unaware = FrontEnd::new(RATE, &room, 0, false);
        unaware.process(before);
        unaware.process(after);
        let first = &after[..(0.1 * RATE) as usize];
        assert!(
            20.0 * deviation(first).log10() > -50.0,
            "{}",
            20.0 * deviation(first).log10()
        );
    }

    #[test]
    fn a_dc_offset_is_removed_without_a_jump_at_the_start() {
        let mut x = noise(5, (2.0 * RATE) as usize, 1e-3);
        for v in &mut x {
            *v += 0.05;
        }
        let room = measure_room(&x, RATE);
        assert!((room.dc - 0.05).abs() < 1e-4, "{room:?}");
        FrontEnd::new(RATE, &room, 0, false).process(&mut x);
        assert!(x.iter().all(|v| v.abs() < 0.01), "the offset came through");
        let mean = x[RATE as usize..]
            .iter()
            .map(|&v| f64::from(v))
            .sum::<f64>()
            / RATE;
        assert!(mean.abs() < 1e-4, "{mean}");
    }

    #[test]
    fn clipping_is_found_and_named_by_its_times() {
        let mut x = sine(440.0, 0.5, (4.0 * RATE) as usize);
        for (range, gain) in [(1.0..1.2, 3.0f32), (3.0..3.05, 3.0)] {
            let (s, e) = ((range.start * RATE) as usize, (range.end * RATE) as usize);
            for v in &mut x[s..e] {
                *v = (*v * gain).clamp(-1.0, 1.0);
            }
        }
        let clips = clipping(&x, RATE);
        assert_eq!(clips.len(), 2, "{clips:?}");
        assert!((clips[0].start_s - 1.0).abs() < 0.002 && (clips[0].end_s - 1.2).abs() < 0.003);
        assert!((clips[1].start_s - 3.0).abs() < 0.002, "{clips:?}");
        let warning = clipping_warning(&clips).unwrap();
        assert!(
            warning.contains("at 1.00 s and 1 more time, up to 3.05 s"),
            "{warning}"
        );
        // A loud sine that stays below full scale, and a single full-scale sample, are not
        // clipping.
        let mut loud = sine(440.0, 0.99, RATE as usize);
        loud[1000] = 1.0;
        assert_eq!(clipping(&loud, RATE), []);
        assert_eq!(clipping_warning(&[]), None);
    }

    #[test]
    fn a_quiet_recording_is_raised_and_a_loud_one_left_alone() {
        // Loud level 10 ms RMS of a sine of amplitude a: a/√2.
        let quiet = sine(
            440.0,
            0.1 * 2f64.sqrt() * 10f64.powf(-30.0 / 20.0),
            RATE as usize,
        );
        let gain = level_gain(&quiet, RATE);
        assert!((20.0 * gain.log10() - 30.0).abs() < 0.2, "{gain}");
        assert_eq!(level_gain(&sine(440.0, 0.5, RATE as usize), RATE), 1.0);
        assert_eq!(level_gain(&vec![0.0; 1000], RATE), 1.0);
        let faint = noise(6, RATE as usize, 1e-6);
        assert_eq!(level_gain(&faint, RATE), MAX_GAIN);
    }

    /// A D3 sawtooth note, `seconds` long, at `amplitude`.
    fn d3(amplitude: f64, seconds: f64) -> Vec<f32> {
        (0..(seconds * RATE) as usize)
            .map(|i| {
                let t = i as f64 / RATE;
                (1..=8)
                    .map(|k| amplitude / k as f64 * (TAU * 146.83 * k as f64 * t).sin())
                    .sum::<f64>() as f32
            })
            .collect()
    }

    #[test]
    fn a_room_s_recording_is_heard_as_the_notes_and_its_silences_as_silence() {
        // A microphone turned low (notes at −41 dBFS RMS), a DC offset, and hum whose 3rd
        // harmonic (150.4 Hz, −52 dBFS) sits beside D3 (146.8 Hz), the otamatone's lowest
        // note: 1 s of room, a note, 0.5 s of room, the note again, 1 s of room.
        let mut recording = Vec::new();
        for (sound, seconds) in [
            (false, 1.0),
            (true, 1.0),
            (false, 0.5),
            (true, 1.0),
            (false, 1.0),
        ] {
            recording.extend(if sound {
                d3(0.01, seconds)
            } else {
                vec![0.0; (seconds * RATE) as usize]
            });
        }
        let len = recording.len();
        let floor = noise(7, len, 2e-5);
        add_hum(&mut recording, 50.13, &[(1, -66.0), (3, -52.0)]);
        for (v, n) in recording.iter_mut().zip(floor) {
            *v += n + 0.02;
        }
        let settings = DetectorSettings::for_instrument(RATE, 146.83, 1174.66);
        let silent = |t: f64| t < 0.95 || (2.05..2.45).contains(&t) || t > 3.55;
        let in_note = |t: f64| (1.1..1.9).contains(&t) || (2.6..3.4).contains(&t);
        let score = |samples: &[f32], settings: &DetectorSettings| {
            let track = pitch_track(samples, RATE, 0.01, settings).unwrap();
            let heard_in_silence = track
                .iter()
                .filter(|e| silent(e.time_s) && e.hz > 0.0)
                .count();
            let notes = track.iter().filter(|e| in_note(e.time_s)).count();
            let right = track
                .iter()
                .filter(|e| in_note(e.time_s) && (1200.0 * (e.hz / 146.83).log2()).abs() < 5.0)
                .count();
            (heard_in_silence, right as f64 / notes as f64)
        };
        // The finding, raw: the hum is heard as a pitch in every silence.
        let (raw_in_silence, _) = score(&recording, &settings);
        assert!(
            raw_in_silence > 100,
            "raw: {raw_in_silence} voiced frames in silence"
        );
        let conditioned = condition_recording(&recording, RATE);
        let found = &conditioned.findings;
        let hum = found.room.hum.as_ref().expect("hum found");
        assert!((hum.mains_hz - 50.13).abs() < 0.03, "{hum:?}");
        assert!(found.gain_db > 20.0, "{}", found.summary());
        assert_eq!(found.clips, []);
        let gated = DetectorSettings {
            min_rms: found.min_rms(settings.min_rms),
            ..settings.clone()
        };
        let (in_silence, right) = score(&conditioned.samples, &gated);
        assert_eq!(in_silence, 0, "{}", found.summary());
        assert!(right > 0.99, "{right}");
    }
}
