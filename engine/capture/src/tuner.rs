//! The live tuner: a capture's samples through the pitch detector, read out as note, cents,
//! confidence and level a fixed number of times a second (`servoscore listen`).

use std::time::{Duration, Instant};

use servoscore_listen::{DetectorSettings, PitchDetector};
use servoscore_plugin_sdk::pitch::{DEFAULT_A4_HZ, hz_to_midi, note_name};

use crate::{Capture, CaptureError};

/// The level meter's range, dB below full scale (its left end).
pub const METER_FLOOR_DB: f64 = -60.0;
/// The meter's width in characters.
pub const METER_WIDTH: usize = 20;
/// The level is the RMS of this much of the latest audio, s.
pub const LEVEL_S: f64 = 0.05;

/// One tuner reading.
#[derive(Debug, Clone, PartialEq)]
pub struct Reading {
    /// The time of the analysed frame's centre, s from the first sample.
    pub time_s: f64,
    /// The pitch heard, Hz; 0 when unvoiced.
    pub hz: f64,
    /// The detector's clarity, 0..1.
    pub confidence: f64,
    /// The RMS level of the latest [`LEVEL_S`], dB relative to full scale.
    pub level_db: f64,
}

impl Reading {
    /// The nearest note's name and the offset from it, cents; `None` when unvoiced.
    pub fn note(&self) -> Option<(String, f64)> {
        (self.hz > 0.0).then(|| {
            let midi = hz_to_midi(self.hz, DEFAULT_A4_HZ);
            (note_name(midi.round()), (midi - midi.round()) * 100.0)
        })
    }

    /// The reading as one line of the tuner:
    /// `  1.250 s  A4    +0.3 cents   440.08 Hz  conf 0.99  -12.0 dB |##############      |`.
    pub fn line(&self) -> String {
        let pitch = match self.note() {
            Some((name, cents)) => {
                format!("{name:<4} {cents:>+6.1} cents {:>9.2} Hz", self.hz)
            }
            None => format!("{:<4} {:>6} {:5} {:>9} {:2}", "--", "", "", "", ""),
        };
        let filled = (((self.level_db - METER_FLOOR_DB) / -METER_FLOOR_DB).clamp(0.0, 1.0)
            * METER_WIDTH as f64)
            .round() as usize;
        format!(
            "{:>7.3} s  {pitch}  conf {:.2}  {:>6.1} dB |{}{}|",
            self.time_s,
            self.confidence,
            self.level_db.max(-99.9),
            "#".repeat(filled),
            " ".repeat(METER_WIDTH - filled)
        )
    }
}

/// The detector over the latest audio.
pub struct Tuner {
    detector: PitchDetector,
    rate: f64,
    /// The latest `keep` samples (oldest first).
    recent: Vec<f32>,
    keep: usize,
    level_len: usize,
    /// Samples pushed so far.
    total: u64,
}

impl Tuner {
    /// A tuner with these detector settings (their rate is the samples' rate).
    pub fn new(settings: DetectorSettings) -> Result<Tuner, CaptureError> {
        let rate = settings.rate_hz;
        let detector = PitchDetector::new(settings)?;
        let level_len = ((LEVEL_S * rate).round() as usize).max(1);
        let keep = detector.window().max(level_len);
        Ok(Tuner {
            detector,
            rate,
            recent: Vec::with_capacity(2 * keep),
            keep,
            level_len,
            total: 0,
        })
    }

    /// Adds samples.
    pub fn push(&mut self, samples: &[f32]) {
        self.total += samples.len() as u64;
        self.recent.extend_from_slice(samples);
        if self.recent.len() > self.keep {
            let excess = self.recent.len() - self.keep;
            self.recent.drain(..excess);
        }
    }

    /// Samples pushed so far.
    pub fn samples(&self) -> u64 {
        self.total
    }

    /// A reading of the latest audio (silence before the first sample).
    pub fn reading(&mut self) -> Reading {
        let window = self.detector.window();
        let start = self.recent.len().saturating_sub(window);
        let estimate = self.detector.estimate(&self.recent[start..]);
        let level_from = self.recent.len().saturating_sub(self.level_len);
        let level = &self.recent[level_from..];
        let rms = if level.is_empty() {
            0.0
        } else {
            (level.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>() / level.len() as f64).sqrt()
        };
        // The frame's centre: `centre()` samples into a frame that ends at the latest sample.
        let frame_start = self.total as f64 - window as f64;
        Reading {
            time_s: (frame_start + self.detector.centre() as f64).max(0.0) / self.rate,
            hz: estimate.hz,
            confidence: estimate.confidence,
            level_db: 20.0 * rms.max(1e-10).log10(),
        }
    }
}

/// How [`listen`] runs.
#[derive(Debug, Clone, PartialEq)]
pub struct ListenOptions {
    /// Stop after this much audio, s; `None`: until `stop` says so.
    pub seconds: Option<f64>,
    /// Readings per second.
    pub updates_per_s: f64,
    /// Keep every sample heard (for `--record`).
    pub keep_audio: bool,
    /// Give up when no audio arrives for this long, s.
    pub silence_timeout_s: f64,
}

