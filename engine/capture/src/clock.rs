//! The capture's monotonic clock and the arithmetic that dates a callback's first sample.
//!
//! Times are nanoseconds since the clock's base `Instant` (on Linux `Instant` is
//! `CLOCK_MONOTONIC`), so they convert to `Instant`s and compare with any other `Instant` taken
//! in the process.

use std::time::{Duration, Instant};

/// A monotonic clock: ns since a base instant.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    base: Instant,
}

impl Default for Clock {
    fn default() -> Self {
        Clock::new()
    }
}

impl Clock {
    /// A clock whose zero is now.
    pub fn new() -> Clock {
        Clock {
            base: Instant::now(),
        }
    }

    /// The clock's zero.
    pub fn base(&self) -> Instant {
        self.base
    }

    /// Now, ns since the base.
    pub fn now_ns(&self) -> i64 {
        self.ns_of(Instant::now())
    }

    /// An instant as ns since the base (negative before it).
    pub fn ns_of(&self, t: Instant) -> i64 {
        match t.checked_duration_since(self.base) {
            Some(d) => d.as_nanos() as i64,
            None => -(self.base.duration_since(t).as_nanos() as i64),
        }
    }

    /// ns since the base as an instant (the base itself when it cannot be represented).
    pub fn instant(&self, ns: i64) -> Instant {
        if ns >= 0 {
            self.base
                .checked_add(Duration::from_nanos(ns as u64))
                .unwrap_or(self.base)
        } else {
            self.base
                .checked_sub(Duration::from_nanos(ns.unsigned_abs()))
                .unwrap_or(self.base)
        }
    }
}

/// The time, ns on a [`Clock`], at which the first frame of a callback's buffer reached the
/// input, less the extra latency the driver does not see.
///
/// - `arrival_ns`: when the callback ran (the clock read at its start);
/// - `capture_to_callback`: how long before the callback its first frame was captured, from the
///   driver's timestamps (cpal's `InputCallbackInfo::timestamp()`: `callback − capture`), when it
///   gives them; without, the buffer's own duration, `frames / rate`, is taken (its first frame
///   is at least that old);
/// - `latency_ms`: the rest of the input path (microphone, converter, a USB interface's
///   buffering) measured by the user, subtracted as well.
pub fn first_sample_ns(
    arrival_ns: i64,
    capture_to_callback: Option<Duration>,
    frames: usize,
    rate_hz: u32,
    latency_ms: f64,
) -> i64 {
    let delay_ns = match capture_to_callback {
        Some(d) => d.as_nanos() as i64,
        None => (frames as f64 * 1e9 / f64::from(rate_hz.max(1))).round() as i64,
    };
    arrival_ns - delay_ns - (latency_ms * 1e6).round() as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_driver_s_capture_time_is_used_when_it_is_given() {
        let t = first_sample_ns(
            1_000_000_000,
            Some(Duration::from_micros(2500)),
            480,
            48_000,
            0.0,
        );
        assert_eq!(t, 997_500_000);
    }

    #[test]
    fn without_it_the_buffer_s_duration_is_taken() {
        // 480 frames at 48 kHz: 10 ms.
        assert_eq!(
            first_sample_ns(1_000_000_000, None, 480, 48_000, 0.0),
            990_000_000
        );
        // 441 frames at 44.1 kHz, and 3.5 ms of measured input latency.
        assert_eq!(
            first_sample_ns(50_000_000, None, 441, 44_100, 3.5),
            36_500_000
        );
    }

    #[test]
    fn ns_and_instants_convert_both_ways() {
        let clock = Clock::new();
        for ns in [0i64, 1, 999_999_999, 12_345_678_901, -5_000_000] {
            let t = clock.instant(ns);
            if ns < 0 && t == clock.base() {
                continue; // a base too close to the boot time cannot go back that far
            }
            assert_eq!(clock.ns_of(t), ns);
        }
        let before = clock.now_ns();
        std::thread::sleep(Duration::from_millis(2));
        assert!(clock.now_ns() - before >= 2_000_000);
    }
}
