//! The instrument plugin kind: how a note becomes a press on the instrument.
//!
//! The engine compiles a score to timed notes, then asks the [`Instrument`] where to press for
//! each one ([`Instrument::press_target`]) and how long its movements take ([`Instrument::timing`]);
//! from those answers it writes the press/release keyframes. The instrument never sees times or
//! source positions: it answers questions about one note at a time, so the same trait can later
//! sit behind a C ABI with plain structs.
//!
//! Thread rule: the engine calls one instrument instance from one thread at a time; an instance
//! must be `Send` so that it can be created on one thread and used on another.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A set of articulation marks on one note, as bit flags (a plain `u32` so that it can cross a C
/// ABI unchanged). `Articulation::NORMAL` is the empty set.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Articulation(pub u32);

impl Articulation {
    /// No mark: the note is pressed for the score's gate fraction of its length.
    pub const NORMAL: Articulation = Articulation(0);
    /// `-.`: pressed for half the note's length.
    pub const STACCATO: Articulation = Articulation(1 << 0);
    /// `-!`: pressed for a quarter of the note's length.
    pub const STACCATISSIMO: Articulation = Articulation(1 << 1);
    /// `--`: pressed for the note's whole length (less the instrument's minimum lift).
    pub const TENUTO: Articulation = Articulation(1 << 2);
    /// `->`: louder (velocity + 20) and pressed firmer.
    pub const ACCENT: Articulation = Articulation(1 << 3);
    /// Reached from the previous note under a slur `( … )`, without lifting.
    pub const LEGATO: Articulation = Articulation(1 << 4);
    /// Reached from the previous note by an audible slide `~>`, without lifting.
    pub const SLIDE: Articulation = Articulation(1 << 5);

    const NAMES: [(Articulation, &'static str); 6] = [
        (Articulation::STACCATO, "staccato"),
        (Articulation::STACCATISSIMO, "staccatissimo"),
        (Articulation::TENUTO, "tenuto"),
        (Articulation::ACCENT, "accent"),
        (Articulation::LEGATO, "legato"),
        (Articulation::SLIDE, "slide"),
    ];

    /// Whether every mark of `other` is in `self`.
    pub fn contains(self, other: Articulation) -> bool {
        self.0 & other.0 == other.0 && other.0 != 0
    }

    /// `self` with the marks of `other` added.
    pub fn with(self, other: Articulation) -> Articulation {
        Articulation(self.0 | other.0)
    }

    /// The names of the marks, e.g. `["staccato", "accent"]`; empty for a normal note.
    pub fn names(self) -> Vec<&'static str> {
        Self::NAMES
            .iter()
            .filter(|(flag, _)| self.contains(*flag))
            .map(|(_, name)| *name)
            .collect()
    }
}

impl fmt::Display for Articulation {
    /// `normal`, or the marks joined with `+` (`staccato+accent`).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names = self.names();
        if names.is_empty() {
            f.write_str("normal")
        } else {
            f.write_str(&names.join("+"))
        }
    }
}

impl fmt::Debug for Articulation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Articulation({self})")
    }
}

/// One note, as the instrument is asked about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoteRequest {
    /// The sounding frequency in Hz (after tuning, transposition and cents offsets).
    pub hz: f64,
    /// The same pitch as a fractional MIDI number (69.0 = A4).
    pub midi: f64,
    /// 1..=127.
    pub velocity: u8,
    pub articulation: Articulation,
}

/// Where and how to press for one note, in the instrument's own coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressTarget {
    /// The press point along the instrument (for the otamatone: mm from the top of the stem).
    pub position_mm: f64,
    /// How far past first contact to press, in mm.
    pub depth_mm: f64,
}

/// How long the instrument's movements take; the keyframe stage times presses, lifts and slurs
/// from these. All in seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// The finger hovers over the next press point this long before it presses.
    pub approach_s: f64,
    /// The shortest time the finger must be off the instrument between two presses.
    pub min_lift_s: f64,
    /// The length of the quick slide that joins two notes under a slur.
    pub legato_glide_s: f64,
}

/// What kind of value an instrument command parameter takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ParamKind {
    /// A length in millimetres: `3mm` or a bare number.
    Millimetres,
    /// A time: `20ms`, `0.1s`.
    Seconds,
    /// A fraction written as a percentage: `80%`.
    Percent,
    /// A plain number.
    Number,
    /// A word such as `on`, `off`, `exp`.
    Word,
}

impl ParamKind {
    /// How a musician would write a value of this kind, for error messages.
    pub fn example(self) -> &'static str {
        match self {
            ParamKind::Millimetres => "a length like 3mm",
            ParamKind::Seconds => "a time like 20ms or 0.1s",
            ParamKind::Percent => "a percentage like 80%",
            ParamKind::Number => "a number",
            ParamKind::Word => "a word",
        }
    }
}

