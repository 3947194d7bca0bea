//! The capture's monotonic clock and the estimator that dates a stream's samples.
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

/// `t` as nanoseconds of `CLOCK_MONOTONIC`, the clock every process on the machine shares (on
/// Linux `Instant` reads it): how two programs say when something happened, e.g. the emulator
/// when it made a click. Good to a microsecond or so.
pub fn monotonic_ns(t: Instant) -> i64 {
    let (at, at_ns) = monotonic_pair();
    at_ns + Clock { base: at }.ns_of(t)
}

/// The `Instant` of `CLOCK_MONOTONIC` nanoseconds `ns` (from another process).
pub fn instant_of_monotonic_ns(ns: i64) -> Instant {
    let (at, at_ns) = monotonic_pair();
    Clock { base: at }.instant(ns - at_ns)
}

/// An `Instant` and the same moment in `CLOCK_MONOTONIC` ns, read once per process.
fn monotonic_pair() -> (Instant, i64) {
    static PAIR: std::sync::OnceLock<(Instant, i64)> = std::sync::OnceLock::new();
    *PAIR.get_or_init(|| {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes the timespec it is given; CLOCK_MONOTONIC always exists.
        let at = Instant::now();
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        (at, ts.tv_sec * 1_000_000_000 + ts.tv_nsec)
    })
}

/// How fast an old bound ages, ppm of the time since its callback: faster than a device
/// clock is slow against the monotonic one (cards are within ±100 ppm), so that the estimate
/// follows such a clock; slow enough that a sound server which starts delivering later for
/// good (its buffer grew: the samples are all there) moves the estimate by a few ms in a
/// minute only, where a sliding minimum would jump by the whole delay.
pub const AGEING_PPM: f64 = 300.0;

/// Dates a capture stream's samples from the sample count: sample `n` is at
/// `origin + n / rate`, and the origin is the lowest bound the callbacks give.
///
/// A callback that delivers stream samples up to index `end` (exclusive) cannot run before
/// its last sample was captured, so `arrival − end / rate` is an upper bound on the time of
/// sample 0, and the lowest of them is the estimate: tight as soon as one callback comes
/// promptly, whatever the others do. The drivers' own delay reports are not used: ALSA's
/// PulseAudio plugin reports delays that are off by 300–730 ms (docs/microphone.md), while a
/// late or bursty delivery only loosens some bounds. Each bound ages upward at
/// [`AGEING_PPM`] of the time since its callback, so that a device clock slower than the
/// monotonic one is followed too (a faster one lowers the bounds, which the minimum follows at
/// once). What is left is the shortest delivery delay (the driver's hand-over, tens of µs on a
/// card, a few ms through a sound server), which the rig's `latency_ms` takes out with the rest
/// of the input path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamOrigin {
    rate_hz: f64,
    /// The lowest of `bound − AGEING·arrival` so far: the aged minimum at time t is this plus
    /// `AGEING·t` (all bounds age alike, so the lowest stays the lowest).
    aged: Option<f64>,
    /// The last callback's arrival, ns: the time the estimate is for.
    last_ns: i64,
}

impl StreamOrigin {
    /// An estimator for a stream at `rate_hz` (its device's rate).
    pub fn new(rate_hz: u32) -> StreamOrigin {
        StreamOrigin {
            rate_hz: f64::from(rate_hz.max(1)),
            aged: None,
            last_ns: 0,
        }
    }

    /// A callback that arrived at `arrival_ns` with the stream's samples up to `end_index`.
    ///
    /// Samples the driver loses (an xrun it recovers from) are not found here: a lasting
    /// lateness of the callbacks looks the same when a sound server merely starts delivering
    /// later (nothing lost), and filling such "gaps" with silence put silence into notes; the
    /// driver's xrun reports are counted instead ([`crate::Capture::recovered_errors`]).
    pub fn observe(&mut self, arrival_ns: i64, end_index: u64) {
        let bound = arrival_ns - (end_index as f64 * 1e9 / self.rate_hz).round() as i64;
        let key = bound as f64 - AGEING_PPM * 1e-6 * arrival_ns as f64;
        self.aged = Some(self.aged.map_or(key, |a| a.min(key)));
        self.last_ns = self.last_ns.max(arrival_ns);
    }

    fn origin_ns_at(&self, t_ns: i64) -> Option<i64> {
        self.aged
            .map(|a| (a + AGEING_PPM * 1e-6 * t_ns as f64).round() as i64)
    }

