//! A whole file → a [`Song`]: paired notes on one tempo map, with the signatures and the
//! tracks' names.
//!
//! Pairing rules (the research notes' "import rules", and what the players that get it right
//! do):
//!
//! * a note-on with velocity 0 is a note-off;
//! * notes pair first-in-first-out per track, channel and key (two overlapping C4s: the first
//!   off ends the first C4);
//! * at one tick, note-offs are handled before note-ons, so a re-struck note ends and starts
//!   again instead of swallowing the new one; an off that finds nothing sounding before that
//!   tick may still end a note that started at the same tick (a zero-length note, dropped with
//!   a warning);
//! * a note still sounding at the end of its track is closed there, and an off with nothing
//!   to end is ignored, each with a [`Warning`];
//! * while the sustain pedal (controller 64 ≥ 64) is down, a released note sounds on until the
//!   pedal is lifted, or until the same key is struck again on that channel;
//! * pitch bend is kept per channel as a curve in semitones, scaled by the bend range (±2
//!   semitones unless RPN 0 sets another), and each note carries the part of the curve it
//!   sounds under.

use std::collections::VecDeque;

use crate::container;
use crate::timing::{Division, TempoChange, TempoMap};
use crate::track::{self, EventKind};
use crate::{MidiError, Warning, WarningKind};

/// How to read a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// For format 2 files (independent sequences): which one, counting from 1; by default
    /// the first that has notes.
    pub sequence: Option<usize>,
    /// Apply the sustain pedal to note ends (default true).
    pub sustain: bool,
}

impl Default for ReadOptions {
    fn default() -> ReadOptions {
        ReadOptions {
            sequence: None,
            sustain: true,
        }
    }
}

/// A pitch bend value from `tick` on, in semitones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BendPoint {
    pub tick: u64,
    pub semitones: f64,
}

/// One paired note.
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    /// 0-based index of the track chunk.
    pub track: usize,
    /// 0-based channel (9 is General MIDI's drum channel 10).
    pub channel: u8,
    pub key: u8,
    pub velocity: u8,
    pub start: u64,
    /// Always after `start`.
    pub end: u64,
    /// The bend under the note: empty when there is none; otherwise the value at `start`
    /// first (at tick `start`), then each change before `end`.
    pub bend: Vec<BendPoint>,
}

/// A track as found, for choosing and naming parts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrackInfo {
    /// 0-based index of the chunk.
    pub index: usize,
    pub name: Option<String>,
    /// The General MIDI program of each channel (the first program change), if any.
    pub programs: [Option<u8>; 16],
    /// Byte offset of the chunk in the file.
    pub offset: usize,
}

/// A time signature from `tick` on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimeSignature {
    pub tick: u64,
    pub numerator: u32,
    /// 1, 2, 4, … 64.
    pub denominator: u32,
}

/// A key signature from `tick` on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeySignature {
    pub tick: u64,
    /// Sharps (1–7) or flats (−1 – −7).
    pub sharps: i8,
    pub minor: bool,
}

/// A file read and paired.
#[derive(Debug, Clone)]
pub struct Song {
    pub format: u16,
    pub division: Division,
    /// The file was wrapped in RIFF `RMID`.
    pub rmid: bool,
    pub tracks: Vec<TrackInfo>,
    /// Format 2: how many sequences the file has, and which one (0-based) was read.
    pub sequences: usize,
    pub sequence: Option<usize>,
    /// Every note of the sequence, by start, then track, channel and key.
    pub notes: Vec<Note>,
    pub tempo: TempoMap,
    pub time_signatures: Vec<TimeSignature>,
    pub key_signatures: Vec<KeySignature>,
    /// The last tick of any track.
    pub end_tick: u64,
    pub warnings: Vec<Warning>,
}

impl Song {
    /// The name of track `index` (0-based), if it has one.
    pub fn track_name(&self, index: usize) -> Option<&str> {
        self.tracks.get(index).and_then(|t| t.name.as_deref())
    }
}

/// At most this many warnings of one kind are listed per track; the rest are counted.
const LISTED_PER_TRACK: usize = 8;

