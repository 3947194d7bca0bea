//! Rig files: which instrument, controller-tuning and hardware plugins a performance uses,
//! their configuration, the instrument's calibration and the robot model.
//!
//! ```toml
//! name = "sim"
//! [instrument]
//! plugin = "otamatone"              # a built-in, or: path = "libmy_instrument.so"
//! calibration = "my-otamatone.toml" # optional; relative to the rig file
//! [instrument.placement]            # optional; where the instrument lies (see `stem`)
//! top = [0.25, 0.10, 0.15]
//! toward = [0.25, 0.30, 0.15]
//! normal = [0.0, 0.0, 1.0]
//! length_mm = 150
//! [instrument.config]               # optional; the plugin's own table
//! [tuning]
//! plugin = "default"
//! [hardware]
//! plugin = "sim"
//! [robot]
//! model = "sciurus17_left_arm"
//! [control]                         # optional
//! feedforward = true                # the default: see `Control`
//! [audio]                           # optional: a microphone, for hardware without sound
//! device = "default"                # see `AudioInput`
//! latency_ms = 12.0
//! ```
//!
//! Paths in a rig file are relative to the rig file. The built-in simulated rig
//! (`rigs/sim.toml`, compiled in) is used when no `--rig` is given.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

use servoscore_plugin_sdk::{Calibration, Instrument};
use servoscore_robot::{Arm, RobotSpec};

use crate::plugins::{PluginError, PluginKind, PluginSource};
use servoscore_score::diagnostic::{Diagnostic, SourceFile};

/// The built-in simulated rig.
pub const BUILTIN_RIG_TOML: &str = include_str!("../../../rigs/sim.toml");

/// One plugin of a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct PluginRef {
    pub source: PluginSource,
    /// The plugin's `config` table, as TOML text.
    pub config_toml: String,
    /// The instrument's calibration file, resolved against the rig's folder.
    pub calibration: Option<PathBuf>,
    /// Where the instrument lies in the robot's frame (`[instrument.placement]`).
    pub placement: Option<crate::plan::stem::StemPlacement>,
    /// For `plugin = "<name>"` found as a library: which folder of the search path it came from.
    pub found_in: Option<crate::plugins::search::SearchOrigin>,
}

/// A rig: what plays.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    pub name: String,
    pub description: String,
    /// The rig file's path, or `built-in` for the default rig.
    pub origin: String,
    pub instrument: PluginRef,
    pub tuning: Option<PluginRef>,
    pub hardware: Option<PluginRef>,
    /// The `[robot]` table, its file paths made absolute (so that it means the same to a
    /// hardware plugin in another folder or process).
    pub robot: RobotSpec,
    /// The arm that table names, read once here: every stage after the rig uses this one.
    pub arm: Arm,
    pub control: Control,
    /// `[audio]`: the input device the rig listens through when its hardware has no audio of
    /// its own (a real arm); `None` without the table.
    pub audio: Option<AudioInput>,
}

/// `[audio]`: the microphone. Its keys are `servoscore listen`'s options (docs/microphone.md):
///
/// ```toml
/// [audio]
/// device = "default"   # "default", an index or a name from `servoscore devices`
/// channel = 0          # optional: one channel (from 0); absent: the mean of all
/// sample_rate = 48000  # optional: the rate to ask the device for; absent: its own
/// latency_ms = 12.5    # the input path's latency the capture's times do not see
/// ```
///
/// A hardware plugin with audio of its own (the simulator, the emulator's socket) keeps it:
/// the table is then not used.
#[derive(Debug, Clone, PartialEq)]
pub struct AudioInput {
    /// How to open the device (the chunks at [`AUDIO_RATE_HZ`], the detector's rate).
    pub capture: servoscore_capture::CaptureConfig,
}

/// The rate the engine hears at, whatever the device gives, Hz.
pub const AUDIO_RATE_HZ: u32 = 44_100;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAudio {
    device: Option<Spanned<toml::Value>>,
    channel: Option<Spanned<i64>>,
    sample_rate: Option<Spanned<i64>>,
    latency_ms: Option<Spanned<f64>>,
}

