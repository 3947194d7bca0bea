//! # A toy xylophone: an example external servoscore instrument plugin
//!
//! This crate is the starting point for writing your own instrument: it implements the SDK's
//! [`Instrument`] trait (what the engine asks an instrument) and
//! [`InstrumentPlugin`] (how the engine builds one from its rig configuration), and exports it as
//! a dynamic library in one line with [`export_plugin!`](servoscore_plugin_sdk::export_plugin).
//! Build it with `cargo build` (it is a default member of the workspace) and name it in a rig
//! file (`rigs/xylophone.toml`: `plugin = "xylophone"`); see this folder's `README.md`.
//!
//! ## The instrument
//!
//! A row of `bars` chromatic bars, the lowest tuned to `lowest` (equal temperament, A4 = 440 Hz),
//! their centres `bar_pitch_mm` apart. One mallet on a carriage runs along the row and strikes a
//! bar from above: unlike the otamatone, which sounds only while pressed and can slide between
//! notes, a bar rings after the strike whatever the mallet does, and the mallet cannot slur from
//! one bar to the next.
//!
//! ## Coordinates
//!
//! Positions are in **mm from the centre of the lowest bar**: bar `i` is at `i × bar_pitch_mm`,
//! pitch rises with position. A bar is struck within [`BAR_WIDTH_FRACTION`] of the spacing
//! around its centre; between two bars ([`Instrument::pitch_at`] returns `None` there) the mallet
//! would hit the gap.
//!
//! ## Mapping a pitch
//!
//! [`Instrument::press_target`] snaps the note to the nearest bar (the score may ask for E4+15c;
//! the xylophone can only play E4). A pitch more than [`SNAP_CENTS`] (50 cents) from every bar
//! is [`InstrumentError::OutOfRange`], with the lowest and highest bar's pitch as the range. The
//! strike depth (how far past first contact the mallet travels) follows the velocity, an accent
//! and the mallet's hardness; see [`Xylophone::depth_mm`].
//!
//! ## Configuration (`[instrument.config]` in the rig file)
//!
//! | key | meaning | default |
//! |---|---|---|
//! | `lowest` | the lowest bar: a note name (`"c5"`, `"f#4"`, `"bb3"`) or a MIDI number | `72` (C5) |
//! | `bars` | how many chromatic bars (1–128, up to MIDI 127) | `25` (C5–C7) |
//! | `bar_pitch_mm` | the centre-to-centre spacing of the bars, mm | `24` |
//! | `strike_depth_mm` | the strike depth of a full-velocity note, mm (more than 0, at most 20) | `4` |
//!
//! Unknown keys are refused, and every error names its key.
//!
//! ## Commands
//!
//! * `\mallet(hardness=0.8)`: the mallet's hardness, 0 (soft yarn) to 1 (hard plastic), default
//!   0.5. A harder mallet sounds brighter and louder with a shallower strike, so the strike
//!   depth is scaled from 1.25× (hardness 0) to 0.75× (hardness 1).

use std::fmt;

use serde::Deserialize;
use serde::de::{self, Deserializer, Visitor};
use servoscore_plugin_sdk::guest::InstrumentPlugin;
use servoscore_plugin_sdk::pitch::{hz_to_midi, midi_to_hz, note_name};
use servoscore_plugin_sdk::{
    ArgValue, Articulation, CommandSpec, ConfigKey, Instrument, InstrumentCommand, InstrumentError,
    InstrumentInfo, NoteRequest, ParamKind, ParamSpec, PluginError, PressTarget, Timing,
};

/// The name a rig file, the engine's messages and [`InstrumentInfo::name`] use.
pub const NAME: &str = "xylophone";

/// The tuning of the bars: A4 = 440 Hz. Bars are fixed; a score with another `a4` plays out of
/// tune on them (and every note is snapped to the nearest bar anyway).
pub const A4_HZ: f64 = 440.0;

