//! The typed syntax tree of a score: what the musician wrote, with spans, before any meaning
//! (time, pitch in Hz, repeats) is given to it.

use crate::diagnostic::Span;

/// A parsed score file.
#[derive(Debug, Clone, Default)]
pub struct Score {
    /// The raw TOML between the `+++` lines and where it starts in the file.
    pub front_matter: Option<FrontMatterText>,
    pub items: Vec<Item>,
}

#[derive(Debug, Clone)]
pub struct FrontMatterText {
    pub text: String,
    /// Byte offset of `text` in the file.
    pub offset: usize,
}

/// One element of the music with its span.
#[derive(Debug, Clone)]
pub struct Item {
    pub kind: ItemKind,
    pub span: Span,
}

#[derive(Debug, Clone)]
pub enum ItemKind {
    Note(Note),
    Rest(Rest),
    /// `o4`
    Octave(i32),
    Bar(BarKind),
    /// `\tempo 4=100`
    Tempo(TempoMark),
    /// `\time 6/8`
    Time(Meter),
    /// `\key g \major`
    Key(KeyMark),
    /// `\accel 4=140 2` / `\rit 4=80 2`
    Ramp {
        accelerando: bool,
        target: TempoMark,
        bars: f64,
    },
    /// `\vel 90`
    Velocity(u8),
    /// `\gate 90%` (as a fraction)
    Gate(f64),
    /// `\vib 30c 5.5Hz`, `\vib(…)`, `\vib off` (`None`)
    Vibrato(Option<VibratoSpec>),
    /// `\slide 1/16 exp`
    SlideDefault(SlideSpec),
    /// `\partial 4`
    Partial(NoteValue),
    /// A standalone dynamic `\mf`: sets the velocity of the notes that follow.
    Dynamic(Dynamic),
    /// A standalone hairpin `\<`, `\>`, `\!`.
    Hairpin(Hairpin),
    /// `~>` between two notes.
    Slide(SlideSpec),
    /// A standalone `~` between two notes.
    Tie,
    SlurOpen,
    SlurClose,
    /// `\tuplet 3/2 { … }`: `num` notes in the time of `den`.
    Tuplet {
        num: u32,
        den: u32,
        body: Vec<Item>,
    },
    /// `\repeat 3 { … }`
    Repeat {
        count: u32,
        body: Vec<Item>,
    },
    /// `\transpose +2 \riff` or `\transpose -3 { … }`
    Transpose {
        semitones: i32,
        body: Vec<Item>,
    },
    /// `riff = { … }`
    Define {
        name: String,
        name_span: Span,
        body: Vec<Item>,
    },
    /// `\riff`
    Reference(String),
    /// `{ … }` on its own: grouping only.
    Block(Vec<Item>),
    /// `\name(key=value, …)`
    InstrumentCommand(CommandCall),
    /// `\segno`, `\coda`, `\fine`, `\dc-al-coda` …
    Navigation(Navigation),
    /// `<c e g>4`: one note per pitch, each with the chord's length and marks.
    Chord(Vec<Note>),
    /// `\breathe`
    Breathe,
    /// `\grace d16`, `\acciaccatura { d16 e }`, `\appoggiatura d8`: notes only.
    Grace {
        kind: GraceKind,
        notes: Vec<Item>,
    },
}

/// How grace notes take their time from the note after them (the principal note).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GraceKind {
    /// `\grace`: as `\acciaccatura`.
    Grace,
    /// `\acciaccatura`: quick, at their written lengths, at most half the principal note.
    Acciaccatura,
    /// `\appoggiatura`: half the principal note (two thirds of a dotted one).
    Appoggiatura,
}

