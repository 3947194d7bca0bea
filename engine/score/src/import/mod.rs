//! Scores from where musicians keep them: MusicXML (`musicxml`, also compressed `.mxl`) and ABC
//! (`abc`), read into one structured [`Melody`] (notes with their spelling and written
//! lengths, tuplets, ties, grace notes, marks, bar lines with repeats and endings, navigation,
//! key, metre and tempo) that [`write`] turns into a readable score in our language. The score
//! keeps the structure (repeats stay repeats) and says in a header comment what was dropped;
//! it then goes through the normal stages, so `play tune.abc` is `play` of the imported score.

pub mod abc;
pub mod musicxml;

mod write;

pub use write::write;

use crate::theory::Frac;

/// Which kind of file `bytes` are, by their content (the name only where the content cannot
/// say: an ABC file need not start with `X:`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    MusicXml,
    /// A zip archive: compressed MusicXML (`.mxl`).
    Mxl,
    Abc,
}

/// The format of a file holding `bytes` and named `name`, or `None` when it is neither
/// MusicXML nor ABC.
pub fn sniff(bytes: &[u8], name: &str) -> Option<Format> {
    let lower = name.to_ascii_lowercase();
    // A zip archive: the only kind a score comes in is compressed MusicXML.
    if bytes.starts_with(b"PK\x03\x04") {
        return Some(Format::Mxl);
    }
    let head = &bytes[..bytes.len().min(4096)];
    // UTF-16 (with its byte-order mark) is MusicXML's, never ABC's.
    if head.starts_with(&[0xFF, 0xFE]) || head.starts_with(&[0xFE, 0xFF]) {
        let text = musicxml::text_of(&head[..head.len() & !1]).unwrap_or_default();
        return (text.contains("<score-partwise") || text.contains("<score-timewise"))
            .then_some(Format::MusicXml);
    }
    let text = String::from_utf8_lossy(head);
    let text = text.trim_start_matches('\u{feff}');
    if text.contains("<score-partwise") || text.contains("<score-timewise") {
        return Some(Format::MusicXml);
    }
    let trimmed = text.trim_start();
    if trimmed.starts_with("<?xml") && (lower.ends_with(".musicxml") || lower.ends_with(".xml")) {
        return Some(Format::MusicXml);
    }
    // ABC: a line that starts a tune (`X:`) or the file's own `%abc` marker; or the name.
    let abc_line = text.lines().any(|l| {
        let l = l.trim_end();
        l.starts_with("%abc")
            || (l.starts_with("X:") && l[2..].trim().chars().all(|c| c.is_ascii_digit()))
    });
    if abc_line || lower.ends_with(".abc") {
        return Some(Format::Abc);
    }
    None
}

/// A written pitch: letter (0 = C … 6 = B), alteration in semitones, octave (4: middle C's).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pitch {
    pub step: u8,
    pub alter: i8,
    pub octave: i32,
}

impl Pitch {
    /// The MIDI number.
    pub fn midi(self) -> i32 {
        (self.octave + 1) * 12
            + crate::theory::NATURAL_SEMITONES[self.step as usize % 7]
            + self.alter as i32
    }

    /// The pitch `semitones` higher, spelt with the same letter moved by the nearest number of
    /// steps (a transposing instrument's written part → what it sounds).
    pub fn transposed(self, chromatic: i32, diatonic: i32) -> Pitch {
        let index = self.octave * 7 + self.step as i32 + diatonic;
        let step = index.rem_euclid(7) as u8;
        let octave = index.div_euclid(7);
        let natural = (octave + 1) * 12 + crate::theory::NATURAL_SEMITONES[step as usize];
        let alter = (self.midi() + chromatic - natural).clamp(-2, 2) as i8;
        Pitch {
            step,
            alter,
            octave,
        }
    }
}

/// A note's marks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Marks {
    pub staccato: bool,
    pub staccatissimo: bool,
    pub tenuto: bool,
    pub accent: bool,
    pub fermata: bool,
    /// A trill, mordent or turn, played as the language plays them (its notes by the key).
    pub ornament: Option<Ornament>,
}

/// The ornaments the score language plays (docs/score-language.md §15).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ornament {
    Trill,
    /// Upper mordent (pralltriller): the note, the one above, the note.
    Prall,
    /// Lower mordent: the note, the one below, the note.
    Mordent,
    Turn,
}

impl Ornament {
    pub fn command(self) -> &'static str {
        match self {
            Ornament::Trill => "\\trill",
            Ornament::Prall => "\\prall",
            Ornament::Mordent => "\\mordent",
            Ornament::Turn => "\\turn",
        }
    }
}

