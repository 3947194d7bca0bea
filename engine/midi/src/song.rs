//! A whole file → a [`Song`]: paired notes on one tempo map, with the signatures and the
//! tracks' names.
//!
//! Pairing rules (the research notes' "import rules", and what the players that get it right
//! do):
//!
//! * a note-on with velocity 0 is a note-off;
//! * notes pair first-in-first-out per track, channel and key (two overlapping C4s: the first
//!   off ends the first C4); where a track has more note-ons than note-offs of a key (a
//!   re-struck string with one note-off), a note-off also ends the other notes of that key
//!   still sounding, as many as the surplus, instead of leaving one to hang to the end of the
//!   track;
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

/// The bend under a note: nothing (no allocation, the usual case) or its points. Reads as a
/// slice of [`BendPoint`]s. One pointer wide, so that a [`Note`] is 32 bytes: a million notes
/// take 32 MB.
#[derive(Debug, Clone, PartialEq, Default)]
// A Box of a Vec on purpose: one pointer, where a Vec would be three.
#[allow(clippy::box_collection)]
pub struct Bend(Option<Box<Vec<BendPoint>>>);

impl std::ops::Deref for Bend {
    type Target = [BendPoint];

    fn deref(&self) -> &[BendPoint] {
        self.0.as_deref().map_or(&[], Vec::as_slice)
    }
}

impl From<Vec<BendPoint>> for Bend {
    fn from(points: Vec<BendPoint>) -> Bend {
        if points.is_empty() {
            Bend(None)
        } else {
            Bend(Some(Box::new(points)))
        }
    }
}