/// A navigation mark: where a D.C. or D.S. goes back to, where its return ends or leaves
/// for the coda, and the jump itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Navigation {
    /// `\segno`: where `\ds` goes back to.
    Segno,
    /// `\tocoda`: on the return, leave here for the `\coda`.
    ToCoda,
    /// `\coda`: where the coda starts.
    Coda,
    /// `\fine`: on the return, the piece ends here.
    Fine,
    /// `\dc`, `\ds` and their `al fine` / `al coda` forms.
    Jump { to: JumpTo, until: JumpUntil },
}

/// Where a jump goes back to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JumpTo {
    /// Da capo: the start.
    Start,
    /// Dal segno: the `\segno`.
    Segno,
}

/// How far the return after a jump plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JumpUntil {
    /// `\dc`, `\ds`: to the `\fine` if there is one, else to the jump.
    Plain,
    /// `\dc-al-fine`, `\ds-al-fine`: to the `\fine`, which must be there.
    Fine,
    /// `\dc-al-coda`, `\ds-al-coda`: to the `\tocoda`, then the `\coda` to the end.
    Coda,
}

impl Navigation {
    /// Every mark with the way it is written: the one table for both directions.
    const WRITTEN: [(Navigation, &'static str); 10] = {
        use JumpTo::*;
        use JumpUntil::*;
        const fn jump(to: JumpTo, until: JumpUntil) -> Navigation {
            Navigation::Jump { to, until }
        }
        [
            (Navigation::Segno, "\\segno"),
            (Navigation::ToCoda, "\\tocoda"),
            (Navigation::Coda, "\\coda"),
            (Navigation::Fine, "\\fine"),
            (jump(Start, Plain), "\\dc"),
            (jump(Segno, Plain), "\\ds"),
            (jump(Start, Fine), "\\dc-al-fine"),
            (jump(Segno, Fine), "\\ds-al-fine"),
            (jump(Start, Coda), "\\dc-al-coda"),
            (jump(Segno, Coda), "\\ds-al-coda"),
        ]
    };

    /// The mark as it is written.
    pub fn written(self) -> &'static str {
        Self::WRITTEN
            .iter()
            .find(|(mark, _)| *mark == self)
            .map_or("", |(_, text)| text)
    }

    /// The mark written as `text` (one of the forms of the `navigation` rule).
    pub fn from_written(text: &str) -> Option<Navigation> {
        Self::WRITTEN
            .iter()
            .find(|(_, written)| *written == text)
            .map(|(mark, _)| *mark)
    }
}

/// A note as written: `c#'4.+15c-.\mf`.
#[derive(Debug, Clone)]
pub struct Note {
    /// 0 = C … 6 = B.
    pub letter: u8,
    /// Explicit accidental in semitones (`n` = `Some(0)`); `None` = take the key signature.
    pub accidental: Option<i32>,
    /// `'` = +1, `,` = −1 per mark.
    pub octave_shift: i32,
    pub length: Option<Length>,
    /// `+15c`
    pub cents: f64,
    pub marks: Vec<NoteMark>,
}

#[derive(Debug, Clone)]
pub struct NoteMark {
    pub kind: NoteMarkKind,
    pub span: Span,
}

#[derive(Debug, Clone)]
pub enum NoteMarkKind {
    Staccato,
    Staccatissimo,
    Tenuto,
    Accent,
    Dynamic(Dynamic),
    Hairpin(Hairpin),
    Vibrato(Option<VibratoSpec>),
    /// `~>` written onto the note: slide from this note into the next.
    Slide(SlideSpec),
    /// `~` written onto the note: tie into the next.
    Tie,
    /// `\fermata`: hold the note longer.
    Fermata(Fermata),
    /// `\trill`, `\prall`, `\mordent`, `\turn`: played as notes.
    Ornament(Ornament),
}