/// The lowest bar unless configured: MIDI 72, C5.
pub const DEFAULT_LOWEST_MIDI: u8 = 72;
/// How many bars unless configured: 25, two chromatic octaves C5–C7.
pub const DEFAULT_BARS: u32 = 25;
/// The centre-to-centre spacing of the bars unless configured, mm.
pub const DEFAULT_BAR_PITCH_MM: f64 = 24.0;
/// The strike depth of a full-velocity, unaccented note with a medium mallet, mm.
pub const DEFAULT_STRIKE_DEPTH_MM: f64 = 4.0;
/// The largest `strike_depth_mm` accepted, mm.
pub const MAX_STRIKE_DEPTH_MM: f64 = 20.0;
/// The mallet hardness before any `\mallet` command.
pub const DEFAULT_HARDNESS: f64 = 0.5;
/// How far from a bar's pitch a note may be and still be played on that bar, in cents.
pub const SNAP_CENTS: f64 = 50.0;
/// The part of the spacing a bar's width takes; the rest is the gap between two bars.
pub const BAR_WIDTH_FRACTION: f64 = 0.8;
/// How much deeper an accented note is struck.
pub const ACCENT_DEPTH_FACTOR: f64 = 1.25;

/// How long before a strike the mallet is over its bar, in seconds: the carriage arrives and the
/// mallet, a few mm above the bar, has a short stroke to make.
pub const APPROACH_S: f64 = 0.03;

/// The shortest time the mallet is off the bars between two strikes, in seconds: long enough to
/// rebound clear of the bar, so that it does not damp the note it has just struck.
pub const MIN_LIFT_S: f64 = 0.02;

/// Rounding slack of the 50-cent snapping rule, in cents.
const SNAP_SLACK_CENTS: f64 = 1e-7;
/// Rounding slack of a bar's edges in [`Instrument::pitch_at`], mm.
const POSITION_SLACK_MM: f64 = 1e-9;

/// The xylophone's configuration: the `[instrument.config]` table of a rig file. Every key is
/// optional ([`Default`] gives the defaults) and unknown keys are refused.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct XylophoneConfig {
    /// The MIDI number of the lowest bar; in TOML a note name (`"c5"`) or a MIDI number (`72`).
    #[serde(deserialize_with = "de_lowest")]
    pub lowest: u8,
    /// How many chromatic bars.
    #[serde(deserialize_with = "de_bars")]
    pub bars: u32,
    /// Centre-to-centre spacing of the bars, mm.
    #[serde(deserialize_with = "de_bar_pitch_mm")]
    pub bar_pitch_mm: f64,
    /// Strike depth of a full-velocity note with a medium mallet, mm.
    #[serde(deserialize_with = "de_strike_depth_mm")]
    pub strike_depth_mm: f64,
}

impl Default for XylophoneConfig {
    fn default() -> XylophoneConfig {
        XylophoneConfig {
            lowest: DEFAULT_LOWEST_MIDI,
            bars: DEFAULT_BARS,
            bar_pitch_mm: DEFAULT_BAR_PITCH_MM,
            strike_depth_mm: DEFAULT_STRIKE_DEPTH_MM,
        }
    }
}

// serde names an unknown key in its message, but not the key of a value of the wrong type
// ("invalid type: string \"x\", expected u32"), and the SDK's `parse_config` reports the message
// without a line (it would point into the engine's re-serialised table, not the rig file). So
// every field says its own name.

/// Deserializes one field, prefixing its errors with the key.
fn keyed<'de, T: Deserialize<'de>, D: Deserializer<'de>>(
    deserializer: D,
    key: &str,
) -> Result<T, D::Error> {
    T::deserialize(deserializer).map_err(|e| de::Error::custom(format!("{key}: {e}")))
}

fn de_bars<'de, D: Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    keyed(d, "bars")
}

fn de_bar_pitch_mm<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    keyed(d, "bar_pitch_mm")
}

fn de_strike_depth_mm<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    keyed(d, "strike_depth_mm")
}

/// `lowest`: a note name or a MIDI number.
fn de_lowest<'de, D: Deserializer<'de>>(d: D) -> Result<u8, D::Error> {
    struct Lowest;

    impl Visitor<'_> for Lowest {
        type Value = u8;

        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a note name like \"c5\" or a MIDI number 0–127")
        }

        fn visit_i64<E: de::Error>(self, v: i64) -> Result<u8, E> {
            u8::try_from(v)
                .ok()
                .filter(|&n| n <= 127)
                .ok_or_else(|| E::custom(format!("MIDI {v} is outside 0–127")))
        }

        fn visit_u64<E: de::Error>(self, v: u64) -> Result<u8, E> {
            self.visit_i64(i64::try_from(v).unwrap_or(i64::MAX))
        }

        fn visit_f64<E: de::Error>(self, v: f64) -> Result<u8, E> {
            Err(E::custom(format!(
                "{v} is not a whole MIDI number 0–127 (or write a note name like \"c5\")"
            )))
        }

        fn visit_str<E: de::Error>(self, v: &str) -> Result<u8, E> {
            note_number(v).map_err(|m| E::custom(format!("{v:?}: {m}")))
        }
    }

    d.deserialize_any(Lowest)
        .map_err(|e| de::Error::custom(format!("lowest: {e}")))
}

