//! MIDI files as scores, and scores as MIDI files: the glue between `servoscore-midi` (reading,
//! reduction, writing at the MIDI level) and the compiler's notes.
//!
//! [`import`] reads a file, reduces it to one melody and writes that melody as a score in our
//! language that a person can read and edit, and that compiles to the same notes (pitch,
//! onset and length within 1 ms) as the MIDI file:
//!
//! * front matter with the title (the first track's name, else the melody track's, else the
//!   file's), the first tempo, meter and key, and `gate = "100%"`, since a MIDI note's length
//!   is how long it sounds;
//! * one bar a line, a bar line at every bar of the file's time signatures (a time signature
//!   in the middle of a bar starts a new bar there); `\time`, `\key` and `\tempo` where the
//!   file changes them;
//! * lengths as note values where the ticks are exactly one: tied (also across bar lines and
//!   tempo changes), dotted, or a single value in a `\tuplet 3/2`, `5/4` or `7/4` group;
//!   anything else in `ms`, exact to the microsecond and independent of the tempo;
//! * a bent note as the pitches its bend settles on, joined by `~>[…ms]` slides (or, for an
//!   instant change, a slur), with cents where a pitch is between semitones;
//! * a rest or note shorter than the 1 ms the compiler can time is folded into its neighbour
//!   (a note) or dropped with a warning.
//!
//! [`export`] writes a score's compiled notes as a type-1 file: the score's starting tempo,
//! meter and key, each note as long as it sounds (its gate; slurred and slid notes to the next
//! onset), its velocity, cents as pitch bend, and each slide as a bend ramp inside one MIDI
//! note. Importing that file gives back the same notes.

use std::fmt::Write as _;

use servoscore_midi::bend::{self, SegmentJoin, SegmentOptions};
use servoscore_midi::song::BendPoint;
use servoscore_midi::timing::{TempoChange, TempoMap};
use servoscore_midi::write::{ExportNote, ExportSong};
use servoscore_midi::{Melody, MidiError, ReadOptions, ReduceOptions, Song, Warning, WarningKind};

use crate::diagnostic::{Diagnostic, SourceFile};
use crate::eval::{Approach, TempoPoint, Timeline};
use crate::front_matter;
use crate::syntax::ast::Mode;
use crate::theory::{self, NATURAL_SEMITONES};

pub use servoscore_midi as smf;

/// The shortest note or rest written: the compiler's [`crate::eval::MIN_LENGTH_S`] and a
/// margin for rounding.
const MIN_PIECE_S: f64 = crate::eval::MIN_LENGTH_S * 1.01;

/// The longest length the language writes in `ms` (3600 s); longer ones are split.
const MAX_MS_PIECE_US: u64 = 3_600_000_000;

/// A rest or note over more bar lines (or tempo changes) than this is written as one length
/// in ms.
const MAX_MARKS_INSIDE: usize = 16;

/// The longest melody imported: 10 hours.
pub const MAX_IMPORT_S: f64 = 36_000.0;

/// How to import.
#[derive(Debug, Clone, Default)]
pub struct ImportOptions {
    pub read: ReadOptions,
    pub reduce: ReduceOptions,
    /// The file's name: the title when no track has one, and for the header comment.
    pub file_name: String,
}

/// A note as the imported score plays it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlayedNote {
    /// Fractional MIDI number.
    pub midi: f64,
    pub start_s: f64,
    pub duration_s: f64,
    pub velocity: u8,
}

/// The result of [`import`].
#[derive(Debug, Clone)]
pub struct Imported {
    /// The score text.
    pub score: String,
    /// What the score plays, note by note (segments of bent notes as notes of their own).
    pub notes: Vec<PlayedNote>,
    pub song: Song,
    pub melody: Melody,
    /// Everything repaired or lost: reading, reduction and writing.
    pub warnings: Vec<Warning>,
}

/// Why [`import_reporting`] failed, and what was repaired or lost before it did (a damaged
/// file's repairs say why nothing is left to play: print them before the error).
#[derive(Debug, Clone)]
pub struct ImportFailure {
    pub error: MidiError,
    pub warnings: Vec<Warning>,
}

impl std::fmt::Display for ImportFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

/// Reads MIDI `bytes` and writes the melody as a score.
pub fn import(bytes: &[u8], options: &ImportOptions) -> Result<Imported, MidiError> {
    import_reporting(bytes, options).map_err(|f| f.error)
}

/// [`import`], with the reading's warnings also when the import fails.
pub fn import_reporting(bytes: &[u8], options: &ImportOptions) -> Result<Imported, ImportFailure> {
    let song = smf::read(bytes, &options.read).map_err(|error| ImportFailure {
        error,
        warnings: Vec::new(),
    })?;
    let fail = |error: MidiError, song: &Song| ImportFailure {
        error,
        warnings: song.warnings.clone(),
    };
    let melody = smf::reduce::reduce(&song, &options.reduce).map_err(|e| fail(e, &song))?;
    if let Some(last) = melody.notes.last() {
        let seconds = song.tempo.seconds(last.end);
        if seconds > MAX_IMPORT_S {
            return Err(fail(MidiError::TooLong { seconds }, &song));
        }
    }
    // Drum hits are mostly struck with their note-off at the same tick: not worth a word
    // unless the drums are played.
    let drums_played = melody.chosen.iter().any(|&(_, c)| c == 9);
    let mut warnings: Vec<Warning> = song
        .warnings
        .iter()
        .filter(|w| {
            drums_played || !(w.kind == WarningKind::ZeroLengthNote && w.channel == Some(9))
        })
        .cloned()
        .collect();
    warnings.extend(melody.warnings.iter().cloned());
    let mut timeline = timeline(&song, &melody);
    let mut folded = fold_short(&mut timeline, &song.tempo);
    warnings.append(&mut folded);
    if !melody.notes.is_empty()
        && !timeline
            .iter()
            .any(|e| matches!(e.kind, EventKind::Note { .. }))
    {
        let error = MidiError::NothingToPlay(format!(
            "every one of the melody's {} notes is shorter than the 1 ms the compiler can time (a damaged tempo or time division?); choose another part with --track N --channel N",
            melody.notes.len()
        ));
        return Err(ImportFailure { error, warnings });
    }
    let notes = played_notes(&timeline, &song.tempo);
    let title = song
        .track_name(0)
        .or_else(|| melody.chosen.first().and_then(|&(t, _)| song.track_name(t)))
        .map(str::to_string)
        .or_else(|| {
            std::path::Path::new(&options.file_name)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
        });
    let comment = header_comment(&song, &melody, options);
    let score = ScoreWriter::new(&song, title).write(&timeline, &comment);
    Ok(Imported {
        score,
        notes,
        song,
        melody,
        warnings,
    })
}

