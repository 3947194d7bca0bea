//! The rig's microphone in the control loop: the `[audio]` input of a rig whose hardware has
//! no sound of its own (a real arm), put on the run's time line.
//!
//! The run's audio is a sample stream whose sample 0 is the first control cycle's start (what
//! the hardware plugins with audio deliver too). The capture dates every chunk by the
//! monotonic time of its first sample ([`servoscore_capture::ChunkInfo::start`], the rig's
//! `latency_ms` taken off), so the first chunk is placed by its time: the samples before the
//! first cycle are dropped, a late start is padded with silence. After that the samples are
//! appended as they come, and each chunk's time is checked against its place: a chunk more than
//! [`REALIGN_TOLERANCE_S`] off (the device's clock running against the monotonic one, the
//! capture's time estimate refined) is moved back a sample at a time (one every
//! [`NUDGE_EVERY`] cycles), one more than [`JUMP_S`] off
//! (samples lost upstream) at once, by silence or by dropping its first samples; both are
//! counted.
//! Nothing here allocates once the buffers are made.

use std::time::{Duration, Instant};

use servoscore_capture::{Capture, CaptureConfig, CaptureError};

/// How far a chunk's place may stray from its time before it is moved back, s: a sample a
/// cycle up to [`JUMP_S`], at once beyond.
pub const REALIGN_TOLERANCE_S: f64 = 0.0005;

/// A stray beyond this is a gap (samples lost), put right at once, s.
pub const JUMP_S: f64 = 0.020;

/// Cycles between two one-sample corrections of a stray: at 200 Hz 20 samples a second, 450 ppm
/// (enough for a device clock hundreds of ppm off), and a pitch heard at most 0.8 cent off while
/// it corrects; a sample every cycle (4500 ppm) read a 0.1 s window 3.5 cents sharp.
pub const NUDGE_EVERY: u32 = 10;

/// Audio the capture must have delivered before the first cycle (its time estimate needs a
/// few callbacks), s.
const SETTLE_S: f64 = 2.0;

/// How long a running input may stay silent (no samples at all) before the run stops, s.
const SILENT_TIMEOUT_S: f64 = 2.0;

/// How long a device may take to deliver its first audio (a sound server's client needs up
/// to ~2 s to connect), s.
const FIRST_AUDIO_TIMEOUT_S: f64 = 10.0;

/// How many samples of silence to put in (positive) or of the chunk to drop (negative) before
/// appending a chunk whose time puts it at `place` to audio that holds `have`: the first chunk
/// (and a gap beyond [`JUMP_S`]) all at once; a smaller stray beyond
/// [`REALIGN_TOLERANCE_S`] one sample at a time (at most one every [`NUDGE_EVERY`] cycles),
/// which no pitch estimate notices, where a jump in one place would smear the window it falls
/// in.
pub fn correction(have: i64, place: i64, rate: f64) -> i64 {
    let off = place - have;
    let tolerance = (REALIGN_TOLERANCE_S * rate).ceil() as i64;
    let jump = (JUMP_S * rate).ceil() as i64;
    if have == 0 || off.abs() > jump {
        off
    } else if off.abs() > tolerance {
        off.signum()
    } else {
        0
    }
}

/// What the microphone did over a run (the report's `microphone`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct MicrophoneStats {
    /// The device's name.
    pub device: String,
    /// Its rate and channels, and the rate heard at.
    pub device_rate_hz: u32,
    pub channels: u16,
    pub rate_hz: u32,
    /// The rig's `latency_ms`, taken off every time.
    pub latency_ms: f64,
    /// Samples the capture dropped because the reader was late (at the device's rate).
    pub overruns: u64,
    /// The driver errors the stream recovered from (xruns: each may have lost audio, which
    /// makes the run's timing suspect), and the last one.
    pub driver_errors: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_driver_error: Option<String>,
    /// Gaps put right at once (beyond the first chunk's placement).
    pub realigned: u32,
    /// Silence put in, and samples dropped, to keep the audio on its time (at the heard rate).
    pub padded_samples: u64,
    pub dropped_samples: u64,
}

/// An open microphone.
pub struct Microphone {
    capture: Capture,
    chunk: Vec<f32>,
    /// The first cycle's start: sample 0 of the run.
    first_cycle: Option<Instant>,
    /// When samples last came.
    last_audio: Instant,
    /// Drains since the last one-sample correction.
    since_nudge: u32,
    stats: MicrophoneStats,
}

