//! An example external **hardware** plugin that is not a robot arm: `midiout` plays the score
//! on a MIDI synthesiser.
//!
//! The engine drives it like any arm: joint goals in, joint states out, at the control rate in
//! real time. Behind it there is no servo: each joint is exactly where its last goal put it
//! (held inside its limits: a goal outside them is not followed past them), the fingertip is
//! found from the rig's arm model (the `robot` table the engine passes to every hardware plugin),
//! and where the fingertip presses the stem described by `[hardware.config.stem]`, the stem's
//! law gives the pitch. That pitch goes out as MIDI: one note on the nearest key with pitch bend
//! for the rest (see [`voice`]), so slides, vibrato and intonation are heard as the robot would
//! play them, on any synthesiser connected to the port.
//!
//! The stem is the simulator's instrument (`servoscore_sim::otamatone`), so the contact and the
//! stem law are the simulator's own; its defaults here are the otamatone plugin's nominal
//! calibration, so a rig that plays with the nominal calibration is heard in tune.
//!
//! MIDI goes out through `midir`: ALSA's sequencer on Linux, or a JACK server with
//! `--features jack`. `port = "…"` connects to the first output port whose name contains it
//! (say `"FLUID"` for FluidSynth); without it the plugin opens a port of its own, `servoscore:out`
//! (ALSA: `aconnect`, JACK: `jack_connect`, to wire it to a synthesiser).
//!
//! Thread rules are the SDK's (`[setup]`, `[control]`, `[any]` on each `Hardware` method):
//! `write_goals` hands MIDI messages to the MIDI system without waiting for them to be
//! delivered (an ALSA sequencer event or a JACK ring buffer write).

pub mod voice;

use midir::{MidiOutput, MidiOutputConnection};
use nalgebra::Vector3;
use serde::Deserialize;
use servoscore_plugin_sdk::abi::GOAL_EFFORT;
use servoscore_plugin_sdk::guest::HardwarePlugin;
use servoscore_plugin_sdk::hardware::{JointGoal, JointState};
use servoscore_plugin_sdk::{ConfigKey, Gains, Hardware, HardwareError, HardwareInfo, PluginError};
use servoscore_robot::{RobotModel, RobotSpec};
use servoscore_sim::otamatone::{Otamatone, OtamatoneWorld};
use std::time::Instant;
use voice::{Voice, VoiceSettings};

/// The fastest control rate it takes, Hz.
pub const MAX_RATE_HZ: f64 = 1000.0;

/// The nominal calibration's head frequency (D6 at A4 = 440 Hz) and `a = L/7` for its 150 mm
/// ribbon: the otamatone plugin's nominal model, so a nominally calibrated rig is in tune.
const NOMINAL_HEAD_HZ: f64 = 1_174.659_071_669_630_3;
const NOMINAL_A_MM: f64 = 150.0 / 7.0;

/// The `[hardware.config]` table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MidiOutConfig {
    /// Connect to the first MIDI output port whose name contains this (case-insensitive);
    /// none: open a port of our own, `<client_name>:out`.
    #[serde(default)]
    pub port: Option<String>,
    /// The MIDI client's name.
    #[serde(default = "default_client_name")]
    pub client_name: String,
    /// MIDI channel, 1–16.
    #[serde(default = "default_channel")]
    pub channel: u8,
    /// Note-on velocity, 1–127.
    #[serde(default = "default_velocity")]
    pub velocity: u8,
    /// The synthesiser's pitch-bend range, semitones each way.
    #[serde(default = "default_bend_range")]
    pub bend_range_semitones: f64,
    /// Concert pitch, Hz.
    #[serde(default = "default_a4")]
    pub a4_hz: f64,
    /// The control rate, Hz.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// The instrument the fingertip plays; default: the built-in rig's (rigs/sim.toml).
    #[serde(default)]
    pub stem: Stem,
    /// The arm (the rig's `[robot]` table, put here by the engine); none: the Sciurus17 left arm.
    #[serde(default)]
    pub robot: Option<RobotSpec>,
}

/// `[hardware.config.stem]`: where the stem lies and what it sounds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stem {
    /// The top of the stem (position 0 mm), m, in the arm's base frame.
    pub top: [f64; 3],
    /// A point further along the stem toward the head, m.
    pub toward: [f64; 3],
    /// The outward surface normal (the finger presses along −normal).
    pub normal: [f64; 3],
    /// Playable ribbon length, mm.
    pub length_mm: f64,
    /// The frequency with the contact at the head end, Hz.
    #[serde(default = "default_head_hz")]
    pub head_hz: f64,
    /// The stem law's `a = R0/ρ`, mm: f(x) = head_hz · a / (a + L − x).
    #[serde(default = "default_a_mm")]
    pub a_mm: f64,
    /// A note sounds while the fingertip is more than this below the surface, mm.
    #[serde(default = "default_threshold_mm")]
    pub threshold_mm: f64,
}

