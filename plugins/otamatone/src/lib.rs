//! # The otamatone, as a servoscore instrument
//!
//! The otamatone is a note-shaped electronic toy instrument: a round head with a mouth, on a long
//! stem. The stem is a ribbon (membrane) potentiometer; pressing it anywhere sounds a pitch that
//! depends on where, and lifting off silences it (it sounds **only while pressed**). Squeezing the
//! head opens the mouth and changes the timbre; servoscore does not play that part yet.
//!
//! The robot plays it with one finger on a carriage along the stem: for each note the engine asks
//! [`Otamatone::press_target`] where to press (and how hard), moves the finger over that point,
//! presses, and lifts at the end of the note; under a slur it slides along the ribbon without
//! lifting.
//!
//! ## Coordinates
//!
//! Press positions are in **mm from the top of the stem** (the free end, away from the head),
//! `x = 0` at the top of the playable ribbon and `x = L` (150 mm nominally) at its head end.
//! Pitch rises with `x`: the lowest note is at the top, and notes get closer together toward
//! the head.
//!
//! ## Calibration
//!
//! Where each pitch is comes from a [`Calibration`]: points (Hz, mm) interpolated monotonically in
//! log-frequency by the SDK's [`PitchMap`](servoscore_plugin_sdk::PitchMap). The built-in one,
//! [`Otamatone::nominal`], is `nominal-calibration.toml`, computed from a physical model of the
//! stem ([`model`]): `f(x) = f_head · a / (a + L − x)` with `L = 150 mm`, `f_head` = D6 and
//! `a = R0/ρ = L/7`, so the ribbon plays D3 (x = 0) to D6 (x = 150 mm), with A4 at about 114 mm.
//! It is **nominal**: a real instrument differs, and should be measured with
//! `servoscore calibrate` (the scale search), whose file [`Otamatone::from_calibration_toml`] loads.
//!
//! To regenerate the shipped file from the model after changing it:
//! `UPDATE_CALIBRATION=1 cargo test -p servoscore-otamatone`.
//!
//! ## Commands
//!
//! * `\depth(mm=3mm)`: how far past first contact to press, 0.5–8 mm (default 3 mm).
//! * `\glide(time=25ms)`: how long a slur's slide between two notes takes, 5–200 ms
//!   (default 25 ms).

pub mod model;

use servoscore_plugin_sdk::{
    ArgValue, Articulation, Calibration, CalibrationError, CommandSpec, Instrument,
    InstrumentCommand, InstrumentError, InstrumentInfo, NoteRequest, ParamKind, ParamSpec,
    PressTarget, Timing,
};

pub use model::{StemModel, nominal_calibration};

/// The instrument's name, as scores and calibration files name it.
pub const NAME: &str = "otamatone";

/// The text of the built-in nominal calibration, `nominal-calibration.toml`.
pub const NOMINAL_CALIBRATION_TOML: &str = include_str!("../nominal-calibration.toml");

/// [`InstrumentInfo::calibration_source`] for [`Otamatone::nominal`].
pub const NOMINAL_CALIBRATION_SOURCE: &str = "built-in nominal calibration (model)";

/// The press depth before any `\depth` command, in mm past first contact.
pub const DEFAULT_DEPTH_MM: f64 = 3.0;
/// The bounds of `\depth(mm=…)`, in mm.
pub const DEPTH_RANGE_MM: (f64, f64) = (0.5, 8.0);
/// The legato glide before any `\glide` command, in seconds.
pub const DEFAULT_GLIDE_S: f64 = 0.025;
/// The bounds of `\glide(time=…)`, in seconds.
pub const GLIDE_RANGE_S: (f64, f64) = (0.005, 0.2);
/// How much firmer an accented note is pressed.
pub const ACCENT_DEPTH_FACTOR: f64 = 1.25;

/// How long before a press the finger is over its point, in seconds.
///
/// The finger hovers a few mm above the ribbon and its stroke to the press depth is a few mm
/// more; a small hobby servo covers that in a few tens of ms, so 40 ms lets it arrive and
/// settle before the note must start.
pub const APPROACH_S: f64 = 0.04;