/// The MIDI number of a note name in scientific pitch notation: a letter `a`–`g` (either case),
/// any number of sharps (`#`, `♯`) or flats (`b`, `♭`), and an octave (`-1` to `9`), so that
/// `"c4"` is 60 and `"c5"` is 72. Errors say why, in words.
pub fn note_number(name: &str) -> Result<u8, String> {
    let wanted =
        "a note name is a letter a–g, optional # or b, and an octave, like \"c5\" or \"f#4\"";
    let mut chars = name.trim().chars().peekable();
    let class = match chars.next().map(|c| c.to_ascii_lowercase()) {
        Some('c') => 0,
        Some('d') => 2,
        Some('e') => 4,
        Some('f') => 5,
        Some('g') => 7,
        Some('a') => 9,
        Some('b') => 11,
        _ => return Err(wanted.to_string()),
    };
    let mut accidental = 0i32;
    while let Some(&c) = chars.peek() {
        match c {
            '#' | '♯' => accidental += 1,
            'b' | '♭' => accidental -= 1,
            _ => break,
        }
        chars.next();
    }
    let octave: String = chars.collect();
    let octave: i32 = match octave.parse() {
        Ok(o) if !octave.starts_with('+') => o,
        _ => return Err(wanted.to_string()),
    };
    if !(-1..=9).contains(&octave) {
        return Err(format!("octave {octave} is outside -1–9"));
    }
    let midi = 12 * (octave + 1) + class + accidental;
    u8::try_from(midi)
        .ok()
        .filter(|&n| n <= 127)
        .ok_or_else(|| format!("MIDI {midi} is outside 0–127"))
}

/// The toy xylophone: its bars, plus the mallet that `\mallet` changes.
#[derive(Debug, Clone, PartialEq)]
pub struct Xylophone {
    lowest: u8,
    bars: u32,
    bar_pitch_mm: f64,
    strike_depth_mm: f64,
    hardness: f64,
}

impl Default for Xylophone {
    /// The xylophone with the default configuration: 25 bars C5–C7, 24 mm apart.
    fn default() -> Xylophone {
        Xylophone::new(XylophoneConfig::default()).expect("the default configuration is valid")
    }
}

impl Xylophone {
    /// The MIDI number of the lowest bar.
    pub fn lowest_midi(&self) -> u8 {
        self.lowest
    }

    /// How many bars there are.
    pub fn bars(&self) -> u32 {
        self.bars
    }

    /// The centre-to-centre spacing of the bars, mm.
    pub fn bar_pitch_mm(&self) -> f64 {
        self.bar_pitch_mm
    }

    /// The mallet hardness set by `\mallet` (0 soft – 1 hard).
    pub fn hardness(&self) -> f64 {
        self.hardness
    }

    /// The pitch of bar `index` (0 = the lowest) in Hz, or `None` past the last bar.
    pub fn bar_hz(&self, index: u32) -> Option<f64> {
        (index < self.bars).then(|| midi_to_hz(f64::from(self.lowest) + f64::from(index), A4_HZ))
    }

    /// The position of bar `index`'s centre, mm.
    pub fn bar_position_mm(&self, index: u32) -> f64 {
        f64::from(index) * self.bar_pitch_mm
    }

    /// The bar nearest to `hz`, if one is within [`SNAP_CENTS`]. A pitch exactly halfway
    /// between two bars goes to the upper one.
    pub fn nearest_bar(&self, hz: f64) -> Option<u32> {
        let offset = hz_to_midi(hz, A4_HZ) - f64::from(self.lowest);
        if !offset.is_finite() {
            return None;
        }
        let index = offset.round().clamp(0.0, f64::from(self.bars - 1));
        ((offset - index).abs() * 100.0 <= SNAP_CENTS + SNAP_SLACK_CENTS).then_some(index as u32)
    }

