//! The round trip of an audio path: clicks played through an output and heard on an input,
//! each one's capture time against the time it was made (`servoscore roundtrip`).
//!
//! The clicks are made the way the emulator makes its instrument's sound: pushed into the
//! output's [`Feed`] a millisecond at a time on the wall clock, each sample at the time it is
//! due. So the round trip is what a rig listening through that path must take off its audio's
//! times (`[audio] latency_ms`) to hear the emulated instrument on time; for a real instrument
//! in front of a microphone, take the output's own latency off it as well (a loop-back cable
//! from the output to the input measures the same path without the air).

use std::time::{Duration, Instant};

use crate::{CaptureConfig, CaptureError, Feed, PlaybackConfig};

/// What to measure.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundTripConfig {
    pub input: CaptureConfig,
    pub output: PlaybackConfig,
    /// Clicks to play.
    pub clicks: usize,
    /// Time between clicks, s.
    pub interval_s: f64,
}

impl Default for RoundTripConfig {
    fn default() -> Self {
        RoundTripConfig {
            input: CaptureConfig::default(),
            output: PlaybackConfig::default(),
            clicks: 8,
            interval_s: 0.5,
        }
    }
}

/// What was measured.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundTrip {
    pub input_device: String,
    pub output_device: String,
    /// Each click's round trip: heard (its capture time, less the input's `latency_ms`) less
    /// made, ms; `None` for a click not heard.
    pub clicks_ms: Vec<Option<f64>>,
    pub median_ms: f64,
    /// Largest less smallest, ms.
    pub spread_ms: f64,
    /// The output driver's own report of its delay, ms (where it gives one).
    pub output_reported_ms: Option<f64>,
    /// Samples the input dropped, and output samples played as silence because the clicks'
    /// feed was late (either makes the measurement suspect).
    pub overruns: u64,
    pub underruns: u64,
}

/// The rate the clicks are made and heard at, Hz.
const RATE: u32 = 44_100;
/// A click: this long a burst of [`CLICK_HZ`] starting at its peak, s.
const CLICK_S: f64 = 0.005;
const CLICK_HZ: f64 = 1_000.0;
const CLICK_AMPLITUDE: f32 = 0.5;
/// How long both streams must have been flowing before the first click, s.
const SETTLE_S: f64 = 2.0;
/// How long a device may take to start, s.
const START_TIMEOUT_S: f64 = 10.0;
/// How late a click may be heard, s.
const LISTEN_S: f64 = 0.4;

/// Sample `i` of a click (0 outside it): a cosine burst, so its first sample is its peak and the
/// onset is sharp.
pub fn click_sample(i: usize, rate: u32) -> f32 {
    let t = i as f64 / f64::from(rate);
    if t >= CLICK_S {
        return 0.0;
    }
    CLICK_AMPLITUDE * (std::f64::consts::TAU * CLICK_HZ * t).cos() as f32
}

/// Where in `audio` a click starts: the first sample of `audio[from..to]` above half the
/// window's peak, if the peak stands `min_ratio` times above `noise_rms` (else `None`: not
/// heard).
pub fn find_click(
    audio: &[f32],
    from: usize,
    to: usize,
    noise_rms: f32,
    min_ratio: f32,
) -> Option<usize> {
    let to = to.min(audio.len());
    let window = audio.get(from..to)?;
    let peak = window.iter().fold(0.0f32, |m, s| m.max(s.abs()));
    if peak <= noise_rms * min_ratio || peak == 0.0 {
        return None;
    }
    window
        .iter()
        .position(|s| s.abs() >= peak * 0.5)
        .map(|i| from + i)
}

fn rms(x: &[f32]) -> f32 {
    if x.is_empty() {
        return 0.0;
    }
    (x.iter().map(|s| s * s).sum::<f32>() / x.len() as f32).sqrt()
}

/// Where the clicks come from: made here and played through an output ([`measure`]), or made
/// by another program that says when ([`measure_external`]: the emulator's `click`).
trait Clicker {
    /// What plays the clicks, for messages.
    fn name(&self) -> String;
    /// Called every millisecond or so: keep the output fed.
    fn tick(&mut self) -> Result<(), CaptureError>;
    /// Whether sound is going out yet.
    fn flowing(&self) -> bool;
    /// Makes a click soon; when its first sample is made.
    fn click(&mut self) -> Result<Instant, CaptureError>;
    /// The output's own delay report and its underruns.
    fn output_stats(&self) -> (Option<f64>, u64);
}