/// The shortest lift between two separate presses, in seconds.
///
/// The otamatone sounds only while pressed, so a lift is a silence: it has to be long enough for
/// the finger to clear the ribbon and the membrane to spring back and break contact (otherwise
/// the two notes run together), and long enough to be heard as a separation: 30 ms.
pub const MIN_LIFT_S: f64 = 0.03;

/// Frequencies this close (relative) outside the calibrated range are played at its edge, so
/// that a note computed a rounding error away from the lowest or highest calibration point is
/// not refused (1e-9 is about 2e-6 cents).
const EDGE_TOLERANCE: f64 = 1e-9;

/// The otamatone instrument: a calibration, plus the state that instrument commands change.
#[derive(Debug, Clone)]
pub struct Otamatone {
    calibration: Calibration,
    calibration_source: String,
    depth_mm: f64,
    glide_s: f64,
}

impl Otamatone {
    /// The otamatone with the built-in nominal calibration (see [`NOMINAL_CALIBRATION_TOML`]).
    pub fn nominal() -> Otamatone {
        let calibration = Calibration::from_toml_str_for(NOMINAL_CALIBRATION_TOML, NAME)
            .expect("the built-in nominal calibration parses (tested)");
        Otamatone::with_source(calibration, NOMINAL_CALIBRATION_SOURCE.to_string())
    }

    /// The otamatone with `calibration` (which is taken to be for an otamatone); its
    /// [`source`](Calibration::source) text is reported as the calibration source.
    pub fn new(calibration: Calibration) -> Otamatone {
        let source = calibration.source.clone();
        Otamatone::with_source(calibration, source)
    }

    /// The otamatone with the calibration file `text`, which must be for the otamatone;
    /// `source_name` (usually the file's path) is reported as the calibration source. Errors carry
    /// a byte span into `text`.
    pub fn from_calibration_toml(
        text: &str,
        source_name: &str,
    ) -> Result<Otamatone, CalibrationError> {
        let calibration = Calibration::from_toml_str_for(text, NAME)?;
        Ok(Otamatone::with_source(calibration, source_name.to_string()))
    }

    fn with_source(calibration: Calibration, calibration_source: String) -> Otamatone {
        Otamatone {
            calibration,
            calibration_source,
            depth_mm: DEFAULT_DEPTH_MM,
            glide_s: DEFAULT_GLIDE_S,
        }
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }

    /// The press depth set by `\depth` (before velocity and accent), in mm.
    pub fn depth_mm(&self) -> f64 {
        self.depth_mm
    }

    /// The legato glide time set by `\glide`, in seconds.
    pub fn glide_s(&self) -> f64 {
        self.glide_s
    }

    fn commands() -> Vec<CommandSpec> {
        vec![
            CommandSpec {
                name: "depth".to_string(),
                params: vec![ParamSpec {
                    name: "mm".to_string(),
                    kind: ParamKind::Millimetres,
                    min: DEPTH_RANGE_MM.0,
                    max: DEPTH_RANGE_MM.1,
                    words: Vec::new(),
                    help: format!(
                        "how far past first contact to press the ribbon, {}–{} mm (default {} \
                         mm); velocity scales it by 0.8–1.2 and an accent adds 25 %",
                        DEPTH_RANGE_MM.0, DEPTH_RANGE_MM.1, DEFAULT_DEPTH_MM
                    ),
                }],
                help: "press depth for the notes that follow, e.g. \\depth(mm=3mm)".to_string(),
            },
            CommandSpec {
                name: "glide".to_string(),
                params: vec![ParamSpec {
                    name: "time".to_string(),
                    kind: ParamKind::Seconds,
                    min: GLIDE_RANGE_S.0,
                    max: GLIDE_RANGE_S.1,
                    words: Vec::new(),
                    help: format!(
                        "how long the slide between two slurred notes takes, {}–{} ms (default \
                         {} ms)",
                        GLIDE_RANGE_S.0 * 1000.0,
                        GLIDE_RANGE_S.1 * 1000.0,
                        DEFAULT_GLIDE_S * 1000.0
                    ),
                }],
                help: "legato glide time for the slurs that follow, e.g. \\glide(time=25ms)"
                    .to_string(),
            },
        ]
    }
}

