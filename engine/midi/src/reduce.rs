//! Polyphony → one melody, as a monophonic instrument must play it.
//!
//! First the melody's part is chosen (a part is one channel of one track). Drums (channel 10)
//! are left out unless asked for. Each part is scored on what the research notes found to
//! tell a melody from an accompaniment:
//!
//! * its track's name: `melody`, `lead`, `vocal`, `voice`, `solo`, `tune`, `theme` count for
//!   it (+3); `bass`, `drum`, `chord`, `pad`, `accomp`, `rhythm`, `harmony`, `string` against
//!   it (−2);
//! * its mean pitch: +1 per octave above middle C (melodies lie above their accompaniment);
//! * how much of its sounding time has more than one note: −3 × that fraction;
//! * its note count: +1 per factor of ten;
//! * a General MIDI bass program (33–40): −1.
//!
//! The best part is the melody; `--track` and `--channel` override the choice (`--track` alone
//! takes all that track's channels together, `--channel` alone that channel in every track).
//!
//! Then a skyline: at each onset the chosen note (by [`Priority`]: the highest, the lowest, or
//! for `last` the highest of the newest notes) takes over from the note sounding, which is cut
//! there. With `highest`, a new note lower than the one sounding does not interrupt it and is
//! dropped (and the other way round with `lowest`); with `last` every onset takes over. What is
//! lost is counted: `dropped` notes are not played at all, `shortened` ones are cut.

use crate::song::{BendPoint, Note, Song};
use crate::{MidiError, Warning, WarningKind};

/// Which of several notes a monophonic instrument plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Priority {
    /// The highest note: the usual melody on top.
    #[default]
    Highest,
    /// The lowest note: a bass line.
    Lowest,
    /// The newest note, whatever its pitch.
    Last,
}

/// How to move the melody's pitch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Transpose {
    #[default]
    None,
    /// By whole octaves, as few as possible (upward on a tie), into the range.
    Auto,
    Semitones(i32),
}

/// How to reduce a song.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReduceOptions {
    /// The track, counting from 1.
    pub track: Option<usize>,
    /// The channel, 1–16.
    pub channel: Option<u8>,
    /// Let channel 10 be chosen without naming it.
    pub include_drums: bool,
    pub priority: Priority,
    pub transpose: Transpose,
    /// The instrument's range as fractional MIDI numbers (low, high), for `Transpose::Auto`
    /// and for reporting notes that do not fit.
    pub range: Option<(f64, f64)>,
}

/// One channel of one track, with what the choice looks at.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// 0-based track index.
    pub track: usize,
    /// 0-based channel.
    pub channel: u8,
    pub name: Option<String>,
    pub program: Option<u8>,
    pub notes: usize,
    pub mean_key: f64,
    /// The fraction of its sounding time during which more than one note sounds.
    pub polyphony: f64,
    /// The melody score (see the module documentation); higher is more melody-like.
    pub score: f64,
}

impl Part {
    pub fn is_drums(&self) -> bool {
        self.channel == 9
    }
}

/// A note of the melody.
#[derive(Debug, Clone, PartialEq)]
pub struct MelodyNote {
    /// MIDI key after transposition.
    pub key: i32,
    pub velocity: u8,
    pub start: u64,
    pub end: u64,
    /// As [`Note::bend`], cut with the note.
    pub bend: Vec<BendPoint>,
    pub track: usize,
    pub channel: u8,
}

/// The reduced melody and what it cost.
#[derive(Debug, Clone)]
pub struct Melody {
    /// In time order, never overlapping.
    pub notes: Vec<MelodyNote>,
    /// Every part with notes, best first.
    pub parts: Vec<Part>,
    /// The (track, channel) pairs the melody was taken from.
    pub chosen: Vec<(usize, u8)>,
    /// How many notes the chosen parts had.
    pub source_notes: usize,
    /// Notes not played at all.
    pub dropped: usize,
    /// Notes cut short by a later one.
    pub shortened: usize,
    pub transposed_by: i32,
    pub warnings: Vec<Warning>,
}

