//! [`RigSetup`]: a rig made ready to move, what every run starts from (`play`, the scale
//! search, identification): the arm the rig names (read once, by [`crate::rig::Rig`]), the
//! stem placed in its frame, the hardware created with the rig's robot in its configuration,
//! the control rate, the gains, the clock and the watchdog. Its joint names are the hardware's,
//! in order: a mismatch is refused here, before anything moves.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use nalgebra::Vector3;
use servoscore_plugin_sdk::{Gains, Hardware, IdentifiedModel, JointModel};

use crate::plan::stem::{Stem, StemError};
use crate::plugins::{self, PluginError};
use crate::rig::Rig;
use crate::robot::RobotModel;
use crate::run::executor::{self, Clock, Safety};
use crate::run::safe_stop::StemLift;

/// Why a rig cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error(
        "the rig has no [instrument.placement]: say where the instrument lies in the robot's frame"
    )]
    NoPlacement,
    #[error("the rig has no [hardware]: name a hardware plugin (e.g. plugin = \"sim\")")]
    NoHardware,
    #[error("{0}")]
    Stem(#[from] StemError),
    #[error("{0}")]
    Plugin(#[from] PluginError),
    #[error("the controller-tuning plugin failed: {0}")]
    Tuning(String),
    #[error("the gains name joint '{joint}', which the robot does not have (joints: {joints})")]
    UnknownJoint { joint: String, joints: String },
    #[error(
        "the hardware's joints do not match the robot's: the hardware ({hardware}) has {}, the robot model ({robot}) has {}; make the rig's [robot] and [hardware] describe the same arm, joint for joint in chain order",
        .hardware_joints.join(", "),
        .robot_joints.join(", ")
    )]
    JointMismatch {
        hardware: String,
        hardware_joints: Vec<String>,
        robot: String,
        robot_joints: Vec<String>,
    },
}

/// The joint models the tuner gets until the joints are identified on the robot: the study's
/// identified models (Tables II and III), which the robot crate keeps by servo model
/// ([`crate::robot::servo`]), for each joint whose servo has one, with its servo model. A joint
/// whose servo the study did not identify is left out (its tuner gives it nothing, and the
/// servo keeps its own gains) until `servoscore identify` measures it.
pub fn published_joint_models(arm: &RobotModel) -> IdentifiedModel {
    IdentifiedModel {
        joints: arm
            .joints
            .iter()
            .filter_map(|joint| {
                let study = crate::robot::servo::spec(&joint.servo_model)?.study?;
                Some(JointModel {
                    joint: joint.name.clone(),
                    a: study.a,
                    b: study.b,
                    c: study.c,
                    motor: None,
                    limits: None,
                    servo_model: Some(joint.servo_model.clone()),
                    counts_per_rad: None,
                    controller_period_s: None,
                })
            })
            .collect(),
    }
}

/// A rig made ready to move: where its instrument lies, the arm, the hardware (created, not yet
/// opened), the control rate, the gains and the clock. [`crate::perform`] and the scale search
/// ([`crate::studies::calibrate`]) both start from it.
pub struct RigSetup {
    pub stem: Stem,
    pub arm: RobotModel,
    /// The tool point in the last link's frame (the fingertip), m.
    pub tool: Vector3<f64>,
    pub hardware: Box<dyn Hardware>,
    /// The control rate: the hardware config's `rate_hz`, else 200 Hz, at most the hardware's.
    pub rate_hz: f64,
    /// Each joint's goal resolution, rad (the hardware's [`JointInfo::resolution_rad`]; 0:
    /// continuous).
    ///
    /// [`JointInfo::resolution_rad`]: servoscore_plugin_sdk::JointInfo::resolution_rad
    pub steps: Vec<f64>,
    /// `--gains`, else the rig's controller-tuning plugin's, fed [`published_joint_models`].
    pub gains: Gains,
    pub clock: Clock,
    /// When the executor stops by itself (the rig's `[control]`).
    pub watchdog: executor::Watchdog,
    /// The input to listen through: the rig's `[audio]`, when the hardware has no audio of its
    /// own (with audio of its own the hardware's is heard, and `[audio]` is not used).
    pub microphone: Option<servoscore_capture::CaptureConfig>,
}

impl std::fmt::Debug for RigSetup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RigSetup")
            .field("stem", &self.stem)
            .field("rate_hz", &self.rate_hz)
            .field("clock", &self.clock)
            .finish_non_exhaustive()
    }
}