/// One grace note before a note.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grace {
    pub pitch: Pitch,
    /// Written length in whole notes.
    pub length: Frac,
}

/// Where a jump sends the music, and the marks it looks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Nav {
    Segno,
    Coda,
    ToCoda,
    Fine,
    Dc,
    Ds,
    DcAlFine,
    DcAlCoda,
    DsAlFine,
    DsAlCoda,
}

impl Nav {
    pub fn command(self) -> &'static str {
        match self {
            Nav::Segno => "\\segno",
            Nav::Coda => "\\coda",
            Nav::ToCoda => "\\tocoda",
            Nav::Fine => "\\fine",
            Nav::Dc => "\\dc",
            Nav::Ds => "\\ds",
            Nav::DcAlFine => "\\dc-al-fine",
            Nav::DcAlCoda => "\\dc-al-coda",
            Nav::DsAlFine => "\\ds-al-fine",
            Nav::DsAlCoda => "\\ds-al-coda",
        }
    }

    pub fn is_jump(self) -> bool {
        !matches!(self, Nav::Segno | Nav::Coda | Nav::ToCoda | Nav::Fine)
    }
}

/// A bar line as the formats write it: what ends here and what starts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Bar {
    /// `:|`: go back to the repeat's start.
    pub repeat_end: bool,
    /// `|:`.
    pub repeat_start: bool,
    /// An ending (volta) starts here, with this number.
    pub ending: Option<u32>,
    /// `||` (or a bar with an ending's end).
    pub double: bool,
    /// `|]`.
    pub final_bar: bool,
}

/// Key modes, as the language names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Major,
    Minor,
    Dorian,
    Phrygian,
    Lydian,
    Mixolydian,
    Locrian,
}

impl Mode {
    /// How many fifths above the major key of the same signature the tonic lies.
    fn fifths_offset(self) -> i32 {
        match self {
            Mode::Major => 0,
            Mode::Minor => 3,
            Mode::Dorian => 2,
            Mode::Phrygian => 4,
            Mode::Lydian => -1,
            Mode::Mixolydian => 1,
            Mode::Locrian => 5,
        }
    }

    fn word(self) -> &'static str {
        match self {
            Mode::Major => "major",
            Mode::Minor => "minor",
            Mode::Dorian => "dorian",
            Mode::Phrygian => "phrygian",
            Mode::Lydian => "lydian",
            Mode::Mixolydian => "mixolydian",
            Mode::Locrian => "locrian",
        }
    }

    /// A mode from its name or a prefix of three letters or more (ABC writes `Dor`, `mix`;
    /// MusicXML `dorian`); `m` alone is minor.
    pub fn from_name(name: &str) -> Option<Mode> {
        let n = name.to_ascii_lowercase();
        if n.is_empty() {
            return Some(Mode::Major);
        }
        if n == "m" {
            return Some(Mode::Minor);
        }
        Some(match n.get(..3).unwrap_or(&n) {
            "maj" | "ion" => Mode::Major,
            "min" | "aeo" => Mode::Minor,
            "dor" => Mode::Dorian,
            "phr" => Mode::Phrygian,
            "lyd" => Mode::Lydian,
            "mix" => Mode::Mixolydian,
            "loc" => Mode::Locrian,
            _ => return None,
        })
    }
}

/// A key signature: fifths (−7 … 7, sharps positive) and mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Key {
    pub fifths: i32,
    pub mode: Mode,
}

impl Key {
    pub const C_MAJOR: Key = Key {
        fifths: 0,
        mode: Mode::Major,
    };

    /// The alteration the signature gives each letter C … B.
    pub fn alters(self) -> [i8; 7] {
        // Sharps in the order F C G D A E B, flats the other way.
        const ORDER: [usize; 7] = [3, 0, 4, 1, 5, 2, 6];
        let mut alters = [0i8; 7];
        let f = self.fifths.clamp(-7, 7);
        if f > 0 {
            for &s in &ORDER[..f as usize] {
                alters[s] = 1;
            }
        } else {
            for &s in ORDER.iter().rev().take((-f) as usize) {
                alters[s] = -1;
            }
        }
        alters
    }

    /// `\key g \major`, `\key d \dorian`.
    pub fn command(self) -> String {
        // The tonic on the line of fifths (C = 0): F C G D A E B, then with sharps, …
        let p = self.fifths.clamp(-7, 7) + self.mode.fifths_offset();
        let letter = "fcgdaeb".as_bytes()[(p + 1).rem_euclid(7) as usize] as char;
        let alter = (p + 1).div_euclid(7);
        let accidental = match alter {
            a if a >= 2 => "##",
            1 => "#",
            0 => "",
            -1 => "b",
            _ => "bb",
        };
        format!("\\key {letter}{accidental} \\{}", self.mode.word())
    }