// ---------------------------------------------------------------- the timeline

/// One thing the score plays, in ticks.
#[derive(Debug, Clone, PartialEq)]
struct Event {
    start: u64,
    end: u64,
    kind: EventKind,
}

#[derive(Debug, Clone, PartialEq)]
enum EventKind {
    Rest,
    Note {
        /// Fractional MIDI number.
        pitch: f64,
        velocity: u8,
        join: SegmentJoin,
        /// The first and last segment of one MIDI note, and whether its segments are slurred
        /// (it has an instant change).
        first: bool,
        last: bool,
        slurred: bool,
    },
}

/// The melody's segments with rests between them, from tick 0.
fn timeline(song: &Song, melody: &Melody) -> Vec<Event> {
    let options = SegmentOptions::default();
    let mut out = Vec::with_capacity(melody.notes.len() * 2);
    let mut at = 0u64;
    for n in &melody.notes {
        if n.start > at {
            out.push(Event {
                start: at,
                end: n.start,
                kind: EventKind::Rest,
            });
        }
        let segments = bend::segments(n, &song.tempo, &options);
        let slurred = segments.iter().any(|s| s.join == SegmentJoin::Step);
        let count = segments.len();
        for (i, s) in segments.into_iter().enumerate() {
            out.push(Event {
                start: s.start,
                end: s.end,
                kind: EventKind::Note {
                    // A bend cannot take a note outside what MIDI (and the language) names.
                    pitch: s.pitch.clamp(0.0, 127.0),
                    velocity: n.velocity,
                    join: s.join,
                    first: i == 0,
                    last: i + 1 == count,
                    slurred,
                },
            });
        }
        at = n.end;
    }
    out
}

/// Folds what is too short to time: a short rest into the note before it (or after it, at the
/// start), a short note away with a warning. Returns the warnings.
fn fold_short(events: &mut Vec<Event>, tempo: &TempoMap) -> Vec<Warning> {
    let short = |e: &Event| tempo.span_seconds(e.start, e.end) < MIN_PIECE_S;
    let mut dropped = Vec::new();
    let mut out: Vec<Event> = Vec::with_capacity(events.len());
    for e in events.drain(..) {
        if !short(&e) {
            out.push(e);
            continue;
        }
        match (&e.kind, out.last_mut()) {
            (EventKind::Rest, Some(prev)) if matches!(prev.kind, EventKind::Note { .. }) => {
                prev.end = e.end;
            }
            (EventKind::Rest, _) => out.push(e),
            (EventKind::Note { pitch, .. }, _) => {
                dropped.push((e.start, *pitch));
                // The time it took becomes (part of) a rest.
                match out.last_mut() {
                    Some(prev) if prev.kind == EventKind::Rest => prev.end = e.end,
                    _ => out.push(Event {
                        kind: EventKind::Rest,
                        ..e
                    }),
                }
            }
        }
    }
    // A short rest left at the start (or between rests) goes into the note after it.
    let mut i = 0;
    while i < out.len() {
        if out[i].kind == EventKind::Rest && short(&out[i]) {
            let start = out[i].start;
            if let Some(next) = out.get_mut(i + 1) {
                next.start = start;
                out.remove(i);
                continue;
            }
            if i > 0 {
                out[i - 1].end = out[i].end;
            }
            out.remove(i);
            continue;
        }
        i += 1;
    }
    // Notes that lost their first segment keep a consistent shape.
    *events = out;
    if dropped.is_empty() {
        return Vec::new();
    }
    let (tick, pitch) = dropped[0];
    let mut w = Warning {
        kind: WarningKind::ZeroLengthNote,
        track: None,
        offset: None,
        tick: Some(tick),
        channel: None,
        time_s: Some(tempo.seconds(tick)),
        message: format!(
            "{} note(s) shorter than 1 ms (the first {}) cannot be timed; dropped",
            dropped.len(),
            servoscore_plugin_sdk::pitch::note_name(pitch)
        ),
    };
    w.time_s = Some(tempo.seconds(tick));
    vec![w]
}

fn played_notes(events: &[Event], tempo: &TempoMap) -> Vec<PlayedNote> {
    events
        .iter()
        .filter_map(|e| match e.kind {
            EventKind::Note {
                pitch, velocity, ..
            } => Some(PlayedNote {
                midi: pitch,
                start_s: tempo.seconds(e.start),
                duration_s: tempo.span_seconds(e.start, e.end),
                velocity,
            }),
            EventKind::Rest => None,
        })
        .collect()
}

fn header_comment(song: &Song, melody: &Melody, options: &ImportOptions) -> String {
    let mut c = String::new();
    let parts: Vec<String> = melody
        .chosen
        .iter()
        .map(|&(t, ch)| {
            let name = song
                .track_name(t)
                .map(|n| format!(" \"{}\"", one_line(n)))
                .unwrap_or_default();
            format!("track {}{name} channel {}", t + 1, ch + 1)
        })
        .collect();
    let from = if options.file_name.is_empty() {
        String::new()
    } else {
        format!(" from {}", one_line(&options.file_name))
    };
    let _ = writeln!(
        c,
        "% Imported{from} by servoscore import ({}, {}{}).",
        match song.format {
            0 => "format 0".to_string(),
            1 => format!("format 1, {} tracks", song.tracks.len()),
            _ => format!(
                "format 2, sequence {} of {}",
                song.sequence.map_or(1, |s| s + 1),
                song.sequences
            ),
        },
        song.division,
        if song.rmid { ", RIFF RMID" } else { "" }
    );
    let _ = writeln!(
        c,
        "% Melody: {} — {} notes; the skyline dropped {} and shortened {}.",
        parts.join(", "),
        melody.notes.len(),
        melody.dropped,
        melody.shortened
    );
    if melody.parts.len() > melody.chosen.len() {
        let others: Vec<String> = melody
            .parts
            .iter()
            .filter(|p| !melody.chosen.contains(&(p.track, p.channel)))
            .take(4)
            .map(|p| one_line(&smf::reduce::describe_part(p)))
            .collect();
        let _ = writeln!(
            c,
            "% Other parts (choose one with --track N --channel N): {}.",
            others.join("; ")
        );
    }
    if melody.transposed_by != 0 {
        let _ = writeln!(c, "% Transposed by {:+} semitones.", melody.transposed_by);
    }
    c
}

