//! Ticks → time: the header's time division and the tempo map.
//!
//! Time is integrated exactly: the position of a tick is kept as microseconds × ticks per
//! quarter in a `u128`, summed segment by segment from the start, and only divided when asked.
//! So a file with hundreds of tempo changes has no drift: the time of the last note is the
//! same as a single division would give.
//!
//! SMPTE division (frames per second × ticks per frame) becomes the same shape: one "quarter
//! note" is one second, `fps × subframes` ticks long (29.97 fps as 30000/1001, so a second of
//! ticks is 1.001 s). Tempo events have no meaning there and are ignored.

/// SMPTE frame rates a MIDI header can name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fps {
    Fps24,
    Fps25,
    /// 29.97 frames per second (drop-frame timecode): 30000/1001.
    Fps29_97,
    Fps30,
}

impl Fps {
    /// The whole number of frames a timecode second counts (30 for 29.97).
    pub fn nominal(self) -> u32 {
        match self {
            Fps::Fps24 => 24,
            Fps::Fps25 => 25,
            Fps::Fps29_97 | Fps::Fps30 => 30,
        }
    }

    /// Microseconds that `nominal()` frames really take.
    fn micros_per_nominal_second(self) -> u64 {
        match self {
            Fps::Fps29_97 => 1_001_000,
            _ => 1_000_000,
        }
    }
}

/// The header's time division.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Division {
    /// Ticks per quarter note (never 0: the reader refuses it).
    Ppq(u16),
    /// SMPTE time: frames per second and ticks per frame (never 0).
    Smpte { fps: Fps, subframes: u8 },
}

impl Division {
    /// Ticks per quarter note; for SMPTE, ticks per (nominal) second, which the tempo map
    /// treats as a quarter note.
    pub fn ticks_per_quarter(self) -> u32 {
        match self {
            Division::Ppq(p) => u32::from(p.max(1)),
            Division::Smpte { fps, subframes } => fps.nominal() * u32::from(subframes.max(1)),
        }
    }

    pub fn is_smpte(self) -> bool {
        matches!(self, Division::Smpte { .. })
    }
}

impl std::fmt::Display for Division {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Division::Ppq(p) => write!(f, "{p} ticks per quarter note"),
            Division::Smpte { fps, subframes } => {
                let rate = match fps {
                    Fps::Fps29_97 => "29.97".to_string(),
                    other => other.nominal().to_string(),
                };
                write!(f, "SMPTE {rate} fps × {subframes} ticks per frame")
            }
        }
    }
}

/// The tempo from `tick` on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TempoChange {
    pub tick: u64,
    pub micros_per_quarter: u32,
}

impl TempoChange {
    /// Quarter notes per minute.
    pub fn bpm(self) -> f64 {
        60_000_000.0 / f64::from(self.micros_per_quarter.max(1))
    }
}

/// The tempo most files start with when they say nothing: 120 quarter notes per minute.
pub const DEFAULT_MICROS_PER_QUARTER: u32 = 500_000;

#[derive(Debug, Clone, Copy)]
struct Segment {
    change: TempoChange,
    /// µs × ticks-per-quarter from the start to `change.tick`.
    scaled_micros: u128,
}

/// Tick → time for one sequence.
#[derive(Debug, Clone)]
pub struct TempoMap {
    ticks_per_quarter: u64,
    segments: Vec<Segment>,
}

impl TempoMap {
    /// The map of `division` with tempo `changes` (any order; at one tick the last one
    /// given wins). SMPTE ignores `changes`.
    pub fn new(division: Division, changes: &[TempoChange]) -> TempoMap {
        let ticks_per_quarter = u64::from(division.ticks_per_quarter());
        let mut merged: Vec<TempoChange> = match division {
            Division::Smpte { fps, .. } => vec![TempoChange {
                tick: 0,
                micros_per_quarter: fps.micros_per_nominal_second() as u32,
            }],
            Division::Ppq(_) => {
                let mut sorted: Vec<(usize, TempoChange)> =
                    changes.iter().copied().enumerate().collect();
                // Stable by tick; at one tick the later one given wins.
                sorted.sort_by_key(|(i, c)| (c.tick, *i));
                let mut out: Vec<TempoChange> = Vec::with_capacity(sorted.len() + 1);
                for (_, c) in sorted {
                    let c = TempoChange {
                        micros_per_quarter: c.micros_per_quarter.max(1),
                        ..c
                    };
                    match out.last_mut() {
                        Some(last) if last.tick == c.tick => *last = c,
                        _ => out.push(c),
                    }
                }
                if out.first().is_none_or(|c| c.tick > 0) {
                    out.insert(
                        0,
                        TempoChange {
                            tick: 0,
                            micros_per_quarter: DEFAULT_MICROS_PER_QUARTER,
                        },
                    );
                }
                out.dedup_by(|later, earlier| {
                    later.micros_per_quarter == earlier.micros_per_quarter
                });
                out
            }
        };
        if merged.is_empty() {
            merged.push(TempoChange {
                tick: 0,
                micros_per_quarter: DEFAULT_MICROS_PER_QUARTER,
            });
        }
        let mut segments = Vec::with_capacity(merged.len());
        let mut scaled = 0u128;
        let mut prev: Option<TempoChange> = None;
        for change in merged {
            if let Some(p) = prev {
                scaled += u128::from(change.tick - p.tick) * u128::from(p.micros_per_quarter);
            }
            segments.push(Segment {
                change,
                scaled_micros: scaled,
            });
            prev = Some(change);
        }
        TempoMap {
            ticks_per_quarter,
            segments,
        }
    }