/// Clicks made here, pushed into a [`Feed`] a millisecond at a time, each sample when it is due
/// (as the emulator makes its sound).
struct OwnOutput {
    playback: crate::Playback,
    feed: Feed,
    began: Instant,
    pushed: usize,
    clicks_at: Vec<usize>,
    block: Vec<f32>,
}

impl Clicker for OwnOutput {
    fn name(&self) -> String {
        self.playback.device().to_string()
    }

    fn tick(&mut self) -> Result<(), CaptureError> {
        if let Some(e) = self.playback.error() {
            return Err(e);
        }
        let due = (self.began.elapsed().as_secs_f64() * f64::from(RATE)) as usize;
        self.block.clear();
        for i in self.pushed..due {
            let s = self
                .clicks_at
                .iter()
                .filter(|&&c| i >= c)
                .map(|&c| click_sample(i - c, RATE))
                .sum::<f32>();
            self.block.push(s);
        }
        self.pushed = due;
        self.feed.push(&self.block);
        Ok(())
    }

    fn flowing(&self) -> bool {
        self.playback.stats().played > 0
    }

    fn click(&mut self) -> Result<Instant, CaptureError> {
        let at = self.pushed + RATE as usize / 100;
        self.clicks_at.push(at);
        Ok(self.began + Duration::from_secs_f64(at as f64 / f64::from(RATE)))
    }

    fn output_stats(&self) -> (Option<f64>, u64) {
        let s = self.playback.stats();
        (s.reported_delay_ms, s.underruns)
    }
}

/// Clicks another program makes: `click` gives the monotonic time of each one's first sample.
struct External<F> {
    name: String,
    click: F,
}

impl<F: FnMut() -> Result<Instant, String>> Clicker for External<F> {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn tick(&mut self) -> Result<(), CaptureError> {
        Ok(())
    }

    fn flowing(&self) -> bool {
        true
    }

    fn click(&mut self) -> Result<Instant, CaptureError> {
        (self.click)().map_err(|reason| CaptureError::Stream {
            device: self.name.clone(),
            reason,
        })
    }

    fn output_stats(&self) -> (Option<f64>, u64) {
        (None, 0)
    }
}

/// Plays `config.clicks` clicks through the output and hears them on the input.
pub fn measure(config: &RoundTripConfig) -> Result<RoundTrip, CaptureError> {
    let mut input = config.input.clone();
    input.output_rate = Some(RATE);
    let capture = crate::open(&input)?;
    let output = PlaybackConfig {
        input_rate: RATE,
        ..config.output.clone()
    };
    let (playback, feed) = crate::open_output(&output)?;
    let mut clicker = OwnOutput {
        playback,
        feed,
        began: Instant::now(),
        pushed: 0,
        clicks_at: Vec::new(),
        block: Vec::with_capacity(RATE as usize / 100),
    };
    listen_for_clicks(config, capture, &mut clicker)
}

/// Hears `config.clicks` clicks that `click` has another program make (the emulator's `click`
/// command, through `servoscore emulate --sound-out`): each call makes one and returns when its
/// first sample was made. `name` names the maker in messages; `config.output` is not used.
pub fn measure_external(
    config: &RoundTripConfig,
    name: &str,
    click: impl FnMut() -> Result<Instant, String>,
) -> Result<RoundTrip, CaptureError> {
    let mut input = config.input.clone();
    input.output_rate = Some(RATE);
    let capture = crate::open(&input)?;
    let mut clicker = External {
        name: name.to_string(),
        click,
    };
    listen_for_clicks(config, capture, &mut clicker)
}

