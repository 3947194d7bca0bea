//! Holding the control period on a busy computer: the loop's thread asks for real-time
//! priority (SCHED_FIFO) and locks its memory where the system allows, sleeps to absolute
//! deadlines (`clock_nanosleep` with `TIMER_ABSTIME` on CLOCK_MONOTONIC, so a late wake-up never
//! pushes the later cycles back), and records how late each cycle started ([`Lateness`]): the
//! report's jitter distribution and missed periods.
//!
//! Thread rules: [`promote_current_thread`] changes the calling thread only; [`sleep_until`]
//! and [`Lateness::record`] allocate nothing.

use std::sync::Once;
use std::time::{Duration, Instant};

use serde::Serialize;

/// The SCHED_FIFO priority the control loop asks for (1–99; 50 leaves room above it for the
/// kernel's own threaded interrupts, as real-time Linux guides advise).
pub const CONTROL_PRIORITY: i32 = 50;

/// The environment variable that turns the request for real-time priority off (`off`).
pub const REALTIME_ENV: &str = "SERVOSCORE_REALTIME";

/// What the control thread got.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Priority {
    /// SCHED_FIFO at [`CONTROL_PRIORITY`]; `memory_locked` when `mlockall` worked too.
    RealTime { memory_locked: bool },
    /// The normal scheduler, and why.
    Normal { why: String },
}

/// Asks for SCHED_FIFO priority for the calling thread and locks the process's memory (no page
/// fault in the loop). Where the system refuses (no permission, a container without
/// CAP_SYS_NICE) the thread stays as it is and the reason is logged once per process.
///
/// `SERVOSCORE_REALTIME=off` in the environment keeps the normal scheduler (to measure what the
/// priority buys, as the load benchmark does).
pub fn promote_current_thread() -> Priority {
    if std::env::var_os(REALTIME_ENV).is_some_and(|v| v == "off") {
        return Priority::Normal {
            why: format!("{REALTIME_ENV}=off"),
        };
    }
    let priority = promote();
    if let Priority::Normal { why } = &priority {
        static SAID: Once = Once::new();
        SAID.call_once(|| {
            log::warn!(
                "the control loop runs without real-time priority: {why}; under load its period may slip (the report counts missed periods)"
            );
        });
    }
    priority
}

#[cfg(target_os = "linux")]
fn promote() -> Priority {
    // SAFETY: plain system calls on the calling thread with valid arguments.
    let param = libc::sched_param {
        sched_priority: CONTROL_PRIORITY,
    };
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        let why = match rc {
            libc::EPERM => "no permission to use SCHED_FIFO (run as root, give the user an rtprio limit in /etc/security/limits.conf, or give the container CAP_SYS_NICE)".to_string(),
            other => format!("SCHED_FIFO refused: {}", std::io::Error::from_raw_os_error(other)),
        };
        return Priority::Normal { why };
    }
    // SAFETY: mlockall has no memory-safety preconditions.
    let memory_locked = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0;
    if !memory_locked {
        log::info!(
            "the control loop's memory is not locked ({}): a page fault may delay a cycle",
            std::io::Error::last_os_error()
        );
    }
    Priority::RealTime { memory_locked }
}

#[cfg(not(target_os = "linux"))]
fn promote() -> Priority {
    Priority::Normal {
        why: "real-time priority is only asked for on Linux".into(),
    }
}

/// Absolute deadlines on CLOCK_MONOTONIC, anchored at an [`Instant`] (on Linux `Instant` reads
/// the same clock).
#[derive(Debug, Clone, Copy)]
pub struct Deadlines {
    anchor: Instant,
    #[cfg(target_os = "linux")]
    anchor_ts: libc::timespec,
}

