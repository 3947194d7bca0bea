//! One track chunk → timed events.
//!
//! A track with nothing unusual in it (the common case) is read directly by `read_clean`,
//! which reads exactly what midly would and gives up at the first thing midly might stop at
//! or read wrongly. Otherwise midly reads the events. In its lenient mode it stops at the first event it cannot read and
//! returns what it had, without an error: running status used right after a meta or sysex
//! event (which most players accept), a data byte over 127, a system message inside a track.
//! So the reading position is watched: if midly stops before the end of the chunk, the whole
//! chunk is read again by [`salvage`], a tolerant parser that keeps running status across meta
//! and sysex events, clamps data bytes over 127, skips bytes it cannot place, reads on after a
//! meta or sysex event whose length runs past the track's end (where the events read cleanly
//! again; midly takes the rest of the track as its body, silently), and says where it did each.

use crate::container::TrackChunk;
use crate::{Warning, WarningKind};

/// What the rest of the reader needs of an event.
///
/// Eight bytes: a track of a million events holds 24 MB of them, not 50 (a track's name is
/// kept on the [`Track`], not as an event).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    NoteOn {
        channel: u8,
        key: u8,
        velocity: u8,
    },
    NoteOff {
        channel: u8,
        key: u8,
    },
    Controller {
        channel: u8,
        controller: u8,
        value: u8,
    },
    /// The raw 14-bit value, 8192 = no bend.
    PitchBend {
        channel: u8,
        value: u16,
    },
    Program {
        channel: u8,
        program: u8,
    },
    Tempo {
        micros_per_quarter: u32,
    },
    /// Numerator and the power of two of the denominator, as stored.
    TimeSignature {
        numerator: u8,
        denominator_power: u8,
    },
    /// Sharps (positive) or flats (negative), and minor.
    KeySignature {
        sharps: i8,
        minor: bool,
    },
    EndOfTrack,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    pub tick: u64,
    /// Offset of the event (its delta time) in the file.
    pub offset: usize,
    pub kind: EventKind,
}

/// The events of one track.
#[derive(Debug, Clone, Default)]
pub struct Track {
    pub events: Vec<Event>,
    /// The tick of End of Track, or of the last event.
    pub end_tick: u64,
    /// The first non-empty Sequence/Track Name meta event, trimmed.
    pub name: Option<String>,
    pub warnings: Vec<Warning>,
}

impl Track {
    fn set_name(&mut self, bytes: &[u8]) {
        if self.name.is_none() {
            let name = String::from_utf8_lossy(bytes).trim().to_string();
            if !name.is_empty() {
                self.name = Some(name);
            }
        }
    }
}

/// Reads the events of `chunk`, the track with 0-based index `index`.
pub fn read(chunk: &TrackChunk<'_>, index: usize) -> Track {
    let mut track = Track::default();
    read_into(chunk, index, &mut track);
    track
}

/// [`read`] into `track`, reusing its event buffer (the reader reads one track at a time).
pub fn read_into(chunk: &TrackChunk<'_>, index: usize, track: &mut Track) {
    if read_clean(chunk, track) {
        return;
    }
    read_with_midly(chunk, index, track);
}