/// One paired note.
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    /// 0-based index of the track chunk.
    pub track: u32,
    /// 0-based channel (9 is General MIDI's drum channel 10).
    pub channel: u8,
    pub key: u8,
    pub velocity: u8,
    pub start: u64,
    /// Always after `start`.
    pub end: u64,
    /// The bend under the note: empty when there is none; otherwise the value at `start`
    /// first (at tick `start`), then each change before `end`.
    pub bend: Bend,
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
///
/// One track at a time: its events are read into one reused buffer, its notes paired, and
/// only the notes, the tempo map and the signatures are kept (the events of a 6 MB file
/// would take 50 MB).
pub fn read(bytes: &[u8], options: &ReadOptions) -> Result<Song, MidiError> {
    let container = container::read(bytes)?;
    let header = container.header;
    let mut warnings = container.warnings.clone();
    let count = container.tracks.len();
    let sequences = if header.format == 2 { count } else { 1 };
    // Format 2: the sequence asked for, or (decided while reading) the first with notes.
    let mut chosen: Option<usize> = match (header.format, options.sequence) {
        (2, Some(n)) if n >= 1 && n <= count => Some(n - 1),
        (2, Some(n)) => {
            return Err(MidiError::NoSuchSequence {
                requested: n,
                count,
            });
        }
        _ => None,
    };

    let mut reader = Reader {
        format: header.format,
        smpte: header.division.is_smpte(),
        sustain: options.sustain,
        tempo_changes: Vec::new(),
        time_signatures: Vec::new(),
        key_signatures: Vec::new(),
        runs: Vec::new(),
        end_tick: 0,
        warnings,
        pairing: Pairing::default(),
    };
    let mut infos = Vec::with_capacity(count);
    let mut track = track::Track::default();
    for (i, chunk) in container.tracks.iter().enumerate() {
        track::read_into(chunk, i, &mut track);
        let mut info = TrackInfo {
            index: i,
            name: track.name.take(),
            programs: [None; 16],
            offset: chunk.offset,
        };
        let mut has_notes = false;
        for e in &track.events {
            match e.kind {
                EventKind::Program { channel, program } => {
                    info.programs[channel as usize].get_or_insert(program);
                }
                EventKind::NoteOn { velocity, .. } if velocity > 0 => has_notes = true,
                _ => {}
            }
        }
        infos.push(info);
        if header.format == 2 {
            if chosen.is_none() && has_notes {
                chosen = Some(i);
            }
            if chosen != Some(i) {
                continue;
            }
        }
        reader.track(i, chunk, &track);
    }
    if header.format == 2 {
        // No sequence has notes: the first is read (for its tempo, signatures and warnings).
        let index = match chosen {
            Some(index) => index,
            None => {
                track::read_into(&container.tracks[0], 0, &mut track);
                reader.track(0, &container.tracks[0], &track);
                0
            }
        };
        if count > 1 {
            reader.warnings.insert(
                container.warnings.len(),
                Warning::new(
                    WarningKind::OtherSequences,
                    format!(
                        "this format 2 file holds {count} independent sequences; reading sequence {} (choose another with --sequence N)",
                        index + 1
                    ),
                ),
            );
        }
        chosen = Some(index);
    }
    drop(track);
    let Reader {
        tempo_changes,
        mut time_signatures,
        mut key_signatures,
        runs,
        end_tick,
        warnings: reader_warnings,
        ..
    } = reader;
    warnings = reader_warnings;
    let tempo = TempoMap::new(header.division, &tempo_changes);
    time_signatures.sort_by_key(|s| s.tick);
    dedup_last_at_tick(&mut time_signatures, |s| s.tick);
    key_signatures.sort_by_key(|s| s.tick);
    dedup_last_at_tick(&mut key_signatures, |s| s.tick);
    let notes = merge_runs(runs);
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

/// What [`read`] gathers from the tracks of the sequence.
struct Reader {
    format: u16,
    smpte: bool,
    sustain: bool,
    tempo_changes: Vec<TempoChange>,
    time_signatures: Vec<TimeSignature>,
    key_signatures: Vec<KeySignature>,
    /// Each track's notes, in order of start, channel and key.
    runs: Vec<Vec<Note>>,
    end_tick: u64,
    warnings: Vec<Warning>,
    pairing: Pairing,
}

/// The tracks' notes (each in order of start, channel and key) as one list in order of start,
/// track, channel and key: a merge of the runs (a sort would move 32 MB four or five times
/// over for a million notes).
fn merge_runs(mut runs: Vec<Vec<Note>>) -> Vec<Note> {
    runs.retain(|r| !r.is_empty());
    match runs.len() {
        0 => return Vec::new(),
        1 => return runs.pop().unwrap_or_default(),
        _ => {}
    }
    let total = runs.iter().map(Vec::len).sum();
    let mut out = Vec::with_capacity(total);
    if runs.len() > 64 {
        // Many tracks (a scan of every run per tick would cost too much): a stable sort.
        for run in runs {
            out.extend(run);
        }
        out.sort_by_key(|n| (n.start, n.track));
        return out;
    }
    let mut iters: Vec<std::iter::Peekable<std::vec::IntoIter<Note>>> =
        runs.into_iter().map(|r| r.into_iter().peekable()).collect();
    // Tick by tick: the earliest start among the runs' next notes, then from each run in track
    // order its notes that start there (the tracks of a file mostly play at the same ticks).
    while let Some(tick) = iters
        .iter_mut()
        .filter_map(|it| it.peek().map(|n| n.start))
        .min()
    {
        for it in &mut iters {
            while let Some(n) = it.next_if(|n| n.start == tick) {
                out.push(n);
            }
        }
        iters.retain_mut(|it| it.peek().is_some());
    }
    out
}

impl Reader {
    /// Track `i` of the sequence: its warnings, tempo changes, signatures and notes.
    fn track(&mut self, i: usize, chunk: &container::TrackChunk<'_>, t: &track::Track) {
        let warnings = &mut self.warnings;
        warnings.extend(t.warnings.iter().cloned());
        self.end_tick = self.end_tick.max(t.end_tick);
        let mut tempo_here = false;
        for e in &t.events {
            match e.kind {
                EventKind::Tempo { micros_per_quarter } => {
                    if micros_per_quarter == 0 {
                        warnings.push(
                            Warning::new(
                                WarningKind::BadTempo,
                                "a tempo of 0 µs per quarter note (no time at all) cannot be played; ignored, the tempo before it goes on",
                            )
                            .track(i)
                            .offset(e.offset)
                            .tick(e.tick),
                        );
                        continue;
                    }
                    tempo_here = true;
                    self.tempo_changes.push(TempoChange {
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
                        self.time_signatures.push(TimeSignature {
                            tick: e.tick,
                            numerator: u32::from(numerator),
                            denominator: 1 << denominator_power,
                        });
                    }
                }
                EventKind::KeySignature { sharps, minor } => {
                    if (-7..=7).contains(&sharps) {
                        self.key_signatures.push(KeySignature {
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
        if tempo_here && self.format == 1 && i > 0 && !self.smpte {
            warnings.push(
                Warning::new(
                    WarningKind::TempoOutsideFirstTrack,
                    "tempo changes in a track other than the first (the conductor track by convention); they are part of the one tempo map",
                )
                .track(i)
                .offset(chunk.offset),
            );
        }
        let run = self
            .pairing
            .pair_track(i, t, self.sustain, &mut self.warnings);
        self.runs.push(run);
    }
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
    /// The note's place in the track's notes (filled in when it ends).
    slot: usize,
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
    /// The channel of every warning counted here, where they share one.
    channel: Option<u8>,
    listed: usize,
    more: usize,
}

impl Capped {
    fn new(kind: WarningKind, track: usize) -> Capped {
        Capped {
            kind,
            track,
            channel: None,
            listed: 0,
            more: 0,
        }
    }

    fn on_channel(mut self, channel: u8) -> Capped {
        self.channel = Some(channel);
        self
    }

    fn push(
        &mut self,
        warnings: &mut Vec<Warning>,
        channel: u8,
        offset: usize,
        tick: u64,
        message: impl FnOnce() -> String,
    ) {
        if self.listed < LISTED_PER_TRACK {
            self.listed += 1;
            warnings.push(
                Warning::new(self.kind, message())
                    .track(self.track)
                    .channel(channel)
                    .offset(offset)
                    .tick(tick),
            );
        } else {
            self.more += 1;
        }
    }

    fn finish(self, warnings: &mut Vec<Warning>, what: &str) {
        if self.more > 0 {
            let mut w =
                Warning::new(self.kind, format!("and {} more {what}", self.more)).track(self.track);
            w.channel = self.channel;
            warnings.push(w);
        }
    }
}

/// The channel of General MIDI's drums (channel 10), 0-based.
const DRUM_CHANNEL: u8 = 9;

/// The buffers of note pairing, reused from track to track.
struct Pairing {
    /// Per channel and key: the notes sounding, oldest first.
    open: Vec<VecDeque<Open>>,
    /// Per channel and key: note-ons less note-offs in the whole track.
    balance: Vec<i32>,
    channels: Vec<ChannelState>,
    deferred: Vec<(u8, u8, usize)>,
    /// The note-ons of one tick: (channel, key, velocity, offset).
    ons: Vec<(u8, u8, u8, usize)>,
}

impl Default for Pairing {
    fn default() -> Pairing {
        Pairing {
            open: vec![VecDeque::new(); 16 * 128],
            balance: vec![0; 16 * 128],
            channels: vec![ChannelState::default(); 16],
            deferred: Vec::new(),
            ons: Vec::new(),
        }
    }
}

impl Pairing {
    /// Pairs the notes of one track (see the module documentation for the rules): its notes
    /// in order of start, channel and key.
    ///
    /// Each note takes its place in the list at its note-on (so the list is in order of
    /// start without a sort) and gets its end at its note-off; a note dropped (zero length)
    /// leaves a gap, closed at the end.
    fn pair_track(
        &mut self,
        index: usize,
        track: &track::Track,
        sustain: bool,
        warnings: &mut Vec<Warning>,
    ) -> Vec<Note> {
        let Pairing {
            open,
            balance,
            channels,
            deferred,
            ons,
        } = self;
        for ch in channels.iter_mut() {
            *ch = ChannelState::default();
        }
        balance.fill(0);
        let events = &track.events;
        let mut note_ons = 0usize;
        for e in events {
            match e.kind {
                EventKind::NoteOn {
                    channel,
                    key,
                    velocity,
                } => {
                    let slot = &mut balance[channel as usize * 128 + key as usize];
                    if velocity > 0 {
                        *slot += 1;
                        note_ons += 1;
                    } else {
                        *slot -= 1;
                    }
                }
                EventKind::NoteOff { channel, key } => {
                    balance[channel as usize * 128 + key as usize] -= 1;
                }
                _ => {}
            }
        }
        let mut out: Vec<Note> = Vec::with_capacity(note_ons);
        let mut gaps = 0usize;
        let track_number = index as u32;
        let mut hanging = Capped::new(WarningKind::HangingNote, index);
        let mut unmatched = Capped::new(WarningKind::UnmatchedNoteOff, index);
        let mut restruck = Capped::new(WarningKind::RestruckNote, index);
        let mut zero = Capped::new(WarningKind::ZeroLengthNote, index);
        // Drums are mostly struck with the off at the note-on's tick: counted apart, so that
        // a program can leave them out with the drums.
        let mut zero_drums =
            Capped::new(WarningKind::ZeroLengthNote, index).on_channel(DRUM_CHANNEL);

        let close = |out: &mut [Note], channels: &mut [ChannelState], o: Open, tick: u64| {
            let n = &mut out[o.slot];
            n.end = tick;
            let ch = &mut channels[n.channel as usize];
            if sustain && ch.pedal {
                ch.held.push(o.slot);
            }
        };

        let mut i = 0;
        while i < events.len() {
            let tick = events[i].tick;
            let mut j = i + 1;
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
                        let k = channel as usize * 128 + key as usize;
                        let slot = &mut open[k];
                        if let Some(o) = slot.front().copied().filter(|o| o.start < tick) {
                            slot.pop_front();
                            close(&mut out, channels, o, tick);
                            // More note-ons than note-offs of this key: a note struck again
                            // without its off ends here too, instead of at the end of the
                            // track (where FIFO would leave it, swallowing every later note).
                            while balance[k] > 0
                                && let Some(o) = slot.front().copied().filter(|o| o.start < tick)
                            {
                                slot.pop_front();
                                balance[k] -= 1;
                                restruck.push(warnings, channel, o.offset, o.start, || {
                                    format!(
                                        "note {} on channel {} sounds again before its note-off, and the track has more note-ons than note-offs of it: it ends with the one before it, at the next note-off (tick {tick})",
                                        crate::pitch_name(f64::from(key)),
                                        channel + 1
                                    )
                                });
                                close(&mut out, channels, o, tick);
                            }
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
                                        out[idx].end = out[idx].end.max(tick);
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
                    EventKind::NoteOn {
                        channel,
                        key,
                        velocity,
                    } => ons.push((channel, key, velocity, e.offset)),
                    _ => {}
                }
            }
            // Pass 2: note-ons, by channel and key; a re-struck key ends the note the pedal
            // holds.
            if ons.len() > 1 {
                ons.sort_by_key(|&(channel, key, _, _)| (channel, key));
            }
            for (channel, key, velocity, offset) in ons.drain(..) {
                let ch = &mut channels[channel as usize];
                if !ch.held.is_empty() {
                    ch.held.retain(|&idx| {
                        let n = &mut out[idx];
                        if n.key == key {
                            n.end = n.end.max(tick);
                            false
                        } else {
                            true
                        }
                    });
                }
                open[channel as usize * 128 + key as usize].push_back(Open {
                    start: tick,
                    slot: out.len(),
                    offset,
                });
                out.push(Note {
                    track: track_number,
                    channel,
                    key,
                    velocity,
                    start: tick,
                    // Until it ends: a note whose end is not after its start is a gap.
                    end: 0,
                    bend: Bend::default(),
                });
            }
            // Pass 3: offs that found nothing before this tick.
            for (channel, key, offset) in deferred.drain(..) {
                let slot = &mut open[channel as usize * 128 + key as usize];
                if slot.pop_front().is_some() {
                    gaps += 1;
                    let zero = if channel == DRUM_CHANNEL {
                        &mut zero_drums
                    } else {
                        &mut zero
                    };
                    zero.push(warnings, channel, offset, tick, || {
                        format!(
                            "note {} on channel {} starts and ends at the same tick; dropped",
                            crate::pitch_name(f64::from(key)),
                            channel + 1
                        )
                    });
                } else {
                    unmatched.push(warnings, channel, offset, tick, || {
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
            if slot.is_empty() {
                continue;
            }
            let channel = (slot_index / 128) as u8;
            let key = (slot_index % 128) as u8;
            for o in slot.drain(..) {
                if o.start < end {
                    hanging.push(warnings, channel, o.offset, o.start, || {
                        format!(
                            "note {} on channel {} is never released; closed at the end of the track",
                            crate::pitch_name(f64::from(key)),
                            channel + 1
                        )
                    });
                    close(&mut out, channels, o, end);
                } else {
                    gaps += 1;
                    let zero = if channel == DRUM_CHANNEL {
                        &mut zero_drums
                    } else {
                        &mut zero
                    };
                    zero.push(warnings, channel, o.offset, o.start, || {
                        format!(
                            "note {} on channel {} starts at the very end of the track; dropped",
                            crate::pitch_name(f64::from(key)),
                            channel + 1
                        )
                    });
                }
            }
        }
        for ch in channels.iter_mut() {
            for idx in ch.held.drain(..) {
                out[idx].end = out[idx].end.max(end);
            }
        }
        hanging.finish(warnings, "notes never released");
        unmatched.finish(warnings, "note-offs with no note sounding");
        restruck.finish(warnings, "notes struck again before their note-off");
        zero.finish(warnings, "zero-length notes");
        zero_drums.finish(warnings, "zero-length notes on channel 10 (drums)");

        if gaps > 0 {
            out.retain(|n| n.end > n.start);
        }
        if channels.iter().any(|c| !c.bends.is_empty()) {
            attach_bends(&mut out, channels);
        }
        out
    }
}

/// Gives each note the part of its channel's bend curve it sounds under.
fn attach_bends(notes: &mut [Note], channels: &[ChannelState]) {
    for n in notes.iter_mut() {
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
            n.bend = Bend::from(curve);
        }
    }
}