/// Said in the header when the score has lengths in `ms`.
const MS_NOTE: &str = "% Lengths in ms are where the MIDI timing is no exact note value.\n";

fn one_line(text: &str) -> String {
    text.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

// ---------------------------------------------------------------- writing the score

/// A bar, a meter, a key or a tempo that starts at a tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Marks {
    bar: bool,
    meter: Option<(u32, u32)>,
    key: Option<(i8, bool)>,
    tempo: Option<u32>,
}

/// One step of writing the music.
#[derive(Debug, Clone)]
enum Op {
    Marks(Marks),
    /// A slide of this many µs into the next note.
    Slide(u64),
    Piece {
        event: Event,
        ticks: (u64, u64),
        length: Length,
        first: bool,
        last: bool,
    },
}

/// How a piece of an event is written.
#[derive(Debug, Clone, PartialEq)]
enum Length {
    /// Tied note values.
    Values(Vec<String>),
    /// Tied note values inside `\tuplet n/m`.
    Tuplet(u32, u32, Vec<String>),
    /// Microseconds (split into parts of at most an hour).
    Micros(Vec<u64>),
}

struct ScoreWriter<'a> {
    song: &'a Song,
    title: Option<String>,
    tempo: &'a TempoMap,
    tpq: u64,
    /// Structural points in tick order.
    marks: Vec<(u64, Marks)>,
    /// Bar starts and meters, to pad the last bar.
    bars: Vec<u64>,
    out: String,
    line: String,
    octave: i32,
    length: String,
    velocity: u8,
    signature: [i32; 7],
    tuplet: Option<(u32, u32)>,
    /// Ticks of the current tempo are notated (false: everything in ms).
    metric: bool,
    /// Some length was written in ms.
    used_ms: bool,
    /// The largest error of a quarter note a written tempo may have (µs).
    tempo_error_us: f64,
}