/// The fast path: a track with nothing that midly would stop at or read wrongly (every event
/// whole, data bytes under 128, running status only after channel messages, meta and sysex
/// bodies inside the track, the meta events midly checks well formed) read directly, as midly
/// would read it. False (and `track` to be read again) at the first thing that is not so: the
/// track then goes through midly and the tolerant reader, which say what they repaired.
fn read_clean(chunk: &TrackChunk<'_>, track: &mut Track) -> bool {
    let data = chunk.data;
    track.events.clear();
    track.warnings.clear();
    track.name = None;
    track.end_tick = 0;
    track.events.reserve(data.len() / 4);
    let mut pos = 0usize;
    let mut tick = 0u64;
    let mut running: Option<u8> = None;
    while pos < data.len() {
        let start = pos;
        // The delta time: at most 4 bytes, the last under 128.
        let mut delta = 0u32;
        let mut ended = false;
        for _ in 0..4 {
            let Some(&b) = data.get(pos) else {
                return false;
            };
            pos += 1;
            delta = (delta << 7) | u32::from(b & 0x7F);
            if b < 0x80 {
                ended = true;
                break;
            }
        }
        if !ended {
            return false;
        }
        tick += u64::from(delta);
        let Some(&first) = data.get(pos) else {
            return false;
        };
        let status = if first < 0x80 {
            match running {
                Some(s) => s,
                None => return false,
            }
        } else {
            pos += 1;
            first
        };
        let offset = chunk.data_offset + start;
        match status {
            0x80..=0xEF => {
                running = Some(status);
                let channel = status & 0x0F;
                let kind = status >> 4;
                let needed = if matches!(kind, 0xC | 0xD) { 1 } else { 2 };
                let Some(bytes) = data.get(pos..pos + needed) else {
                    return false;
                };
                if bytes.iter().any(|b| *b >= 0x80) {
                    return false;
                }
                pos += needed;
                let event = match kind {
                    0x8 => EventKind::NoteOff {
                        channel,
                        key: bytes[0],
                    },
                    0x9 => EventKind::NoteOn {
                        channel,
                        key: bytes[0],
                        velocity: bytes[1],
                    },
                    0xB => EventKind::Controller {
                        channel,
                        controller: bytes[0],
                        value: bytes[1],
                    },
                    0xC => EventKind::Program {
                        channel,
                        program: bytes[0],
                    },
                    0xE => EventKind::PitchBend {
                        channel,
                        value: u16::from(bytes[0]) | (u16::from(bytes[1]) << 7),
                    },
                    _ => continue,
                };
                track.events.push(Event {
                    tick,
                    offset,
                    kind: event,
                });
            }
            0xFF => {
                running = None;
                let Some(&kind) = data.get(pos) else {
                    return false;
                };
                pos += 1;
                let Some(len) = varlen_whole(data, &mut pos) else {
                    return false;
                };
                let Some(body) = pos
                    .checked_add(len as usize)
                    .and_then(|end| data.get(pos..end))
                else {
                    return false;
                };
                pos += body.len();
                let event = match kind {
                    0x51 if body.len() >= 3 => EventKind::Tempo {
                        micros_per_quarter: u32::from_be_bytes([0, body[0], body[1], body[2]]),
                    },
                    0x58 if body.len() >= 4 => EventKind::TimeSignature {
                        numerator: body[0],
                        denominator_power: body[1],
                    },
                    0x59 if body.len() >= 2 => EventKind::KeySignature {
                        sharps: body[0] as i8,
                        minor: body[1] != 0,
                    },
                    // midly stops at a key signature it cannot read.
                    0x59 => return false,
                    0x03 => {
                        track.set_name(body);
                        continue;
                    }
                    0x2F => EventKind::EndOfTrack,
                    // What midly reads as numbers (and may stop at): left to midly.
                    0x00 | 0x20 | 0x21 | 0x54 => return false,
                    _ => continue,
                };
                let end = event == EventKind::EndOfTrack;
                track.events.push(Event {
                    tick,
                    offset,
                    kind: event,
                });
                if end {
                    break;
                }
            }
            0xF0 | 0xF7 => {
                running = None;
                let Some(len) = varlen_whole(data, &mut pos) else {
                    return false;
                };
                match pos.checked_add(len as usize) {
                    Some(end) if end <= data.len() => pos = end,
                    _ => return false,
                }
            }
            _ => return false,
        }
    }
    track.end_tick = tick;
    true
}

/// Reads `chunk` through midly; where midly stops early (or would read wrongly), through the
/// tolerant reader.
fn read_with_midly(chunk: &TrackChunk<'_>, index: usize, track: &mut Track) {
    let data = chunk.data;
    let mut iter = midly::EventIter::new(data);
    track.events.clear();
    track.warnings.clear();
    track.name = None;
    track.end_tick = 0;
    // Most events are 3 or 4 bytes long (running status, one-byte deltas).
    track.events.reserve(data.len() / 4);
    let mut tick = 0u64;
    loop {
        let unread = iter.unread().len();
        let pos = data.len() - unread;
        match iter.next() {
            Some(Ok(ev)) => {
                tick += u64::from(ev.delta.as_int());
                // midly takes a meta or sysex body that runs past the track's end as the rest
                // of the track, silently: the tolerant reader finds where the events go on.
                if !matches!(ev.kind, midly::TrackEventKind::Midi { .. })
                    && body_overruns(data, pos)
                {
                    return salvage_from(chunk, index, pos, track, false);
                }
                if let midly::TrackEventKind::Meta(midly::MetaMessage::TrackName(name)) = ev.kind {
                    track.set_name(name);
                    continue;
                }
                if let Some(kind) = convert(&ev.kind) {
                    let end = kind == EventKind::EndOfTrack;
                    track.events.push(Event {
                        tick,
                        offset: chunk.data_offset + pos,
                        kind,
                    });
                    if end {
                        break;
                    }
                }
            }
            // Only with midly's `strict` feature; treated like the silent stop below.
            Some(Err(_)) => return salvage_from(chunk, index, pos, track, true),
            None if unread > 0 => return salvage_from(chunk, index, pos, track, true),
            None => break,
        }
    }
    track.end_tick = tick;
}