fn listen_for_clicks(
    config: &RoundTripConfig,
    mut capture: crate::Capture,
    clicker: &mut dyn Clicker,
) -> Result<RoundTrip, CaptureError> {
    let rate = f64::from(RATE);
    let mut heard: Vec<f32> = Vec::with_capacity(RATE as usize * 30);
    // (first index, start) of each chunk heard.
    let mut chunks: Vec<(u64, Instant)> = Vec::new();
    let mut step = |capture: &mut crate::Capture,
                    clicker: &mut dyn Clicker,
                    heard: &mut Vec<f32>|
     -> Result<(), CaptureError> {
        clicker.tick()?;
        if let Some(info) = capture.read(heard)? {
            chunks.push((info.first_index, info.start));
        }
        std::thread::sleep(Duration::from_millis(1));
        Ok(())
    };
    // Both streams running.
    let began = Instant::now();
    let mut flowing: Option<Instant> = None;
    while flowing.is_none_or(|t| t.elapsed().as_secs_f64() < SETTLE_S) {
        step(&mut capture, clicker, &mut heard)?;
        if flowing.is_none() && !heard.is_empty() && clicker.flowing() {
            flowing = Some(Instant::now());
        }
        if flowing.is_none() && began.elapsed().as_secs_f64() > START_TIMEOUT_S {
            return Err(CaptureError::NoAudio {
                device: format!("{} → {}", clicker.name(), capture.device()),
                seconds: START_TIMEOUT_S,
            });
        }
    }
    let noise_rms = rms(&heard[heard.len().saturating_sub(RATE as usize / 2)..]);
    let mut made = Vec::new();
    for _ in 0..config.clicks.max(1) {
        made.push(clicker.click()?);
        let next = Instant::now() + Duration::from_secs_f64(config.interval_s.max(0.1));
        while Instant::now() < next {
            step(&mut capture, clicker, &mut heard)?;
        }
    }
    // The last click's sound may still be on its way.
    let tail = Instant::now();
    while tail.elapsed().as_secs_f64() < LISTEN_S {
        step(&mut capture, clicker, &mut heard)?;
    }
    let (output_reported_ms, underruns) = clicker.output_stats();
    let overruns = capture.overruns();
    drop(capture);

    // Heard sample index ↔ time, from the chunk nearest before (the times follow the count
    // within a chunk; silence put in for lost samples moves the count between chunks).
    let signed_s = |a: Instant, b: Instant| {
        if a >= b {
            a.duration_since(b).as_secs_f64()
        } else {
            -b.duration_since(a).as_secs_f64()
        }
    };
    let time_of = |j: usize| -> Option<Instant> {
        let (first, start) = chunks.iter().rev().find(|(i, _)| *i as usize <= j)?;
        Some(*start + Duration::from_secs_f64((j - *first as usize) as f64 / rate))
    };
    let index_at = |t: Instant| -> Option<usize> {
        let (first, start) = chunks
            .iter()
            .rev()
            .find(|(_, s)| *s <= t)
            .or(chunks.first())?;
        Some((*first as f64 + signed_s(t, *start) * rate).max(0.0) as usize)
    };
    let clicks_ms: Vec<Option<f64>> = made
        .iter()
        .map(|&m| {
            // From a little before it was made (the times' own error) to LISTEN_S after.
            let from = index_at(m.checked_sub(Duration::from_millis(20)).unwrap_or(m))?;
            let to = index_at(m + Duration::from_secs_f64(LISTEN_S))?;
            let at = find_click(&heard, from, to, noise_rms, 8.0)?;
            time_of(at).map(|t| signed_s(t, m) * 1e3)
        })
        .collect();
    let mut sorted: Vec<f64> = clicks_ms.iter().flatten().copied().collect();
    if sorted.is_empty() {
        return Err(CaptureError::NoAudio {
            device: "the clicks (is the output connected to the input, and loud enough?)"
                .to_string(),
            seconds: signed_s(Instant::now(), began),
        });
    }
    sorted.sort_by(f64::total_cmp);
    Ok(RoundTrip {
        input_device: config.input.device.to_string(),
        output_device: clicker.name(),
        median_ms: sorted[sorted.len() / 2],
        spread_ms: sorted[sorted.len() - 1] - sorted[0],
        clicks_ms,
        output_reported_ms,
        overruns,
        underruns,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_click_starts_at_its_peak_and_ends_after_five_ms() {
        assert_eq!(click_sample(0, 44_100), CLICK_AMPLITUDE);
        assert_eq!(click_sample(221, 44_100), 0.0);
        assert!(click_sample(11, 44_100).abs() < CLICK_AMPLITUDE);
    }

    #[test]
    fn a_click_is_found_at_its_onset_above_the_noise() {
        let mut audio: Vec<f32> = (0..2000)
            .map(|i| 0.01 * ((i * 7919) % 13) as f32 / 13.0)
            .collect();
        for i in 0..221 {
            audio[1000 + i] += 0.3 * click_sample(i, 44_100) / CLICK_AMPLITUDE;
        }
        let noise = rms(&audio[..900]);
        assert_eq!(find_click(&audio, 500, 2000, noise, 8.0), Some(1000));
        // Not in the window, or drowned: not heard.
        assert_eq!(find_click(&audio, 1300, 2000, noise, 8.0), None);
        assert_eq!(find_click(&audio, 500, 2000, 0.2, 8.0), None);
    }
}