/// An ornament written onto a note, realised as notes of the `[defaults] ornament` value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ornament {
    pub kind: OrnamentKind,
    /// The auxiliary note's accidental in semitones (`\trill(#)`); `None`: the key's. A turn's
    /// applies to its upper note.
    pub accidental: Option<i32>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OrnamentKind {
    /// `\trill`: the note and the one above it by the key, alternating, ending on the note.
    Trill,
    /// `\prall` (upper mordent): the note, the one above, the note.
    Prall,
    /// `\mordent` (lower mordent): the note, the one below, the note.
    Mordent,
    /// `\turn`: the one above, the note, the one below, the note.
    Turn,
}

/// How long a fermata holds its note or rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fermata {
    /// `\fermata(3x)`: this many times its written length (`\fermata` alone: 2).
    Factor(f64),
    /// `\fermata(1.5s)`: this long in all.
    Seconds(f64),
}

impl Fermata {
    /// What `\fermata` without an argument does: twice the written length.
    pub const DEFAULT: Fermata = Fermata::Factor(2.0);

    /// The held length of a note or rest written `seconds` long.
    pub fn hold(self, seconds: f64) -> f64 {
        match self {
            Fermata::Factor(f) => seconds * f,
            Fermata::Seconds(s) => s,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Rest {
    pub length: Option<Length>,
    pub fermata: Option<Fermata>,
}

/// A duration as written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Length {
    Value(NoteValue),
    /// `250ms`, `1.5s`, in seconds.
    Seconds(f64),
}

/// `4.` = quarter with one dot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NoteValue {
    /// 1, 2, 4, … 64
    pub denominator: u32,
    pub dots: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TempoMark {
    pub beat: NoteValue,
    pub per_minute: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Meter {
    pub beats: u32,
    pub unit: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Major,
    Minor,
    Ionian,
    Dorian,
    Phrygian,
    Lydian,
    Mixolydian,
    Aeolian,
    Locrian,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeyMark {
    /// 0 = C … 6 = B.
    pub letter: u8,
    pub accidental: i32,
    pub mode: Mode,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dynamic {
    Ppp,
    Pp,
    P,
    Mp,
    Mf,
    F,
    Ff,
    Fff,
    /// `\sfz`: this note only, loud; the level after it is the one before.
    Sfz,
    /// `\fp`: this note forte, then piano from the next note on.
    Fp,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hairpin {
    Crescendo,
    Decrescendo,
    /// `\!`: end a hairpin without a new dynamic.
    End,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VibratoSpec {
    pub depth_cents: f64,
    pub rate_hz: f64,
    pub delay_s: f64,
}

/// `~>[80ms, start=50%, curve=exp]`; each part is optional.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlideSpec {
    pub time: Option<SlideTime>,
    /// Where in the first note the slide starts, as a fraction of that note.
    pub start: Option<f64>,
    pub curve: Option<SlideCurve>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SlideTime {
    /// A fraction of a whole note at the current tempo (`1/16`).
    Fraction {
        num: u32,
        den: u32,
    },
    Seconds(f64),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(test, derive(serde::Serialize))]
#[cfg_attr(test, serde(rename_all = "lowercase"))]
pub enum SlideCurve {
    /// Constant speed in pitch (cents per second).
    Linear,
    /// Fast first, then settling into the target, like an analogue portamento.
    Exp,
}

/// The bar lines, including repeat signs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BarKind {
    /// `|`
    Single,
    /// `||`: a section end; also ends the last volta ending.
    Double,
    /// `|]`
    Final,
    /// `|:`
    RepeatStart,
    /// `:|` optionally followed by the number of the next ending (`:|2`).
    RepeatEnd(Option<u32>),
    /// `:|:`
    RepeatEndStart,
    /// `|1`: the start of ending 1.
    Ending(u32),
}

/// `\name(key=value, …)` as written.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandCall {
    pub name: String,
    pub args: Vec<Arg>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Arg {
    pub key: Option<String>,
    pub value: ArgValue,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum ArgValue {
    /// A number with its unit suffix as written (`""` when none).
    Quantity {
        value: f64,
        unit: String,
    },
    Fraction {
        num: u32,
        den: u32,
    },
    Word(String),
}