/// The `[audio]` table checked, each bad value an error at its own span.
fn audio_input(raw: RawAudio, diags: &mut Vec<Diagnostic>) -> Option<AudioInput> {
    let before = diags.len();
    let device = match raw.device {
        None => servoscore_capture::DeviceSpec::Default,
        Some(v) => {
            let span = v.span();
            match v.into_inner() {
                toml::Value::String(s) => s.parse().unwrap_or_default(),
                toml::Value::Integer(i) if i >= 0 => {
                    servoscore_capture::DeviceSpec::Index(i as usize)
                }
                other => {
                    diags.push(
                        Diagnostic::error(
                            span,
                            format!("[audio] device must be a name or an index, not {other}"),
                        )
                        .with_help(
                            "device = \"default\", a name, or an index from `servoscore devices`",
                        ),
                    );
                    servoscore_capture::DeviceSpec::Default
                }
            }
        }
    };
    let channel = raw.channel.and_then(|c| {
        let span = c.span();
        match u16::try_from(*c.get_ref()) {
            Ok(ch) => Some(ch),
            Err(_) => {
                diags.push(
                    Diagnostic::error(
                        span,
                        format!("[audio] channel {} is not a channel", c.get_ref()),
                    )
                    .with_help("channels count from 0; leave channel out to hear the mean of all"),
                );
                None
            }
        }
    });
    let sample_rate = raw.sample_rate.and_then(|r| {
        let span = r.span();
        match u32::try_from(*r.get_ref()) {
            Ok(hz) if (4_000..=768_000).contains(&hz) => Some(hz),
            _ => {
                diags.push(
                    Diagnostic::error(
                        span,
                        format!("[audio] sample_rate {} Hz is not a sound card's rate", r.get_ref()),
                    )
                    .with_help("use one of the rates `servoscore devices` lists (44100, 48000, …), or leave it out for the device's own"),
                );
                None
            }
        }
    });
    let latency_ms = match raw.latency_ms {
        None => 0.0,
        Some(l) => {
            let (span, ms) = (l.span(), *l.get_ref());
            if !(ms.is_finite() && (0.0..=2000.0).contains(&ms)) {
                diags.push(
                    Diagnostic::error(span, format!("[audio] latency_ms {ms} is out of range"))
                        .with_help("the input latency is 0 to 2000 ms: measure it with `servoscore roundtrip` (docs/microphone.md)"),
                );
            }
            ms
        }
    };
    (diags.len() == before).then(|| AudioInput {
        capture: servoscore_capture::CaptureConfig {
            device,
            channel,
            sample_rate,
            output_rate: Some(AUDIO_RATE_HZ),
            latency_ms,
            ..servoscore_capture::CaptureConfig::default()
        },
    })
}

/// `[control]`: how the performance uses the gains.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Control {
    /// Play with feedforward (default true): send each joint's goals its gains' `lag_s` early,
    /// and let the gains' feedforward terms (`feedforward_velocity`, `feedforward_acceleration`)
    /// reach the servos. Gains without them (the factory ones) play the same either way.
    /// `servoscore play --feedforward on|off` overrides it.
    #[serde(default = "yes")]
    pub feedforward: bool,
    /// Failed hardware cycles in a row that stop the run safely (default 3).
    #[serde(default = "default_failed_cycles")]
    pub max_failed_cycles: u32,
    /// The largest distance of a joint from its goal, rad, before the run stops safely
    /// (default 0.3); 0 turns the check off.
    #[serde(default = "default_following_error")]
    pub max_following_error_rad: f64,
    /// How far behind its schedule a control cycle may end, s, before the run stops safely
    /// (default 1.0; 0 turns the check off). Keep it above what `max_failed_cycles − 1` failed
    /// cycles cost (a bus's timeout × tries each).
    #[serde(default = "default_max_late")]
    pub max_late_s: f64,
}