    /// The estimated time of sample 0, ns, as of the last callback (`None` before the first).
    pub fn origin_ns(&self) -> Option<i64> {
        self.origin_ns_at(self.last_ns)
    }

    /// The time of stream position `position` (fractional samples), ns.
    pub fn time_of(&self, position: f64) -> Option<i64> {
        self.origin_ns()
            .map(|o| o + (position * 1e9 / self.rate_hz).round() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 48 kHz, 10 ms callbacks delivered by a driver that batches them: every fourth one
    /// prompt, the others late by up to 30 ms.
    #[test]
    fn the_origin_is_the_lowest_bound_of_bursty_deliveries() {
        let mut origin = StreamOrigin::new(48_000);
        assert_eq!(origin.origin_ns(), None);
        let true_origin = 5_000_000_000i64;
        for k in 0..100u64 {
            let end = (k + 1) * 480;
            let captured = true_origin + (end * 1_000_000_000 / 48_000) as i64;
            let late = if k % 4 == 3 {
                40_000
            } else {
                (3 - k % 4) as i64 * 10_000_000
            };
            origin.observe(captured + late, end);
        }
        // Only the prompt deliveries' 40 µs remain, and the ageing of the best bound (at most
        // 300 ppm of the second since).
        let off = origin.origin_ns().unwrap() - true_origin;
        assert!((40_000..=40_000 + 300_000).contains(&off), "{off} ns");
    }

    #[test]
    fn late_deliveries_that_catch_up_do_not_move_the_times() {
        let mut origin = StreamOrigin::new(48_000);
        for k in 0..1_000u64 {
            let end = (k + 1) * 480;
            // A stall of 150 ms every 2 s, then the backlog arrives at once.
            let stall = if k % 200 < 15 {
                (15 - k % 200) as i64 * 10_000_000
            } else {
                0
            };
            let arrival = (end * 1_000_000_000 / 48_000) as i64 + stall;
            origin.observe(arrival, end);
            if k >= 20 {
                // The prompt deliveries' bound, aged by at most 300 ppm of 10 s.
                let off = origin.origin_ns().unwrap();
                assert!((0..=3_000_000).contains(&off), "callback {k}: {off} ns");
            }
        }
    }

    /// A sound server that delivers 19 ms later for good after the first second (its buffer
    /// grew; nothing lost): the estimate moves by the ageing only.
    #[test]
    fn a_driver_delivering_later_for_good_barely_moves_the_times() {
        let mut origin = StreamOrigin::new(48_000);
        let mut first = None;
        for k in 0..1_000u64 {
            let end = (k + 1) * 480;
            let later = if k >= 100 { 19_000_000 } else { 0 };
            let arrival = (end * 1_000_000_000 / 48_000) as i64 + 100_000 + later;
            origin.observe(arrival, end);
            if k == 99 {
                first = origin.origin_ns();
            }
        }
        // 9 s later: 300 ppm of it at most.
        let moved = origin.origin_ns().unwrap() - first.unwrap();
        assert!((0..=2_800_000).contains(&moved), "{moved} ns");
    }

    #[test]
    fn a_slow_device_clock_is_followed_within_the_window() {
        // The device runs 200 ppm slow: 48 kHz nominal, 47 990.4 Hz by the monotonic clock.
        let mut origin = StreamOrigin::new(48_000);
        let true_rate = 48_000.0 * (1.0 - 200e-6);
        let mut worst_ms = 0.0f64;
        for k in 1..=6_000u64 {
            let end = k * 480; // one minute of 10 ms callbacks
            let arrival = (end as f64 / true_rate * 1e9) as i64 + 100_000;
            origin.observe(arrival, end);
            if k > 100 {
                let error = origin.time_of(end as f64).unwrap() - arrival;
                worst_ms = worst_ms.max((error as f64 / 1e6).abs());
            }
        }
        // Without the window the error would grow to 12 ms over the minute.
        assert!(worst_ms < 1.0, "{worst_ms} ms");
    }

    #[test]
    fn monotonic_ns_round_trips_and_is_the_system_clock() {
        let t = Instant::now() + Duration::from_millis(3);
        let ns = monotonic_ns(t);
        let back = instant_of_monotonic_ns(ns);
        let off = if back > t { back - t } else { t - back };
        assert!(off < Duration::from_micros(1), "{off:?}");
        // Against a fresh reading of the clock: within what it takes to read it.
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        let now = Instant::now();
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        let ns_now = ts.tv_sec * 1_000_000_000 + ts.tv_nsec;
        assert!((monotonic_ns(now) - ns_now).abs() < 5_000_000);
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
