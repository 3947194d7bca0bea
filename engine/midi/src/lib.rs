//! # servoscore-midi
//!
//! Standard MIDI Files for a monophonic instrument: reading any of them (formats 0, 1 and 2,
//! RIFF-wrapped `.rmi`, PPQ and SMPTE time division, and the usual damage found in the wild),
//! reducing the notes to one melody, and writing notes back as a type-1 file.
//!
//! The stages, each its own module:
//!
//! 1. [`container`]: the bytes → the header and the track chunks with their byte offsets
//!    (RIFF unwrapped, chunk lengths checked against the file, lengths that lie repaired);
//! 2. [`track`]: one chunk → timed events: a clean track directly (a fast path that reads
//!    what midly would), else through midly; where midly stops early (it does so silently in
//!    its lenient mode) a tolerant parser of our own reads on, and says where;
//! 3. [`timing`]: the time division and one tempo map merged from all tracks, integrated
//!    exactly in integer ticks and microseconds;
//! 4. [`song`]: events → paired [`Note`]s, one track at a time (note-off before note-on at
//!    one tick, FIFO per channel and key, a re-struck key's leftover note ended at the next
//!    note-off where note-ons outnumber note-offs, sustain pedal, pitch bend curves with their
//!    RPN 0 range), time and key signatures: a [`Song`];
//! 5. [`reduce`]: a [`Song`] → one [`Melody`]: the melody part chosen (or the one asked for),
//!    a skyline with a note priority, transposition into a range, and counts of what was lost;
//! 6. [`bend`]: a bent note → pitch segments joined by slides (what an otamatone can play);
//! 7. [`write`]: notes → a type-1 file; [`build`] writes arbitrary (also malformed) files for
//!    tests.
//!
//! Nothing here panics on bad input: a file that cannot be read at all is a [`MidiError`];
//! everything that can be read is, with a [`Warning`] for each repair (naming the track, the
//! byte offset or the time).

pub mod bend;
pub mod build;
pub mod container;
pub mod reduce;
pub mod song;
pub mod timing;
pub mod track;
pub mod write;

use std::fmt;

pub use bend::{PitchSegment, SegmentJoin};
pub use reduce::{Melody, MelodyNote, Part, Priority, ReduceOptions, Transpose};
pub use song::{KeySignature, Note, ReadOptions, Song, TimeSignature, read};
pub use timing::{Division, TempoMap};

/// Why a file could not be read or reduced at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MidiError {
    #[error("not a MIDI file: it starts with {found}, not 'MThd' (or 'RIFF' for .rmi)")]
    NotMidi { found: String },
    #[error("RIFF file without MIDI data: {reason}")]
    BadRiff { reason: &'static str },
    #[error("the MIDI header chunk is {len} bytes long; it needs at least 6")]
    ShortHeader { len: usize },
    #[error(
        "the MIDI header gives a time division of 0 ticks per quarter note, so no event has a time; the file is damaged"
    )]
    ZeroDivision,
    #[error(
        "the MIDI header gives SMPTE time at {fps} frames per second with 0 ticks per frame, so no event has a time; the file is damaged"
    )]
    ZeroTicksPerFrame { fps: &'static str },
    #[error(
        "the MIDI header gives SMPTE time at {fps} frames per second, which is none of 24, 25, 29.97 (-29) or 30"
    )]
    BadFps { fps: i8 },
    #[error("the MIDI header gives format {format}; only formats 0, 1 and 2 exist")]
    BadFormat { format: u16 },
    #[error("the file has no track chunk ('MTrk') after its header")]
    NoTracks,
    #[error(
        "this format 2 file holds {count} independent sequence(s); there is no sequence {requested}"
    )]
    NoSuchSequence { requested: usize, count: usize },
    #[error("there is no track {requested}: the file has {count} track(s), numbered from 1")]
    NoSuchTrack { requested: usize, count: usize },
    #[error("channel {0} does not exist: MIDI channels are numbered 1 to 16")]
    NoSuchChannel(u8),
    #[error("{0}")]
    NothingToPlay(String),
    #[error(
        "the melody lasts {seconds:.0} s, longer than anyone will play it (a damaged time in the file?); choose another part with --track N --channel N"
    )]
    TooLong { seconds: f64 },
}