fn default_max_late() -> f64 {
    crate::run::executor::DEFAULT_MAX_LATE_S
}

fn default_failed_cycles() -> u32 {
    crate::run::executor::Watchdog::default().max_failed_cycles
}

fn default_following_error() -> f64 {
    crate::run::executor::DEFAULT_MAX_FOLLOWING_ERROR_RAD
}

impl Control {
    /// The executor's watchdog this table asks for.
    pub fn watchdog(&self) -> crate::run::executor::Watchdog {
        crate::run::executor::Watchdog {
            max_failed_cycles: self.max_failed_cycles.max(1),
            max_following_error_rad: (self.max_following_error_rad > 0.0
                && self.max_following_error_rad.is_finite())
            .then_some(self.max_following_error_rad),
            max_late_s: (self.max_late_s > 0.0 && self.max_late_s.is_finite())
                .then_some(self.max_late_s),
        }
    }
}

fn yes() -> bool {
    true
}

impl Default for Control {
    fn default() -> Control {
        Control {
            feedforward: true,
            max_failed_cycles: default_failed_cycles(),
            max_following_error_rad: default_following_error(),
            max_late_s: default_max_late(),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRig {
    name: Option<String>,
    description: Option<String>,
    instrument: RawPlugin,
    tuning: Option<RawPlugin>,
    hardware: Option<RawPlugin>,
    robot: Option<Spanned<RobotSpec>>,
    control: Option<Control>,
    audio: Option<RawAudio>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlugin {
    plugin: Option<Spanned<String>>,
    path: Option<Spanned<String>>,
    calibration: Option<Spanned<String>>,
    placement: Option<crate::plan::stem::StemPlacement>,
    config: Option<toml::Table>,
}

impl Rig {
    /// The built-in simulated rig.
    pub fn builtin() -> Rig {
        let source = SourceFile::new("built-in rig rigs/sim.toml", BUILTIN_RIG_TOML);
        let mut rig =
            Rig::parse(&source, Path::new(".")).expect("the built-in rig is valid (tested)");
        rig.origin = "built-in".to_string();
        rig
    }

    /// Reads the rig file at `path`.
    pub fn load(path: &Path) -> Result<Rig, RigError> {
        let text = std::fs::read_to_string(path).map_err(|e| RigError::Read {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let source = SourceFile::new(path.display().to_string(), text);
        let base = path.parent().unwrap_or(Path::new("."));
        Rig::parse(&source, base).map_err(|diagnostics| RigError::Invalid {
            file: source,
            diagnostics,
        })
    }

    /// Parses a rig from `source`; relative paths are resolved against `base`.
    pub fn parse(source: &SourceFile, base: &Path) -> Result<Rig, Vec<Diagnostic>> {
        let raw: RawRig = toml::from_str(source.text()).map_err(|e| {
            vec![crate::files::toml_diagnostic(
                &e,
                "rig file",
                "a rig has name, description, [instrument], [tuning], [hardware], [robot], [control] and [audio]; each plugin table has plugin or path, and optional calibration and [….config]",
            )]
        })?;
        let mut diags = Vec::new();
        let instrument = plugin_ref("instrument", raw.instrument, base, &mut diags);
        let tuning = raw
            .tuning
            .map(|t| plugin_ref("tuning", t, base, &mut diags));
        let hardware = raw
            .hardware
            .map(|h| plugin_ref("hardware", h, base, &mut diags));
        let (robot, arm) = match raw.robot {
            None => {
                let robot = RobotSpec::default();
                let arm = robot.load(None).expect("the built-in arm loads (tested)");
                (robot, Some(arm))
            }
            Some(spanned) => {
                let span = spanned.span();
                let robot = spanned.into_inner().with_absolute_paths(Some(base));
                match robot.load(None) {
                    Ok(arm) => (robot, Some(arm)),
                    Err(e) => {
                        diags.push(Diagnostic::error(span, format!("[robot]: {e}")).with_help(
                            "[robot] names the arm: model = \"sciurus17_left_arm\" (or a model file), or urdf = \"arm.urdf\" with base_link and tip_link; paths are relative to the rig file",
                        ));
                        (robot, None)
                    }
                }
            }
        };
        let audio = raw.audio.and_then(|a| audio_input(a, &mut diags));
        if !diags.is_empty() {
            return Err(diags);
        }
        Ok(Rig {
            name: raw.name.unwrap_or_else(|| "rig".to_string()),
            description: raw.description.unwrap_or_default(),
            origin: source.name().to_string(),
            instrument: instrument.expect("no diagnostics"),
            tuning: tuning.map(|t| t.expect("no diagnostics")),
            hardware: hardware.map(|h| h.expect("no diagnostics")),
            robot,
            arm: arm.expect("no diagnostics"),
            control: raw.control.unwrap_or_default(),
            audio,
        })
    }

    /// Creates the rig's instrument; `calibration` (from `--calibration`) overrides the rig's.
    /// The calibration file is checked here so that its errors name its file, line and column.
    pub fn instrument(&self, calibration: Option<&Path>) -> Result<Box<dyn Instrument>, RigError> {
        let mut config: toml::Table =
            toml::from_str(&self.instrument.config_toml).unwrap_or_default();
        if let Some(path) = calibration.or(self.instrument.calibration.as_deref()) {
            let text = std::fs::read_to_string(path).map_err(|e| RigError::Read {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })?;
            let source = SourceFile::new(path.display().to_string(), text);
            // Checked for the instrument it will be given to, so that a file made for another
            // instrument is refused at its `instrument` key.
            let instrument_name = match &self.instrument.source {
                PluginSource::Builtin(name) => name.clone(),
                PluginSource::Path(path) => {
                    crate::plugins::load_library(path)
                        .map_err(RigError::Plugin)?
                        .name
                }
            };
            if let Err(err) = Calibration::from_toml_str_for(source.text(), &instrument_name) {
                let d = Diagnostic::error(err.span().unwrap_or(0..0), err.to_string()).with_help(
                    "a calibration file lists [[point]] entries with hz and position_mm",
                );
                return Err(RigError::Invalid {
                    file: source,
                    diagnostics: vec![d],
                });
            }
            config.insert(
                "calibration_toml".into(),
                toml::Value::String(source.text().to_string()),
            );
            config.insert(
                "calibration_source".into(),
                toml::Value::String(source.name().to_string()),
            );
        }
        let config_toml = toml::to_string(&config).unwrap_or_default();
        match crate::plugins::instrument(&self.instrument.source, &config_toml) {
            Ok(instrument) => Ok(instrument),
            // Refused with the calibration: if it starts without one, the calibration is what it
            // refused (it takes none, or not this one); say so rather than pass on the plugin's
            // words about configuration keys the user never wrote.
            Err(PluginError::Create { plugin, message })
                if config.contains_key("calibration_toml")
                    && crate::plugins::instrument(
                        &self.instrument.source,
                        &self.instrument.config_toml,
                    )
                    .is_ok() =>
            {
                Err(RigError::Plugin(PluginError::Create {
                    plugin,
                    message: format!(
                        "this instrument refused the calibration file ({message}); if it takes no calibration, remove `calibration` from the rig, or --calibration"
                    ),
                }))
            }
            Err(other) => Err(RigError::Plugin(other)),
        }
    }
}

fn plugin_ref(
    table: &str,
    raw: RawPlugin,
    base: &Path,
    diags: &mut Vec<Diagnostic>,
) -> Option<PluginRef> {
    let kind = match table {
        "instrument" => PluginKind::Instrument,
        "tuning" => PluginKind::Tuner,
        _ => PluginKind::Hardware,
    };
    let (source, found_in) = match (raw.plugin, raw.path) {
        (Some(name), None) => {
            let span = name.span();
            match crate::plugins::resolve_name(kind, name.get_ref()) {
                Ok(resolved) => resolved,
                Err(message) => {
                    diags.push(
                        Diagnostic::error(span, format!("[{table}] {message}"))
                            .with_help(crate::plugins::search::NOT_FOUND_HELP),
                    );
                    return None;
                }
            }
        }
        (None, Some(path)) => (PluginSource::Path(base.join(path.into_inner())), None),
        (Some(name), Some(_)) => {
            diags.push(Diagnostic::error(
                name.span(),
                format!("[{table}] names both a built-in plugin and a path: keep one"),
            ));
            return None;
        }
        (None, None) => {
            diags.push(
                Diagnostic::error(
                    0..0,
                    format!("[{table}] needs plugin = \"<name>\" (built in, or a library in the plugin search path) or path = \"<library>\""),
                )
                .with_help("servoscore plugins lists the built-in plugins"),
            );
            return None;
        }
    };
    let config_toml = raw
        .config
        .map(|c| toml::to_string(&c).unwrap_or_default())
        .unwrap_or_default();
    Some(PluginRef {
        source,
        config_toml,
        calibration: raw.calibration.map(|c| base.join(c.into_inner())),
        placement: raw.placement,
        found_in,
    })
}

/// Why a rig could not be used.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("cannot read '{}': {reason}", path.display())]
    Read { path: PathBuf, reason: String },
    #[error("{} is not valid", file.name())]
    Invalid {
        file: SourceFile,
        diagnostics: Vec<Diagnostic>,
    },
    #[error(transparent)]
    Plugin(PluginError),
}

impl RigError {
    /// The error as a user sees it, with file, line and caret where there is one.
    pub fn render(&self) -> String {
        match self {
            RigError::Invalid { file, diagnostics } => diagnostics
                .iter()
                .map(|d| file.render(d))
                .collect::<Vec<_>>()
                .join("\n"),
            other => other.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_audio(table: &str) -> (SourceFile, Result<Rig, Vec<Diagnostic>>) {
        let text = format!("{BUILTIN_RIG_TOML}\n[audio]\n{table}\n");
        let source = SourceFile::new("audio-rig.toml", text);
        let parsed = Rig::parse(&source, Path::new("."));
        (source, parsed)
    }

    #[test]
    fn the_audio_table_names_the_input_and_its_latency() {
        assert_eq!(Rig::builtin().audio, None);
        let (_, rig) = with_audio(
            "device = \"USB Audio\"\nchannel = 1\nsample_rate = 48000\nlatency_ms = 12.5",
        );
        let capture = rig.unwrap().audio.unwrap().capture;
        assert_eq!(
            capture.device,
            servoscore_capture::DeviceSpec::Name("USB Audio".into())
        );
        assert_eq!(capture.channel, Some(1));
        assert_eq!(capture.sample_rate, Some(48_000));
        assert_eq!(capture.output_rate, Some(AUDIO_RATE_HZ));
        assert_eq!(capture.latency_ms, 12.5);
        // An index, and the defaults.
        let (_, rig) = with_audio("device = 2");
        let capture = rig.unwrap().audio.unwrap().capture;
        assert_eq!(capture.device, servoscore_capture::DeviceSpec::Index(2));
        assert_eq!((capture.channel, capture.latency_ms), (None, 0.0));
    }

    #[test]
    fn a_bad_audio_value_is_an_error_at_its_line_and_column() {
        let rig_lines = BUILTIN_RIG_TOML.lines().count();
        for (table, line, words) in [
            ("latency_ms = -3.0", 1, "latency_ms -3 is out of range"),
            (
                "device = \"default\"\nchannel = -1",
                2,
                "channel -1 is not a channel",
            ),
            ("sample_rate = 12", 1, "sample_rate 12 Hz"),
            ("device = 1.5", 1, "device must be a name or an index"),
        ] {
            let (source, rig) = with_audio(table);
            let diags = rig.expect_err(table);
            assert_eq!(diags.len(), 1, "{table}: {diags:?}");
            let rendered = source.render(&diags[0]);
            assert!(rendered.contains(words), "{table}: {rendered}");
            let (at, _) = source.line_col(diags[0].span.start);
            assert_eq!(at, rig_lines + 2 + line, "{table}: {rendered}");
        }
        // An unknown key is refused by name.
        let (source, rig) = with_audio("latency = 3");
        let rendered = source.render(&rig.unwrap_err()[0]);
        assert!(rendered.contains("latency"), "{rendered}");
    }

    #[test]
    fn builtin_rig_is_the_simulated_otamatone() {
        let rig = Rig::builtin();
        assert_eq!(
            rig.instrument.source,
            PluginSource::Builtin("otamatone".into())
        );
        assert_eq!(
            rig.tuning.unwrap().source,
            PluginSource::Builtin("default".into())
        );
        assert_eq!(
            rig.hardware.unwrap().source,
            PluginSource::Builtin("sim".into())
        );
        assert_eq!(rig.origin, "built-in");
    }

    #[test]
    fn the_builtin_rigs_stem_is_within_the_arms_reach() {
        let rig = Rig::builtin();
        let placement = rig
            .instrument
            .placement
            .expect("the built-in rig places the otamatone");
        let stem = crate::plan::stem::Stem::from_placement(&placement).unwrap();
        assert_eq!(stem.length_mm, 150.0);
        stem.check_reach(&rig.arm.model, &rig.arm.tool_point(), 4.0, 10.0)
            .unwrap();
    }

    /// The simulated world holds the otamatone where the planner believes it is.
    #[test]
    fn the_builtin_rigs_simulated_otamatone_lies_where_the_rig_places_it() {
        let rig = Rig::builtin();
        let placement = rig.instrument.placement.unwrap();
        let config: toml::Table = toml::from_str(&rig.hardware.unwrap().config_toml).unwrap();
        let world = &config["otamatone"];
        let floats = |key: &str| -> Vec<f64> {
            world[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_float().or(v.as_integer().map(|i| i as f64)).unwrap())
                .collect()
        };
        assert_eq!(floats("top"), placement.top);
        assert_eq!(floats("toward"), placement.toward);
        assert_eq!(floats("normal"), placement.normal);
        assert_eq!(
            world["length_mm"].as_integer().unwrap() as f64,
            placement.length_mm
        );
    }

    #[test]
    fn the_builtin_rigs_hardware_is_the_simulator() {
        let rig = Rig::builtin();
        let hardware = rig.hardware.unwrap();
        let mut sim = crate::plugins::hardware(&hardware.source, &hardware.config_toml).unwrap();
        let info = sim.describe();
        assert_eq!(info.joints.len(), 7);
        assert_eq!(info.joints[0].name, "l_arm_joint1");
        let mut states = vec![servoscore_plugin_sdk::JointState::default(); 7];
        assert_eq!(sim.read_states(&mut states).unwrap(), 7);
        assert_eq!(states[0].stamp_ns, 5_000_000);
    }

    #[test]
    fn errors_name_the_line() {
        let source = SourceFile::new(
            "bad.toml",
            "name = \"x\"\n[instrument]\nplugn = \"otamatone\"\n",
        );
        let diags = Rig::parse(&source, Path::new(".")).unwrap_err();
        assert_eq!(source.line_col(diags[0].span.start).0, 3);
        assert!(
            diags[0].message.contains("unknown field `plugn`"),
            "{}",
            diags[0].message
        );
    }

    #[test]
    fn paths_are_relative_to_the_rig() {
        let source = SourceFile::new(
            "r.toml",
            "[instrument]\npath = \"lib/x.so\"\ncalibration = \"c.toml\"\n",
        );
        let rig = Rig::parse(&source, Path::new("/rigs")).unwrap();
        assert_eq!(
            rig.instrument.source,
            PluginSource::Path("/rigs/lib/x.so".into())
        );
        assert_eq!(
            rig.instrument.calibration,
            Some(PathBuf::from("/rigs/c.toml"))
        );
    }
}

pub mod setup;