impl RigSetup {
    /// Places the rig's instrument, creates its hardware (with `seed` overriding the config's
    /// `seed`) and decides the gains (`gains`, else the rig's tuner's).
    pub fn new(rig: &Rig, gains: Option<&Gains>, seed: Option<u64>) -> Result<Self, SetupError> {
        let placement = rig
            .instrument
            .placement
            .as_ref()
            .ok_or(SetupError::NoPlacement)?;
        let hardware_ref = rig.hardware.as_ref().ok_or(SetupError::NoHardware)?;
        let stem = Stem::from_placement(placement)?;
        let arm = rig.arm.model.clone();
        let mut config: toml::Table = toml::from_str(&hardware_ref.config_toml).unwrap_or_default();
        if let Some(seed) = seed {
            config.insert("seed".into(), toml::Value::Integer(seed as i64));
        }
        // The hardware is told which arm it drives (a simulator simulates it), unless its own
        // configuration says.
        if !config.contains_key(servoscore_plugin_sdk::ROBOT_CONFIG_KEY)
            && let Ok(robot) = toml::Value::try_from(&rig.robot)
        {
            config.insert(servoscore_plugin_sdk::ROBOT_CONFIG_KEY.into(), robot);
        }
        let hardware = plugins::hardware(
            &hardware_ref.source,
            &toml::to_string(&config).unwrap_or_default(),
        )?;
        let info = hardware.describe();
        let hardware_joints: Vec<String> = info.joints.iter().map(|j| j.name.clone()).collect();
        let robot_joints: Vec<String> = arm.joints.iter().map(|j| j.name.clone()).collect();
        if hardware_joints != robot_joints {
            return Err(SetupError::JointMismatch {
                hardware: hardware_ref.source.to_string(),
                hardware_joints,
                robot: arm.name.clone(),
                robot_joints,
            });
        }
        let gains = match gains {
            Some(gains) => gains.clone(),
            None => match &rig.tuning {
                Some(tuning) => plugins::tuner(&tuning.source, &tuning.config_toml)?
                    .compute_gains(&published_joint_models(&arm))
                    .map_err(|e| SetupError::Tuning(e.0))?,
                None => Gains::default(),
            },
        };
        if let Some(g) = gains
            .joints
            .iter()
            .find(|g| !arm.joints.iter().any(|j| j.name == g.joint))
        {
            return Err(SetupError::UnknownJoint {
                joint: g.joint.clone(),
                joints: arm
                    .joints
                    .iter()
                    .map(|j| j.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        Ok(RigSetup {
            stem,
            arm,
            tool: rig.arm.tool_point(),
            hardware,
            rate_hz: rate_of(&config, info.max_rate_hz),
            steps: info.joints.iter().map(|j| j.resolution_rad).collect(),
            gains,
            clock: if info.simulated {
                Clock::Simulated
            } else {
                Clock::RealTime
            },
            watchdog: rig.control.watchdog(),
            microphone: match &rig.audio {
                Some(audio) if !info.has_audio => Some(audio.capture.clone()),
                Some(_) => {
                    log::info!(
                        "the hardware has audio of its own: the rig's [audio] input is not used"
                    );
                    None
                }
                None => None,
            },
        })
    }
}

impl RigSetup {
    /// The safe stop every run on this rig uses: `interrupt` (Ctrl-C) stops it, the finger is
    /// lifted [`crate::run::safe_stop::SAFE_LIFT_MM`] off the stem and checked from the
    /// measured angles through the arm model, the stem and the tool
    /// ([`StemLift`]), the rig's watchdog applies.
    pub fn safety<'a>(&self, interrupt: Option<&'a AtomicBool>) -> Safety<'a> {
        Safety {
            interrupt,
            lift: Some(Arc::new(StemLift {
                arm: self.arm.clone(),
                stem: self.stem.clone(),
                tool: self.tool,
            })),
            watchdog: self.watchdog,
        }
    }
}

/// The control rate: the hardware config's `rate_hz` (the simulator's), else 200 Hz, at most
/// what the hardware supports.
fn rate_of(config: &toml::Table, max_rate_hz: f64) -> f64 {
    let rate = match config.get("rate_hz") {
        Some(toml::Value::Integer(i)) => *i as f64,
        Some(toml::Value::Float(f)) => *f,
        _ => 200.0,
    };
    rate.min(max_rate_hz)
}