impl Default for Otamatone {
    /// [`Otamatone::nominal`].
    fn default() -> Otamatone {
        Otamatone::nominal()
    }
}

/// The value of the command's single numeric parameter `spec`, checked against its kind and
/// bounds (the engine checks too; this is the instrument's own defence).
fn checked_number(command: &InstrumentCommand, spec: &ParamSpec) -> Result<f64, InstrumentError> {
    let bad = |message: String| InstrumentError::BadArgument {
        command: command.name.clone(),
        message,
    };
    if let Some(other) = command.args.iter().find(|a| a.key != spec.name) {
        return Err(bad(format!(
            "unknown parameter `{}`; \\{} takes only {}=…",
            other.key, command.name, spec.name
        )));
    }
    let units: &[&str] = match spec.kind {
        ParamKind::Millimetres => &["mm", ""],
        ParamKind::Seconds => &["s", "ms"],
        _ => &[""],
    };
    let arg = command
        .args
        .iter()
        .find(|a| a.key == spec.name)
        .ok_or_else(|| bad(format!("needs {}=… ({})", spec.name, spec.kind.example())))?;
    let value = match &arg.value {
        ArgValue::Number { value, unit } if units.contains(&unit.as_str()) => *value,
        other => {
            return Err(bad(format!(
                "{} must be {}, not {other}",
                spec.name,
                spec.kind.example()
            )));
        }
    };
    let slack = 1e-9 * spec.max.abs().max(spec.min.abs());
    if !(value >= spec.min - slack && value <= spec.max + slack) {
        let shown = |v: f64| match spec.kind {
            ParamKind::Seconds => format!("{}ms", v * 1000.0),
            ParamKind::Millimetres => format!("{v}mm"),
            _ => format!("{v}"),
        };
        return Err(bad(format!(
            "{} = {} is outside {}–{}",
            spec.name,
            shown(value),
            shown(spec.min),
            shown(spec.max)
        )));
    }
    Ok(value.clamp(spec.min, spec.max))
}

impl Instrument for Otamatone {
    fn describe(&self) -> InstrumentInfo {
        let map = &self.calibration.map;
        InstrumentInfo {
            name: NAME.to_string(),
            description: "otamatone: a ribbon stem pressed by one finger; pitch rises from the \
                          top of the stem (x = 0 mm) toward the head, and it sounds only while \
                          pressed"
                .to_string(),
            min_hz: map.min_hz(),
            max_hz: map.max_hz(),
            articulations: [
                "staccato",
                "staccatissimo",
                "tenuto",
                "accent",
                "legato",
                "slide",
            ]
            .iter()
            .map(|s| s.to_string())
            .collect(),
            commands: Otamatone::commands(),
            calibration_source: self.calibration_source.clone(),
            calibration_nominal: self.calibration.nominal,
        }
    }

    fn press_target(&self, note: &NoteRequest) -> Result<PressTarget, InstrumentError> {
        let map = &self.calibration.map;
        let (min_hz, max_hz) = (map.min_hz(), map.max_hz());
        let hz = note.hz;
        let snapped = if hz < min_hz && hz >= min_hz * (1.0 - EDGE_TOLERANCE) {
            min_hz
        } else if hz > max_hz && hz <= max_hz * (1.0 + EDGE_TOLERANCE) {
            max_hz
        } else {
            hz
        };
        let position_mm = map
            .position_mm(snapped)
            .ok_or(InstrumentError::OutOfRange { hz, min_hz, max_hz })?;
        let velocity = f64::from(note.velocity.min(127));
        let mut depth_mm = self.depth_mm * (0.8 + 0.4 * velocity / 127.0);
        if note.articulation.contains(Articulation::ACCENT) {
            depth_mm *= ACCENT_DEPTH_FACTOR;
        }
        Ok(PressTarget {
            position_mm,
            depth_mm,
        })
    }

    fn pitch_at(&self, position_mm: f64) -> Option<f64> {
        self.calibration.map.hz_at(position_mm)
    }