impl Default for Stem {
    /// The built-in rig's stem (rigs/sim.toml's `[instrument.placement]`), with the nominal law.
    fn default() -> Stem {
        Stem {
            top: [0.25, 0.10, 0.15],
            toward: [0.25, 0.30, 0.15],
            normal: [0.0, 0.0, 1.0],
            length_mm: 150.0,
            head_hz: default_head_hz(),
            a_mm: default_a_mm(),
            threshold_mm: default_threshold_mm(),
        }
    }
}

fn default_client_name() -> String {
    "servoscore".into()
}
fn default_channel() -> u8 {
    1
}
fn default_velocity() -> u8 {
    100
}
fn default_bend_range() -> f64 {
    2.0
}
fn default_a4() -> f64 {
    440.0
}
fn default_rate() -> f64 {
    200.0
}
fn default_head_hz() -> f64 {
    NOMINAL_HEAD_HZ
}
fn default_a_mm() -> f64 {
    NOMINAL_A_MM
}
fn default_threshold_mm() -> f64 {
    0.5
}

impl Stem {
    /// The simulator's instrument with this geometry and law. Its contact force is taken as
    /// 1 N per mm of depth, so its force threshold is `threshold_mm`; its sound is not used.
    fn world(&self) -> OtamatoneWorld {
        OtamatoneWorld {
            top: self.top,
            toward: self.toward,
            normal: self.normal,
            length_mm: self.length_mm,
            head_hz: self.head_hz,
            a_mm: self.a_mm,
            stiffness_n_per_mm: 1.0,
            threshold_n: self.threshold_mm,
            level: 0.0,
            reverb: None,
            mains: None,
        }
    }
}

/// The plugin.
pub struct MidiOut {
    config: MidiOutConfig,
    model: RobotModel,
    /// The fingertip in the tip frame.
    tool: Vector3<f64>,
    stem: Otamatone,
    /// Where each joint is, rad, and how fast it got there, rad/s.
    angles: Vec<f64>,
    velocities: Vec<f64>,
    voice: Voice,
    connection: Option<MidiOutputConnection>,
    /// The name of the port it sends to, once open.
    port_name: Option<String>,
    clock: Instant,
}

impl MidiOut {
    /// Checks the configuration and builds the arm; opens nothing yet.
    pub fn new(config: MidiOutConfig) -> Result<MidiOut, PluginError> {
        if !(config.rate_hz > 0.0 && config.rate_hz <= MAX_RATE_HZ) {
            return Err(PluginError(format!(
                "rate_hz = {} must be in (0, {MAX_RATE_HZ}]",
                config.rate_hz
            )));
        }
        if !(config.stem.threshold_mm >= 0.0 && config.stem.threshold_mm.is_finite()) {
            return Err(PluginError(format!(
                "stem.threshold_mm = {} must not be negative",
                config.stem.threshold_mm
            )));
        }
        if config.client_name.trim().is_empty() {
            return Err(PluginError("client_name must not be empty".into()));
        }
        let settings = VoiceSettings {
            channel: config.channel,
            velocity: config.velocity,
            bend_range_semitones: config.bend_range_semitones,
            a4_hz: config.a4_hz,
        };
        settings.check().map_err(PluginError)?;
        let stem = Otamatone::new(&config.stem.world())
            .map_err(|e| PluginError(format!("[stem]: {}", e.trim_start_matches("otamatone: "))))?;
        let arm = config
            .robot
            .clone()
            .unwrap_or_default()
            .load(None)
            .map_err(|e| PluginError(format!("the arm: {e}")))?;
        let angles = arm.model.init_pose.clone();
        Ok(MidiOut {
            velocities: vec![0.0; angles.len()],
            angles,
            tool: arm.tool.translation.vector,
            model: arm.model,
            stem,
            voice: Voice::new(settings),
            connection: None,
            port_name: None,
            clock: Instant::now(),
            config,
        })
    }

    /// The port it sends to, once open.
    pub fn port_name(&self) -> Option<&str> {
        self.port_name.as_deref()
    }