    /// The strike depth for `velocity` (0–127) and `articulation` with the current mallet:
    /// `strike_depth_mm × (0.5 + 0.5 · velocity/127) × (1.25 − 0.5 · hardness)`, × 1.25 more
    /// for an accent. With the defaults a full-velocity note is struck 4 mm deep.
    pub fn depth_mm(&self, velocity: u8, articulation: Articulation) -> f64 {
        let velocity = f64::from(velocity.min(127)) / 127.0;
        let mut depth =
            self.strike_depth_mm * (0.5 + 0.5 * velocity) * (1.25 - 0.5 * self.hardness);
        if articulation.contains(Articulation::ACCENT) {
            depth *= ACCENT_DEPTH_FACTOR;
        }
        depth
    }

    fn range_hz(&self) -> (f64, f64) {
        let lowest = f64::from(self.lowest);
        (
            midi_to_hz(lowest, A4_HZ),
            midi_to_hz(lowest + f64::from(self.bars - 1), A4_HZ),
        )
    }

    fn commands() -> Vec<CommandSpec> {
        vec![CommandSpec {
            name: "mallet".to_string(),
            params: vec![ParamSpec {
                name: "hardness".to_string(),
                kind: ParamKind::Number,
                min: 0.0,
                max: 1.0,
                words: Vec::new(),
                help: format!(
                    "the mallet's hardness, 0 (soft) to 1 (hard), default {DEFAULT_HARDNESS}; \
                     a harder mallet is struck shallower (1.25× the depth at 0, 0.75× at 1)"
                ),
            }],
            help: "the mallet for the notes that follow, e.g. \\mallet(hardness=0.8)".to_string(),
        }]
    }
}

fn config_error(key: &str, value: impl fmt::Display, message: &str) -> PluginError {
    PluginError(format!("configuration: {key} = {value}: {message}"))
}

impl InstrumentPlugin for Xylophone {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = XylophoneConfig;

    /// Checks the configuration's values (its types were checked when it was parsed).
    fn new(config: XylophoneConfig) -> Result<Xylophone, PluginError> {
        let XylophoneConfig {
            lowest,
            bars,
            bar_pitch_mm,
            strike_depth_mm,
        } = config;
        if bars == 0 {
            return Err(config_error(
                "bars",
                bars,
                "a xylophone needs at least one bar",
            ));
        }
        let highest = u32::from(lowest) + bars - 1;
        if highest > 127 {
            return Err(config_error(
                "bars",
                bars,
                &format!(
                    "from lowest = {} the highest bar would be MIDI {highest}, above MIDI 127 (G9)",
                    note_name(f64::from(lowest))
                ),
            ));
        }
        if !(bar_pitch_mm.is_finite() && bar_pitch_mm > 0.0) {
            return Err(config_error(
                "bar_pitch_mm",
                bar_pitch_mm,
                "must be a positive spacing in mm",
            ));
        }
        if !(strike_depth_mm.is_finite()
            && strike_depth_mm > 0.0
            && strike_depth_mm <= MAX_STRIKE_DEPTH_MM)
        {
            return Err(config_error(
                "strike_depth_mm",
                strike_depth_mm,
                &format!("must be more than 0 and at most {MAX_STRIKE_DEPTH_MM} mm"),
            ));
        }
        Ok(Xylophone {
            lowest,
            bars,
            bar_pitch_mm,
            strike_depth_mm,
            hardness: DEFAULT_HARDNESS,
        })
    }

    /// The keys of [`XylophoneConfig`], for `servoscore plugins check` (which also creates the
    /// xylophone with each default, so that this list cannot drift from the struct unnoticed).
    fn config_schema() -> Option<Vec<ConfigKey>> {
        Some(vec![
            ConfigKey::new(
                "lowest",
                "string or integer",
                "the lowest bar: a note name (\"c5\", \"f#4\") or a MIDI number",
            )
            .with_default(format!(
                "\"{}\"",
                note_name(f64::from(DEFAULT_LOWEST_MIDI)).to_lowercase()
            )),
            ConfigKey::new(
                "bars",
                "integer",
                "how many chromatic bars (up to MIDI 127)",
            )
            .with_default(DEFAULT_BARS.to_string()),
            ConfigKey::new(
                "bar_pitch_mm",
                "number",
                "centre-to-centre spacing of the bars, mm",
            )
            .with_default(format!("{DEFAULT_BAR_PITCH_MM:?}")),
            ConfigKey::new(
                "strike_depth_mm",
                "number",
                "strike depth of a full-velocity note, mm (more than 0, at most 20)",
            )
            .with_default(format!("{DEFAULT_STRIKE_DEPTH_MM:?}")),
        ])
    }
}

