//! One track chunk → timed events.
//!
//! midly reads the events. In its lenient mode it stops at the first event it cannot read and
//! returns what it had, without an error: running status used right after a meta or sysex
//! event (which most players accept), a data byte over 127, a system message inside a track.
//! So the reading position is watched: if midly stops before the end of the chunk, the whole
//! chunk is read again by [`salvage`], a tolerant parser that keeps running status across meta
//! and sysex events, clamps data bytes over 127, skips bytes it cannot place, and says where it
//! did each.

use crate::container::TrackChunk;
use crate::{Warning, WarningKind};

/// What the rest of the reader needs of an event.
#[derive(Debug, Clone, PartialEq, Eq)]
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
    TrackName(String),
    EndOfTrack,
}

#[derive(Debug, Clone, PartialEq, Eq)]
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
    pub warnings: Vec<Warning>,
}

/// Reads the events of `chunk`, the track with 0-based index `index`.
pub fn read(chunk: &TrackChunk<'_>, index: usize) -> Track {
    let data = chunk.data;
    let mut iter = midly::EventIter::new(data);
    let mut track = Track {
        events: Vec::with_capacity(data.len() / 3),
        ..Track::default()
    };
    let mut tick = 0u64;
    loop {
        let unread = iter.unread().len();
        let pos = data.len() - unread;
        match iter.next() {
            Some(Ok(ev)) => {
                tick += u64::from(ev.delta.as_int());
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
            Some(Err(_)) => return salvage_from(chunk, index, pos),
            None if unread > 0 => return salvage_from(chunk, index, pos),
            None => break,
        }
    }
    track.end_tick = tick;
    track
}

/// midly stopped at `pos`: read the whole chunk again tolerantly and say so.
fn salvage_from(chunk: &TrackChunk<'_>, index: usize, pos: usize) -> Track {
    let midly_events = {
        let mut n = 0usize;
        let mut iter = midly::EventIter::new(chunk.data);
        while let Some(Ok(_)) = iter.next() {
            n += 1;
        }
        n
    };
    let mut track = salvage(chunk, index);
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
    track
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
            MetaMessage::TrackName(name) => {
                EventKind::TrackName(String::from_utf8_lossy(name).trim().to_string())
            }
            MetaMessage::EndOfTrack => EventKind::EndOfTrack,
            _ => return None,
        },
        _ => return None,
    })
}

/// Reads a track chunk tolerantly: every event midly would read, read the same way, and on
/// past what stops midly.
pub fn salvage(chunk: &TrackChunk<'_>, index: usize) -> Track {
    let data = chunk.data;
    let at = |pos: usize| chunk.data_offset + pos;
    let mut track = Track::default();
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
                    push(kind, &mut track);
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
                let end = pos.saturating_add(len as usize).min(data.len());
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
                    0x03 => Some(EventKind::TrackName(
                        String::from_utf8_lossy(body).trim().to_string(),
                    )),
                    0x2F => Some(EventKind::EndOfTrack),
                    _ => None,
                };
                if let Some(kind) = kind {
                    let end = kind == EventKind::EndOfTrack;
                    push(kind, &mut track);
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
                pos = pos.saturating_add(len as usize).min(data.len());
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
    track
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
