//! Notes → a type-1 Standard MIDI File that any synthesiser plays.
//!
//! Track 1 is the conductor track: the title, the tempo map, time and key signatures. Track 2
//! holds the melody on one channel: its name, an optional program, the pitch bend range
//! (RPN 0, wide enough for every bend written, at least the usual ±2 semitones and at most
//! ±24), then the notes with their velocities and bends. At one tick a note-off comes before
//! a bend, and a bend before a note-on, so a bend meant for the next note never bends the end
//! of the one before.

use crate::build::{FileBuilder, TrackBuilder};
use crate::song::{BendPoint, KeySignature, TimeSignature};
use crate::timing::TempoChange;

/// One note to write.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportNote {
    pub start: u64,
    /// After `start`.
    pub end: u64,
    pub key: u8,
    /// 1–127.
    pub velocity: u8,
    /// Bend in semitones from `key`, from each tick on (ticks within `start..end`); a note
    /// without bend sounds at its key.
    pub bend: Vec<BendPoint>,
}

/// What a file to write holds.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExportSong {
    pub ticks_per_quarter: u16,
    /// Tempo changes (the first should be at tick 0; 120 bpm is assumed before it).
    pub tempo: Vec<TempoChange>,
    pub time_signatures: Vec<TimeSignature>,
    pub key_signatures: Vec<KeySignature>,
    pub title: Option<String>,
    pub melody_name: Option<String>,
    /// 0-based channel of the melody.
    pub channel: u8,
    pub program: Option<u8>,
    /// In time order, not overlapping.
    pub notes: Vec<ExportNote>,
}

/// The widest bend range written.
pub const MAX_BEND_RANGE: f64 = 24.0;

/// The bend range (whole semitones) that `song` needs.
pub fn bend_range(song: &ExportSong) -> u8 {
    let widest = song
        .notes
        .iter()
        .flat_map(|n| n.bend.iter())
        .fold(0.0f64, |m, b| m.max(b.semitones.abs()));
    widest.ceil().clamp(2.0, MAX_BEND_RANGE) as u8
}

/// The 14-bit value of a bend of `semitones` with `range`.
pub fn bend_value(semitones: f64, range: u8) -> u16 {
    let v = 8192.0 + semitones / f64::from(range.max(1)) * 8192.0;
    v.round().clamp(0.0, 16383.0) as u16
}

/// The bytes of `song` as a type-1 file.
pub fn write(song: &ExportSong) -> Vec<u8> {
    let mut conductor = TrackBuilder::new();
    if let Some(title) = &song.title {
        conductor.track_name(title);
    }
    let mut meta: Vec<(u64, u8, Vec<u8>)> = Vec::new();
    for t in &song.tempo {
        let b = t.micros_per_quarter.clamp(1, 0xFF_FFFF).to_be_bytes();
        meta.push((t.tick, 0x51, b[1..].to_vec()));
    }
    for s in &song.time_signatures {
        let power = s.denominator.max(1).trailing_zeros() as u8;
        meta.push((
            s.tick,
            0x58,
            vec![s.numerator.clamp(1, 255) as u8, power, 24, 8],
        ));
    }
    for k in &song.key_signatures {
        meta.push((k.tick, 0x59, vec![k.sharps as u8, u8::from(k.minor)]));
    }
    meta.sort_by_key(|m| m.0);
    for (tick, kind, data) in &meta {
        conductor.at(*tick).meta(*kind, data);
    }

    let channel = song.channel & 15;
    let range = bend_range(song);
    let mut melody = TrackBuilder::new();
    if let Some(name) = &song.melody_name {
        melody.track_name(name);
    }
    if let Some(p) = song.program {
        melody.program(channel, p.min(127));
    }
    melody.bend_range(channel, range, 0);

    // (tick, order at that tick, event): offs, then bends, then ons.
    #[derive(Clone, Copy)]
    enum Ev {
        Off(u8),
        Bend(u16),
        On(u8, u8),
    }
    let mut events: Vec<(u64, u8, Ev)> = Vec::with_capacity(song.notes.len() * 2);
    let mut current = bend_value(0.0, range);
    for n in &song.notes {
        let mut points = n.bend.iter().filter(|b| b.tick < n.end).peekable();
        let at_start = match points.peek() {
            Some(b) if b.tick <= n.start => points.next().map_or(0.0, |b| b.semitones),
            _ => 0.0,
        };
        let v = bend_value(at_start, range);
        if v != current {
            events.push((n.start, 1, Ev::Bend(v)));
            current = v;
        }
        events.push((n.start, 2, Ev::On(n.key.min(127), n.velocity.clamp(1, 127))));
        // Every point, also one that repeats a value: where a movement ends is part of it.
        for b in points {
            let v = bend_value(b.semitones, range);
            events.push((b.tick.max(n.start), 1, Ev::Bend(v)));
            current = v;
        }
        events.push((n.end.max(n.start + 1), 0, Ev::Off(n.key.min(127))));
    }
    events.sort_by_key(|e| (e.0, e.1));
    let mut last_tick = 0;
    for (tick, _, ev) in events {
        melody.at(tick);
        last_tick = tick;
        match ev {
            Ev::Off(key) => melody.note_off(channel, key),
            Ev::Bend(v) => melody.pitch_bend(channel, v),
            Ev::On(key, vel) => melody.note_on(channel, key, vel),
        };
    }
    if current != bend_value(0.0, range) {
        melody.at(last_tick).pitch_bend(channel, 8192);
    }

    FileBuilder::new(1, song.ticks_per_quarter.clamp(1, 0x7FFF))
        .track(conductor)
        .track(melody)
        .build()
}
