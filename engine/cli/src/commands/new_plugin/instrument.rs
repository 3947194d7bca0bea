//! {{name}}: a servoscore instrument plugin, written by `servoscore new-plugin`.
//!
//! A row of `keys` chromatic bars from `lowest` (a MIDI number), `spacing_mm` apart: bar `i` is
//! at `i × spacing_mm` from the lowest bar's centre, so pitch rises with position. Replace the
//! mapping with your instrument's; keep every method, each says when the engine calls it.
//!
//! Thread rules (docs/plugins.md §2): `[any]` may be called from any thread, often, and must be
//! cheap; `[compile]` runs while a score is compiled, one call at a time per instance; the
//! engine never calls one instance from two threads at once, but may create it on one thread
//! and use it on another (hence `Send`, which the trait requires).

use serde::Deserialize;
use servoscore_plugin_sdk::guest::InstrumentPlugin;
use servoscore_plugin_sdk::pitch::{hz_to_midi, midi_to_hz};
use servoscore_plugin_sdk::{
    Articulation, CommandSpec, ConfigKey, Instrument, InstrumentCommand, InstrumentError,
    InstrumentInfo, NoteRequest, ParamKind, ParamSpec, PluginError, PressTarget, Timing,
};

/// The name a rig's `plugin = "{{name}}"` uses.
pub const NAME: &str = "{{name}}";

/// How far from a bar's pitch a note may be and still be played on it, cents.
const SNAP_CENTS: f64 = 50.0;

/// The `[instrument.config]` table of a rig. Unknown keys are refused, so a misspelt key is an
/// error, not a silently ignored setting.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The lowest bar's MIDI number (60 is C4).
    pub lowest: u8,
    /// How many chromatic bars.
    pub keys: u32,
    /// Centre-to-centre distance of two bars, mm.
    pub spacing_mm: f64,
    /// How far past first contact a full-velocity note is struck, mm.
    pub depth_mm: f64,
}

impl Default for Config {
    fn default() -> Config {
        Config {
            lowest: 60,
            keys: 25,
            spacing_mm: 20.0,
            depth_mm: 3.0,
        }
    }
}

/// The instrument, with what its commands change.
#[derive(Debug, Clone)]
pub struct {{type}} {
    config: Config,
    /// Set by `\damp(amount=…)`: a fraction of the strike depth taken off.
    damping: f64,
}

impl {{type}} {
    fn range_hz(&self) -> (f64, f64) {
        let low = f64::from(self.config.lowest);
        (
            midi_to_hz(low, 440.0),
            midi_to_hz(low + f64::from(self.config.keys - 1), 440.0),
        )
    }
}

impl Instrument for {{type}} {
    /// `[any]`, cheap: the engine may ask often and keep the answer, so it must not depend on
    /// the commands applied so far.
    fn describe(&self) -> InstrumentInfo {
        let (min_hz, max_hz) = self.range_hz();
        InstrumentInfo {
            name: NAME.into(),
            description: format!(
                "{} bars from MIDI {}, {} mm apart",
                self.config.keys, self.config.lowest, self.config.spacing_mm
            ),
            min_hz,
            max_hz,
            articulations: vec!["accent".into()],
            commands: vec![CommandSpec {
                name: "damp".into(),
                params: vec![ParamSpec {
                    name: "amount".into(),
                    kind: ParamKind::Percent,
                    min: 0.0,
                    max: 0.9,
                    words: Vec::new(),
                    help: "how much shallower the following notes are struck".into(),
                }],
                help: "strike the following notes shallower, e.g. \\damp(amount=30%)".into(),
            }],
            calibration_source: "none".into(),
            calibration_nominal: true,
        }
    }