/// Reads a Standard MIDI File (or RIFF `.rmi`).
pub fn read(bytes: &[u8], options: &ReadOptions) -> Result<Song, MidiError> {
    let container = container::read(bytes)?;
    let header = container.header;
    let mut warnings = container.warnings.clone();
    let tracks: Vec<track::Track> = container
        .tracks
        .iter()
        .enumerate()
        .map(|(i, chunk)| track::read(chunk, i))
        .collect();

    let sequences = if header.format == 2 { tracks.len() } else { 1 };
    let chosen: Option<usize> = if header.format == 2 {
        let has_notes = |t: &track::Track| {
            t.events
                .iter()
                .any(|e| matches!(e.kind, EventKind::NoteOn { velocity, .. } if velocity > 0))
        };
        let index = match options.sequence {
            Some(n) if n >= 1 && n <= tracks.len() => n - 1,
            Some(n) => {
                return Err(MidiError::NoSuchSequence {
                    requested: n,
                    count: tracks.len(),
                });
            }
            None => tracks.iter().position(has_notes).unwrap_or(0),
        };
        if tracks.len() > 1 {
            warnings.push(Warning::new(
                WarningKind::OtherSequences,
                format!(
                    "this format 2 file holds {} independent sequences; reading sequence {} (choose another with --sequence N)",
                    tracks.len(),
                    index + 1
                ),
            ));
        }
        Some(index)
    } else {
        None
    };
    let in_sequence = |i: usize| chosen.is_none_or(|c| c == i);

    let mut infos = Vec::with_capacity(tracks.len());
    let mut tempo_changes = Vec::new();
    let mut time_signatures = Vec::new();
    let mut key_signatures = Vec::new();
    let mut notes = Vec::new();
    let mut end_tick = 0u64;
    for (i, (t, chunk)) in tracks.iter().zip(&container.tracks).enumerate() {
        let mut info = TrackInfo {
            index: i,
            name: None,
            programs: [None; 16],
            offset: chunk.offset,
        };
        for e in &t.events {
            match &e.kind {
                EventKind::TrackName(name) if info.name.is_none() && !name.is_empty() => {
                    info.name = Some(name.clone())
                }
                EventKind::Program { channel, program } => {
                    info.programs[*channel as usize].get_or_insert(*program);
                }
                _ => {}
            }
        }
        infos.push(info);
        if !in_sequence(i) {
            continue;
        }
        warnings.extend(t.warnings.iter().cloned());
        end_tick = end_tick.max(t.end_tick);
        let mut tempo_here = false;
        for e in &t.events {
            match e.kind {
                EventKind::Tempo { micros_per_quarter } => {
                    tempo_here = true;
                    tempo_changes.push(TempoChange {
                        tick: e.tick,
                        micros_per_quarter,
                    });
                }
                EventKind::TimeSignature {
                    numerator,
                    denominator_power,
                } => {
                    if numerator == 0 || numerator > 64 || denominator_power > 6 {
                        warnings.push(
                            Warning::new(
                                WarningKind::BadSignature,
                                format!(
                                    "time signature {numerator}/2^{denominator_power} cannot be written (1–64 beats of a 1/1 … 1/64 note); ignored"
                                ),
                            )
                            .track(i)
                            .offset(e.offset)
                            .tick(e.tick),
                        );
                    } else {
                        time_signatures.push(TimeSignature {
                            tick: e.tick,
                            numerator: u32::from(numerator),
                            denominator: 1 << denominator_power,
                        });
                    }
                }
                EventKind::KeySignature { sharps, minor } => {
                    if (-7..=7).contains(&sharps) {
                        key_signatures.push(KeySignature {
                            tick: e.tick,
                            sharps,
                            minor,
                        });
                    } else {
                        warnings.push(
                            Warning::new(
                                WarningKind::BadSignature,
                                format!("key signature with {sharps} sharps does not exist (−7 to 7); ignored"),
                            )
                            .track(i)
                            .offset(e.offset)
                            .tick(e.tick),
                        );
                    }
                }
                _ => {}
            }
        }
        if tempo_here && header.format == 1 && i > 0 && !header.division.is_smpte() {
            warnings.push(
                Warning::new(
                    WarningKind::TempoOutsideFirstTrack,
                    "tempo changes in a track other than the first (the conductor track by convention); they are part of the one tempo map",
                )
                .track(i)
                .offset(chunk.offset),
            );
        }
        pair_track(i, t, options.sustain, &mut notes, &mut warnings);
    }
    let tempo = TempoMap::new(header.division, &tempo_changes);
    time_signatures.sort_by_key(|s| s.tick);
    dedup_last_at_tick(&mut time_signatures, |s| s.tick);
    key_signatures.sort_by_key(|s| s.tick);
    dedup_last_at_tick(&mut key_signatures, |s| s.tick);
    notes.sort_by_key(|n| (n.start, n.track, n.channel, n.key));
    for w in &mut warnings {
        if let Some(t) = w.tick {
            w.time_s = Some(tempo.seconds(t));
        }
    }
    Ok(Song {
        format: header.format,
        division: header.division,
        rmid: container.rmid,
        tracks: infos,
        sequences,
        sequence: chosen,
        notes,
        tempo,
        time_signatures,
        key_signatures,
        end_tick,
        warnings,
    })
}

