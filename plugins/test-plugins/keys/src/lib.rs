//! The instrument the test plugins share: a row of keys, one a semitone, a fixed distance apart,
//! from a lowest key at 0 mm. It has no calibration, no articulations, fixed timing, and refuses
//! every command it does not handle with [`InstrumentError::UnknownCommand`].
//!
//! A plugin crate cannot implement the SDK's traits for a type of this crate (the orphan rule),
//! so this crate implements them for [`Keys<B>`], generic over what differs from plugin to plugin:
//! a [`KeysBehaviour`] (its name, version, description and configuration, its [`Row`], its
//! commands, and hooks that run before a press and on a command). A test plugin is its behaviour
//! and one line:
//!
//! ```ignore
//! servoscore_plugin_sdk::export_plugin!(instrument: Keys<MyBehaviour>);
//! ```

use serde::Deserialize;
use serde::de::DeserializeOwned;
use servoscore_plugin_sdk::guest::InstrumentPlugin;
use servoscore_plugin_sdk::pitch::midi_to_hz;
use servoscore_plugin_sdk::{
    CommandSpec, Instrument, InstrumentCommand, InstrumentError, InstrumentInfo, NoteRequest,
    PluginError, PressTarget, Timing,
};

/// Where the keys are: key `k` (MIDI `lowest_midi + k`) lies at `k · spacing_mm`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    /// The MIDI number of the first key, at 0 mm.
    pub lowest_midi: f64,
    /// How many keys (at least 1).
    pub keys: u32,
    /// The distance between two neighbouring keys.
    pub spacing_mm: f64,
    /// How far past first contact every press goes.
    pub depth_mm: f64,
}

impl Row {
    /// `keys` keys from `lowest_midi`, 10 mm apart, pressed 2 mm deep.
    pub const fn new(lowest_midi: f64, keys: u32) -> Row {
        Row {
            lowest_midi,
            keys,
            spacing_mm: 10.0,
            depth_mm: 2.0,
        }
    }

    /// The same keys `spacing_mm` apart.
    pub const fn spaced(self, spacing_mm: f64) -> Row {
        Row { spacing_mm, ..self }
    }

    /// The same keys, pressed `depth_mm` deep.
    pub const fn pressed(self, depth_mm: f64) -> Row {
        Row { depth_mm, ..self }
    }

    /// The highest key's MIDI number.
    pub fn highest_midi(&self) -> f64 {
        self.lowest_midi + f64::from(self.keys) - 1.0
    }

    /// Whether `key` (counted from 0) is one of the row's keys.
    fn has(&self, key: f64) -> bool {
        (0.0..f64::from(self.keys)).contains(&key)
    }
}

/// What one test plugin makes of the row of keys.
pub trait KeysBehaviour: Sized + Send + 'static {
    /// The name a rig file uses for the plugin, and its instrument's name.
    const NAME: &'static str;
    /// Usually `env!("CARGO_PKG_VERSION")`, written in the plugin's crate.
    const VERSION: &'static str;
    /// The instrument's description.
    const DESCRIPTION: &'static str;
    /// Its configuration table; use `#[serde(deny_unknown_fields)]`, or [`NoConfig`].
    type Config: DeserializeOwned;

    /// Builds the behaviour from its configuration, or says why not.
    fn new(config: Self::Config) -> Result<Self, PluginError>;

    /// Where the keys are.
    fn row(&self) -> Row;

    /// The commands the instrument describes (none by default).
    fn commands(&self) -> Vec<CommandSpec> {
        Vec::new()
    }

    /// Runs first in every `press_target`, before the note is looked up (nothing by default).
    fn before_press(&self, _note: &NoteRequest) {}

    /// Where key `key` (counted from 0) is pressed, given where the row puts it (there, by
    /// default): a plugin that misplaces keys overrides it.
    fn place(&self, _key: f64, position_mm: f64) -> f64 {
        position_mm
    }

    /// Sees every command; the instrument then refuses it as unknown (nothing by default).
    fn on_command(&mut self, _command: &InstrumentCommand) {}
}

/// The configuration of a plugin that takes none: an empty table.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoConfig {}

/// The row of keys, played as behaviour `B` says.
#[derive(Debug)]
pub struct Keys<B>(pub B);