    /// `approach_s` = [`APPROACH_S`], `min_lift_s` = [`MIN_LIFT_S`], `legato_glide_s` = the
    /// current `\glide` time (default [`DEFAULT_GLIDE_S`]: quick enough to sound like a slur
    /// rather than a portamento, slow enough for the carriage to follow; the note keeps sounding
    /// during it because the finger stays down).
    fn timing(&self) -> Timing {
        Timing {
            approach_s: APPROACH_S,
            min_lift_s: MIN_LIFT_S,
            legato_glide_s: self.glide_s,
        }
    }

    fn apply_command(&mut self, command: &InstrumentCommand) -> Result<(), InstrumentError> {
        let commands = Otamatone::commands();
        let spec = commands
            .iter()
            .find(|c| c.name == command.name)
            .ok_or_else(|| InstrumentError::UnknownCommand {
                name: command.name.clone(),
            })?;
        let value = checked_number(command, &spec.params[0])?;
        match command.name.as_str() {
            "depth" => self.depth_mm = value,
            "glide" => self.glide_s = value,
            other => {
                return Err(InstrumentError::UnknownCommand {
                    name: other.to_string(),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::CommandArg;
    use servoscore_plugin_sdk::pitch::midi_to_hz;
    use std::path::Path;

    fn note(midi: f64) -> NoteRequest {
        NoteRequest {
            hz: midi_to_hz(midi, 440.0),
            midi,
            velocity: 127,
            articulation: Articulation::NORMAL,
        }
    }

    fn command(name: &str, key: &str, value: f64, unit: &str) -> InstrumentCommand {
        InstrumentCommand {
            name: name.to_string(),
            args: vec![CommandArg {
                key: key.to_string(),
                value: ArgValue::Number {
                    value,
                    unit: unit.to_string(),
                },
            }],
        }
    }

    #[test]
    fn nominal_parses_and_describes_itself() {
        let c = Calibration::from_toml_str(NOMINAL_CALIBRATION_TOML).unwrap();
        assert_eq!(c.instrument, "otamatone");
        assert!(c.nominal);
        let o = Otamatone::nominal();
        let info = o.describe();
        assert_eq!(info.name, "otamatone");
        assert!((info.min_hz - 146.83).abs() < 0.01);
        assert!((info.max_hz - 1174.66).abs() < 0.01);
        assert_eq!(
            info.calibration_source,
            "built-in nominal calibration (model)"
        );
        assert!(info.calibration_nominal);
        assert_eq!(
            info.articulations,
            [
                "staccato",
                "staccatissimo",
                "tenuto",
                "accent",
                "legato",
                "slide"
            ]
        );
        let names: Vec<&str> = info.commands.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["depth", "glide"]);
        let depth = &info.commands[0].params[0];
        assert_eq!(
            (depth.name.as_str(), depth.kind),
            ("mm", ParamKind::Millimetres)
        );
        assert_eq!((depth.min, depth.max), (0.5, 8.0));
        let glide = &info.commands[1].params[0];
        assert_eq!(
            (glide.name.as_str(), glide.kind),
            ("time", ParamKind::Seconds)
        );
        assert_eq!((glide.min, glide.max), (0.005, 0.2));
    }

    #[test]
    fn shipped_file_starts_with_a_nominal_warning() {
        assert!(
            NOMINAL_CALIBRATION_TOML.starts_with("# servoscore calibration file\n#\n# NOMINAL"),
            "{}",
            &NOMINAL_CALIBRATION_TOML[..200.min(NOMINAL_CALIBRATION_TOML.len())]
        );
        assert!(NOMINAL_CALIBRATION_TOML.contains("servoscore calibrate"));
    }

    /// The shipped `nominal-calibration.toml` is the model's output. With `UPDATE_CALIBRATION=1`
    /// this rewrites it from [`nominal_calibration`] first.
    #[test]
    fn shipped_file_matches_the_model() {
        let expected = nominal_calibration();
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("nominal-calibration.toml");
        let updating = std::env::var_os("UPDATE_CALIBRATION").is_some_and(|v| v == "1");
        if updating {
            std::fs::write(&path, expected.to_toml_string()).expect("write the calibration file");
        }
        let text = std::fs::read_to_string(&path).expect("read nominal-calibration.toml");
        if !updating {
            // The copy compiled in is the file on disk.
            assert_eq!(text, NOMINAL_CALIBRATION_TOML);
        }
        let hint = "nominal-calibration.toml is out of date with the model: run \
                    UPDATE_CALIBRATION=1 cargo test -p servoscore-otamatone";
        let shipped = Calibration::from_toml_str(&text).expect("the shipped file parses");
        assert_eq!(shipped.instrument, expected.instrument, "{hint}");
        assert_eq!(shipped.nominal, expected.nominal, "{hint}");
        assert_eq!(shipped.source, expected.source, "{hint}");
        assert_eq!(shipped.a4_hz, expected.a4_hz, "{hint}");
        assert_eq!(
            shipped.model.keys().collect::<Vec<_>>(),
            expected.model.keys().collect::<Vec<_>>(),
            "{hint}"
        );
        for (k, v) in &expected.model {
            assert!(
                (shipped.model[k] - v).abs() <= 1e-9 * v.abs(),
                "{k}: {hint}"
            );
        }
        let (a, b) = (shipped.map.points(), expected.map.points());
        assert_eq!(a.len(), b.len(), "{hint}");
        for (p, q) in a.iter().zip(b) {
            assert!((p.hz - q.hz).abs() <= 1e-9 * q.hz, "{p:?} vs {q:?}: {hint}");
            assert!(
                (p.position_mm - q.position_mm).abs() <= 1e-6,
                "{p:?} vs {q:?}: {hint}"
            );
        }
    }

    #[test]
    fn d3_is_at_the_top_and_pitch_rises_toward_the_head() {
        let o = Otamatone::nominal();
        let d3 = o.press_target(&note(50.0)).unwrap();
        assert!(d3.position_mm.abs() < 1e-6, "{d3:?}");
        let d6 = o.press_target(&note(86.0)).unwrap();
        assert!((d6.position_mm - 150.0).abs() < 1e-6, "{d6:?}");
        let mut last = -1.0;
        for tenth in 500..=860 {
            let p = o.press_target(&note(f64::from(tenth) / 10.0)).unwrap();
            assert!(p.position_mm > last, "at MIDI {}", f64::from(tenth) / 10.0);
            last = p.position_mm;
        }
    }

    #[test]
    fn a4_matches_the_closed_form_model() {
        let o = Otamatone::nominal();
        let model = StemModel::nominal();
        let a4 = o.press_target(&note(69.0)).unwrap();
        assert!(
            (a4.position_mm - model.position_at(440.0)).abs() < 0.01,
            "{a4:?}"
        );
        // Between the calibration points too (quarter tones).
        for q in 0..=72 {
            let hz = midi_to_hz(50.0 + f64::from(q) / 2.0, 440.0);
            let p = o.press_target(&NoteRequest { hz, ..note(69.0) }).unwrap();
            assert!(
                (p.position_mm - model.position_at(hz)).abs() < 0.01,
                "{hz} Hz"
            );
        }
    }

    #[test]
    fn pitch_at_inverts_press_target() {
        let o = Otamatone::nominal();
        let p = o.press_target(&note(69.0)).unwrap();
        let hz = o.pitch_at(p.position_mm).unwrap();
        assert!((hz - 440.0).abs() < 440.0 * 1e-9, "{hz}");
        assert_eq!(o.pitch_at(-0.5), None);
        assert_eq!(o.pitch_at(150.5), None);
        assert_eq!(o.pitch_at(f64::NAN), None);
        assert!((o.pitch_at(0.0).unwrap() - 146.832).abs() < 0.001);
    }

    #[test]
    fn out_of_range_names_the_range() {
        let o = Otamatone::nominal();
        for midi in [49.0, 86.5, 20.0] {
            match o.press_target(&note(midi)) {
                Err(InstrumentError::OutOfRange { hz, min_hz, max_hz }) => {
                    assert_eq!(hz, midi_to_hz(midi, 440.0));
                    assert!((min_hz - 146.832).abs() < 0.001);
                    assert!((max_hz - 1174.659).abs() < 0.001);
                }
                other => panic!("MIDI {midi}: {other:?}"),
            }
        }
        let nan = NoteRequest {
            hz: f64::NAN,
            ..note(69.0)
        };
        assert!(matches!(
            o.press_target(&nan),
            Err(InstrumentError::OutOfRange { .. })
        ));
        let e = o.press_target(&note(49.0)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "138.59 Hz is outside the playable range 146.83–1174.66 Hz"
        );
        // A rounding error's worth below D3 is still D3.
        let nearly = NoteRequest {
            hz: midi_to_hz(50.0, 440.0) * (1.0 - 1e-12),
            ..note(50.0)
        };
        assert_eq!(o.press_target(&nearly).unwrap().position_mm, 0.0);
    }

    #[test]
    fn depth_follows_velocity_accent_and_command() {
        let mut o = Otamatone::nominal();
        let soft = NoteRequest {
            velocity: 1,
            ..note(60.0)
        };
        let loud = note(60.0);
        assert!((o.press_target(&loud).unwrap().depth_mm - 3.0 * 1.2).abs() < 1e-12);
        let expected_soft = 3.0 * (0.8 + 0.4 / 127.0);
        assert!((o.press_target(&soft).unwrap().depth_mm - expected_soft).abs() < 1e-12);
        let accented = NoteRequest {
            articulation: Articulation::STACCATO.with(Articulation::ACCENT),
            ..note(60.0)
        };
        assert!((o.press_target(&accented).unwrap().depth_mm - 3.0 * 1.2 * 1.25).abs() < 1e-12);

        o.apply_command(&command("depth", "mm", 5.0, "mm")).unwrap();
        assert_eq!(o.depth_mm(), 5.0);
        assert!((o.press_target(&loud).unwrap().depth_mm - 6.0).abs() < 1e-12);
        // Bare numbers are millimetres too.
        o.apply_command(&command("depth", "mm", 0.5, "")).unwrap();
        assert_eq!(o.depth_mm(), 0.5);
    }

    #[test]
    fn glide_sets_the_legato_time() {
        let mut o = Otamatone::nominal();
        assert_eq!(
            o.timing(),
            Timing {
                approach_s: 0.04,
                min_lift_s: 0.03,
                legato_glide_s: 0.025
            }
        );
        o.apply_command(&command("glide", "time", 0.05, "ms"))
            .unwrap();
        assert_eq!(o.timing().legato_glide_s, 0.05);
        o.apply_command(&command("glide", "time", 0.2, "s"))
            .unwrap();
        assert_eq!(o.timing().legato_glide_s, 0.2);
        o.apply_command(&command("glide", "time", 200.0 * 0.001, "ms"))
            .unwrap();
        o.apply_command(&command("glide", "time", 5.0 / 1000.0, "ms"))
            .unwrap();
        assert_eq!(o.glide_s(), 0.005);
    }

    #[test]
    fn bad_commands_are_refused_and_change_nothing() {
        let mut o = Otamatone::nominal();
        let e = o
            .apply_command(&command("vibrato", "rate", 5.0, ""))
            .unwrap_err();
        assert_eq!(
            e,
            InstrumentError::UnknownCommand {
                name: "vibrato".to_string()
            }
        );
        for (cmd, message) in [
            (
                command("depth", "mm", 9.0, "mm"),
                "mm = 9mm is outside 0.5mm–8mm",
            ),
            (
                command("depth", "mm", 0.1, "mm"),
                "mm = 0.1mm is outside 0.5mm–8mm",
            ),
            (
                command("depth", "mm", f64::NAN, "mm"),
                "mm = NaNmm is outside 0.5mm–8mm",
            ),
            (
                command("glide", "time", 0.001, "ms"),
                "time = 1ms is outside 5ms–200ms",
            ),
            (
                command("glide", "time", 1.0, "s"),
                "time = 1000ms is outside 5ms–200ms",
            ),
            (
                command("glide", "time", 0.02, ""),
                "time must be a time like 20ms or 0.1s, not 0.02",
            ),
            (
                command("depth", "depth", 3.0, "mm"),
                "unknown parameter `depth`; \\depth takes only mm=…",
            ),
        ] {
            let e = o.apply_command(&cmd).unwrap_err();
            match &e {
                InstrumentError::BadArgument {
                    command,
                    message: m,
                } => {
                    assert_eq!(command, &cmd.name);
                    assert_eq!(m, message);
                }
                other => panic!("{other:?}"),
            }
        }
        let missing = InstrumentCommand {
            name: "depth".to_string(),
            args: vec![],
        };
        assert!(matches!(
            o.apply_command(&missing),
            Err(InstrumentError::BadArgument { .. })
        ));
        let word = InstrumentCommand {
            name: "depth".to_string(),
            args: vec![CommandArg {
                key: "mm".to_string(),
                value: ArgValue::Word("deep".to_string()),
            }],
        };
        assert!(matches!(
            o.apply_command(&word),
            Err(InstrumentError::BadArgument { .. })
        ));
        assert_eq!(o.depth_mm(), DEFAULT_DEPTH_MM);
        assert_eq!(o.glide_s(), DEFAULT_GLIDE_S);
    }

    #[test]
    fn loads_a_measured_calibration() {
        let text = "instrument = \"otamatone\"\nnominal = false\nsource = \"measured\"\n\
                    [[point]]\nhz = 150\nposition_mm = 2\n\
                    [[point]]\nhz = 300\nposition_mm = 80\n\
                    [[point]]\nhz = 600\nposition_mm = 120\n";
        let o = Otamatone::from_calibration_toml(text, "my-otamatone.toml").unwrap();
        let info = o.describe();
        assert_eq!(info.calibration_source, "my-otamatone.toml");
        assert!(!info.calibration_nominal);
        assert_eq!((info.min_hz, info.max_hz), (150.0, 600.0));
        let p = o
            .press_target(&NoteRequest {
                hz: 300.0,
                ..note(62.0)
            })
            .unwrap();
        assert_eq!(p.position_mm, 80.0);

        let other = text.replace("\"otamatone\"", "\"kazoo\"");
        let e = Otamatone::from_calibration_toml(&other, "x.toml").unwrap_err();
        assert!(matches!(e, CalibrationError::WrongInstrument { .. }));
        assert_eq!(&other[e.span().unwrap()], "\"kazoo\"");

        let o = Otamatone::new(Calibration::from_toml_str(text).unwrap());
        assert_eq!(o.describe().calibration_source, "measured");
    }

    #[test]
    fn is_send() {
        fn send<T: Send>(_: &T) {}
        send(&Otamatone::nominal());
        let boxed: Box<dyn Instrument> = Box::new(Otamatone::nominal());
        assert_eq!(boxed.describe().name, "otamatone");
    }
}

/// The otamatone's rig configuration (`[instrument.config]`). The engine fills both keys from
/// the rig's `calibration` file; without them the built-in nominal calibration is used.
#[derive(Debug, Clone, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OtamatoneConfig {
    /// The text of a calibration file.
    pub calibration_toml: Option<String>,
    /// Where that text came from, for messages and reports.
    pub calibration_source: Option<String>,
}

impl servoscore_plugin_sdk::guest::InstrumentPlugin for Otamatone {
    const NAME: &'static str = "otamatone";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = OtamatoneConfig;

    fn new(config: OtamatoneConfig) -> Result<Self, servoscore_plugin_sdk::PluginError> {
        match config.calibration_toml {
            None => Ok(Otamatone::nominal()),
            Some(text) => {
                let source = config
                    .calibration_source
                    .unwrap_or_else(|| "calibration".into());
                Otamatone::from_calibration_toml(&text, &source)
                    .map_err(|e| servoscore_plugin_sdk::PluginError(format!("{source}: {e}")))
            }
        }
    }

    /// The keys of [`OtamatoneConfig`], for `servoscore plugins check otamatone`. A rig sets
    /// neither directly: its `calibration = "file"` (or `--calibration`) fills both.
    fn config_schema() -> Option<Vec<servoscore_plugin_sdk::ConfigKey>> {
        use servoscore_plugin_sdk::ConfigKey;
        Some(vec![
            ConfigKey::new(
                "calibration_toml",
                "string",
                "the text of a calibration file (the engine fills it from the rig's calibration); none: the nominal calibration",
            ),
            ConfigKey::new(
                "calibration_source",
                "string",
                "where that text came from, for messages and reports",
            ),
        ])
    }
}