    /// The pitch the stem sounds with the arm where it is now, Hz; `None`: silent.
    pub fn sounding_hz(&self) -> Option<f64> {
        let tip = self.model.tool_position(&self.angles, &self.tool);
        let contact = self.stem.contact(&tip);
        self.stem
            .sounds(&contact)
            .then(|| self.stem.hz_at(contact.position_mm))
    }

    /// Sends through the open connection; the first failure is the cycle's error.
    fn play(&mut self, hz: Option<f64>) -> Result<(), HardwareError> {
        let Some(connection) = self.connection.as_mut() else {
            return Err(HardwareError::Other(
                "the MIDI port is not open (open comes first)".into(),
            ));
        };
        let mut failed = None;
        self.voice.update(hz, &mut |message| {
            if let Err(e) = connection.send(message)
                && failed.is_none()
            {
                failed = Some(e);
            }
        });
        match failed {
            None => Ok(()),
            Some(e) => Err(HardwareError::Other(format!(
                "sending MIDI to {}: {e}",
                self.port_name.as_deref().unwrap_or("the port")
            ))),
        }
    }
}

/// Opens the MIDI system as `client` and connects to the first output port whose name contains
/// `wanted`, or opens a port of its own. The errors say what there is and what to do.
fn connect(client: &str, wanted: Option<&str>) -> Result<(MidiOutputConnection, String), String> {
    let output = MidiOutput::new(client).map_err(|e| {
        format!(
            "cannot open the MIDI system ({}): {e}; {}",
            BACKEND.0, BACKEND.1
        )
    })?;
    let Some(wanted) = wanted else {
        return own_port(output, client);
    };
    let ports = output.ports();
    let names: Vec<String> = ports
        .iter()
        .map(|p| output.port_name(p).unwrap_or_else(|_| "?".into()))
        .collect();
    let lower = wanted.to_lowercase();
    let Some(index) = names.iter().position(|n| n.to_lowercase().contains(&lower)) else {
        return Err(format!(
            "no MIDI output port's name contains {wanted:?}; the ports now are: {} (start the synthesiser first, or leave `port` out to open a port of servoscore's own)",
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        ));
    };
    let name = names[index].clone();
    let connection = output
        .connect(&ports[index], "out")
        .map_err(|e| format!("connecting to the MIDI port {name:?}: {e}"))?;
    Ok((connection, name))
}

#[cfg(unix)]
fn own_port(output: MidiOutput, client: &str) -> Result<(MidiOutputConnection, String), String> {
    use midir::os::unix::VirtualOutput;
    let connection = output
        .create_virtual("out")
        .map_err(|e| format!("opening the MIDI port {client}:out: {e}"))?;
    Ok((connection, format!("{client}:out")))
}

#[cfg(not(unix))]
fn own_port(_output: MidiOutput, _client: &str) -> Result<(MidiOutputConnection, String), String> {
    Err(
        "this system cannot open a MIDI port of servoscore's own: set `port` to a synthesiser's"
            .into(),
    )
}

/// Which MIDI system this build talks to, and what to check when it cannot be opened.
#[cfg(feature = "jack")]
const BACKEND: (&str, &str) = (
    "a JACK client",
    "is a JACK server running (jackd, or PipeWire's JACK), and JACK_DEFAULT_SERVER set to its name if it is not the default?",
);
#[cfg(all(target_os = "linux", not(feature = "jack")))]
const BACKEND: (&str, &str) = (
    "ALSA's sequencer",
    "does /dev/snd/seq exist (the snd-seq kernel module), and may this user open it (group audio)? Without it, build with --features jack and run a JACK server",
);
#[cfg(all(not(target_os = "linux"), not(feature = "jack")))]
const BACKEND: (&str, &str) = ("the system's MIDI", "is a MIDI device or driver present?");

impl Hardware for MidiOut {
    fn describe(&self) -> HardwareInfo {
        HardwareInfo {
            name: "midiout".into(),
            joints: self
                .model
                .joints
                .iter()
                .map(|j| servoscore_sim::joint_info(j, 0.0))
                .collect(),
            max_rate_hz: MAX_RATE_HZ,
            supports_effort: false,
            has_audio: false,
            // MIDI is heard as it is sent: the engine runs it in real time.
            simulated: false,
        }
    }