/// One parameter of an instrument command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamSpec {
    pub name: String,
    pub kind: ParamKind,
    /// Inclusive bounds, in the parameter's base unit (mm, s, fraction 0–1, number).
    pub min: f64,
    pub max: f64,
    /// For [`ParamKind::Word`]: the accepted words.
    pub words: Vec<String>,
    pub help: String,
}

/// An instrument command a score may use as `\name(key=value, …)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandSpec {
    pub name: String,
    pub params: Vec<ParamSpec>,
    pub help: String,
}

/// What an instrument says about itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstrumentInfo {
    pub name: String,
    pub description: String,
    /// The lowest and highest playable frequency in Hz, inclusive.
    pub min_hz: f64,
    pub max_hz: f64,
    /// The articulation marks it plays differently (names as in [`Articulation::names`]).
    pub articulations: Vec<String>,
    /// The instrument commands it accepts.
    pub commands: Vec<CommandSpec>,
    /// Where its calibration came from (a file path or "built-in nominal calibration").
    pub calibration_source: String,
    /// True when the calibration is a model, not a measurement of this instrument.
    pub calibration_nominal: bool,
}

/// A parameter value written in a score, with the unit the musician wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ArgValue {
    /// A number, converted to the base unit: mm for `mm`, seconds for `ms`/`s`, a fraction for
    /// `%`, cents for `c`, Hz for `Hz`. `unit` is the suffix as written (`""` if none).
    Number { value: f64, unit: String },
    /// A note-value fraction such as `1/16` (of a whole note).
    Fraction { num: u32, den: u32 },
    /// A bare word.
    Word(String),
}

impl fmt::Display for ArgValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ArgValue::Number { value, unit } => match unit.as_str() {
                "ms" => write!(f, "{}ms", value * 1000.0),
                "%" => write!(f, "{}%", value * 100.0),
                _ => write!(f, "{value}{unit}"),
            },
            ArgValue::Fraction { num, den } => write!(f, "{num}/{den}"),
            ArgValue::Word(w) => f.write_str(w),
        }
    }
}

/// One `key=value` of an instrument command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandArg {
    pub key: String,
    pub value: ArgValue,
}

/// An instrument command from the score, already checked against the instrument's
/// [`CommandSpec`] by the engine (known name, known keys, right kinds, in bounds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstrumentCommand {
    pub name: String,
    pub args: Vec<CommandArg>,
}

impl InstrumentCommand {
    /// The numeric value of argument `key`, in its base unit.
    pub fn number(&self, key: &str) -> Option<f64> {
        self.args
            .iter()
            .find(|a| a.key == key)
            .and_then(|a| match a.value {
                ArgValue::Number { value, .. } => Some(value),
                _ => None,
            })
    }

    /// The word value of argument `key`.
    pub fn word(&self, key: &str) -> Option<&str> {
        self.args
            .iter()
            .find(|a| a.key == key)
            .and_then(|a| match &a.value {
                ArgValue::Word(w) => Some(w.as_str()),
                _ => None,
            })
    }
}

/// Why an instrument refused a request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InstrumentError {
    /// The pitch lies outside what the instrument (as calibrated) can play.
    #[error("{hz:.2} Hz is outside the playable range {min_hz:.2}–{max_hz:.2} Hz")]
    OutOfRange { hz: f64, min_hz: f64, max_hz: f64 },
    /// The instrument has no such command.
    #[error("the instrument has no command \\{name}")]
    UnknownCommand { name: String },
    /// A command argument the instrument cannot use.
    #[error("\\{command}: {message}")]
    BadArgument { command: String, message: String },
    /// Anything else, in the instrument's words.
    #[error("{0}")]
    Other(String),
}

/// An instrument plugin: maps notes to press targets through its calibration.
///
/// Thread rule for every method: called from one thread at a time, never concurrently.
pub trait Instrument: Send {
    /// What the instrument is and can do. `[any]`, cheap, may be called often.
    fn describe(&self) -> InstrumentInfo;

    /// Where and how to press for `note`. `[compile]`
    ///
    /// Returns [`InstrumentError::OutOfRange`] for a pitch outside the calibrated range.
    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError>;

    /// The pitch in Hz the instrument is expected to sound when pressed at `position_mm`, or
    /// `None` if no note sounds there. `[any]`
    fn pitch_at(&self, position_mm: f64) -> Option<f64>;

    /// How long the instrument's movements take, given the commands applied so far. `[compile]`
    fn timing(&self) -> Timing;

    /// Apply an instrument command from the score; it affects the notes after it. `[compile]`
    fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError>;
}