/// True when the meta or sysex event at `pos` (its delta time) declares a body longer than
/// what is left of the track.
fn body_overruns(data: &[u8], pos: usize) -> bool {
    let mut at = pos;
    if varlen(data, &mut at).is_none() {
        return false;
    }
    match data.get(at) {
        Some(0xFF) => at += 2,
        Some(0xF0 | 0xF7) => at += 1,
        _ => return false,
    }
    match varlen(data, &mut at) {
        Some(len) => at.saturating_add(len as usize) > data.len(),
        None => false,
    }
}

/// midly stopped at `pos` (or read an event wrongly there): read the whole chunk again
/// tolerantly and, where midly stopped (`stopped`), say so.
fn salvage_from(chunk: &TrackChunk<'_>, index: usize, pos: usize, out: &mut Track, stopped: bool) {
    let midly_events = {
        let mut n = 0usize;
        let mut iter = midly::EventIter::new(chunk.data);
        while let Some(Ok(_)) = iter.next() {
            n += 1;
        }
        n
    };
    let mut track = std::mem::take(out);
    salvage_into(chunk, index, &mut track);
    if !stopped {
        *out = track;
        return;
    }
    let notes = |events: &[Event]| {
        events
            .iter()
            .filter(|e| matches!(e.kind, EventKind::NoteOn { velocity, .. } if velocity > 0))
            .count()
    };
    let salvaged_notes = notes(&track.events);
    track.warnings.insert(
        0,
        Warning::new(
            WarningKind::Salvaged,
            format!(
                "midly stops reading this track here after {midly_events} event(s), {} bytes before its end, without an error; the tolerant reader read on ({salvaged_notes} notes in the track)",
                chunk.data.len() - pos
            ),
        )
        .track(index)
        .offset(chunk.data_offset + pos),
    );
    *out = track;
}

fn convert(kind: &midly::TrackEventKind<'_>) -> Option<EventKind> {
    use midly::{MetaMessage, MidiMessage, TrackEventKind};
    Some(match *kind {
        TrackEventKind::Midi { channel, message } => {
            let channel = channel.as_int();
            match message {
                MidiMessage::NoteOn { key, vel } => EventKind::NoteOn {
                    channel,
                    key: key.as_int(),
                    velocity: vel.as_int(),
                },
                MidiMessage::NoteOff { key, .. } => EventKind::NoteOff {
                    channel,
                    key: key.as_int(),
                },
                MidiMessage::Controller { controller, value } => EventKind::Controller {
                    channel,
                    controller: controller.as_int(),
                    value: value.as_int(),
                },
                MidiMessage::PitchBend { bend } => EventKind::PitchBend {
                    channel,
                    value: bend.0.as_int(),
                },
                MidiMessage::ProgramChange { program } => EventKind::Program {
                    channel,
                    program: program.as_int(),
                },
                _ => return None,
            }
        }
        TrackEventKind::Meta(meta) => match meta {
            MetaMessage::Tempo(t) => EventKind::Tempo {
                micros_per_quarter: t.as_int(),
            },
            MetaMessage::TimeSignature(n, d, _, _) => EventKind::TimeSignature {
                numerator: n,
                denominator_power: d,
            },
            MetaMessage::KeySignature(sharps, minor) => EventKind::KeySignature { sharps, minor },
            MetaMessage::EndOfTrack => EventKind::EndOfTrack,
            _ => return None,
        },
        _ => return None,
    })
}