    fn open(&mut self) -> Result<(), HardwareError> {
        if self.connection.is_some() {
            return Ok(());
        }
        let (connection, name) = connect(&self.config.client_name, self.config.port.as_deref())
            .map_err(HardwareError::Other)?;
        // JACK applies a new connection from its next cycle: what is sent before it is lost.
        #[cfg(feature = "jack")]
        std::thread::sleep(std::time::Duration::from_millis(100));
        self.connection = Some(connection);
        self.port_name = Some(name);
        self.clock = Instant::now();
        // Whatever the synthesiser held from before (a note, a bend) ends now.
        let mut voice = self.voice.clone();
        let connection = self.connection.as_mut().expect("just opened");
        voice.silence(&mut |m| {
            let _ = connection.send(m);
        });
        self.voice = voice;
        Ok(())
    }

    fn close(&mut self) -> Result<(), HardwareError> {
        let Some(mut connection) = self.connection.take() else {
            return Ok(());
        };
        let mut failed = None;
        self.voice.silence(&mut |m| {
            if let Err(e) = connection.send(m) {
                failed.get_or_insert(e);
            }
        });
        // JACK delivers from a ring buffer in its next process cycles, and midir cannot say when
        // that is done: give it half a second (many cycles, even on a busy machine) before the
        // port goes away. ALSA's sequencer has the events already.
        #[cfg(feature = "jack")]
        std::thread::sleep(std::time::Duration::from_millis(500));
        connection.close();
        match failed {
            None => Ok(()),
            Some(e) => Err(HardwareError::Other(format!(
                "silencing the MIDI port {}: {e} (a note may still sound: send All Notes Off from the synthesiser)",
                self.port_name.as_deref().unwrap_or("?")
            ))),
        }
    }

    /// There are no servos to tune: gains are accepted for the joints it has.
    fn set_gains(&mut self, gains: &Gains) -> Result<(), HardwareError> {
        for g in &gains.joints {
            if !self.model.joints.iter().any(|j| j.name == g.joint) {
                return Err(HardwareError::Other(format!(
                    "gains for {:?}, a joint this arm does not have (it has {})",
                    g.joint,
                    self.model.joint_names()
                )));
            }
        }
        Ok(())
    }

    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
        if goals.len() != self.angles.len() {
            return Err(HardwareError::Other(format!(
                "{} goals for {} joints",
                goals.len(),
                self.angles.len()
            )));
        }
        if let Some(i) = goals.iter().position(|g| g.mode == GOAL_EFFORT) {
            return Err(HardwareError::Unsupported(format!(
                "an effort goal for {}: the MIDI output's joints take positions only",
                self.model.joints[i].name
            )));
        }
        for (i, (goal, joint)) in goals.iter().zip(&self.model.joints).enumerate() {
            let angle = joint.clamp(goal.position);
            self.velocities[i] = (angle - self.angles[i]) * self.config.rate_hz;
            self.angles[i] = angle;
        }
        let hz = self.sounding_hz();
        self.play(hz)
    }

    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        let stamp_ns = u64::try_from(self.clock.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let n = states.len().min(self.angles.len());
        for (i, state) in states.iter_mut().enumerate().take(n) {
            *state = JointState {
                position: self.angles[i],
                velocity: self.velocities[i],
                effort: 0.0,
                stamp_ns,
                flags: 0,
                reserved: 0,
            };
        }
        Ok(n)
    }
}

impl HardwarePlugin for MidiOut {
    const NAME: &'static str = "midiout";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = MidiOutConfig;

    fn new(config: MidiOutConfig) -> Result<Self, PluginError> {
        MidiOut::new(config)
    }

    /// The keys of [`MidiOutConfig`], for `servoscore plugins check midiout`.
    fn config_schema() -> Option<Vec<ConfigKey>> {
        Some(vec![
            ConfigKey::new(
                "port",
                "string",
                "connect to the first MIDI output port whose name contains this (case-insensitive); none: open servoscore's own port <client_name>:out",
            ),
            ConfigKey::new("client_name", "string", "the MIDI client's name")
                .with_default(format!("{:?}", default_client_name())),
            ConfigKey::new("channel", "integer", "MIDI channel, 1 to 16")
                .with_default(default_channel().to_string()),
            ConfigKey::new("velocity", "integer", "note-on velocity, 1 to 127")
                .with_default(default_velocity().to_string()),
            ConfigKey::new(
                "bend_range_semitones",
                "number",
                "the synthesiser's pitch-bend range, semitones each way (more than 0, at most 24)",
            )
            .with_default(format!("{:?}", default_bend_range())),
            ConfigKey::new("a4_hz", "number", "concert pitch, Hz")
                .with_default(format!("{:?}", default_a4())),
            ConfigKey::new("rate_hz", "number", "the control rate, Hz, in (0, 1000]")
                .with_default(format!("{:?}", default_rate())),
            ConfigKey::new(
                "stem",
                "table",
                "the instrument the fingertip plays: top, toward, normal (m), length_mm, head_hz, a_mm, threshold_mm; default: the built-in rig's stem, the nominal otamatone's law, 0.5 mm",
            ),
            ConfigKey::new(
                "robot",
                "table",
                "the arm: the rig's [robot], put here by the engine; none: the Sciurus17 left arm",
            ),
        ])
    }
}