const MELODY_WORDS: [&str; 7] = ["melod", "lead", "vocal", "voice", "solo", "tune", "theme"];
const ACCOMPANIMENT_WORDS: [&str; 9] = [
    "bass", "drum", "chord", "pad", "accomp", "rhythm", "harmon", "string", "perc",
];

/// The parts of `song` with notes, best melody first.
///
/// One pass over the notes (in order of start, so each part's notes come in order too): per
/// part its count, key sum and a sweep of its sounding time.
pub fn parts(song: &Song) -> Vec<Part> {
    let tracks = song
        .notes
        .iter()
        .map(|n| n.track as usize + 1)
        .max()
        .unwrap_or(0)
        .max(song.tracks.len());
    let mut sweeps: Vec<Option<Sweep>> = (0..tracks * 16).map(|_| None).collect();
    for n in &song.notes {
        sweeps[n.track as usize * 16 + n.channel as usize]
            .get_or_insert_with(Sweep::default)
            .add(n);
    }
    let mut parts: Vec<Part> = sweeps
        .into_iter()
        .enumerate()
        .filter_map(|(i, sweep)| sweep.map(|s| (i / 16, (i % 16) as u8, s)))
        .map(|(track, channel, sweep)| {
            let count = sweep.count;
            let key_sum = sweep.key_sum;
            let polyphony = sweep.finish();
            let name = song.track_name(track).map(str::to_string);
            let program = song
                .tracks
                .get(track)
                .and_then(|t| t.programs[channel as usize]);
            let mean_key = key_sum as f64 / count as f64;
            let lower = name.as_deref().unwrap_or("").to_lowercase();
            let mut score = (mean_key - 60.0) / 12.0 - 3.0 * polyphony + (count as f64).log10();
            if MELODY_WORDS.iter().any(|w| lower.contains(w)) {
                score += 3.0;
            }
            if ACCOMPANIMENT_WORDS.iter().any(|w| lower.contains(w)) {
                score -= 2.0;
            }
            if program.is_some_and(|p| (32..40).contains(&p)) {
                score -= 1.0;
            }
            Part {
                track,
                channel,
                name,
                program,
                notes: count,
                mean_key,
                polyphony,
                score,
            }
        })
        .collect();
    parts.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then((a.track, a.channel).cmp(&(b.track, b.channel)))
    });
    parts
}

/// One part's notes swept in order of start: how long something sounds, and how long more
/// than one note does (ends before starts at one tick: touching notes do not overlap).
#[derive(Default)]
struct Sweep {
    /// The ends of the notes sounding, latest first (a part seldom has more than a few).
    ends: Vec<u64>,
    last: u64,
    sounding: u64,
    poly: u64,
    count: usize,
    key_sum: u64,
}

impl Sweep {
    fn add(&mut self, n: &Note) {
        self.count += 1;
        self.key_sum += u64::from(n.key);
        while let Some(&end) = self.ends.last()
            && end <= n.start
        {
            self.advance(end);
            self.ends.pop();
        }
        self.advance(n.start);
        let at = self.ends.partition_point(|&e| e > n.end);
        self.ends.insert(at, n.end);
    }

    /// Time passes to `tick` with the notes in `ends` sounding.
    fn advance(&mut self, tick: u64) {
        let span = tick.saturating_sub(self.last);
        let depth = self.ends.len();
        if depth >= 1 {
            self.sounding += span;
        }
        if depth >= 2 {
            self.poly += span;
        }
        self.last = self.last.max(tick);
    }

    /// The fraction of the time with at least one note sounding that has more than one.
    fn finish(mut self) -> f64 {
        while let Some(&end) = self.ends.last() {
            self.advance(end);
            self.ends.pop();
        }
        if self.sounding == 0 {
            0.0
        } else {
            self.poly as f64 / self.sounding as f64
        }
    }
}