/// Reads a track chunk tolerantly: every event midly would read, read the same way, and on
/// past what stops midly.
pub fn salvage(chunk: &TrackChunk<'_>, index: usize) -> Track {
    let mut track = Track::default();
    salvage_into(chunk, index, &mut track);
    track
}

fn salvage_into(chunk: &TrackChunk<'_>, index: usize, track: &mut Track) {
    track.events.clear();
    track.warnings.clear();
    track.name = None;
    let data = chunk.data;
    let at = |pos: usize| chunk.data_offset + pos;
    let mut pos = 0usize;
    let mut tick = 0u64;
    let mut running: Option<u8> = None;
    let mut after_meta = false;
    let mut warned_running = false;
    let mut clamped = 0usize;
    let mut first_clamp = None;
    let mut skipped = 0usize;
    let mut first_skip = None;
    while pos < data.len() {
        let event_start = pos;
        let Some(delta) = varlen(data, &mut pos) else {
            track.warnings.push(
                Warning::new(
                    WarningKind::Unreadable,
                    "the track ends inside an event's delta time; the rest is lost",
                )
                .track(index)
                .offset(at(event_start)),
            );
            break;
        };
        tick += u64::from(delta);
        let Some(&first) = data.get(pos) else {
            break;
        };
        let status = if first < 0x80 {
            match running {
                Some(s) => {
                    if after_meta && !warned_running {
                        warned_running = true;
                        track.warnings.push(
                            Warning::new(
                                WarningKind::RunningStatusAfterMeta,
                                "running status continues after a meta or sysex event (the standard says it ends there); kept it",
                            )
                            .track(index)
                            .offset(at(event_start)),
                        );
                    }
                    s
                }
                None => {
                    // A data byte with nothing to belong to: skip it and look again.
                    skipped += 1;
                    first_skip.get_or_insert(at(pos));
                    pos += 1;
                    continue;
                }
            }
        } else {
            pos += 1;
            first
        };
        after_meta = false;
        let push = |kind: EventKind, track: &mut Track| {
            track.events.push(Event {
                tick,
                offset: at(event_start),
                kind,
            })
        };
        match status {
            0x80..=0xEF => {
                running = Some(status);
                let needed = if matches!(status >> 4, 0xC | 0xD) {
                    1
                } else {
                    2
                };
                if pos + needed > data.len() {
                    track.warnings.push(
                        Warning::new(
                            WarningKind::Unreadable,
                            "the track ends inside a channel message; the rest is lost",
                        )
                        .track(index)
                        .offset(at(event_start)),
                    );
                    break;
                }
                let mut bytes = [0u8; 2];
                for (i, b) in bytes.iter_mut().take(needed).enumerate() {
                    let raw = data[pos + i];
                    if raw > 127 {
                        clamped += 1;
                        first_clamp.get_or_insert(at(pos + i));
                    }
                    *b = raw.min(127);
                }
                pos += needed;
                let channel = status & 0x0F;
                let kind = match status >> 4 {
                    0x8 => Some(EventKind::NoteOff {
                        channel,
                        key: bytes[0],
                    }),
                    0x9 => Some(EventKind::NoteOn {
                        channel,
                        key: bytes[0],
                        velocity: bytes[1],
                    }),
                    0xB => Some(EventKind::Controller {
                        channel,
                        controller: bytes[0],
                        value: bytes[1],
                    }),
                    0xC => Some(EventKind::Program {
                        channel,
                        program: bytes[0],
                    }),
                    0xE => Some(EventKind::PitchBend {
                        channel,
                        value: u16::from(bytes[0]) | (u16::from(bytes[1]) << 7),
                    }),
                    _ => None,
                };
                if let Some(kind) = kind {
                    push(kind, track);
                }
            }
            0xFF => {
                after_meta = running.is_some();
                let Some(&kind_byte) = data.get(pos) else {
                    break;
                };
                pos += 1;
                let Some(len) = varlen(data, &mut pos) else {
                    break;
                };
                let declared_end = pos.saturating_add(len as usize);
                let end = if declared_end > data.len() {
                    let what = format!("a meta event (type {kind_byte:#04x})");
                    let end = overlong(data, pos, len, &what, event_start, index, chunk, track);
                    if end < data.len() {
                        // Read on where the events make sense again, the body lost.
                        pos = end;
                        continue;
                    }
                    end
                } else {
                    declared_end
                };
                let body = &data[pos..end];
                pos = end;
                let kind = match kind_byte {
                    0x51 if body.len() >= 3 => Some(EventKind::Tempo {
                        micros_per_quarter: u32::from_be_bytes([0, body[0], body[1], body[2]]),
                    }),
                    0x58 if body.len() >= 2 => Some(EventKind::TimeSignature {
                        numerator: body[0],
                        denominator_power: body[1],
                    }),
                    0x59 if body.len() >= 2 => Some(EventKind::KeySignature {
                        sharps: body[0] as i8,
                        minor: body[1] != 0,
                    }),
                    0x03 => {
                        track.set_name(body);
                        None
                    }
                    0x2F => Some(EventKind::EndOfTrack),
                    _ => None,
                };
                if let Some(kind) = kind {
                    let end = kind == EventKind::EndOfTrack;
                    push(kind, track);
                    if end {
                        break;
                    }
                }
            }
            0xF0 | 0xF7 => {
                after_meta = running.is_some();
                let Some(len) = varlen(data, &mut pos) else {
                    break;
                };
                let declared_end = pos.saturating_add(len as usize);
                pos = if declared_end > data.len() {
                    let what = format!("a sysex event ({status:#04x})");
                    overlong(data, pos, len, &what, event_start, index, chunk, track)
                } else {
                    declared_end
                };
            }
            _ => {
                // System common or real-time bytes have no place in a file: skip them and
                // their data bytes.
                skipped += 1;
                first_skip.get_or_insert(at(event_start));
                pos += match status {
                    0xF2 => 2,
                    0xF1 | 0xF3 => 1,
                    _ => 0,
                }
                .min(data.len() - pos);
            }
        }
    }
    if let Some(offset) = first_clamp {
        track.warnings.push(
            Warning::new(
                WarningKind::DataByteClamped,
                format!("{clamped} data byte(s) over 127 (the first here) clamped to 127"),
            )
            .track(index)
            .offset(offset),
        );
    }
    if let Some(offset) = first_skip {
        track.warnings.push(
            Warning::new(
                WarningKind::Unreadable,
                format!("{skipped} byte(s) that belong to no event (the first here) skipped"),
            )
            .track(index)
            .offset(offset),
        );
    }
    track.end_tick = tick;
}