impl Default for ListenOptions {
    fn default() -> Self {
        ListenOptions {
            seconds: None,
            updates_per_s: 20.0,
            keep_audio: false,
            silence_timeout_s: 3.0,
        }
    }
}

/// What [`listen`] heard.
#[derive(Debug, Clone, Default)]
pub struct Listened {
    /// Every sample heard (when `keep_audio`), mono at `rate`.
    pub audio: Vec<f32>,
    pub rate: u32,
    /// The monotonic time of the first sample.
    pub first_sample: Option<Instant>,
    /// Every reading shown.
    pub readings: Vec<Reading>,
    /// Samples dropped because the reader was late (at the device's rate).
    pub overruns: u64,
    /// Seconds of audio heard.
    pub seconds: f64,
}

/// Runs the tuner on `capture`: reads its audio, and `updates_per_s` times a second hands a
/// reading to `show`, until `seconds` of audio were heard or `stop()` is true. The detector
/// works at the capture's rate with `settings` (made for that rate).
pub fn listen(
    capture: &mut Capture,
    settings: DetectorSettings,
    options: &ListenOptions,
    mut stop: impl FnMut() -> bool,
    mut show: impl FnMut(&Reading),
) -> Result<Listened, CaptureError> {
    let rate = capture.rate();
    let mut tuner = Tuner::new(settings)?;
    let limit = options
        .seconds
        .map(|s| (s.max(0.0) * f64::from(rate)).round() as u64);
    let period = Duration::from_secs_f64(1.0 / options.updates_per_s.clamp(0.5, 1000.0));
    let mut heard = Listened {
        rate,
        ..Listened::default()
    };
    let mut chunk = Vec::new();
    let started = Instant::now();
    let mut last_audio = started;
    let mut next = started + period;
    loop {
        if stop() {
            break;
        }
        chunk.clear();
        if let Some(info) = capture.read(&mut chunk)? {
            last_audio = Instant::now();
            heard.first_sample.get_or_insert(info.start);
            let take = match limit {
                Some(limit) => chunk.len().min((limit - tuner.samples()) as usize),
                None => chunk.len(),
            };
            tuner.push(&chunk[..take]);
            if options.keep_audio {
                heard.audio.extend_from_slice(&chunk[..take]);
            }
        } else if last_audio.elapsed().as_secs_f64() > options.silence_timeout_s {
            return Err(CaptureError::NoAudio {
                device: capture.device().to_string(),
                seconds: options.silence_timeout_s,
            });
        }
        let done = limit.is_some_and(|l| tuner.samples() >= l);
        let now = Instant::now();
        if now >= next || done {
            if tuner.samples() > 0 {
                let r = tuner.reading();
                show(&r);
                heard.readings.push(r);
            }
            while next <= now {
                next += period;
            }
        }
        if done {
            break;
        }
        std::thread::sleep(Duration::from_millis(2).min(next.saturating_duration_since(now)));
    }
    heard.overruns = capture.overruns();
    heard.seconds = tuner.samples() as f64 / f64::from(rate);
    Ok(heard)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(hz: f64, rate: f64, len: usize, amp: f64) -> Vec<f32> {
        (0..len)
            .map(|i| (amp * (2.0 * std::f64::consts::PI * hz * i as f64 / rate).sin()) as f32)
            .collect()
    }

    #[test]
    fn a_held_note_reads_as_its_name_and_cents() {
        let rate = 44_100.0;
        let mut tuner = Tuner::new(DetectorSettings::for_instrument(rate, 146.8, 1174.7)).unwrap();
        // A4 + 10 cents, at half scale (−9 dB RMS).
        let hz = 440.0 * 2f64.powf(10.0 / 1200.0);
        for block in tone(hz, rate, 44_100, 0.5).chunks(441) {
            tuner.push(block);
        }
        let r = tuner.reading();
        let (name, cents) = r.note().unwrap();
        assert_eq!(name, "A4");
        assert!((cents - 10.0).abs() < 0.1, "{cents}");
        assert!(r.confidence > 0.95);
        assert!(
            (r.level_db - 20.0 * (0.5 / 2f64.sqrt()).log10()).abs() < 0.1,
            "{}",
            r.level_db
        );
        assert!((r.time_s - (1.0 - 0.0075)).abs() < 0.002, "{}", r.time_s);
        let line = r.line();
        assert!(
            line.contains("A4") && line.contains("+10.0 cents"),
            "{line}"
        );
        assert!(line.contains("|#################   |"), "{line}");
    }

    #[test]
    fn silence_is_unvoiced_with_an_empty_meter() {
        let mut tuner = Tuner::new(DetectorSettings::otamatone(44_100.0)).unwrap();
        tuner.push(&[0.0; 4410]);
        let r = tuner.reading();
        assert_eq!(r.note(), None);
        let line = r.line();
        assert!(
            line.contains("--") && line.ends_with(&format!("|{}|", " ".repeat(20))),
            "{line}"
        );
        // Lines are the same width voiced or not, so one rewritten with \r leaves nothing behind.
        let voiced = Reading {
            hz: 523.25,
            confidence: 0.99,
            level_db: -6.0,
            time_s: 1.0,
        };
        assert_eq!(
            voiced.line().chars().count(),
            line.chars().count(),
            "{}\n{line}",
            voiced.line()
        );
    }
}