impl Deadlines {
    /// Deadlines counted from now.
    pub fn new() -> Deadlines {
        #[cfg(target_os = "linux")]
        {
            let mut ts = libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            };
            // SAFETY: `ts` is a valid out-pointer.
            unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
            Deadlines {
                anchor: Instant::now(),
                anchor_ts: ts,
            }
        }
        #[cfg(not(target_os = "linux"))]
        Deadlines {
            anchor: Instant::now(),
        }
    }

    /// The instant the deadlines count from.
    pub fn anchor(&self) -> Instant {
        self.anchor
    }

    /// Sleeps until `offset` after the anchor (returns at once when that has passed); a signal
    /// that interrupts the sleep does not shorten it.
    pub fn sleep_until(&self, offset: Duration) {
        #[cfg(target_os = "linux")]
        {
            let nanos = self.anchor_ts.tv_nsec as u128 + offset.as_nanos() % 1_000_000_000;
            let deadline = libc::timespec {
                tv_sec: self.anchor_ts.tv_sec
                    + (offset.as_secs() as libc::time_t)
                    + (nanos / 1_000_000_000) as libc::time_t,
                tv_nsec: (nanos % 1_000_000_000) as libc::c_long,
            };
            loop {
                // SAFETY: valid timespec, null remainder (unused with TIMER_ABSTIME).
                let rc = unsafe {
                    libc::clock_nanosleep(
                        libc::CLOCK_MONOTONIC,
                        libc::TIMER_ABSTIME,
                        &deadline,
                        std::ptr::null_mut(),
                    )
                };
                if rc != libc::EINTR {
                    break;
                }
            }
        }
        #[cfg(not(target_os = "linux"))]
        if let Some(wait) = (self.anchor + offset).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
}

impl Default for Deadlines {
    fn default() -> Deadlines {
        Deadlines::new()
    }
}

/// How late each cycle started against its deadline.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Lateness {
    /// Per cycle, s.
    pub late_s: Vec<f32>,
    /// Cycles that started a whole period or more after their deadline (the next one was due).
    pub missed_periods: usize,
}

impl Lateness {
    /// Room for `cycles` without reallocating.
    pub fn reserve(&mut self, cycles: usize) {
        self.late_s.reserve(cycles);
    }

    /// One cycle that started `late` after its deadline, with period `period`.
    pub fn record(&mut self, late: Duration, period: Duration) {
        self.late_s.push(late.as_secs_f32());
        if late >= period {
            self.missed_periods += 1;
        }
    }

    /// The distribution, or `None` without cycles.
    pub fn summary(&self) -> Option<Jitter> {
        if self.late_s.is_empty() {
            return None;
        }
        let mut sorted: Vec<f32> = self.late_s.clone();
        sorted.sort_by(f32::total_cmp);
        let at = |p: f64| {
            let i = ((sorted.len() - 1) as f64 * p).round() as usize;
            f64::from(sorted[i]) * 1000.0
        };
        Some(Jitter {
            cycles: sorted.len(),
            p50_ms: at(0.50),
            p99_ms: at(0.99),
            max_ms: at(1.0),
            missed_periods: self.missed_periods,
        })
    }
}

/// The control loop's lateness over a run, as the report gives it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Jitter {
    pub cycles: usize,
    /// How late a cycle started: the median, the 99th percentile and the worst, ms.
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// Cycles that started a whole period late or more.
    pub missed_periods: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lateness_counts_missed_periods_and_gives_percentiles() {
        let period = Duration::from_millis(5);
        let mut l = Lateness::default();
        for ms in 0..100u64 {
            l.record(Duration::from_micros(ms * 10), period);
        }
        l.record(Duration::from_millis(7), period);
        let j = l.summary().unwrap();
        assert_eq!((j.cycles, j.missed_periods), (101, 1));
        assert!((j.p50_ms - 0.5).abs() < 1e-6, "{j:?}");
        assert!((j.max_ms - 7.0).abs() < 1e-6, "{j:?}");
        assert!(j.p99_ms < 1.0, "{j:?}");
        assert_eq!(Lateness::default().summary(), None);
    }

    #[test]
    fn sleeping_to_an_absolute_deadline_never_returns_early() {
        let d = Deadlines::new();
        for k in 1..=5u32 {
            let offset = Duration::from_millis(2) * k;
            d.sleep_until(offset);
            // Only the lower bound: a busy machine may wake us late, never early.
            assert!(d.anchor().elapsed() >= offset);
        }
        // A deadline in the past returns at once.
        d.sleep_until(Duration::ZERO);
    }
}