impl std::fmt::Debug for Microphone {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Microphone")
            .field("capture", &self.capture)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Microphone {
    /// Opens the input and waits until it delivers (a silent device is an error, after
    /// [`FIRST_AUDIO_TIMEOUT_S`]), then [`SETTLE_S`] more. `[control]`: call it on the thread
    /// that runs the loop.
    pub fn open(config: &CaptureConfig) -> Result<Microphone, CaptureError> {
        let capture = servoscore_capture::open(config)?;
        let format = capture.format().clone();
        let rate = capture.rate();
        let mut microphone = Microphone {
            // A read returns at most what the capture's ring holds: no growth in the loop.
            chunk: Vec::with_capacity(
                (f64::from(rate) * config.buffer_s.max(0.05)).ceil() as usize + 1,
            ),
            first_cycle: None,
            last_audio: Instant::now(),
            since_nudge: 0,
            stats: MicrophoneStats {
                device: capture.device().to_string(),
                device_rate_hz: format.sample_rate,
                channels: format.channels,
                rate_hz: rate,
                latency_ms: capture.latency_ms(),
                ..MicrophoneStats::default()
            },
            capture,
        };
        let began = Instant::now();
        let mut heard = 0usize;
        let mut flowing_since: Option<Instant> = None;
        loop {
            microphone.chunk.clear();
            if let Some(info) = microphone.capture.read(&mut microphone.chunk)? {
                heard += info.len;
                flowing_since.get_or_insert_with(Instant::now);
            }
            match flowing_since {
                Some(t) if t.elapsed().as_secs_f64() >= SETTLE_S && heard > 0 => break,
                None if began.elapsed().as_secs_f64() > FIRST_AUDIO_TIMEOUT_S => {
                    return Err(CaptureError::NoAudio {
                        device: microphone.stats.device.clone(),
                        seconds: FIRST_AUDIO_TIMEOUT_S,
                    });
                }
                _ => std::thread::sleep(Duration::from_millis(5)),
            }
        }
        microphone.last_audio = Instant::now();
        Ok(microphone)
    }

    /// The run's first cycle starts now-ish, at `at`: sample 0 of the run's audio.
    pub fn start(&mut self, at: Instant) {
        self.first_cycle = Some(at);
    }

    /// The rate heard at, Hz.
    pub fn rate_hz(&self) -> f64 {
        f64::from(self.capture.rate())
    }

    /// Appends the audio that arrived since the last call to `audio` (the run's, sample 0 at
    /// the first cycle), each chunk where its time puts it. Before [`start`](Self::start) the
    /// audio is read and dropped (so that the capture's ring does not overflow).
    pub fn drain(&mut self, audio: &mut Vec<f32>) -> Result<(), CaptureError> {
        self.chunk.clear();
        let info = self.capture.read(&mut self.chunk)?;
        self.stats.overruns = self.capture.overruns();
        // The count only: the last error's text is copied when the stats are asked for.
        self.stats.driver_errors = self.capture.recovered_error_count();
        if info.is_some() {
            self.last_audio = Instant::now();
        } else if self.last_audio.elapsed().as_secs_f64() > SILENT_TIMEOUT_S {
            return Err(CaptureError::NoAudio {
                device: self.stats.device.clone(),
                seconds: SILENT_TIMEOUT_S,
            });
        }
        let (Some(info), Some(first_cycle)) = (info, self.first_cycle) else {
            return Ok(());
        };
        let rate = self.rate_hz();
        let seconds = if info.start >= first_cycle {
            info.start.duration_since(first_cycle).as_secs_f64()
        } else {
            -first_cycle.duration_since(info.start).as_secs_f64()
        };
        let place = (seconds * rate).round() as i64;
        let have = audio.len() as i64;
        let mut correction = correction(have, place, rate);
        self.since_nudge = self.since_nudge.saturating_add(1);
        if correction.abs() == 1 && have > 0 {
            if self.since_nudge < NUDGE_EVERY {
                correction = 0;
            } else {
                self.since_nudge = 0;
            }
        }
        let counted = have > 0 && correction != 0;
        if counted && correction.abs() > 1 {
            self.stats.realigned += 1;
        }
        let skip = if correction > 0 {
            audio.resize(audio.len() + correction as usize, 0.0);
            if counted {
                self.stats.padded_samples += correction as u64;
            }
            0
        } else {
            let skip = (-correction) as usize;
            if counted {
                self.stats.dropped_samples += skip.min(self.chunk.len()) as u64;
            }
            skip
        };
        if skip < self.chunk.len() {
            audio.extend_from_slice(&self.chunk[skip..]);
        }
        Ok(())
    }

    /// What it did so far.
    pub fn stats(&self) -> MicrophoneStats {
        let (driver_errors, last_driver_error) = self.capture.recovered_errors();
        MicrophoneStats {
            driver_errors,
            last_driver_error,
            ..self.stats.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_chunk_and_gaps_are_placed_at_once_strays_a_sample_at_a_time() {
        let rate = 44_100.0;
        // The first chunk: 10 ms after the first cycle, or begun 5 ms before it.
        assert_eq!(correction(0, 441, rate), 441);
        assert_eq!(correction(0, -220, rate), -220);
        // On its place, or within 0.5 ms (22 samples): nothing.
        assert_eq!(correction(10_000, 10_000, rate), 0);
        assert_eq!(correction(10_000, 10_022, rate), 0);
        // A stray: one sample toward its place.
        assert_eq!(correction(10_000, 10_030, rate), 1);
        assert_eq!(correction(10_000, 9_900, rate), -1);
        // A gap of 30 ms (more than 20): at once.
        assert_eq!(correction(10_000, 11_323, rate), 1_323);
    }
}
