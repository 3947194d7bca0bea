//! Sound out to a real output device: what `servoscore emulate --sound-out` plays the emulated
//! instrument through (so that a rig hears it with its microphone, as it would a real one),
//! and the click of `servoscore roundtrip`.
//!
//! ```text
//! producer thread ──Feed::push──▶ resampler to the device's rate ──▶ SPSC ring (rtrb)
//! ring ──output callback (cpal)──▶ every channel; silence until `prefill` is buffered
//! ```
//!
//! The producer pushes sound as it is made, on the wall clock (the emulator one millisecond
//! a millisecond). The callback starts taking it once [`PlaybackConfig::prefill_ms`] is
//! buffered, and so each sample waits about that long: a steady latency, which the round trip
//! measures. When the ring runs dry (the producer was late) the callback plays silence, counts
//! the missing samples as underruns and waits for the prefill again, so the latency returns to
//! what it was instead of shrinking. The callback neither locks nor allocates.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use crate::DeviceSpec;
use crate::resample::Resampler;

/// How to open an output.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaybackConfig {
    pub device: DeviceSpec,
    /// The rate of the samples pushed, Hz.
    pub input_rate: u32,
    /// The rate to ask the device for, Hz; `None`: its default.
    pub sample_rate: Option<u32>,
    /// Sound buffered before the callback plays it (and again after an underrun), ms.
    pub prefill_ms: f64,
    /// How much the ring holds before pushed samples are dropped, s.
    pub buffer_s: f64,
}

impl Default for PlaybackConfig {
    fn default() -> Self {
        PlaybackConfig {
            device: DeviceSpec::Default,
            input_rate: 44_100,
            sample_rate: None,
            prefill_ms: 30.0,
            buffer_s: 1.0,
        }
    }
}

/// How much the ring may hold beyond the prefill and a callback's frames before the backlog is
/// cut, s: more than the level's own swing (the feed's millisecond steps, a sound server's
/// uneven callbacks: ±2 ms seen), so that only a stall cuts; a smaller stray is the drift
/// correction's.
pub const SLACK_S: f64 = 0.020;

/// What the feed and the callback share: the counts behind [`PlaybackStats`].
#[derive(Debug, Default)]
pub struct Counters {
    /// Output samples the callback had to fill with silence while playing (the feed was late).
    underruns: AtomicU64,
    /// Device-rate samples the feed dropped because the ring was full.
    dropped: AtomicU64,
    /// Output samples played from the ring.
    played: AtomicU64,
    /// Samples skipped because the ring held more than the prefill (the output had stalled,
    /// e.g. a sound server starting up): skipping them keeps the latency where it was set.
    skipped: AtomicU64,
    /// Samples played twice because the device takes faster than the feed pushes.
    stretched: AtomicU64,
    /// The driver's last delay report, callback to playback, ns (`u64::MAX`: none).
    reported_delay_ns: AtomicU64,
    /// Whether the callback is playing (primed) rather than waiting for the prefill.
    primed: AtomicBool,
}

impl Counters {
    fn new() -> Arc<Counters> {
        let c = Counters::default();
        c.reported_delay_ns.store(u64::MAX, Ordering::Relaxed);
        Arc::new(c)
    }

    /// The driver's delay from callback to playback, as the output callback got it.
    /// `[audio callback]`
    pub fn report_delay(&self, ns: Option<u64>) {
        self.reported_delay_ns
            .store(ns.unwrap_or(u64::MAX), Ordering::Relaxed);
    }
}

/// The producer's end: push mono samples at the input rate. `Send`: it goes to the thread
/// that makes the sound. `[any thread, one at a time]`
pub struct Feed {
    ring: rtrb::Producer<f32>,
    resampler: Resampler,
    scratch: Vec<f32>,
    counters: Arc<Counters>,
}

impl std::fmt::Debug for Feed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Feed")
            .field("in_rate", &self.resampler.in_rate())
            .field("out_rate", &self.resampler.out_rate())
            .finish_non_exhaustive()
    }
}