    /// The front matter's spelling: `g major`.
    pub fn front_matter(self) -> String {
        let c = self.command();
        c.trim_start_matches("\\key ").replace('\\', "")
    }
}

/// A tempo: `per_minute` beats of `beat` (whole notes) a minute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tempo {
    pub beat: Frac,
    pub per_minute: f64,
}

/// One thing in the written order of the melody.
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// A note (`pitch` some) or a rest, `length` its written length in whole notes (a
    /// tuplet's factor not applied).
    Note {
        pitch: Option<Pitch>,
        length: Frac,
        /// Tied to the next note.
        tie: bool,
        marks: Marks,
        /// Grace notes before it, and whether they lean on it (appoggiatura) or are crushed
        /// (acciaccatura).
        grace: Vec<Grace>,
        appoggiatura: bool,
    },
    /// `actual` notes in the time of `normal`.
    TupletStart {
        actual: u32,
        normal: u32,
    },
    TupletEnd,
    SlurStart,
    SlurEnd,
    Bar(Bar),
    Time {
        beats: u32,
        unit: u32,
    },
    Key(Key),
    Tempo(Tempo),
    /// `\p`, `\mf` … (the word without the backslash).
    Dynamic(&'static str),
    /// `\<`, `\>`, `\!`.
    Hairpin(char),
    Breathe,
    Nav(Nav),
}

/// A melody read from a file, and what its reading left out.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Melody {
    pub title: Option<String>,
    pub composer: Option<String>,
    /// Where it came from, for the header: "tune X:3 of tunes.abc", "part P1 (Flute)".
    pub source: String,
    pub items: Vec<Item>,
    /// What was dropped, one line each ("12 × chord note(s) below the top note").
    pub dropped: Vec<String>,
    /// Problems with a place: "measure 12: …", "line 4, column 7: …".
    pub warnings: Vec<String>,
}

impl Melody {
    /// The notes' MIDI numbers (for `--transpose auto` and the range check).
    pub fn pitches(&self) -> impl Iterator<Item = i32> + '_ {
        self.items.iter().filter_map(|i| match i {
            Item::Note { pitch: Some(p), .. } => Some(p.midi()),
            _ => None,
        })
    }

    /// Every pitch moved by `semitones` (spelt anew in the nearest letters).
    pub fn transpose(&mut self, semitones: i32) {
        if semitones == 0 {
            return;
        }
        let diatonic = (semitones as f64 * 7.0 / 12.0).round() as i32;
        for item in &mut self.items {
            if let Item::Note { pitch, grace, .. } = item {
                if let Some(p) = pitch {
                    *p = p.transposed(semitones, diatonic);
                }
                for g in grace {
                    g.pitch = g.pitch.transposed(semitones, diatonic);
                }
            }
        }
    }
}

/// Counts of what was dropped, summed while reading and listed in the header.
#[derive(Debug, Default)]
pub(crate) struct Dropped {
    counts: Vec<(String, usize)>,
}

impl Dropped {
    pub(crate) fn add(&mut self, what: &str) {
        match self.counts.iter_mut().find(|(w, _)| w == what) {
            Some((_, n)) => *n += 1,
            None => self.counts.push((what.to_string(), 1)),
        }
    }

    pub(crate) fn lines(self) -> Vec<String> {
        self.counts
            .into_iter()
            .map(|(what, n)| format!("{n} × {what}"))
            .collect()
    }
}

/// An error that stops an import, with its place in the file's own terms.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ImportError {
    #[error("{0}")]
    MusicXml(String),
    #[error("line {line}, column {column}: {message}")]
    Abc {
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{0}")]
    Choice(String),
}

/// Which note of a chord the melody keeps (`--priority`, as for MIDI files): the top one by
/// default.
pub use servoscore_midi::Priority;

/// Whether `candidate`, written after `kept` in the same chord, is the note to keep instead.
pub(crate) fn chord_prefers(priority: Priority, kept: Pitch, candidate: Pitch) -> bool {
    match priority {
        Priority::Highest => candidate.midi() > kept.midi(),
        Priority::Lowest => candidate.midi() < kept.midi(),
        Priority::Last => true,
    }
}

/// What the header says of the chord notes a `priority` left out.
pub(crate) fn chord_dropped(priority: Priority) -> &'static str {
    match priority {
        Priority::Highest => "chord note(s) below the top note",
        Priority::Lowest => "chord note(s) above the bottom note",
        Priority::Last => "chord note(s) before the last one written",
    }
}

/// The most notes one import keeps (the compiler's own bound applies after).
pub const MAX_ITEMS: usize = 2_000_000;
