//! {{name}}: a servoscore hardware plugin, written by `servoscore new-plugin`.
//!
//! An ideal arm: every joint is where it was last told to be, at once. Replace the bodies of
//! `open`, `close`, `write_goals` and `read_states` with your device's; keep every method, each
//! says when the engine calls it.
//!
//! Thread rules (docs/plugins.md §2): `[any]` may be called from any thread, and must be cheap;
//! `[setup]` (open, close, set_gains, follow_plan) may block; `[control]` (write_goals, read_states,
//! read_audio) runs on the control thread at the control rate: no allocation, no blocking, and
//! retry a transient error within the cycle yourself. The engine never calls one instance from
//! two threads at once (hence `Send`).

use serde::Deserialize;
use servoscore_plugin_sdk::abi::{GOAL_EFFORT, GOAL_POSITION};
use servoscore_plugin_sdk::guest::HardwarePlugin;
use servoscore_plugin_sdk::hardware::{JointGoal, JointState};
use servoscore_plugin_sdk::{
    ConfigKey, Gains, Hardware, HardwareError, HardwareInfo, JointInfo, PluginError,
};

/// The name a rig's `[hardware] plugin = "{{name}}"` uses.
pub const NAME: &str = "{{name}}";

/// The `[hardware.config]` table of a rig. Unknown keys are refused.
#[derive(Debug, Clone, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The joints, in the order of the rig's robot model (the engine refuses to move when the
    /// names differ from the robot's).
    pub joints: Vec<String>,
    /// Every joint's position limits, rad.
    pub min_position: f64,
    pub max_position: f64,
    /// The engine puts the rig's `[robot]` table here; this plugin does not need it.
    pub robot: Option<serde::de::IgnoredAny>,
}

impl Default for Config {
    fn default() -> Config {
        Config {
            joints: vec!["joint1".into()],
            min_position: -1.5,
            max_position: 1.5,
            robot: None,
        }
    }
}

/// The arm.
#[derive(Debug)]
pub struct {{type}} {
    info: HardwareInfo,
    /// Each joint's last goal, allocated once in `new` (the control loop allocates nothing).
    goals: Vec<JointGoal>,
    open: bool,
    /// Monotonic time of `open`, for the states' stamps.
    opened_at: std::time::Instant,
}

impl Hardware for {{type}} {
    /// `[any]`, cheap and non-blocking; the engine reads it once, so it must not change.
    fn describe(&self) -> HardwareInfo {
        self.info.clone()
    }

    /// `[setup]`: connect to the device and prepare it.
    fn open(&mut self) -> Result<(), HardwareError> {
        self.open = true;
        self.opened_at = std::time::Instant::now();
        Ok(())
    }

    /// `[setup]`: leave the device safe (torque off, or at rest). Also called after a safe stop.
    fn close(&mut self) -> Result<(), HardwareError> {
        self.open = false;
        Ok(())
    }

    /// `[setup]`: the gains the rig's tuner (or --gains) computed, one entry per joint.
    fn set_gains(&mut self, _gains: &Gains) -> Result<(), HardwareError> {
        Ok(())
    }

    /// `[control]`: one goal per joint, in `describe().joints` order.
    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
        if !self.open {
            return Err(HardwareError::Other("write_goals before open".into()));
        }
        if goals.len() != self.goals.len() {
            return Err(HardwareError::Other(format!(
                "{} goals for {} joints",
                goals.len(),
                self.goals.len()
            )));
        }
        for (slot, goal) in self.goals.iter_mut().zip(goals) {
            match goal.mode {
                GOAL_POSITION => *slot = *goal,
                GOAL_EFFORT => return Err(HardwareError::Unsupported("effort goals".into())),
                other => return Err(HardwareError::Other(format!("unknown goal mode {other}"))),
            }
        }
        Ok(())
    }

    /// `[control]`: fill one state per joint (at most `states.len()`), return how many.
    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        if !self.open {
            return Err(HardwareError::Other("read_states before open".into()));
        }
        let stamp_ns = self.opened_at.elapsed().as_nanos() as u64;
        for (state, goal) in states.iter_mut().zip(&self.goals) {
            *state = JointState {
                position: goal.position,
                velocity: goal.velocity,
                stamp_ns,
                ..JointState::default()
            };
        }
        Ok(states.len().min(self.goals.len()))
    }

    // read_audio: the trait's default says `Unsupported`, right for `has_audio: false`. With a
    // microphone, return the samples captured since the last call without blocking.

    // follow_plan (`[setup]`, before a piece's first cycle): the trait's default answers false,
    // so the goals come cycle by cycle through write_goals. Hardware that executes a whole
    // trajectory itself (a ROS 2 FollowJointTrajectory action) sends it there and answers true.
}

impl HardwarePlugin for {{type}} {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = Config;

    /// `[setup]`: checks the configuration (errors name the key) without touching the device.
    fn new(config: Config) -> Result<Self, PluginError> {
        if config.joints.is_empty() {
            return Err(PluginError("configuration: joints = []: name at least one joint".into()));
        }
        if !(config.min_position.is_finite()
            && config.max_position.is_finite()
            && config.min_position < config.max_position)
        {
            return Err(PluginError(format!(
                "configuration: min_position = {}, max_position = {}: must be finite and rising",
                config.min_position, config.max_position
            )));
        }
        let rest = 0.0_f64.clamp(config.min_position, config.max_position);
        let joints = config
            .joints
            .iter()
            .map(|name| JointInfo {
                name: name.clone(),
                min_position: config.min_position,
                max_position: config.max_position,
                max_velocity: 5.0,
                max_effort: 1.0,
                resolution_rad: 0.0,
                effort_resolution: 0.0,
            })
            .collect();
        Ok({{type}} {
            info: HardwareInfo {
                name: NAME.into(),
                joints,
                max_rate_hz: 1000.0,
                supports_effort: false,
                has_audio: false,
                // No clock of its own: the engine paces it in real time.
                simulated: false,
            },
            goals: vec![
                JointGoal {
                    position: rest,
                    ..JointGoal::default()
                };
                config.joints.len()
            ],
            open: false,
            opened_at: std::time::Instant::now(),
        })
    }

    /// What `servoscore plugins check` prints; it also tries each default against `Config`.
    fn config_schema() -> Option<Vec<ConfigKey>> {
        Some(vec![
            ConfigKey::new("joints", "array of strings", "the joint names, in the robot's order")
                .with_default("[\"joint1\"]"),
            ConfigKey::new("min_position", "number", "every joint's lower limit, rad")
                .with_default("-1.5"),
            ConfigKey::new("max_position", "number", "every joint's upper limit, rad")
                .with_default("1.5"),
            ConfigKey::new("robot", "table", "the rig's [robot], put here by the engine"),
        ])
    }
}

// The library's one exported symbol, `servoscore_plugin_entry`: once, in this cdylib crate.
servoscore_plugin_sdk::export_plugin!(hardware: {{type}});