/// Keeps, of several entries at one tick, the last.
fn dedup_last_at_tick<T: Copy>(items: &mut Vec<T>, tick: impl Fn(&T) -> u64) {
    let mut out: Vec<T> = Vec::with_capacity(items.len());
    for item in items.drain(..) {
        match out.last_mut() {
            Some(last) if tick(last) == tick(&item) => *last = item,
            _ => out.push(item),
        }
    }
    *items = out;
}

/// A note sounding, not yet paired with its off.
#[derive(Debug, Clone, Copy)]
struct Open {
    start: u64,
    velocity: u8,
    offset: usize,
}

/// Per channel: the pedal, the notes it holds, the bend range and curve.
#[derive(Debug, Clone)]
struct ChannelState {
    pedal: bool,
    /// Indices into the track's notes of released notes the pedal holds.
    held: Vec<usize>,
    /// RPN selected by controllers 101 and 100.
    rpn: (Option<u8>, Option<u8>),
    bend_range: f64,
    bends: Vec<BendPoint>,
}

impl Default for ChannelState {
    fn default() -> ChannelState {
        ChannelState {
            pedal: false,
            held: Vec::new(),
            rpn: (None, None),
            bend_range: 2.0,
            bends: Vec::new(),
        }
    }
}

/// Counts warnings of one kind in one track: the first few listed, the rest summed up.
struct Capped {
    kind: WarningKind,
    track: usize,
    listed: usize,
    more: usize,
}

impl Capped {
    fn new(kind: WarningKind, track: usize) -> Capped {
        Capped {
            kind,
            track,
            listed: 0,
            more: 0,
        }
    }

    fn push(
        &mut self,
        warnings: &mut Vec<Warning>,
        offset: usize,
        tick: u64,
        message: impl FnOnce() -> String,
    ) {
        if self.listed < LISTED_PER_TRACK {
            self.listed += 1;
            warnings.push(
                Warning::new(self.kind, message())
                    .track(self.track)
                    .offset(offset)
                    .tick(tick),
            );
        } else {
            self.more += 1;
        }
    }

    fn finish(self, warnings: &mut Vec<Warning>, what: &str) {
        if self.more > 0 {
            warnings.push(
                Warning::new(self.kind, format!("and {} more {what}", self.more)).track(self.track),
            );
        }
    }
}