    pub fn ticks_per_quarter(&self) -> u64 {
        self.ticks_per_quarter
    }

    /// The tempo changes in tick order, the first at tick 0.
    pub fn changes(&self) -> impl Iterator<Item = TempoChange> + '_ {
        self.segments.iter().map(|s| s.change)
    }

    /// The tempo in force at `tick`.
    pub fn tempo_at(&self, tick: u64) -> TempoChange {
        self.segment(tick).change
    }

    fn segment(&self, tick: u64) -> &Segment {
        let i = self
            .segments
            .partition_point(|s| s.change.tick <= tick)
            .saturating_sub(1);
        &self.segments[i]
    }

    /// µs × ticks-per-quarter at `tick`: the exact time before the one division.
    fn scaled(&self, tick: u64) -> u128 {
        let s = self.segment(tick);
        s.scaled_micros + u128::from(tick - s.change.tick) * u128::from(s.change.micros_per_quarter)
    }

    /// Microseconds from the start to `tick`, rounded to the nearest.
    pub fn micros(&self, tick: u64) -> u64 {
        let tpq = u128::from(self.ticks_per_quarter);
        ((self.scaled(tick) + tpq / 2) / tpq).min(u128::from(u64::MAX)) as u64
    }

    /// Seconds from the start to `tick`.
    pub fn seconds(&self, tick: u64) -> f64 {
        let scaled = self.scaled(tick);
        let tpq = u128::from(self.ticks_per_quarter);
        // Whole microseconds exactly, then the remainder: no precision lost on long files.
        (scaled / tpq) as f64 * 1e-6 + (scaled % tpq) as f64 / tpq as f64 * 1e-6
    }

    /// Seconds from tick `a` to tick `b` (b ≥ a).
    pub fn span_seconds(&self, a: u64, b: u64) -> f64 {
        let d = self.scaled(b).saturating_sub(self.scaled(a));
        let tpq = u128::from(self.ticks_per_quarter);
        (d / tpq) as f64 * 1e-6 + (d % tpq) as f64 / tpq as f64 * 1e-6
    }

    /// The first tick at or after `seconds`.
    pub fn tick_at(&self, seconds: f64) -> u64 {
        let target = (seconds.max(0.0) * 1e6) as u128 * u128::from(self.ticks_per_quarter);
        let i = self
            .segments
            .partition_point(|s| s.scaled_micros <= target)
            .saturating_sub(1);
        let s = &self.segments[i];
        let per = u128::from(s.change.micros_per_quarter.max(1));
        let ticks = (target - s.scaled_micros).div_ceil(per);
        s.change
            .tick
            .saturating_add(ticks.min(u128::from(u64::MAX)) as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_drift_over_many_tempo_changes() {
        // 1000 changes alternating between tempos whose tick lengths are not whole µs.
        let changes: Vec<TempoChange> = (0..1000)
            .map(|i| TempoChange {
                tick: i * 7,
                micros_per_quarter: if i % 2 == 0 { 333_333 } else { 461_539 },
            })
            .collect();
        let map = TempoMap::new(Division::Ppq(480), &changes);
        let exact: u128 = (0..1000u128)
            .map(|i| 7 * if i % 2 == 0 { 333_333 } else { 461_539 })
            .sum();
        let expected = (exact + 240) / 480;
        assert_eq!(u128::from(map.micros(7000)), expected);
    }

    #[test]
    fn same_tick_last_wins_and_default_fills_the_start() {
        let map = TempoMap::new(
            Division::Ppq(100),
            &[
                TempoChange {
                    tick: 100,
                    micros_per_quarter: 1_000_000,
                },
                TempoChange {
                    tick: 100,
                    micros_per_quarter: 250_000,
                },
            ],
        );
        assert_eq!(map.micros(100), 500_000);
        assert_eq!(map.micros(200), 750_000);
        assert_eq!(map.tick_at(0.75), 200);
    }

    #[test]
    fn smpte_29_97_is_30000_over_1001() {
        let map = TempoMap::new(
            Division::Smpte {
                fps: Fps::Fps29_97,
                subframes: 4,
            },
            &[TempoChange {
                tick: 0,
                micros_per_quarter: 1,
            }],
        );
        // 120 ticks = 30 frames = 1.001 s.
        assert_eq!(map.micros(120), 1_001_000);
        assert_eq!(map.micros(30 * 4 * 1000), 1_001_000_000);
    }
}