/// The fraction of the time with at least one note sounding that has more than one (`notes`
/// in order of start).
#[cfg(test)]
fn polyphony(notes: &[&Note]) -> f64 {
    let mut sweep = Sweep::default();
    for n in notes {
        sweep.add(n);
    }
    sweep.finish()
}

/// Chooses the melody of `song` and reduces it to one note at a time.
pub fn reduce(song: &Song, options: &ReduceOptions) -> Result<Melody, MidiError> {
    if let Some(t) = options.track
        && (t == 0 || t > song.tracks.len())
    {
        return Err(MidiError::NoSuchTrack {
            requested: t,
            count: song.tracks.len(),
        });
    }
    if let Some(c) = options.channel
        && !(1..=16).contains(&c)
    {
        return Err(MidiError::NoSuchChannel(c));
    }
    let all = parts(song);
    let wanted_track = options.track.map(|t| t - 1);
    let wanted_channel = options.channel.map(|c| c - 1);
    let selectable: Vec<&Part> = all
        .iter()
        .filter(|p| wanted_track.is_none_or(|t| p.track == t))
        .filter(|p| wanted_channel.is_none_or(|c| p.channel == c))
        .filter(|p| !p.is_drums() || options.include_drums || wanted_channel == Some(9))
        .collect();
    let chosen: Vec<(usize, u8)> = if options.track.is_some() || options.channel.is_some() {
        selectable.iter().map(|p| (p.track, p.channel)).collect()
    } else {
        selectable
            .first()
            .map(|p| vec![(p.track, p.channel)])
            .unwrap_or_default()
    };
    if chosen.is_empty() {
        let listing: Vec<String> = all.iter().map(describe_part).collect();
        let what = match (options.track, options.channel) {
            (Some(t), Some(c)) => format!("track {t} has no notes on channel {c}"),
            (Some(t), None) => format!("track {t} has no notes (outside channel 10)"),
            (None, Some(c)) => format!("no track has notes on channel {c}"),
            (None, None) => "the file has no notes outside channel 10 (drums)".to_string(),
        };
        let hint = if listing.is_empty() {
            // A damaged file: say what the reader found (the file cut short, a track that
            // could not be read) rather than only that there are no notes.
            let damage = song
                .warnings
                .iter()
                .find(|w| w.message.contains("cut short"))
                .or_else(|| {
                    song.warnings.iter().find(|w| {
                        matches!(
                            w.kind,
                            WarningKind::TrackLength
                                | WarningKind::Unreadable
                                | WarningKind::EventLength
                                | WarningKind::Salvaged
                        )
                    })
                });
            match damage {
                Some(w) => format!("it holds no notes at all; the file is damaged ({w})"),
                None => "it holds no notes at all".to_string(),
            }
        } else {
            format!(
                "parts with notes: {}; choose one with --track N --channel N",
                listing.join("; ")
            )
        };
        return Err(MidiError::NothingToPlay(format!("{what}; {hint}")));
    }
    let mut wanted = vec![false; (song.tracks.len() + 1) * 16];
    for &(t, c) in &chosen {
        if let Some(w) = wanted.get_mut(t * 16 + c as usize) {
            *w = true;
        }
    }
    let source: Vec<&Note> = song
        .notes
        .iter()
        .filter(|n| {
            wanted
                .get(n.track as usize * 16 + n.channel as usize)
                .copied()
                .unwrap_or(false)
        })
        .collect();
    let source_notes = source.len();
    let (mut notes, dropped, shortened) = skyline(&source, options.priority);

    let mut warnings = Vec::new();
    let transposed_by = match options.transpose {
        Transpose::None => 0,
        Transpose::Semitones(n) => n,
        Transpose::Auto => options
            .range
            .map_or(0, |(lo, hi)| octave_shift(&notes, lo, hi)),
    };
    if transposed_by != 0 {
        for n in &mut notes {
            n.key += transposed_by;
        }
    }
    let before = notes.len();
    notes.retain(|n| (0..=127).contains(&n.key));
    let off_midi = before - notes.len();
    if off_midi > 0 {
        warnings.push(Warning::new(
            WarningKind::OutOfRange,
            format!("{off_midi} note(s) moved outside MIDI's 0–127 by the transposition; dropped"),
        ));
    }
    if let Some((lo, hi)) = options.range {
        let mut listed = 0;
        let mut more = 0;
        for n in &notes {
            let (low, high) = pitch_extent(n);
            if low >= lo - 1e-9 && high <= hi + 1e-9 {
                continue;
            }
            if listed == 20 {
                more += 1;
                continue;
            }
            listed += 1;
            let pitch = if low < lo { low } else { high };
            let mut w = Warning::new(
                WarningKind::OutOfRange,
                format!(
                    "{} is outside the instrument's range {} to {}{}",
                    crate::pitch_name(pitch),
                    crate::pitch_name(lo),
                    crate::pitch_name(hi),
                    if transposed_by != 0 {
                        format!(" even after transposing by {transposed_by:+} semitones")
                    } else {
                        " (--transpose auto moves the melody by octaves)".to_string()
                    }
                ),
            )
            .track(n.track)
            .tick(n.start);
            w.time_s = Some(song.tempo.seconds(n.start));
            warnings.push(w);
        }
        if more > 0 {
            warnings.push(Warning::new(
                WarningKind::OutOfRange,
                format!("and {more} more notes outside the instrument's range"),
            ));
        }
    }
    Ok(Melody {
        notes,
        parts: all,
        chosen,
        source_notes,
        dropped: dropped + off_midi,
        shortened,
        transposed_by,
        warnings,
    })
}