/// Pairs the notes of one track (see the module documentation for the rules).
fn pair_track(
    index: usize,
    track: &track::Track,
    sustain: bool,
    out: &mut Vec<Note>,
    warnings: &mut Vec<Warning>,
) {
    let mut notes: Vec<Note> = Vec::new();
    let mut open: Vec<VecDeque<Open>> = vec![VecDeque::new(); 16 * 128];
    let mut channels: Vec<ChannelState> = vec![ChannelState::default(); 16];
    let mut hanging = Capped::new(WarningKind::HangingNote, index);
    let mut unmatched = Capped::new(WarningKind::UnmatchedNoteOff, index);
    let mut zero = Capped::new(WarningKind::ZeroLengthNote, index);
    let events = &track.events;
    let mut deferred: Vec<(u8, u8, usize)> = Vec::new();

    let close = |notes: &mut Vec<Note>,
                 channels: &mut [ChannelState],
                 channel: u8,
                 key: u8,
                 o: Open,
                 tick: u64| {
        let idx = notes.len();
        notes.push(Note {
            track: index,
            channel,
            key,
            velocity: o.velocity,
            start: o.start,
            end: tick,
            bend: Vec::new(),
        });
        let ch = &mut channels[channel as usize];
        if sustain && ch.pedal {
            ch.held.push(idx);
        }
    };

    let mut i = 0;
    while i < events.len() {
        let tick = events[i].tick;
        let mut j = i;
        while j < events.len() && events[j].tick == tick {
            j += 1;
        }
        let group = &events[i..j];
        // Pass 1: controllers, bends and note-offs, in file order.
        for e in group {
            match e.kind {
                EventKind::NoteOff { channel, key }
                | EventKind::NoteOn {
                    channel,
                    key,
                    velocity: 0,
                } => {
                    let slot = &mut open[channel as usize * 128 + key as usize];
                    if let Some(o) = slot.front().copied().filter(|o| o.start < tick) {
                        slot.pop_front();
                        close(&mut notes, &mut channels, channel, key, o, tick);
                    } else {
                        deferred.push((channel, key, e.offset));
                    }
                }
                EventKind::Controller {
                    channel,
                    controller,
                    value,
                } => {
                    let ch = &mut channels[channel as usize];
                    match controller {
                        64 => {
                            let down = value >= 64;
                            if ch.pedal && !down {
                                for idx in ch.held.drain(..) {
                                    notes[idx].end = notes[idx].end.max(tick);
                                }
                            }
                            ch.pedal = down;
                        }
                        101 => ch.rpn.0 = Some(value),
                        100 => ch.rpn.1 = Some(value),
                        6 if ch.rpn == (Some(0), Some(0)) => {
                            ch.bend_range = f64::from(value) + ch.bend_range.fract();
                        }
                        38 if ch.rpn == (Some(0), Some(0)) => {
                            ch.bend_range = ch.bend_range.trunc() + f64::from(value) / 100.0;
                        }
                        _ => {}
                    }
                }
                EventKind::PitchBend { channel, value } => {
                    let ch = &mut channels[channel as usize];
                    let semitones = (f64::from(value) - 8192.0) / 8192.0 * ch.bend_range;
                    ch.bends.push(BendPoint { tick, semitones });
                }
                _ => {}
            }
        }
        // Pass 2: note-ons; a re-struck key ends the note the pedal holds.
        for e in group {
            if let EventKind::NoteOn {
                channel,
                key,
                velocity,
            } = e.kind
                && velocity > 0
            {
                let ch = &mut channels[channel as usize];
                ch.held.retain(|&idx| {
                    let n = &mut notes[idx];
                    if n.key == key {
                        n.end = n.end.max(tick);
                        false
                    } else {
                        true
                    }
                });
                open[channel as usize * 128 + key as usize].push_back(Open {
                    start: tick,
                    velocity,
                    offset: e.offset,
                });
            }
        }
        // Pass 3: offs that found nothing before this tick.
        for (channel, key, offset) in deferred.drain(..) {
            let slot = &mut open[channel as usize * 128 + key as usize];
            if slot.pop_front().is_some() {
                zero.push(warnings, offset, tick, || {
                    format!(
                        "note {} on channel {} starts and ends at the same tick; dropped",
                        crate::pitch_name(f64::from(key)),
                        channel + 1
                    )
                });
            } else {
                unmatched.push(warnings, offset, tick, || {
                    format!(
                        "note-off for {} on channel {} with no such note sounding; ignored",
                        crate::pitch_name(f64::from(key)),
                        channel + 1
                    )
                });
            }
        }
        i = j;
    }
    let end = track.end_tick;
    for (slot_index, slot) in open.iter_mut().enumerate() {
        let channel = (slot_index / 128) as u8;
        let key = (slot_index % 128) as u8;
        for o in slot.drain(..) {
            if o.start < end {
                hanging.push(warnings, o.offset, o.start, || {
                    format!(
                        "note {} on channel {} is never released; closed at the end of the track",
                        crate::pitch_name(f64::from(key)),
                        channel + 1
                    )
                });
                close(&mut notes, &mut channels, channel, key, o, end);
            } else {
                zero.push(warnings, o.offset, o.start, || {
                    format!(
                        "note {} on channel {} starts at the very end of the track; dropped",
                        crate::pitch_name(f64::from(key)),
                        channel + 1
                    )
                });
            }
        }
    }
    for ch in &mut channels {
        for idx in ch.held.drain(..) {
            notes[idx].end = notes[idx].end.max(end);
        }
    }
    hanging.finish(warnings, "notes never released");
    unmatched.finish(warnings, "note-offs with no note sounding");
    zero.finish(warnings, "zero-length notes");

    for n in &mut notes {
        let bends = &channels[n.channel as usize].bends;
        if bends.is_empty() {
            continue;
        }
        let from = bends.partition_point(|b| b.tick <= n.start);
        let at_start = from.checked_sub(1).map_or(0.0, |k| bends[k].semitones);
        let inner = bends[from..].iter().take_while(|b| b.tick < n.end);
        let mut curve = vec![BendPoint {
            tick: n.start,
            semitones: at_start,
        }];
        for b in inner {
            match curve.last_mut() {
                Some(last) if last.tick == b.tick => last.semitones = b.semitones,
                _ => curve.push(*b),
            }
        }
        if curve.len() > 1 || at_start != 0.0 {
            n.bend = curve;
        }
    }
    out.append(&mut notes);
}
