//! Writing MIDI files byte by byte: well-formed ones, and on purpose the malformed ones found
//! in the wild (running status after a meta event, data bytes over 127, wrong chunk lengths,
//! a wrong track count, a RIFF wrapper, trailing bytes). The tests of this crate and of the
//! engine build every case they read with it; [`crate::write`] builds its files with it too.
//!
//! ```
//! use servoscore_midi::build::{FileBuilder, TrackBuilder};
//! let mut track = TrackBuilder::new();
//! track.tempo(500_000).note_on(0, 60, 90).at(480).note_off(0, 60);
//! let bytes = FileBuilder::new(0, 480).track(track).build();
//! let song = servoscore_midi::read(&bytes, &Default::default()).unwrap();
//! assert_eq!(song.notes.len(), 1);
//! assert_eq!(song.tempo.micros(480), 500_000);
//! ```

/// The length written into a track chunk's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeclaredLength {
    /// The true length.
    #[default]
    True,
    /// The true length plus this many bytes (negative: fewer).
    Off(i64),
}

/// One track's events, in the order given.
#[derive(Debug, Clone, Default)]
pub struct TrackBuilder {
    bytes: Vec<u8>,
    /// Tick of the last event written, and of the next one.
    last: u64,
    next: u64,
    running_status: bool,
    keep_status_across_meta: bool,
    status: Option<u8>,
    end_of_track: bool,
    no_end_of_track: bool,
    length: DeclaredLength,
}

impl TrackBuilder {
    pub fn new() -> TrackBuilder {
        TrackBuilder::default()
    }

    /// The next events happen at absolute tick `tick` (not before the last one).
    pub fn at(&mut self, tick: u64) -> &mut TrackBuilder {
        self.next = tick.max(self.last);
        self
    }

    /// Leave out a channel message's status byte when it repeats the previous one.
    pub fn running_status(&mut self, on: bool) -> &mut TrackBuilder {
        self.running_status = on;
        self
    }

    /// With running status: keep it across meta and sysex events as many writers do, although
    /// the standard ends it there (midly then stops reading the track).
    pub fn keep_running_status_across_meta(&mut self, on: bool) -> &mut TrackBuilder {
        self.keep_status_across_meta = on;
        self
    }

    /// What the chunk header will claim the length is.
    pub fn declared_length(&mut self, length: DeclaredLength) -> &mut TrackBuilder {
        self.length = length;
        self
    }

    /// Do not end the track with End of Track.
    pub fn without_end_of_track(&mut self) -> &mut TrackBuilder {
        self.no_end_of_track = true;
        self
    }

    fn delta(&mut self) {
        let delta = self.next - self.last;
        self.last = self.next;
        write_varlen(&mut self.bytes, delta);
    }

    /// A channel message: status and data bytes exactly as given (data bytes may be > 127).
    pub fn channel_message(&mut self, status: u8, data: &[u8]) -> &mut TrackBuilder {
        self.delta();
        if !(self.running_status && self.status == Some(status)) {
            self.bytes.push(status);
        }
        self.status = Some(status);
        self.bytes.extend_from_slice(data);
        self
    }

    pub fn note_on(&mut self, channel: u8, key: u8, velocity: u8) -> &mut TrackBuilder {
        self.channel_message(0x90 | (channel & 15), &[key, velocity])
    }

    /// A note-off message (0x80) with release velocity 64.
    pub fn note_off(&mut self, channel: u8, key: u8) -> &mut TrackBuilder {
        self.channel_message(0x80 | (channel & 15), &[key, 64])
    }

    pub fn controller(&mut self, channel: u8, controller: u8, value: u8) -> &mut TrackBuilder {
        self.channel_message(0xB0 | (channel & 15), &[controller, value])
    }

    pub fn program(&mut self, channel: u8, program: u8) -> &mut TrackBuilder {
        self.channel_message(0xC0 | (channel & 15), &[program])
    }

