//! A test hardware plugin whose bus is stuck: two joints with proper limits that open, close
//! and report their (resting) states, but `write_goals` always fails. Only a check that sends
//! goals (`servoscore plugins check`) finds it before a performance does.

use serde::Deserialize;
use servoscore_plugin_sdk::guest::HardwarePlugin;
use servoscore_plugin_sdk::hardware::{JointGoal, JointState};
use servoscore_plugin_sdk::{Gains, Hardware, HardwareError, HardwareInfo, JointInfo, PluginError};

/// The message of every `write_goals`.
pub const STUCK: &str = "the bus is stuck: no goal reaches the servos";

/// The hardware.
#[derive(Debug)]
pub struct Stuck;

/// Only the engine's `robot` key, which it ignores.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub robot: Option<serde::de::IgnoredAny>,
}

impl Hardware for Stuck {
    fn describe(&self) -> HardwareInfo {
        HardwareInfo {
            name: "stuck-hardware".into(),
            joints: ["shoulder", "elbow"]
                .iter()
                .map(|name| JointInfo {
                    name: (*name).into(),
                    min_position: -1.0,
                    max_position: 1.0,
                    max_velocity: 2.0,
                    max_effort: 1.0,
                    resolution_rad: 0.0,
                    effort_resolution: 0.0,
                })
                .collect(),
            max_rate_hz: 500.0,
            supports_effort: false,
            has_audio: false,
            simulated: true,
        }
    }

    fn open(&mut self) -> Result<(), HardwareError> {
        Ok(())
    }

    fn close(&mut self) -> Result<(), HardwareError> {
        Ok(())
    }

    fn set_gains(&mut self, _gains: &Gains) -> Result<(), HardwareError> {
        Ok(())
    }

    fn write_goals(&mut self, _goals: &[JointGoal]) -> Result<(), HardwareError> {
        Err(HardwareError::Other(STUCK.into()))
    }

    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        let n = states.len().min(2);
        for state in &mut states[..n] {
            *state = JointState::default();
        }
        Ok(n)
    }
}

impl HardwarePlugin for Stuck {
    const NAME: &'static str = "stuck-hardware";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = Config;

    fn new(_config: Config) -> Result<Self, PluginError> {
        Ok(Stuck)
    }
}

servoscore_plugin_sdk::export_plugin!(hardware: Stuck);