/// What a [`Warning`] is about, for programs (the message is for people).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WarningKind {
    /// midly stopped reading a track early; the rest was read by the tolerant parser.
    Salvaged,
    /// A track used running status right after a meta or sysex event.
    RunningStatusAfterMeta,
    /// A data byte over 127 was clamped to 127.
    DataByteClamped,
    /// An event could not be read at all; the track stops there.
    Unreadable,
    /// A track chunk's declared length does not match where the track really ends.
    TrackLength,
    /// The header's track count does not match the chunks found.
    TrackCount,
    /// Bytes that belong to no chunk.
    StrayBytes,
    /// A note still sounding at the end of its track was closed there.
    HangingNote,
    /// A note-off with no note sounding on that channel and key.
    UnmatchedNoteOff,
    /// A note that starts and ends at the same tick.
    ZeroLengthNote,
    /// A key struck again before its note-off, in a track whose note-ons of that key
    /// outnumber its note-offs: the leftover note ends at the next note-off of the key.
    RestruckNote,
    /// A meta or sysex event whose length runs past the end of its track.
    EventLength,
    /// A tempo of 0 µs per quarter note (no time at all): ignored.
    BadTempo,
    /// Tempo changes in a track other than the first of a format 1 file.
    TempoOutsideFirstTrack,
    /// A time or key signature that cannot be used.
    BadSignature,
    /// A note that still does not fit the instrument's range after transposition.
    OutOfRange,
    /// A format 2 file: only one of its sequences is played.
    OtherSequences,
}

/// A repair made while reading, or something lost while reducing.
#[derive(Debug, Clone, PartialEq)]
pub struct Warning {
    pub kind: WarningKind,
    /// The track (0-based index of its chunk); shown as "track N" counting from 1.
    pub track: Option<usize>,
    /// Byte offset in the file (after any RIFF wrapper has been accounted for: the offset in
    /// the file as stored).
    pub offset: Option<usize>,
    /// Tick of the event concerned.
    pub tick: Option<u64>,
    /// The 0-based channel of the notes concerned (9 is the drum channel), where there is one.
    pub channel: Option<u8>,
    /// Seconds from the start, when the tempo map is known.
    pub time_s: Option<f64>,
    pub message: String,
}

impl Warning {
    pub(crate) fn new(kind: WarningKind, message: impl Into<String>) -> Warning {
        Warning {
            kind,
            track: None,
            offset: None,
            tick: None,
            channel: None,
            time_s: None,
            message: message.into(),
        }
    }

    pub(crate) fn track(mut self, track: usize) -> Warning {
        self.track = Some(track);
        self
    }

    pub(crate) fn offset(mut self, offset: usize) -> Warning {
        self.offset = Some(offset);
        self
    }

    pub(crate) fn tick(mut self, tick: u64) -> Warning {
        self.tick = Some(tick);
        self
    }

    pub(crate) fn channel(mut self, channel: u8) -> Warning {
        self.channel = Some(channel);
        self
    }
}

impl fmt::Display for Warning {
    /// `track 2, byte 0x1a (26), 1.250 s: message`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut place = Vec::new();
        if let Some(t) = self.track {
            place.push(format!("track {}", t + 1));
        }
        if let Some(o) = self.offset {
            place.push(format!("byte {o:#x} ({o})"));
        }
        match (self.time_s, self.tick) {
            (Some(s), Some(t)) => place.push(format!("{s:.3} s (tick {t})")),
            (None, Some(t)) => place.push(format!("tick {t}")),
            _ => {}
        }
        if place.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}: {}", place.join(", "), self.message)
        }
    }
}

/// The name of MIDI key `key` with any cents (60 → `C4`, 61.5 → `C#4+50c`).
pub(crate) fn pitch_name(midi: f64) -> String {
    servoscore_plugin_sdk::pitch::note_name(midi)
}