/// `track 2 "Lead" channel 1: 120 notes, mean E5, 3 % polyphonic`.
pub fn describe_part(p: &Part) -> String {
    format!(
        "track {}{} channel {}{}: {} notes, mean {}, {:.0} % polyphonic",
        p.track + 1,
        p.name
            .as_deref()
            .map(|n| format!(" \"{n}\""))
            .unwrap_or_default(),
        p.channel + 1,
        if p.is_drums() { " (drums)" } else { "" },
        p.notes,
        crate::pitch_name(p.mean_key.round()),
        p.polyphony * 100.0
    )
}

/// The lowest and highest pitch a note sounds, bends included.
fn pitch_extent(n: &MelodyNote) -> (f64, f64) {
    let key = f64::from(n.key);
    n.bend.iter().fold((key, key), |(lo, hi), b| {
        (lo.min(key + b.semitones), hi.max(key + b.semitones))
    })
}

/// Whole octaves (in semitones) that bring every note into `lo..=hi`: as few as possible,
/// upward on a tie; if none does, the shift that leaves the fewest notes outside.
fn octave_shift(notes: &[MelodyNote], lo: f64, hi: f64) -> i32 {
    if notes.is_empty() {
        return 0;
    }
    let outside = |shift: f64| {
        notes
            .iter()
            .filter(|n| {
                let (a, b) = pitch_extent(n);
                a + shift < lo - 1e-9 || b + shift > hi + 1e-9
            })
            .count()
    };
    let mut best = (usize::MAX, 0i32);
    for k in 0..=10 {
        for octaves in [k, -k] {
            let miss = outside(12.0 * f64::from(octaves));
            if miss == 0 {
                return 12 * octaves;
            }
            if miss < best.0 {
                best = (miss, 12 * octaves);
            }
        }
    }
    best.1
}