impl Feed {
    /// Pushes `samples` (mono, -1..1, at the input rate). What does not fit is dropped and
    /// counted ([`PlaybackStats::dropped`]); never blocks.
    pub fn push(&mut self, samples: &[f32]) {
        self.scratch.clear();
        self.resampler.process(samples, &mut self.scratch);
        let n = self.scratch.len().min(self.ring.slots());
        if n < self.scratch.len() {
            self.counters
                .dropped
                .fetch_add((self.scratch.len() - n) as u64, Ordering::Relaxed);
        }
        if n > 0
            && let Ok(chunk) = self.ring.write_chunk_uninit(n)
        {
            chunk.fill_from_iter(self.scratch[..n].iter().copied());
        }
    }
}

/// The callback's end: fills interleaved output frames from the ring (cpal's output callback,
/// or any other host's).
///
/// The feed pushes at the wall clock's rate and the device takes at its own, which differ by
/// its clock's error (tens to hundreds of ppm: a sound server's null sink here ran ~120 ppm
/// fast), so the ring's level would creep and the latency with it. The callback holds it at
/// the prefill (what it starts from: it primes when the prefill is left after its first fill,
/// and cuts a backlog back to that): it averages the level left after each fill (over
/// [`LEVEL_CALLBACKS`] callbacks: the feed's steps and a sound server's bursts of callbacks
/// average out), and when the average strays more than [`LEVEL_BAND_S`] from the prefill,
/// plays one sample twice (too low) or skips one (too high) per callback, counting its own
/// correction into the average at once (so it does not overshoot): inaudible, and able to
/// follow clocks 1000s of ppm apart. So every stream waits the same in the ring.
pub struct Source {
    ring: rtrb::Consumer<f32>,
    prefill: usize,
    /// What the ring may hold beyond the prefill and the callback's own frames.
    slack: usize,
    band: f64,
    /// The level (samples left after a fill) to hold: the prefill, once [`LEVEL_CALLBACKS`]
    /// have been averaged after priming; the smoothed level; callbacks since priming.
    target: Option<f64>,
    level: f64,
    since_primed: u32,
    /// The last sample played (repeated to stretch).
    last: f32,
    counters: Arc<Counters>,
}

/// How far the ring's smoothed level may stray from its target before a sample is repeated or
/// skipped, s.
pub const LEVEL_BAND_S: f64 = 0.001;

/// The smoothing of the ring's level, callbacks (about 0.7 s at 150 callbacks a second).
pub const LEVEL_CALLBACKS: u32 = 100;

impl Source {
    /// Fills `out` (`channels` interleaved) with the next samples, the same on every channel;
    /// silence while waiting for the prefill. No lock, no allocation.
    /// `[audio callback]`
    pub fn fill(&mut self, out: &mut [f32], channels: usize) {
        let channels = channels.max(1);
        let frames = out.len() / channels;
        // A backlog beyond the prefill (the output stalled while the feed went on) would be
        // latency for good: the oldest samples go.
        // It is cut to what leaves the prefill after this fill.
        let most = self.prefill + frames + self.slack;
        if self.ring.slots() > most {
            self.skip(self.ring.slots() - (self.prefill + frames));
        }
        let mut primed = self.counters.primed.load(Ordering::Relaxed);
        if !primed && self.ring.slots() >= self.prefill + frames {
            primed = true;
            self.since_primed = 0;
        }
        // Drift: one sample more or less than the frames, when the level has strayed.
        let mut repeat = 0;
        if primed && let Some(target) = self.target {
            if self.level > target + self.band && self.ring.slots() > frames {
                self.skip(1);
                self.level -= 1.0;
            } else if self.level < target - self.band && frames > 1 {
                repeat = 1;
                self.level += 1.0;
            }
        }
        let take = if primed {
            (frames - repeat).min(self.ring.slots())
        } else {
            0
        };
        let mut k = 0;
        if repeat > 0 {
            out[..channels].fill(self.last);
            k = 1;
            self.counters.stretched.fetch_add(1, Ordering::Relaxed);
        }
        if take > 0
            && let Ok(chunk) = self.ring.read_chunk(take)
        {
            let (a, b) = chunk.as_slices();
            for &s in a.iter().chain(b) {
                out[k * channels..(k + 1) * channels].fill(s);
                k += 1;
                self.last = s;
            }
            chunk.commit_all();
            self.counters
                .played
                .fetch_add(take as u64, Ordering::Relaxed);
        }
        out[k * channels..].fill(0.0);
        if primed && k < frames {
            // Ran dry while playing: wait for the prefill again, so the latency comes back.
            self.counters
                .underruns
                .fetch_add((frames - k) as u64, Ordering::Relaxed);
            primed = false;
        }
        if primed {
            let left = self.ring.slots() as f64;
            self.since_primed = self.since_primed.saturating_add(1);
            let n = f64::from(self.since_primed.min(LEVEL_CALLBACKS));
            // The plain mean over the first callbacks, then a moving average of that length;
            // the drift is corrected once the average means something.
            self.level += (left - self.level) / n;
            self.target = (self.since_primed >= LEVEL_CALLBACKS).then_some(self.prefill as f64);
        }
        self.counters.primed.store(primed, Ordering::Relaxed);
    }

