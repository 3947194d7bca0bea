//! A bent note → the pitches it settles on, joined by slides.
//!
//! A MIDI pitch bend is a series of steps. An otamatone plays a bend as a slide, and a score
//! writes a slide between two notes, so a bent note becomes *segments*: one per pitch the bend
//! settles on. Bend events less than [`SegmentOptions::ramp_gap_s`] apart form one movement
//! (a ramp); the pitch the ramp ends on starts a new segment at the ramp's last event, reached
//! by a slide that starts at the ramp's first event (a single event is a step: a quick legato
//! move). A ramp that comes back to where it started (vibrato made with the bend wheel, within
//! [`SegmentOptions::min_change`]) leaves the pitch as it was; a segment shorter than
//! [`SegmentOptions::min_segment_s`] is not made (the bend at the very start of a note is the
//! note's pitch; one just before its end is dropped).

use crate::reduce::MelodyNote;
use crate::timing::TempoMap;

/// How a segment is reached from the one before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentJoin {
    /// The note's first segment: pressed.
    Start,
    /// A slide that starts moving at tick `from` and arrives at the segment's start.
    Slide { from: u64 },
    /// An instant change at the segment's start.
    Step,
}

/// One pitch of a bent note.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PitchSegment {
    pub start: u64,
    pub end: u64,
    /// Fractional MIDI number.
    pub pitch: f64,
    pub join: SegmentJoin,
}

/// Thresholds of [`segments`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentOptions {
    /// Bend events at most this far apart are one movement.
    pub ramp_gap_s: f64,
    /// The shortest segment made.
    pub min_segment_s: f64,
    /// The smallest change of pitch (semitones) that makes a new segment.
    pub min_change: f64,
}

impl Default for SegmentOptions {
    fn default() -> SegmentOptions {
        SegmentOptions {
            ramp_gap_s: 0.05,
            min_segment_s: 0.002,
            min_change: 0.01,
        }
    }
}

/// The segments of `note` (one, at its key, when it is not bent).
pub fn segments(
    note: &MelodyNote,
    tempo: &TempoMap,
    options: &SegmentOptions,
) -> Vec<PitchSegment> {
    let key = f64::from(note.key);
    let start_bend = note.bend.first().map_or(0.0, |b| b.semitones);
    let mut out = vec![PitchSegment {
        start: note.start,
        end: note.end,
        pitch: key + start_bend,
        join: SegmentJoin::Start,
    }];
    let inner = note.bend.get(1..).unwrap_or(&[]);
    let mut level = start_bend;
    let mut k = 0;
    while k < inner.len() {
        let first = inner[k].tick;
        let mut m = k;
        while m + 1 < inner.len()
            && tempo.span_seconds(inner[m].tick, inner[m + 1].tick) <= options.ramp_gap_s
        {
            m += 1;
        }
        let last = inner[m].tick;
        let target = inner[m].semitones;
        k = m + 1;
        if (target - level).abs() < options.min_change {
            continue;
        }
        let cur = out.last_mut().expect("at least one segment");
        if tempo.span_seconds(cur.start, last) < options.min_segment_s {
            cur.pitch = key + target;
            level = target;
            continue;
        }
        if tempo.span_seconds(last, note.end) < options.min_segment_s {
            break;
        }
        cur.end = last;
        let join = if first == last {
            SegmentJoin::Step
        } else {
            SegmentJoin::Slide { from: first }
        };
        out.push(PitchSegment {
            start: last,
            end: note.end,
            pitch: key + target,
            join,
        });
        level = target;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::song::BendPoint;
    use crate::timing::Division;

    fn bent(points: &[(u64, f64)]) -> MelodyNote {
        MelodyNote {
            key: 60,
            velocity: 90,
            start: 0,
            end: 960,
            bend: points
                .iter()
                .map(|&(tick, semitones)| BendPoint { tick, semitones })
                .collect(),
            track: 0,
            channel: 0,
        }
    }

    #[test]
    fn a_ramp_makes_a_slide_and_a_return_to_level_makes_nothing() {
        // 480 ticks per quarter at 120 bpm: a tick is 1/960 s.
        let tempo = TempoMap::new(Division::Ppq(480), &[]);
        let ramp: Vec<(u64, f64)> = std::iter::once((0, 0.0))
            .chain((0..=10).map(|i| (480 + 4 * i, 0.2 * i as f64)))
            .collect();
        let s = segments(&bent(&ramp), &tempo, &SegmentOptions::default());
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].start, s[0].end, s[0].pitch), (0, 520, 60.0));
        assert_eq!(s[1].join, SegmentJoin::Slide { from: 480 });
        assert_eq!((s[1].start, s[1].end), (520, 960));
        assert!((s[1].pitch - 62.0).abs() < 1e-9);

        let wobble = [(0, 0.0), (100, 0.3), (110, -0.3), (120, 0.0)];
        assert_eq!(
            segments(&bent(&wobble), &tempo, &SegmentOptions::default()).len(),
            1
        );
        // A step, and a bend one tick after the onset that is the note's pitch.
        let step = [(0, 0.0), (1, 0.5), (600, -1.0)];
        let s = segments(&bent(&step), &tempo, &SegmentOptions::default());
        assert_eq!(s.len(), 2);
        assert!((s[0].pitch - 60.5).abs() < 1e-9);
        assert_eq!(s[1].join, SegmentJoin::Step);
        assert!((s[1].pitch - 59.0).abs() < 1e-9);
    }
}