/// How far after a meta or sysex event's length the reader looks for events that make sense.
const RESYNC_WINDOW: usize = 64 * 1024;

/// A meta or sysex event at `event_start` whose body (from `body`, `len` bytes declared) runs
/// past the end of the track: where to read on, with a warning. The declared length is wrong
/// (the events after it are whole) more often than the track is cut, so the first place after
/// the body's start where the next events read cleanly is taken; with none, the rest of the
/// track is the body (and lost).
#[allow(clippy::too_many_arguments)]
fn overlong(
    data: &[u8],
    body: usize,
    len: u32,
    what: &str,
    event_start: usize,
    index: usize,
    chunk: &TrackChunk<'_>,
    track: &mut Track,
) -> usize {
    let left = data.len() - body;
    let limit = data.len().min(body + RESYNC_WINDOW);
    // A sysex body ends with F7: right after one is the likeliest place.
    let after_f7 = || {
        (body..limit)
            .filter(|&at| data[at] == 0xF7)
            .map(|at| at + 1)
            .find(|&at| reads_cleanly(data, at))
    };
    let sysex = what.starts_with("a sysex");
    let resync = sysex
        .then(after_f7)
        .flatten()
        .or_else(|| (body..limit).find(|&at| reads_cleanly(data, at)));
    let message = match resync {
        Some(at) => format!(
            "{what} declares {len} bytes but the track has {left} left; its body is taken to end at byte {:#x}, where the events read cleanly again, and the track is read on from there",
            chunk.data_offset + at
        ),
        None => format!(
            "{what} declares {len} bytes but the track has {left} left; the rest of the track is lost"
        ),
    };
    track.warnings.push(
        Warning::new(WarningKind::EventLength, message)
            .track(index)
            .offset(chunk.data_offset + event_start),
    );
    resync.unwrap_or(data.len())
}