    fn skip(&mut self, n: usize) {
        if let Ok(chunk) = self.ring.read_chunk(n) {
            chunk.commit_all();
            self.counters.skipped.fetch_add(n as u64, Ordering::Relaxed);
        }
    }
}

/// A feed and its callback's source for a device at `device_rate`, and their counters.
pub fn channel(config: &PlaybackConfig, device_rate: u32) -> (Feed, Source, Arc<Counters>) {
    let counters = Counters::new();
    let capacity = (config.buffer_s.max(0.1) * f64::from(device_rate)).ceil() as usize;
    let prefill = ((config.prefill_ms.max(0.0) / 1000.0) * f64::from(device_rate)).round() as usize;
    let (producer, consumer) = rtrb::RingBuffer::new(capacity.max(prefill + 1));
    (
        Feed {
            ring: producer,
            resampler: Resampler::new(config.input_rate, device_rate),
            scratch: Vec::with_capacity(capacity),
            counters: counters.clone(),
        },
        Source {
            ring: consumer,
            prefill,
            slack: (SLACK_S * f64::from(device_rate)).round() as usize,
            band: LEVEL_BAND_S * f64::from(device_rate),
            target: None,
            level: 0.0,
            since_primed: 0,
            last: 0.0,
            counters: counters.clone(),
        },
        counters,
    )
}

/// What a playback has done so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaybackStats {
    /// Output samples filled with silence because the feed was late.
    pub underruns: u64,
    /// Samples dropped because the ring was full.
    pub dropped: u64,
    /// Output samples played from the feed.
    pub played: u64,
    /// Samples skipped to keep the latency where it was set (after the output stalled, or
    /// for a device slower than the feed), and samples played twice (a faster one).
    pub skipped: u64,
    pub stretched: u64,
    /// The driver's last report of its delay from callback to playback, ms (PulseAudio's
    /// ALSA plugin gives unsteady ones: the round trip is what to trust).
    pub reported_delay_ms: Option<f64>,
}