    /// A 14-bit pitch bend value (8192 = none).
    pub fn pitch_bend(&mut self, channel: u8, value: u16) -> &mut TrackBuilder {
        let value = value.min(16383);
        self.channel_message(
            0xE0 | (channel & 15),
            &[(value & 0x7F) as u8, (value >> 7) as u8],
        )
    }

    /// The pitch bend range (RPN 0) in semitones and cents.
    pub fn bend_range(&mut self, channel: u8, semitones: u8, cents: u8) -> &mut TrackBuilder {
        self.controller(channel, 101, 0)
            .controller(channel, 100, 0)
            .controller(channel, 6, semitones.min(127))
            .controller(channel, 38, cents.min(99))
            .controller(channel, 101, 127)
            .controller(channel, 100, 127)
    }

    /// A meta event of type `kind`.
    pub fn meta(&mut self, kind: u8, data: &[u8]) -> &mut TrackBuilder {
        self.delta();
        self.bytes.extend_from_slice(&[0xFF, kind]);
        write_varlen(&mut self.bytes, data.len() as u64);
        self.bytes.extend_from_slice(data);
        if !self.keep_status_across_meta {
            self.status = None;
        }
        if kind == 0x2F {
            self.end_of_track = true;
        }
        self
    }

    pub fn tempo(&mut self, micros_per_quarter: u32) -> &mut TrackBuilder {
        let b = micros_per_quarter.min(0xFF_FFFF).to_be_bytes();
        self.meta(0x51, &b[1..])
    }

    /// `denominator_power`: 2 for a quarter note (4), 3 for an eighth (8) …
    pub fn time_signature(&mut self, numerator: u8, denominator_power: u8) -> &mut TrackBuilder {
        self.meta(0x58, &[numerator, denominator_power, 24, 8])
    }

    pub fn key_signature(&mut self, sharps: i8, minor: bool) -> &mut TrackBuilder {
        self.meta(0x59, &[sharps as u8, u8::from(minor)])
    }

    pub fn track_name(&mut self, name: &str) -> &mut TrackBuilder {
        self.meta(0x03, name.as_bytes())
    }

    pub fn end_of_track(&mut self) -> &mut TrackBuilder {
        self.meta(0x2F, &[])
    }

    /// Bytes written as they are, with no delta time.
    pub fn raw(&mut self, bytes: &[u8]) -> &mut TrackBuilder {
        self.bytes.extend_from_slice(bytes);
        self
    }

    /// The chunk: `MTrk`, the declared length, the events (End of Track added if missing).
    pub fn chunk(&self) -> Vec<u8> {
        let mut track = self.clone();
        if !track.end_of_track && !track.no_end_of_track {
            track.end_of_track();
        }
        let declared = match track.length {
            DeclaredLength::True => track.bytes.len() as i64,
            DeclaredLength::Off(d) => track.bytes.len() as i64 + d,
        }
        .clamp(0, i64::from(u32::MAX)) as u32;
        let mut out = Vec::with_capacity(track.bytes.len() + 8);
        out.extend_from_slice(b"MTrk");
        out.extend_from_slice(&declared.to_be_bytes());
        out.extend_from_slice(&track.bytes);
        out
    }
}

/// A whole file.
#[derive(Debug, Clone)]
pub struct FileBuilder {
    format: u16,
    division: u16,
    tracks: Vec<TrackBuilder>,
    declared_tracks: Option<u16>,
    rmid: bool,
    trailing: Vec<u8>,
}

impl FileBuilder {
    /// A file of `format` with `ticks_per_quarter` (0 writes the invalid division 0).
    pub fn new(format: u16, ticks_per_quarter: u16) -> FileBuilder {
        FileBuilder {
            format,
            division: ticks_per_quarter & 0x7FFF,
            tracks: Vec::new(),
            declared_tracks: None,
            rmid: false,
            trailing: Vec::new(),
        }
    }

    /// SMPTE division: `fps` 24, 25, 29 (29.97) or 30, `subframes` ticks per frame.
    pub fn smpte(format: u16, fps: u8, subframes: u8) -> FileBuilder {
        let mut b = FileBuilder::new(format, 0);
        b.division = u16::from_be_bytes([(-(fps as i8)) as u8, subframes]);
        b
    }