impl Instrument for Xylophone {
    fn describe(&self) -> InstrumentInfo {
        let (min_hz, max_hz) = self.range_hz();
        let lowest = f64::from(self.lowest);
        InstrumentInfo {
            name: NAME.to_string(),
            description: format!(
                "toy xylophone: {} chromatic bars {}–{}, {} mm apart, struck by one mallet; \
                 position 0 mm is the centre of the lowest bar; notes snap to the nearest bar \
                 and cannot be slurred",
                self.bars,
                note_name(lowest),
                note_name(lowest + f64::from(self.bars - 1)),
                self.bar_pitch_mm
            ),
            min_hz,
            max_hz,
            articulations: vec!["staccato".to_string(), "accent".to_string()],
            commands: Xylophone::commands(),
            calibration_source: "equal-tempered bars from the rig configuration, A4 = 440 Hz"
                .to_string(),
            calibration_nominal: true,
        }
    }

    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        let Some(index) = self.nearest_bar(note.hz) else {
            let (min_hz, max_hz) = self.range_hz();
            return Err(InstrumentError::OutOfRange {
                hz: note.hz,
                min_hz,
                max_hz,
            });
        };
        Ok(PressTarget {
            position_mm: self.bar_position_mm(index),
            depth_mm: self.depth_mm(note.velocity, note.articulation),
        })
    }

    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        if !position_mm.is_finite() {
            return None;
        }
        let index = (position_mm / self.bar_pitch_mm).round();
        if index < 0.0 || index >= f64::from(self.bars) {
            return None;
        }
        let off_centre = (position_mm - index * self.bar_pitch_mm).abs();
        if off_centre > 0.5 * BAR_WIDTH_FRACTION * self.bar_pitch_mm + POSITION_SLACK_MM {
            return None;
        }
        self.bar_hz(index as u32)
    }

    /// `approach_s` = [`APPROACH_S`], `min_lift_s` = [`MIN_LIFT_S`], `legato_glide_s` = 0: the
    /// mallet cannot join two bars, so there is no glide.
    fn timing(&self) -> Timing {
        Timing {
            approach_s: APPROACH_S,
            min_lift_s: MIN_LIFT_S,
            legato_glide_s: 0.0,
        }
    }

    fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
        if command.name != "mallet" {
            return Err(InstrumentError::UnknownCommand {
                name: command.name.clone(),
            });
        }
        // The engine checked the command against `describe()`'s spec already; this is the
        // plugin's own defence, for a host that did not.
        let bad = |message: String| InstrumentError::BadArgument {
            command: command.name.clone(),
            message,
        };
        if let Some(other) = command.args.iter().find(|a| a.key != "hardness") {
            return Err(bad(format!(
                "unknown parameter `{}`; \\mallet takes only hardness=…",
                other.key
            )));
        }
        let arg = command
            .args
            .iter()
            .find(|a| a.key == "hardness")
            .ok_or_else(|| bad("needs hardness=… (a number 0–1)".to_string()))?;
        let hardness = match &arg.value {
            ArgValue::Number { value, unit } if unit.is_empty() => *value,
            other => return Err(bad(format!("hardness must be a number 0–1, not {other}"))),
        };
        if !(0.0..=1.0).contains(&hardness) {
            return Err(bad(format!("hardness = {hardness} is outside 0–1")));
        }
        self.hardness = hardness;
        Ok(())
    }
}

// The one line that makes this crate a servoscore plugin library: it exports the entry symbol
// `servoscore_plugin_entry`, whose descriptor carries the ABI version, the name "xylophone", this
// crate's version and the vtable of extern "C" shims around the trait methods above.
servoscore_plugin_sdk::export_plugin!(instrument: Xylophone);

#[cfg(test)]
mod tests;