/// The skyline of `notes` (sorted by start) under `priority`: (melody, dropped, shortened).
fn skyline(notes: &[&Note], priority: Priority) -> (Vec<MelodyNote>, usize, usize) {
    let mut out: Vec<MelodyNote> = Vec::new();
    let (mut dropped, mut shortened) = (0usize, 0usize);
    let mut i = 0;
    while i < notes.len() {
        let start = notes[i].start;
        let mut j = i;
        while j < notes.len() && notes[j].start == start {
            j += 1;
        }
        let group = &notes[i..j];
        // The highest (lowest) key; of identical keys starting together (a unison of two
        // voices) the longer note, then the first (track, channel).
        let mut pick = group[0];
        for &n in &group[1..] {
            let better_key = match priority {
                Priority::Lowest => n.key < pick.key,
                Priority::Highest | Priority::Last => n.key > pick.key,
            };
            if better_key || (n.key == pick.key && n.end > pick.end) {
                pick = n;
            }
        }
        dropped += group.len() - 1;
        i = j;
        if let Some(cur) = out.last_mut()
            && cur.end > start
        {
            let takes_over = match priority {
                Priority::Highest => i32::from(pick.key) >= cur.key,
                Priority::Lowest => i32::from(pick.key) <= cur.key,
                Priority::Last => true,
            };
            if !takes_over {
                dropped += 1;
                continue;
            }
            cur.end = start;
            cur.bend.retain(|b| b.tick < start);
            shortened += 1;
        }
        out.push(MelodyNote {
            key: i32::from(pick.key),
            velocity: pick.velocity,
            start: pick.start,
            end: pick.end,
            bend: pick.bend.to_vec(),
            track: pick.track as usize,
            channel: pick.channel,
        });
    }
    (out, dropped, shortened)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn note(key: u8, start: u64, end: u64) -> Note {
        Note {
            track: 0,
            channel: 0,
            key,
            velocity: 64,
            start,
            end,
            bend: Default::default(),
        }
    }

    fn keys_and_spans(m: &[MelodyNote]) -> Vec<(i32, u64, u64)> {
        m.iter().map(|n| (n.key, n.start, n.end)).collect()
    }

    #[test]
    fn skyline_priorities() {
        // A chord C-E-G at 0 held to 100, a low A at 50 to 150, a high C at 120 to 200.
        let notes = [
            note(60, 0, 100),
            note(64, 0, 100),
            note(67, 0, 100),
            note(57, 50, 150),
            note(72, 120, 200),
        ];
        let refs: Vec<&Note> = notes.iter().collect();
        let (m, dropped, shortened) = skyline(&refs, Priority::Highest);
        assert_eq!(keys_and_spans(&m), vec![(67, 0, 100), (72, 120, 200)]);
        assert_eq!((dropped, shortened), (3, 0));

        let (m, dropped, shortened) = skyline(&refs, Priority::Lowest);
        assert_eq!(keys_and_spans(&m), vec![(60, 0, 50), (57, 50, 150)]);
        assert_eq!((dropped, shortened), (3, 1));

        let (m, dropped, shortened) = skyline(&refs, Priority::Last);
        assert_eq!(
            keys_and_spans(&m),
            vec![(67, 0, 50), (57, 50, 120), (72, 120, 200)]
        );
        assert_eq!((dropped, shortened), (2, 2));
    }

    #[test]
    fn polyphony_counts_overlap_not_touching() {
        let a = note(60, 0, 100);
        let b = note(62, 100, 200);
        let c = note(64, 150, 250);
        assert_eq!(polyphony(&[&a, &b]), 0.0);
        assert!((polyphony(&[&a, &b, &c]) - 50.0 / 250.0).abs() < 1e-12);
    }

    #[test]
    fn octave_shift_prefers_few_octaves_upward() {
        let m = |key| MelodyNote {
            key,
            velocity: 1,
            start: 0,
            end: 1,
            bend: Vec::new(),
            track: 0,
            channel: 0,
        };
        assert_eq!(octave_shift(&[m(40), m(50)], 50.0, 86.0), 12);
        assert_eq!(octave_shift(&[m(60)], 50.0, 86.0), 0);
        assert_eq!(octave_shift(&[m(100)], 50.0, 86.0), -24);
        // Wider than the range: the shift that leaves the fewest notes outside.
        assert_eq!(octave_shift(&[m(30), m(80)], 50.0, 86.0), 0);
    }
}