    /// `[compile]`: where and how deep to press for one note. A pitch it cannot play is
    /// `OutOfRange`, which the engine reports at the note (or transposes, with --transpose auto).
    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        let (min_hz, max_hz) = self.range_hz();
        let offset = hz_to_midi(note.hz, 440.0) - f64::from(self.config.lowest);
        let bar = offset.round();
        if !offset.is_finite()
            || bar < 0.0
            || bar > f64::from(self.config.keys - 1)
            || (offset - bar).abs() * 100.0 > SNAP_CENTS
        {
            return Err(InstrumentError::OutOfRange {
                hz: note.hz,
                min_hz,
                max_hz,
            });
        }
        let velocity = f64::from(note.velocity.min(127)) / 127.0;
        let mut depth_mm = self.config.depth_mm * (0.5 + 0.5 * velocity) * (1.0 - self.damping);
        if note.articulation.contains(Articulation::ACCENT) {
            depth_mm *= 1.25;
        }
        Ok(PressTarget {
            position_mm: bar * self.config.spacing_mm,
            depth_mm,
        })
    }

    /// `[any]`: the pitch that sounds when pressed at `position_mm`, or `None` (between bars).
    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        let bar = (position_mm / self.config.spacing_mm).round();
        let on_bar = (position_mm - bar * self.config.spacing_mm).abs() <= 0.4 * self.config.spacing_mm;
        (on_bar && bar >= 0.0 && bar < f64::from(self.config.keys))
            .then(|| midi_to_hz(f64::from(self.config.lowest) + bar, 440.0))
    }

    /// `[compile]`: how long the movements take, given the commands applied so far.
    fn timing(&self) -> Timing {
        Timing {
            approach_s: 0.03,
            min_lift_s: 0.02,
            legato_glide_s: 0.0,
        }
    }

    /// `[compile]`: a score's `\name(key=value, …)`. The engine has already checked it against
    /// the `CommandSpec` of `describe` (name, keys, kinds, ranges; a percentage arrives as a
    /// fraction); checking again here is still good practice.
    fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
        match command.name.as_str() {
            "damp" => {
                let amount = command.number("amount").unwrap_or(0.0);
                if !(0.0..=0.9).contains(&amount) {
                    return Err(InstrumentError::BadArgument {
                        command: command.name.clone(),
                        message: format!("amount = {amount}: must be 0 to 90%"),
                    });
                }
                self.damping = amount;
                Ok(())
            }
            _ => Err(InstrumentError::UnknownCommand {
                name: command.name.clone(),
            }),
        }
    }
}

impl InstrumentPlugin for {{type}} {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = Config;

    /// `[setup]`: checks the configuration; errors name the key and the value.
    fn new(config: Config) -> Result<Self, PluginError> {
        if config.keys == 0 || u32::from(config.lowest) + config.keys > 128 {
            return Err(PluginError(format!(
                "configuration: keys = {}: needs 1 to {} bars from MIDI {}",
                config.keys,
                128 - u32::from(config.lowest),
                config.lowest
            )));
        }
        if !(config.spacing_mm.is_finite() && config.spacing_mm > 0.0) {
            return Err(PluginError(format!(
                "configuration: spacing_mm = {}: must be a positive distance in mm",
                config.spacing_mm
            )));
        }
        if !(config.depth_mm.is_finite() && config.depth_mm > 0.0 && config.depth_mm <= 20.0) {
            return Err(PluginError(format!(
                "configuration: depth_mm = {}: must be more than 0 and at most 20 mm",
                config.depth_mm
            )));
        }
        Ok({{type}} {
            config,
            damping: 0.0,
        })
    }

    /// What `servoscore plugins check` prints; it also tries each default against `Config`.
    fn config_schema() -> Option<Vec<ConfigKey>> {
        Some(vec![
            ConfigKey::new("lowest", "integer", "the lowest bar's MIDI number (60 = C4)")
                .with_default("60"),
            ConfigKey::new("keys", "integer", "how many chromatic bars").with_default("25"),
            ConfigKey::new("spacing_mm", "number", "centre-to-centre distance of two bars, mm")
                .with_default("20.0"),
            ConfigKey::new(
                "depth_mm",
                "number",
                "strike depth of a full-velocity note, mm (more than 0, at most 20)",
            )
            .with_default("3.0"),
        ])
    }
}

// The library's one exported symbol, `servoscore_plugin_entry`: once, in this cdylib crate.
servoscore_plugin_sdk::export_plugin!(instrument: {{type}});