servoscore_plugin_sdk::export_plugin!(hardware: MidiOut);

#[cfg(test)]
mod tests {
    use super::*;

    /// The built-in rig's stem (rigs/sim.toml's placement).
    const STEM: &str = "[stem]\ntop = [0.25, 0.10, 0.15]\ntoward = [0.25, 0.30, 0.15]\nnormal = [0.0, 0.0, 1.0]\nlength_mm = 150\n";

    fn plugin(extra: &str) -> Result<MidiOut, PluginError> {
        let config: MidiOutConfig = toml::from_str(&format!("{extra}\n{STEM}")).unwrap();
        MidiOut::new(config)
    }

    #[test]
    fn the_arm_at_rest_is_silent_and_its_joints_are_the_models() {
        let p = plugin("").unwrap();
        assert_eq!(p.describe().joints.len(), 7);
        assert_eq!(p.describe().joints[0].name, "l_arm_joint1");
        assert!(!p.describe().simulated);
        assert_eq!(p.sounding_hz(), None);
    }

    #[test]
    fn the_fingertip_pressed_into_the_stem_sounds_the_stem_law() {
        let mut p = plugin("").unwrap();
        // Put the fingertip 2 mm below the surface, 75 mm along the stem, by inverse kinematics.
        let target = Vector3::new(0.25, 0.175, 0.148);
        let rest = p.model.init_pose.clone();
        let solution = p
            .model
            .ik(&target, &p.tool, &rest, &rest, &Default::default());
        assert!(solution.converged, "the built-in rig reaches its stem");
        p.angles = solution.q;
        let hz = p.sounding_hz().expect("pressed 2 mm deep");
        let want = NOMINAL_HEAD_HZ * NOMINAL_A_MM / (NOMINAL_A_MM + 150.0 - 75.0);
        assert!((hz - want).abs() < 0.01 * want, "{hz} vs {want}");
        // Lifted 5 mm above the surface: silent.
        let lifted = Vector3::new(0.25, 0.175, 0.155);
        p.angles = p
            .model
            .ik(
                &lifted,
                &p.tool,
                &p.angles.clone(),
                &rest,
                &Default::default(),
            )
            .q;
        assert_eq!(p.sounding_hz(), None);
    }

    #[test]
    fn goals_outside_the_limits_are_held_at_the_limits_and_effort_is_refused() {
        let mut p = plugin("").unwrap();
        // Without a port the goals are still taken before the send fails.
        let upper = p.model.joints[0].upper;
        let mut goals = vec![JointGoal::default(); 7];
        for (g, a) in goals.iter_mut().zip(&p.angles) {
            g.position = *a;
        }
        goals[0].position = upper + 1.0;
        assert!(p.write_goals(&goals).is_err(), "not open");
        assert_eq!(p.angles[0], upper);
        goals[1].mode = GOAL_EFFORT;
        assert!(matches!(
            p.write_goals(&goals),
            Err(HardwareError::Unsupported(m)) if m.contains("l_arm_joint2")
        ));
    }

    #[test]
    fn bad_configuration_names_the_key() {
        for (extra, key) in [
            ("channel = 17", "channel = 17"),
            ("velocity = 0", "velocity = 0"),
            ("rate_hz = 0", "rate_hz = 0"),
            ("bend_range_semitones = -1", "bend_range_semitones = -1"),
            ("client_name = \" \"", "client_name"),
        ] {
            let Err(e) = plugin(extra) else {
                panic!("{extra} is refused")
            };
            assert!(e.0.contains(key), "{extra}: {e}");
        }
        let config: Result<MidiOutConfig, _> = toml::from_str(&format!("colour = 1\n{STEM}"));
        assert!(config.unwrap_err().to_string().contains("colour"));
        let config: Result<MidiOutConfig, _> = toml::from_str("[stem]\nlength_mm = 150");
        assert!(config.unwrap_err().to_string().contains("top"));
        // Without a stem: the built-in rig's, which the test's STEM repeats.
        let default: MidiOutConfig = toml::from_str("").unwrap();
        let stem: MidiOutConfig = toml::from_str(STEM).unwrap();
        assert_eq!(default.stem.world(), stem.stem.world());
    }
}