impl<'a> ScoreWriter<'a> {
    fn new(song: &'a Song, title: Option<String>) -> ScoreWriter<'a> {
        ScoreWriter {
            song,
            title,
            tempo: &song.tempo,
            tpq: song.tempo.ticks_per_quarter(),
            marks: Vec::new(),
            bars: Vec::new(),
            out: String::new(),
            line: String::new(),
            octave: 4,
            length: "4".to_string(),
            velocity: theory::DEFAULT_VELOCITY,
            signature: [0; 7],
            tuplet: None,
            metric: true,
            used_ms: false,
            tempo_error_us: 0.5,
        }
    }

    fn write(mut self, events: &[Event], comment: &str) -> String {
        let end = events.last().map_or(0, |e| e.end);
        self.plan(end);
        let first_meter = self
            .song
            .time_signatures
            .first()
            .filter(|s| s.tick == 0)
            .map_or((4, 4), |s| (s.numerator, s.denominator));
        let first_key = self
            .song
            .key_signatures
            .first()
            .filter(|k| k.tick == 0)
            .map(|k| (k.sharps, k.minor));
        let first_tempo = self.tempo.tempo_at(0).micros_per_quarter;
        let title = self.title.take();
        self.out.push_str("+++\n");
        if let Some(t) = title {
            let _ = writeln!(self.out, "title = {}", toml_string(&one_line(&t)));
        }
        // Every quarter note of the piece may carry the error of its tempo's decimal.
        let quarters = (end.div_ceil(self.tpq.max(1))).max(1) as f64;
        self.tempo_error_us = MAX_TEMPO_DRIFT_US / quarters;
        let tempo_text = tempo_mark(first_tempo, self.tempo_error_us);
        self.metric = tempo_text.is_some();
        let _ = writeln!(
            self.out,
            "tempo = \"{}\"",
            tempo_text.unwrap_or_else(|| "4=120".to_string())
        );
        let _ = writeln!(self.out, "meter = \"{}/{}\"", first_meter.0, first_meter.1);
        if let Some((sharps, minor)) = first_key {
            let text = key_text(sharps, minor);
            self.set_key(&text);
            let _ = writeln!(self.out, "key = \"{text}\"");
        }
        self.out.push_str("\n[defaults]\ngate = \"100%\"\n+++\n");
        self.out.push_str(comment);
        let comment_end = self.out.len();

        // First what to write, then a look at the tuplets, then the text.
        let mut ops: Vec<Op> = Vec::with_capacity(events.len() * 2);
        let mut next_mark = 0usize;
        // Marks at tick 0 are in the front matter.
        while next_mark < self.marks.len() && self.marks[next_mark].0 == 0 {
            next_mark += 1;
        }
        let mut pending: Vec<Marks> = Vec::new();
        for e in events {
            // A slide into this segment stands before any bar line at its start.
            if let EventKind::Note {
                join: SegmentJoin::Slide { from },
                ..
            } = e.kind
            {
                let us = self.tempo.micros(e.start) - self.tempo.micros(from);
                ops.push(Op::Slide(us.max(1)));
            }
            // Marks up to the event's start.
            while next_mark < self.marks.len() && self.marks[next_mark].0 <= e.start {
                pending.push(self.marks[next_mark].1);
                next_mark += 1;
            }
            ops.extend(pending.drain(..).map(Op::Marks));
            // Marks inside the event split it, unless a piece would be too short to write.
            let inside: Vec<(u64, Marks)> = self.marks[next_mark..]
                .iter()
                .take_while(|(t, _)| *t < e.end)
                .copied()
                .collect();
            next_mark += inside.len();
            let mut cuts: Vec<u64> = vec![e.start];
            cuts.extend(inside.iter().map(|(t, _)| *t));
            cuts.push(e.end);
            // A long rest or note is one length in ms rather than bar after bar of ties.
            let splittable = inside.len() <= MAX_MARKS_INSIDE
                && cuts
                    .windows(2)
                    .all(|w| self.tempo.span_seconds(w[0], w[1]) >= MIN_PIECE_S);
            if splittable {
                for (i, w) in cuts.windows(2).enumerate() {
                    if i > 0 {
                        ops.push(Op::Marks(inside[i - 1].1));
                    }
                    ops.push(Op::Piece {
                        event: e.clone(),
                        ticks: (w[0], w[1]),
                        length: self.length_of(w[0], w[1]),
                        first: i == 0,
                        last: i + 2 == cuts.len(),
                    });
                }
            } else if let Some(long) = self.long_pieces(e, &inside) {
                ops.extend(long);
            } else {
                ops.push(Op::Piece {
                    event: e.clone(),
                    ticks: (e.start, e.end),
                    length: self.micros_of(e.start, e.end),
                    first: true,
                    last: true,
                });
                // What the event passed over, once: a bar line, the last meter, key, tempo.
                pending.push(inside.iter().fold(Marks::default(), |acc, (_, m)| Marks {
                    bar: acc.bar || m.bar,
                    meter: m.meter.or(acc.meter),
                    key: m.key.or(acc.key),
                    tempo: m.tempo.or(acc.tempo),
                }));
            }
        }
        ops.extend(pending.drain(..).map(Op::Marks));
        // Pad the last bar with a rest and end with a final bar line.
        let mut final_bar = false;
        if let Some(&bar_end) = self.bars.iter().find(|&&b| b >= end)
            && end > 0
        {
            if bar_end == end {
                final_bar = true;
            } else if self.tempo.span_seconds(end, bar_end) >= MIN_PIECE_S {
                ops.push(Op::Piece {
                    event: Event {
                        start: end,
                        end: bar_end,
                        kind: EventKind::Rest,
                    },
                    ticks: (end, bar_end),
                    length: self.length_of(end, bar_end),
                    first: true,
                    last: true,
                });
                final_bar = true;
            }
        }
        self.complete_tuplets(&mut ops);
        for op in ops {
            match op {
                Op::Marks(m) => self.emit_marks(m),
                Op::Slide(us) => {
                    self.close_tuplet();
                    self.word(&format!("~>[{}]", format_ms(us)));
                }
                Op::Piece {
                    event,
                    length,
                    first,
                    last,
                    ..
                } => self.piece(&event, length, first, last),
            }
        }
        self.close_tuplet();
        if final_bar {
            self.word("|]");
        }
        self.flush_line();
        if self.used_ms {
            self.out.insert_str(comment_end, MS_NOTE);
        }
        self.out
    }

    /// The bar starts, meters, keys and tempos up to `end`.
    fn plan(&mut self, end: u64) {
        let mut marks: std::collections::BTreeMap<u64, Marks> = Default::default();
        for t in self.tempo.changes() {
            if t.tick <= end {
                marks.entry(t.tick).or_default().tempo = Some(t.micros_per_quarter);
            }
        }
        for k in &self.song.key_signatures {
            if k.tick <= end {
                marks.entry(k.tick).or_default().key = Some((k.sharps, k.minor));
            }
        }
        // Bars: from each time signature on, every bar's length.
        let mut signatures: Vec<(u64, u32, u32)> = self
            .song
            .time_signatures
            .iter()
            .map(|s| (s.tick, s.numerator, s.denominator))
            .collect();
        if signatures.first().is_none_or(|s| s.0 > 0) {
            signatures.insert(0, (0, 4, 4));
        }
        for (i, &(tick, num, den)) in signatures.iter().enumerate() {
            if tick > end {
                break;
            }
            let until = signatures.get(i + 1).map_or(u64::MAX, |s| s.0);
            let m = marks.entry(tick).or_default();
            m.bar = true;
            if tick > 0 || i > 0 {
                m.meter = Some((num, den));
            }
            let bar = u64::from(num) * 4 * self.tpq;
            if !bar.is_multiple_of(u64::from(den)) {
                // A bar of a fractional number of ticks: no bar lines in this meter.
                continue;
            }
            let bar = bar / u64::from(den);
            let mut b = tick;
            self.bars.push(b);
            if bar == 0 {
                continue;
            }
            loop {
                b += bar;
                if b >= until {
                    break;
                }
                self.bars.push(b);
                if b > end {
                    break;
                }
                marks.entry(b).or_default().bar = true;
            }
        }
        self.bars.sort_unstable();
        self.marks = marks.into_iter().collect();
    }

    fn emit_marks(&mut self, m: Marks) {
        if m.bar {
            self.close_tuplet();
            self.word("|");
            self.flush_line();
        }
        if let Some((num, den)) = m.meter {
            self.close_tuplet();
            self.word(&format!("\\time {num}/{den}"));
        }
        if let Some((sharps, minor)) = m.key {
            self.close_tuplet();
            let text = key_text(sharps, minor);
            self.set_key(&text);
            let (tonic, mode) = text.split_once(' ').unwrap_or((&text, "major"));
            self.word(&format!("\\key {tonic} \\{mode}"));
        }
        if let Some(us) = m.tempo {
            self.close_tuplet();
            match tempo_mark(us, self.tempo_error_us) {
                Some(text) => {
                    self.metric = true;
                    self.word(&format!("\\tempo {text}"));
                }
                None => self.metric = false,
            }
        }
    }

    /// A rest or note over many bar lines (`inside`: the marks strictly inside it, in order)
    /// as one length in ms between its first and its last bar line, and as note values (as
    /// any other piece) before the first and after the last: so the bar it starts in is
    /// complete and the bar it ends in starts where the file's does, and every later bar
    /// line stays where it is (one length in ms from its start would move them all, and fail
    /// the bar check). `None` when that leaves a piece too short to time.
    fn long_pieces(&self, e: &Event, inside: &[(u64, Marks)]) -> Option<Vec<Op>> {
        let first_bar = inside.iter().position(|(_, m)| m.bar)?;
        let last_bar = inside.iter().rposition(|(_, m)| m.bar)?;
        if first_bar == last_bar {
            return None;
        }
        let head: Vec<u64> = std::iter::once(e.start)
            .chain(inside[..=first_bar].iter().map(|(t, _)| *t))
            .collect();
        let tail: Vec<u64> = inside[last_bar..]
            .iter()
            .map(|(t, _)| *t)
            .chain(std::iter::once(e.end))
            .collect();
        let middle = (inside[first_bar].0, inside[last_bar].0);
        let long_enough = |a: u64, b: u64| self.tempo.span_seconds(a, b) >= MIN_PIECE_S;
        if !head.windows(2).all(|w| long_enough(w[0], w[1]))
            || !tail.windows(2).all(|w| long_enough(w[0], w[1]))
            || !long_enough(middle.0, middle.1)
        {
            return None;
        }
        let piece = |(a, b): (u64, u64), length: Length, first: bool, last: bool| Op::Piece {
            event: e.clone(),
            ticks: (a, b),
            length,
            first,
            last,
        };
        let mut ops = Vec::new();
        for (i, w) in head.windows(2).enumerate() {
            if i > 0 {
                ops.push(Op::Marks(inside[i - 1].1));
            }
            ops.push(piece(
                (w[0], w[1]),
                self.length_of(w[0], w[1]),
                i == 0,
                false,
            ));
        }
        ops.push(Op::Marks(inside[first_bar].1));
        ops.push(piece(
            middle,
            self.micros_of(middle.0, middle.1),
            false,
            false,
        ));
        // What the ms passed over, once: a bar line, the last meter, key and tempo.
        ops.push(Op::Marks(inside[first_bar + 1..=last_bar].iter().fold(
            Marks::default(),
            |acc, (_, m)| Marks {
                bar: acc.bar || m.bar,
                meter: m.meter.or(acc.meter),
                key: m.key.or(acc.key),
                tempo: m.tempo.or(acc.tempo),
            },
        )));
        let count = tail.len() - 1;
        for (j, w) in tail.windows(2).enumerate() {
            if j > 0 {
                ops.push(Op::Marks(inside[last_bar + j].1));
            }
            ops.push(piece(
                (w[0], w[1]),
                self.length_of(w[0], w[1]),
                false,
                j + 1 == count,
            ));
        }
        Some(ops)
    }

    fn set_key(&mut self, text: &str) {
        if let Some(key) = front_matter::parse_key(text) {
            self.signature = theory::key_signature(&key);
        }
    }

    fn micros_of(&self, a: u64, b: u64) -> Length {
        Length::Micros(split_micros(self.tempo.micros(b) - self.tempo.micros(a)))
    }

    /// A tuplet is written only where it is complete: where a run of pieces in one ratio
    /// together last a plain note value (`\tuplet 3/2 { c8 d e }`, not a lone
    /// `\tuplet 5/4 { r32 }` for a tenth of a beat). Other tuplet pieces become ms.
    fn complete_tuplets(&self, ops: &mut [Op]) {
        let ratio = |op: &Op| match op {
            Op::Piece {
                length: Length::Tuplet(n, m, _),
                ..
            } => Some((*n, *m)),
            _ => None,
        };
        let mut i = 0;
        while i < ops.len() {
            let Some((n, m)) = ratio(&ops[i]) else {
                i += 1;
                continue;
            };
            let mut j = i;
            let mut ticks = 0u64;
            while j < ops.len() && ratio(&ops[j]) == Some((n, m)) {
                if let Op::Piece { ticks: (a, b), .. } = ops[j] {
                    ticks += b - a;
                }
                j += 1;
            }
            // Complete when what the run lasts is itself a plain value (three triplet
            // eighths: a quarter).
            let g = gcd(ticks, 4 * self.tpq);
            let complete = note_values(ticks / g, 4 * self.tpq / g).is_some();
            if !complete {
                for op in &mut ops[i..j] {
                    if let Op::Piece {
                        ticks: (a, b),
                        length,
                        ..
                    } = op
                    {
                        *length = self.micros_of(*a, *b);
                    }
                }
            }
            i = j;
        }
    }

    /// How the ticks `a..b` are written.
    fn length_of(&self, a: u64, b: u64) -> Length {
        let micros = || self.micros_of(a, b);
        if !self.metric {
            return micros();
        }
        let whole_den = 4 * self.tpq;
        let g = gcd(b - a, whole_den);
        let (num, den) = ((b - a) / g, whole_den / g);
        let odd = den >> den.trailing_zeros();
        let (n, m) = match odd {
            1 => (1, 1),
            3 => (3, 2),
            5 => (5, 4),
            7 => (7, 4),
            _ => return micros(),
        };
        // The written value: the length × n/m.
        let (wn, wd) = (num * n, den * m);
        let g = gcd(wn, wd);
        match note_values(wn / g, wd / g) {
            Some(values) if n == 1 => Length::Values(values),
            // Inside a tuplet only single values read as music (a 5/4 of `4~ 32` is exact
            // but no one writes it).
            Some(values) if values.len() == 1 => Length::Tuplet(n as u32, m as u32, values),
            _ => micros(),
        }
    }

    /// Writes one piece of `e`: `first`/`last` piece of the event.
    fn piece(&mut self, e: &Event, length: Length, first: bool, last: bool) {
        match &length {
            Length::Tuplet(n, m, _) => {
                if self.tuplet != Some((*n, *m)) {
                    self.close_tuplet();
                    self.word(&format!("\\tuplet {n}/{m} {{"));
                    self.tuplet = Some((*n, *m));
                }
            }
            _ => self.close_tuplet(),
        }
        let written: Vec<String> = match length {
            Length::Values(v) | Length::Tuplet(_, _, v) => v,
            Length::Micros(parts) => {
                self.used_ms = true;
                parts.into_iter().map(format_ms).collect()
            }
        };
        match e.kind {
            EventKind::Rest => {
                for l in written {
                    let token = format!("r{}", self.sticky(&l));
                    self.word(&token);
                }
            }
            EventKind::Note {
                pitch,
                velocity,
                first: first_segment,
                last: last_segment,
                slurred,
                ..
            } => {
                if first && first_segment {
                    if velocity != self.velocity {
                        self.word(&velocity_word(velocity));
                        self.velocity = velocity;
                    }
                    if slurred {
                        self.word("(");
                    }
                }
                let key = pitch.round() as i32;
                let cents = (pitch - f64::from(key)) * 100.0;
                let (letter, accidental, written_acc) = spell(key, &self.signature);
                let octave = (key - NATURAL_SEMITONES[letter] - accidental).div_euclid(12) - 1;
                let (o, marks) = if octave < 0 {
                    (0, ",".repeat((-octave) as usize))
                } else {
                    (octave.min(9), "'".repeat((octave - 9).max(0) as usize))
                };
                if o != self.octave {
                    self.word(&format!("o{o}"));
                    self.octave = o;
                }
                let count = written.len();
                for (i, l) in written.into_iter().enumerate() {
                    let mut token = format!(
                        "{}{}{}{}",
                        ['c', 'd', 'e', 'f', 'g', 'a', 'b'][letter],
                        written_acc,
                        marks,
                        self.sticky(&l)
                    );
                    if cents.abs() >= 0.005 {
                        token.push_str(&format_cents(cents));
                    }
                    let last_of_event = last && i + 1 == count;
                    if !last_of_event {
                        token.push('~');
                    }
                    self.word(&token);
                }
                if last && last_segment && slurred {
                    self.close_tuplet();
                    self.word(")");
                }
            }
        }
    }

    /// The length text if it differs from the sticky one, else nothing.
    fn sticky(&mut self, length: &str) -> String {
        if self.length == length {
            String::new()
        } else {
            self.length = length.to_string();
            length.to_string()
        }
    }

    fn close_tuplet(&mut self) {
        if self.tuplet.take().is_some() {
            self.word("}");
        }
    }

    fn word(&mut self, w: &str) {
        if !self.line.is_empty() {
            self.line.push(' ');
        }
        self.line.push_str(w);
    }

    fn flush_line(&mut self) {
        if !self.line.is_empty() {
            self.out.push_str(&self.line);
            self.out.push('\n');
            self.line.clear();
        }
    }
}

/// Microseconds in parts the language accepts.
fn split_micros(us: u64) -> Vec<u64> {
    let parts = us.div_ceil(MAX_MS_PIECE_US).max(1);
    let base = us / parts;
    let mut out = vec![base; parts as usize];
    if let Some(last) = out.last_mut() {
        *last += us - base * parts;
    }
    out
}

/// `227.604ms`: microsecond precision, trailing zeros trimmed.
fn format_ms(us: u64) -> String {
    let mut text = format!("{}.{:03}", us / 1000, us % 1000);
    while text.ends_with('0') {
        text.pop();
    }
    if text.ends_with('.') {
        text.pop();
    }
    format!("{text}ms")
}

fn format_cents(cents: f64) -> String {
    let mut text = format!("{:.2}", cents.abs());
    while text.ends_with('0') {
        text.pop();
    }
    if text.ends_with('.') {
        text.pop();
    }
    format!("{}{text}c", if cents < 0.0 { '-' } else { '+' })
}

/// `4=120`, or with a longer beat for tempos over 1000 quarter notes a minute; `None` where
/// no beat fits the language's 1–1000. The number is the shortest decimal that the file's
/// whole microseconds per quarter round back to (a file says 714286 µs for 84 a minute: `4=84`,
/// not `4=83.999966`; the difference, under a microsecond a beat, is far inside the 1 ms the
/// round trip keeps).
///
/// `max_error_us` bounds the error of a quarter note (written tempo against the file's): the
/// writer passes the drift it allows ([`MAX_TEMPO_DRIFT_US`]) over the quarter notes the
/// piece lasts, so that a short decimal is written only where it cannot add up to a
/// noticeable drift (`4=109.091` for 550 000 µs is 0.46 µs a quarter short: 1.4 ms after 27
/// minutes; a long piece gets `4=109.0909091`).
fn tempo_mark(micros_per_quarter: u32, max_error_us: f64) -> Option<String> {
    let micros = f64::from(micros_per_quarter.max(1));
    let bpm = 60_000_000.0 / micros;
    [(4u32, 1.0), (2, 0.5), (1, 0.25)]
        .iter()
        .find(|(_, f)| (1.0..=1000.0).contains(&(bpm * f)))
        .map(|(beat, f)| {
            let text = (0..=MAX_TEMPO_DECIMALS)
                .map(|decimals| trim_number(bpm * f, decimals))
                .find(|text| {
                    text.parse::<f64>().is_ok_and(|v| {
                        let written = 60_000_000.0 * f / v;
                        written.round() == micros && (written - micros).abs() <= max_error_us
                    })
                })
                .unwrap_or_else(|| trim_number(bpm * f, MAX_TEMPO_DECIMALS));
            format!("{beat}={text}")
        })
}

/// The most decimals a tempo is written with: at 4=1 the error of a quarter is then under
/// 0.03 µs, at 4=100 under 0.00003 µs.
const MAX_TEMPO_DECIMALS: usize = 9;

/// How far the notes of an imported score may drift from the file's times through tempos
/// written as decimals, over the whole piece (µs); the promise is 1 ms.
const MAX_TEMPO_DRIFT_US: f64 = 100.0;

fn trim_number(x: f64, decimals: usize) -> String {
    let mut text = format!("{x:.decimals$}");
    if text.contains('.') {
        while text.ends_with('0') {
            text.pop();
        }
        if text.ends_with('.') {
            text.pop();
        }
    }
    text
}

/// `g major`, `f# minor` from a MIDI key signature.
fn key_text(sharps: i8, minor: bool) -> String {
    const MAJOR: [&str; 15] = [
        "cb", "gb", "db", "ab", "eb", "bb", "f", "c", "g", "d", "a", "e", "b", "f#", "c#",
    ];
    const MINOR: [&str; 15] = [
        "ab", "eb", "bb", "f", "c", "g", "d", "a", "e", "b", "f#", "c#", "g#", "d#", "a#",
    ];
    let i = (sharps.clamp(-7, 7) + 7) as usize;
    if minor {
        format!("{} minor", MINOR[i])
    } else {
        format!("{} major", MAJOR[i])
    }
}

/// The velocity as a dynamic where one is exact, else `\vel N`.
fn velocity_word(v: u8) -> String {
    const DYNAMICS: [(u8, &str); 8] = [
        (16, "ppp"),
        (33, "pp"),
        (49, "p"),
        (64, "mp"),
        (80, "mf"),
        (96, "f"),
        (112, "ff"),
        (127, "fff"),
    ];
    DYNAMICS
        .iter()
        .find(|(d, _)| *d == v)
        .map_or_else(|| format!("\\vel {v}"), |(_, name)| format!("\\{name}"))
}

/// How to write MIDI key `key` under key signature `signature`: (letter 0–6, its alteration in
/// semitones, the accidental to write). The bare letter where the key gives that pitch; else a
/// natural; else one sharp or flat, in the direction of the key.
fn spell(key: i32, signature: &[i32; 7]) -> (usize, i32, &'static str) {
    let pc = key.rem_euclid(12);
    let sharp_key = signature.iter().sum::<i32>() >= 0;
    let mut best = (i32::MAX, 0usize, 0i32, "");
    for (letter, &natural) in NATURAL_SEMITONES.iter().enumerate() {
        let mut alteration = (pc - natural).rem_euclid(12);
        if alteration > 6 {
            alteration -= 12;
        }
        if alteration.abs() > 2 {
            continue;
        }
        let (cost, written) = if alteration == signature[letter] {
            (0, "")
        } else {
            match alteration {
                0 => (1, "n"),
                1 => (if sharp_key { 2 } else { 3 }, "#"),
                -1 => (if sharp_key { 3 } else { 2 }, "b"),
                2 => (5, "##"),
                _ => (5, "bb"),
            }
        };
        if cost < best.0 {
            best = (cost, letter, alteration, written);
        }
    }
    (best.1, best.2, best.3)
}

/// `num/den` whole notes (den a power of two) as tied note values, largest first; `None` when
/// that takes more than 16 values or needs a value shorter than a double-dotted 64th allows.
pub(crate) fn note_values(mut num: u64, den: u64) -> Option<Vec<String>> {
    if !den.is_power_of_two() || den > 256 {
        return None;
    }
    // In 256ths of a whole note.
    num *= 256 / den;
    // Every value (plain, dotted, double-dotted) in 256ths, longest first; made once (the
    // writer asks for every piece of a million-note import).
    static VALUES: std::sync::OnceLock<Vec<(u64, String)>> = std::sync::OnceLock::new();
    let values = VALUES.get_or_init(|| {
        let mut values: Vec<(u64, String)> = Vec::new();
        for base in [1u64, 2, 4, 8, 16, 32, 64] {
            let plain = 256 / base;
            values.push((plain, base.to_string()));
            if plain >= 2 {
                values.push((plain + plain / 2, format!("{base}.")));
            }
            if plain >= 4 {
                values.push((plain + plain / 2 + plain / 4, format!("{base}..")));
            }
        }
        values.sort_by_key(|v| std::cmp::Reverse(v.0));
        values
    });
    let mut out = Vec::new();
    while num > 0 {
        let (v, text) = values.iter().find(|(v, _)| *v <= num)?;
        num -= v;
        if out.len() == 16 {
            return None;
        }
        out.push(text.clone());
    }
    Some(out)
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a.max(1)
}

pub(crate) fn toml_string(text: &str) -> String {
    let mut s = String::from("\"");
    for c in text.chars() {
        match c {
            '"' => s.push_str("\\\""),
            '\\' => s.push_str("\\\\"),
            c if c.is_control() => {}
            c => s.push(c),
        }
    }
    s.push('"');
    s
}

// ---------------------------------------------------------------- export

/// Ticks per quarter note of exported files: a tick is 0.26 ms at 4=120.
pub const EXPORT_TICKS_PER_QUARTER: u16 = 1920;

/// What [`export`] wrote.
#[derive(Debug, Clone)]
pub struct Exported {
    pub bytes: Vec<u8>,
    pub notes: usize,
    /// Slides written as a new note because they reach beyond ±24 semitones of bend.
    pub slides_restruck: usize,
}

/// The score in `source` as a type-1 MIDI file; the diagnostics when it does not compile to
/// notes.
pub fn export(source: &SourceFile) -> Result<(Exported, Vec<Diagnostic>), Vec<Diagnostic>> {
    let (timeline, diags) = crate::notes(source);
    if crate::diagnostic::has_errors(&diags) {
        return Err(diags);
    }
    let mut scratch = Vec::new();
    let (score, _) = crate::syntax::parse(source.text());
    let header = front_matter::read(score.front_matter.as_ref(), &mut scratch);
    let quarters_per_beat = theory::note_value_length(header.tempo.beat).to_f64() * 4.0;
    let micros = (60_000_000.0 / (header.tempo.per_minute * quarters_per_beat))
        .round()
        .clamp(1.0, 16_777_215.0) as u32;
    let signature = theory::key_signature(&header.key);
    let sharps = signature.iter().sum::<i32>().clamp(-7, 7) as i8;
    let (song, restruck) = export_song(&timeline, micros);
    let song = ExportSong {
        time_signatures: vec![smf::TimeSignature {
            tick: 0,
            numerator: header.meter.beats,
            denominator: header.meter.unit,
        }],
        key_signatures: vec![smf::KeySignature {
            tick: 0,
            sharps,
            minor: matches!(header.key.mode, Mode::Minor | Mode::Aeolian),
        }],
        ..song
    };
    let notes = song.notes.len();
    let bytes = smf::write::write(&song);
    Ok((
        Exported {
            bytes,
            notes,
            slides_restruck: restruck,
        },
        diags,
    ))
}

/// Seconds → ticks through the score's tempo map, and the tempo changes to write for it.
///
/// Each [`TempoPoint`] becomes a tempo change in whole microseconds per quarter note, and the
/// ticks are counted against those rounded tempos, as a player will: the tick of each change
/// is placed from where the player's clock has got to, so the rounding never adds up
/// (every tick stays within half a tick of the score's time).
struct TickMap {
    /// (score time, the player's time, tick, ticks per second) at each change.
    segments: Vec<(f64, f64, u64, f64)>,
    changes: Vec<TempoChange>,
}

impl TickMap {
    fn new(points: &[TempoPoint], fallback_micros: u32) -> TickMap {
        let tpq = f64::from(EXPORT_TICKS_PER_QUARTER);
        let micros = |p: &TempoPoint| {
            (1e6 / (4.0 * p.whole_per_s))
                .round()
                .clamp(1.0, 16_777_215.0) as u32
        };
        let mut points: Vec<(f64, u32)> = points.iter().map(|p| (p.time_s, micros(p))).collect();
        if points.first().is_none_or(|p| p.0 > 0.0) {
            // Before the first timed note (or with none): the score's starting tempo.
            let first = points.first().map_or(fallback_micros, |p| p.1);
            points.insert(0, (0.0, first));
        }
        let mut map = TickMap {
            segments: Vec::with_capacity(points.len()),
            changes: Vec::with_capacity(points.len()),
        };
        for (time_s, micros) in points {
            let per_s = tpq * 1e6 / f64::from(micros);
            let (tick, played) = match map.segments.last() {
                None => (0, 0.0),
                Some(&(_, played, tick, rate)) => {
                    let t = tick + ((time_s - played) * rate).round().max(0.0) as u64;
                    (t, played + (t - tick) as f64 / rate)
                }
            };
            if map
                .changes
                .last()
                .is_some_and(|c| c.micros_per_quarter == micros)
            {
                continue;
            }
            if let Some(last) = map.changes.last_mut().filter(|c| c.tick == tick) {
                last.micros_per_quarter = micros;
                map.segments.last_mut().expect("a change has a segment").3 = per_s;
                continue;
            }
            map.segments.push((time_s, played, tick, per_s));
            map.changes.push(TempoChange {
                tick,
                micros_per_quarter: micros,
            });
        }
        map
    }