impl<B: KeysBehaviour> Instrument for Keys<B> {
    fn describe(&self) -> InstrumentInfo {
        let row = self.0.row();
        InstrumentInfo {
            name: B::NAME.into(),
            description: B::DESCRIPTION.into(),
            min_hz: midi_to_hz(row.lowest_midi, 440.0),
            max_hz: midi_to_hz(row.highest_midi(), 440.0),
            articulations: vec![],
            commands: self.0.commands(),
            calibration_source: "none".into(),
            calibration_nominal: true,
        }
    }

    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        self.0.before_press(note);
        let row = self.0.row();
        let key = note.midi.round() - row.lowest_midi;
        if !row.has(key) {
            let info = self.describe();
            return Err(InstrumentError::OutOfRange {
                hz: note.hz,
                min_hz: info.min_hz,
                max_hz: info.max_hz,
            });
        }
        Ok(PressTarget {
            position_mm: self.0.place(key, row.spacing_mm * key),
            depth_mm: row.depth_mm,
        })
    }

    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        let row = self.0.row();
        let key = (position_mm / row.spacing_mm).round();
        row.has(key)
            .then(|| midi_to_hz(row.lowest_midi + key, 440.0))
    }

    fn timing(&self) -> Timing {
        Timing {
            approach_s: 0.02,
            min_lift_s: 0.01,
            legato_glide_s: 0.0,
        }
    }

    fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
        self.0.on_command(command);
        Err(InstrumentError::UnknownCommand {
            name: command.name.clone(),
        })
    }
}

impl<B: KeysBehaviour> InstrumentPlugin for Keys<B> {
    const NAME: &'static str = B::NAME;
    const VERSION: &'static str = B::VERSION;
    type Config = B::Config;

    fn new(config: B::Config) -> Result<Self, PluginError> {
        B::new(config).map(Keys)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::Articulation;
    use servoscore_plugin_sdk::guest::parse_config;

    /// An octave from C4, 10 mm apart.
    #[derive(Debug)]
    struct Octave;

    impl KeysBehaviour for Octave {
        const NAME: &'static str = "octave";
        const VERSION: &'static str = "1.2.3";
        const DESCRIPTION: &'static str = "an octave";
        type Config = NoConfig;

        fn new(_config: NoConfig) -> Result<Self, PluginError> {
            Ok(Octave)
        }

        fn row(&self) -> Row {
            Row::new(60.0, 12)
        }
    }

    fn note(midi: f64) -> NoteRequest {
        NoteRequest {
            hz: midi_to_hz(midi, 440.0),
            midi,
            velocity: 80,
            articulation: Articulation::NORMAL,
        }
    }

    fn octave() -> Keys<Octave> {
        <Keys<Octave> as InstrumentPlugin>::new(parse_config("").unwrap()).unwrap()
    }

    #[test]
    fn names_and_range_come_from_the_behaviour() {
        assert_eq!(<Keys<Octave> as InstrumentPlugin>::NAME, "octave");
        assert_eq!(<Keys<Octave> as InstrumentPlugin>::VERSION, "1.2.3");
        let info = octave().describe();
        assert_eq!(info.name, "octave");
        assert_eq!(info.description, "an octave");
        assert_eq!(info.min_hz, midi_to_hz(60.0, 440.0));
        assert_eq!(info.max_hz, midi_to_hz(71.0, 440.0));
        assert!(info.commands.is_empty());
    }

    #[test]
    fn a_key_every_spacing_and_nothing_outside_the_row() {
        let keys = octave();
        let target = keys.press_target(&note(64.2)).unwrap();
        assert_eq!(target.position_mm, 40.0);
        assert_eq!(target.depth_mm, 2.0);
        for outside in [59.0, 72.0] {
            assert!(matches!(
                keys.press_target(&note(outside)),
                Err(InstrumentError::OutOfRange { .. })
            ));
        }
        assert_eq!(keys.pitch_at(41.0), Some(midi_to_hz(64.0, 440.0)));
        assert_eq!(keys.pitch_at(-6.0), None);
        assert_eq!(keys.pitch_at(115.0), None);
    }

    #[test]
    fn commands_are_unknown_and_config_keys_refused() {
        let mut keys = octave();
        let command = InstrumentCommand {
            name: "louder".into(),
            args: vec![],
        };
        assert_eq!(
            keys.apply_command(&command),
            Err(InstrumentError::UnknownCommand {
                name: "louder".into()
            })
        );
        let refused = parse_config::<NoConfig>("colour = \"red\"").unwrap_err();
        assert!(refused.0.contains("unknown field `colour`"), "{refused}");
    }
}