    pub fn track(mut self, track: TrackBuilder) -> FileBuilder {
        self.tracks.push(track);
        self
    }

    pub fn track_ref(mut self, track: &TrackBuilder) -> FileBuilder {
        self.tracks.push(track.clone());
        self
    }

    /// The track count the header claims (default: the true one).
    pub fn declared_tracks(mut self, count: u16) -> FileBuilder {
        self.declared_tracks = Some(count);
        self
    }

    /// Wrap the file in RIFF `RMID`, as `.rmi` files are.
    pub fn rmid(mut self) -> FileBuilder {
        self.rmid = true;
        self
    }

    /// Bytes after the last chunk.
    pub fn trailing(mut self, bytes: &[u8]) -> FileBuilder {
        self.trailing = bytes.to_vec();
        self
    }

    pub fn build(&self) -> Vec<u8> {
        let mut smf = Vec::new();
        smf.extend_from_slice(b"MThd");
        smf.extend_from_slice(&6u32.to_be_bytes());
        smf.extend_from_slice(&self.format.to_be_bytes());
        let count = self
            .declared_tracks
            .unwrap_or(self.tracks.len().min(u16::MAX as usize) as u16);
        smf.extend_from_slice(&count.to_be_bytes());
        smf.extend_from_slice(&self.division.to_be_bytes());
        for t in &self.tracks {
            smf.extend_from_slice(&t.chunk());
        }
        smf.extend_from_slice(&self.trailing);
        if !self.rmid {
            return smf;
        }
        let mut riff = Vec::with_capacity(smf.len() + 20);
        riff.extend_from_slice(b"RIFF");
        let body = 4 + 8 + smf.len() + (smf.len() & 1);
        riff.extend_from_slice(&(body as u32).to_le_bytes());
        riff.extend_from_slice(b"RMID");
        riff.extend_from_slice(b"data");
        riff.extend_from_slice(&(smf.len() as u32).to_le_bytes());
        riff.extend_from_slice(&smf);
        if smf.len() & 1 == 1 {
            riff.push(0);
        }
        riff
    }
}

fn write_varlen(out: &mut Vec<u8>, mut value: u64) {
    let mut stack = vec![(value & 0x7F) as u8];
    value >>= 7;
    while value > 0 {
        stack.push((value & 0x7F) as u8 | 0x80);
        value >>= 7;
    }
    out.extend(stack.iter().rev());
}

/// The benchmark file of issue 17 (6 MB, 17 tracks): a conductor track with a tempo change
/// every 64 notes (976 of them) and `tracks` tracks of `notes_per_track` notes each (16 and
/// 62,500: a million notes), on channels 1–16 less 10, with running status, velocity-0
/// note-offs and two notes always sounding in each track.
pub fn benchmark_file(tracks: u64, notes_per_track: u64) -> Vec<u8> {
    let mut conductor = TrackBuilder::new();
    for i in 0..notes_per_track / 64 {
        conductor
            .at(i * 64 * 120)
            .tempo(400_000 + (i as u32 % 9) * 25_000);
    }
    let mut file = FileBuilder::new(1, 480).track(conductor);
    for t in 0..tracks {
        let channel = [0u8, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 14, 15, 0][t as usize % 16];
        let mut track = TrackBuilder::new();
        track.running_status(true);
        // Each note lasts 180 ticks and starts every 120: always two sounding.
        let mut offs: std::collections::VecDeque<(u64, u8)> = Default::default();
        for i in 0..notes_per_track {
            let at = i * 120;
            while let Some(&(end, key)) = offs.front() {
                if end > at {
                    break;
                }
                track.at(end).note_on(channel, key, 0);
                offs.pop_front();
            }
            let key = 40 + ((i * 7 + t * 3) % 48) as u8;
            track.at(at).note_on(channel, key, 64 + (i % 60) as u8);
            offs.push_back((at + 180, key));
        }
        for (end, key) in offs {
            track.at(end).note_on(channel, key, 0);
        }
        file = file.track(track);
    }
    file.build()
}