impl Counters {
    /// What has been played, dropped and missed so far.
    pub fn stats(&self) -> PlaybackStats {
        let delay = self.reported_delay_ns.load(Ordering::Relaxed);
        PlaybackStats {
            underruns: self.underruns.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            played: self.played.load(Ordering::Relaxed),
            skipped: self.skipped.load(Ordering::Relaxed),
            stretched: self.stretched.load(Ordering::Relaxed),
            reported_delay_ms: (delay != u64::MAX).then(|| delay as f64 / 1e6),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(prefill_ms: f64) -> PlaybackConfig {
        PlaybackConfig {
            input_rate: 1000,
            prefill_ms,
            ..PlaybackConfig::default()
        }
    }

    #[test]
    fn silence_until_the_prefill_is_left_after_a_fill_then_the_samples_on_every_channel() {
        let (mut feed, mut source, counters) = channel(&config(2.0), 1000);
        let mut out = [9.0f32; 8]; // 4 stereo frames
        feed.push(&[0.1, 0.2, 0.3, 0.4, 0.5]);
        source.fill(&mut out, 2);
        assert_eq!(
            out, [0.0; 8],
            "5 samples: 4 frames would leave less than the 2 of prefill"
        );
        feed.push(&[0.6]);
        source.fill(&mut out, 2);
        assert_eq!(out, [0.1, 0.1, 0.2, 0.2, 0.3, 0.3, 0.4, 0.4]);
        assert_eq!(source.ring.slots(), 2, "the prefill is left");
        assert_eq!(counters.stats().played, 4);
        assert_eq!(counters.stats().underruns, 0);
    }

    #[test]
    fn running_dry_counts_underruns_and_waits_for_the_prefill_again() {
        let (mut feed, mut source, counters) = channel(&config(2.0), 1000);
        let mut out = [0.0f32; 3];
        feed.push(&[1.0, 1.0, 1.0, 0.5, 0.5]);
        source.fill(&mut out, 1);
        assert_eq!(out, [1.0; 3]);
        source.fill(&mut out, 1);
        assert_eq!(out, [0.5, 0.5, 0.0]);
        assert_eq!(counters.stats().underruns, 1);
        // Four samples do not leave the prefill after three: silence, and they stay buffered.
        feed.push(&[0.25, 0.25, 0.25, 0.75]);
        source.fill(&mut out, 1);
        assert_eq!(out, [0.0; 3]);
        feed.push(&[0.75]);
        source.fill(&mut out, 1);
        assert_eq!(out, [0.25, 0.25, 0.25]);
    }

    #[test]
    fn a_backlog_beyond_the_prefill_is_skipped_so_the_latency_stays() {
        // 1 kHz: prefill 5, slack 20 samples.
        let (mut feed, mut source, counters) = channel(&config(5.0), 1000);
        let samples: Vec<f32> = (0..100).map(|i| i as f32).collect();
        feed.push(&samples); // the output stalled for 100 ms
        let mut out = [0.0f32; 4];
        source.fill(&mut out, 1);
        // Cut to the prefill after this fill (5 + 4 kept): the 91 oldest went.
        assert_eq!(counters.stats().skipped, 91);
        assert_eq!(out, [91.0, 92.0, 93.0, 94.0]);
        assert_eq!(source.ring.slots(), 5);
    }

    /// A device whose clock runs 200 ppm fast or slow against the feed's (the null sink here
    /// ran ~120 ppm off): the level, and with it the latency, stays where it settled within
    /// the band (1 kHz: 1 sample) and the smoothing's lag (2 samples).
    #[test]
    fn a_device_clock_faster_or_slower_than_the_feed_s_is_followed() {
        for (fast, stretched) in [(true, true), (false, false)] {
            let (mut feed, mut source, counters) = channel(&config(50.0), 1000);
            let mut out = [0.0f32; 100];
            let mut levels = Vec::new();
            for k in 0..20_000 {
                // 100 samples a callback, one less (or more) every fiftieth.
                let n = match (k % 50 == 49, fast) {
                    (false, _) => 100,
                    (true, true) => 99,
                    (true, false) => 101,
                };
                feed.push(&vec![0.25; n]);
                if k == 0 {
                    feed.push(&[0.25; 50]); // the prefill
                }
                source.fill(&mut out, 1);
                levels.push(source.ring.slots() as i64);
            }
            let target = source.target.expect("set after the first callbacks");
            let settled = &levels[1000..];
            let (lo, hi) = (
                *settled.iter().min().unwrap(),
                *settled.iter().max().unwrap(),
            );
            assert!(
                (target - lo as f64).abs() <= 4.0 && (hi as f64 - target).abs() <= 4.0,
                "fast {fast}: target {target}, then {lo}..{hi}"
            );
            let s = counters.stats();
            assert_eq!(s.underruns, 0);
            // One way only, the drift's 400 samples less what went before the target was set.
            let (wanted, unwanted) = if stretched {
                (s.stretched, s.skipped)
            } else {
                (s.skipped, s.stretched)
            };
            assert!(
                unwanted == 0 && (360..=400).contains(&wanted),
                "fast {fast}: {s:?}"
            );
        }
    }

    #[test]
    fn a_full_ring_drops_and_counts() {
        let mut c = config(0.0);
        c.buffer_s = 0.1; // 100 samples at 1 kHz
        let (mut feed, _source, counters) = channel(&c, 1000);
        feed.push(&[0.0; 150]);
        assert_eq!(counters.stats().dropped, 50);
    }

    #[test]
    fn the_feed_resamples_to_the_device_s_rate() {
        let mut c = config(0.0);
        c.input_rate = 44_100;
        let (mut feed, mut source, counters) = channel(&c, 48_000);
        feed.push(&vec![0.0f32; 44_100]);
        let mut out = vec![0.0f32; 2 * 47_900];
        source.fill(&mut out, 2);
        let played = counters.stats().played as i64;
        // One second in, one second out (less the resampler's filter delay; what is not
        // played is left in the ring).
        assert_eq!(played, 47_900);
        assert!((source.ring.slots() as i64 + played - 48_000).abs() < 100);
    }
}