    fn tick(&self, s: f64) -> u64 {
        let s = s.max(0.0);
        let i = self
            .segments
            .partition_point(|seg| seg.0 <= s)
            .saturating_sub(1);
        let (_, played, tick, rate) = self.segments[i];
        tick + ((s - played) * rate).round().max(0.0) as u64
    }
}

/// The notes of `timeline` through its tempo map (`micros_per_quarter` before it starts).
fn export_song(timeline: &Timeline, micros_per_quarter: u32) -> (ExportSong, usize) {
    let map = TickMap::new(&timeline.tempo, micros_per_quarter);
    let tick = |s: f64| map.tick(s);
    let notes = &timeline.notes;
    let mut out: Vec<ExportNote> = Vec::with_capacity(notes.len());
    let mut restruck = 0usize;
    for (i, n) in notes.iter().enumerate() {
        let next = notes.get(i + 1);
        // Joined to the next note: sounds until it starts.
        let joined = next.is_some_and(|m| {
            matches!(m.approach, Approach::Legato | Approach::Slide(_))
                && (m.start_s - (n.start_s + n.duration_s)).abs() < 1e-6
        });
        let sounding = if joined {
            n.duration_s
        } else {
            n.duration_s * n.gate
        };
        let end = tick(n.start_s + sounding).max(tick(n.start_s) + 1);
        let continues = match (n.approach, out.last()) {
            (Approach::Slide(_), Some(prev)) => {
                prev.end >= tick(n.start_s) && (n.midi - f64::from(prev.key)).abs() <= 24.0
            }
            _ => false,
        };
        if let (Approach::Slide(shape), true) = (n.approach, continues) {
            let prev = out.last_mut().expect("checked");
            let base = f64::from(prev.key);
            let from = prev.bend.last().map_or(0.0, |b| b.semitones);
            let to = n.midi - base;
            let t0 = tick(shape.start_s).max(prev.start);
            let t1 = tick(shape.start_s + shape.duration_s).max(t0);
            prev.bend.retain(|b| b.tick < t0);
            if t1 == t0 {
                prev.bend.push(BendPoint {
                    tick: t1,
                    semitones: to,
                });
            } else {
                // Steps of 10 ms at most; the first at t0 (already moving), the last at t1.
                let steps = ((shape.duration_s / 0.01).ceil() as u64).max(1);
                for k in 0..=steps {
                    let x = if k == steps {
                        1.0
                    } else {
                        (k as f64 + 0.5) / steps as f64
                    };
                    let shaped = match shape.curve {
                        crate::syntax::ast::SlideCurve::Linear => x,
                        crate::syntax::ast::SlideCurve::Exp => {
                            (1.0 - (-4.0 * x).exp()) / (1.0 - (-4.0f64).exp())
                        }
                    };
                    let at = t0 + (t1 - t0) * k / steps;
                    let semitones = from + (to - from) * shaped;
                    match prev.bend.last_mut() {
                        Some(last) if last.tick == at => last.semitones = semitones,
                        _ => prev.bend.push(BendPoint {
                            tick: at,
                            semitones,
                        }),
                    }
                }
            }
            prev.end = end;
            continue;
        }
        if matches!(n.approach, Approach::Slide(_)) {
            restruck += 1;
        }
        let key = n.midi.round().clamp(0.0, 127.0);
        let cents = n.midi - key;
        out.push(ExportNote {
            start: tick(n.start_s),
            end,
            key: key as u8,
            velocity: n.velocity.clamp(1, 127),
            bend: if cents.abs() > 1e-9 {
                vec![BendPoint {
                    tick: tick(n.start_s),
                    semitones: cents,
                }]
            } else {
                Vec::new()
            },
        });
    }
    // A note never ends after the next one starts (rounding to ticks).
    for i in 1..out.len() {
        let start = out[i].start;
        let prev = &mut out[i - 1];
        prev.end = prev.end.min(start).max(prev.start + 1);
    }
    let song = ExportSong {
        ticks_per_quarter: EXPORT_TICKS_PER_QUARTER,
        tempo: map.changes.clone(),
        title: timeline.title.clone(),
        melody_name: Some("Melody".to_string()),
        notes: out,
        ..ExportSong::default()
    };
    (song, restruck)
}