/// True when the events from `at` read as the standard writes them (a status byte first, as
/// after a meta event; data bytes under 128; meta and sysex lengths inside the track) for
/// eight events or to the track's end or its End of Track.
fn reads_cleanly(data: &[u8], mut at: usize) -> bool {
    let mut running: Option<u8> = None;
    for _ in 0..8 {
        if at >= data.len() {
            return at == data.len();
        }
        // A delta time: at most 4 bytes, the last under 128.
        let mut ended = false;
        for _ in 0..4 {
            let Some(&b) = data.get(at) else {
                return false;
            };
            at += 1;
            if b & 0x80 == 0 {
                ended = true;
                break;
            }
        }
        if !ended {
            return false;
        }
        let Some(&first) = data.get(at) else {
            return false;
        };
        let status = if first < 0x80 {
            match running {
                Some(s) => s,
                None => return false,
            }
        } else {
            at += 1;
            first
        };
        match status {
            0x80..=0xEF => {
                running = Some(status);
                let needed = if matches!(status >> 4, 0xC | 0xD) {
                    1
                } else {
                    2
                };
                match data.get(at..at + needed) {
                    Some(bytes) if bytes.iter().all(|b| *b < 0x80) => at += needed,
                    _ => return false,
                }
            }
            0xFF => {
                running = None;
                let Some(&kind) = data.get(at) else {
                    return false;
                };
                if kind >= 0x80 {
                    return false;
                }
                at += 1;
                let Some(len) = varlen(data, &mut at) else {
                    return false;
                };
                if kind == 0x2F {
                    return len == 0;
                }
                at = match at.checked_add(len as usize) {
                    Some(end) if end <= data.len() => end,
                    _ => return false,
                };
            }
            0xF0 | 0xF7 => {
                running = None;
                let Some(len) = varlen(data, &mut at) else {
                    return false;
                };
                at = match at.checked_add(len as usize) {
                    Some(end) if end <= data.len() => end,
                    _ => return false,
                };
            }
            _ => return false,
        }
    }
    true
}

/// A variable-length quantity that ends within 4 bytes (else `None`).
fn varlen_whole(data: &[u8], pos: &mut usize) -> Option<u32> {
    let mut value = 0u32;
    for _ in 0..4 {
        let b = *data.get(*pos)?;
        *pos += 1;
        value = (value << 7) | u32::from(b & 0x7F);
        if b & 0x80 == 0 {
            return Some(value);
        }
    }
    None
}

/// A variable-length quantity (at most 4 bytes, as the standard allows).
fn varlen(data: &[u8], pos: &mut usize) -> Option<u32> {
    let mut value = 0u32;
    for _ in 0..4 {
        let b = *data.get(*pos)?;
        *pos += 1;
        value = (value << 7) | u32::from(b & 0x7F);
        if b & 0x80 == 0 {
            return Some(value);
        }
    }
    Some(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fast path reads every well-formed track exactly as midly does.
    #[test]
    fn the_fast_path_reads_as_midly_does() {
        use crate::build::TrackBuilder;
        let mut t = TrackBuilder::new();
        t.running_status(true)
            .track_name("  Lead ")
            .tempo(500_000)
            .time_signature(3, 2)
            .key_signature(-3, true)
            .program(2, 40)
            .note_on(2, 60, 90)
            .meta(0x01, b"text")
            .raw(b"\x00\xF0\x03\x7E\x7F\xF7")
            .at(100)
            .controller(2, 64, 127)
            .pitch_bend(2, 9000)
            .channel_message(0xD2, &[5])
            .note_on(2, 60, 0)
            .at(200)
            .note_off(2, 61)
            .end_of_track();
        let chunk_bytes = t.chunk();
        let chunk = TrackChunk {
            offset: 0,
            data_offset: 8,
            data: &chunk_bytes[8..],
        };
        let mut fast = Track::default();
        assert!(read_clean(&chunk, &mut fast));
        let mut slow = Track::default();
        read_with_midly(&chunk, 0, &mut slow);
        assert_eq!(fast.events, slow.events);
        assert_eq!(fast.end_tick, slow.end_tick);
        assert_eq!(fast.name.as_deref(), Some("Lead"));
        assert_eq!(fast.name, slow.name);
        assert!(slow.warnings.is_empty());
        assert_eq!(fast.events.len(), 10);
    }
}
