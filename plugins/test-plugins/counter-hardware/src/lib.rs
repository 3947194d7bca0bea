//! A test hardware plugin with no device behind it: each joint's state echoes its last goal
//! (position, velocity and effort as written), and every `read_states` call stamps the states
//! with the next value of a counter (1, 2, 3, …) instead of a clock. Used for the ABI-cost
//! benchmark and the hardware-adapter tests.
//!
//! `write_goals` and `read_states` copy between the host's buffers and a goal array allocated
//! once in [`HardwarePlugin::new`]: on success they allocate nothing (only an error message
//! does).
//!
//! The crate is both a `cdylib` (the plugin, loaded at run time) and an `rlib`, so that a
//! benchmark can link [`CounterHardware`] statically too. The rlib also carries the exported
//! entry symbol, so link at most one such crate into any binary.
//!
//! Configuration: `joints = 7` (1 to [`MAX_JOINTS`], default 7).

use serde::Deserialize;
use servoscore_plugin_sdk::guest::HardwarePlugin;
use servoscore_plugin_sdk::hardware::{JointGoal, JointState};
use servoscore_plugin_sdk::{Gains, Hardware, HardwareError, HardwareInfo, JointInfo, PluginError};

/// The most joints it accepts.
pub const MAX_JOINTS: usize = 64;

/// The echoing hardware.
#[derive(Debug, Clone)]
pub struct CounterHardware {
    /// The last goal of each joint (all zero until written).
    goals: Vec<JointGoal>,
    /// The stamp of the last `read_states`.
    counter: u64,
    open: bool,
}

/// Its configuration.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CounterConfig {
    /// How many joints, named `joint0`, `joint1`, ….
    #[serde(default = "default_joints")]
    pub joints: usize,
    /// The rig's `[robot]`, which the engine passes to every hardware plugin; a counter has no
    /// arm to build from it.
    #[serde(default)]
    pub robot: Option<serde::de::IgnoredAny>,
}

fn default_joints() -> usize {
    7
}

impl Default for CounterConfig {
    fn default() -> CounterConfig {
        CounterConfig {
            robot: None,
            joints: default_joints(),
        }
    }
}

impl CounterHardware {
    /// The stamp the last `read_states` gave (0 before the first).
    pub fn counter(&self) -> u64 {
        self.counter
    }

    /// Whether `open` was called (and `close` not since). Goals and states work either way.
    pub fn is_open(&self) -> bool {
        self.open
    }
}

impl Hardware for CounterHardware {
    fn describe(&self) -> HardwareInfo {
        HardwareInfo {
            name: "counter-hardware".into(),
            joints: (0..self.goals.len())
                .map(|i| JointInfo {
                    name: format!("joint{i}"),
                    min_position: -std::f64::consts::PI,
                    max_position: std::f64::consts::PI,
                    max_velocity: 10.0,
                    max_effort: 5.0,
                    resolution_rad: 0.0,
                    effort_resolution: 0.0,
                })
                .collect(),
            max_rate_hz: 10_000.0,
            supports_effort: true,
            has_audio: false,
            simulated: true,
        }
    }

    fn open(&mut self) -> Result<(), HardwareError> {
        self.open = true;
        Ok(())
    }

    fn close(&mut self) -> Result<(), HardwareError> {
        self.open = false;
        Ok(())
    }

    fn set_gains(&mut self, gains: &Gains) -> Result<(), HardwareError> {
        let joints = self.goals.len();
        for g in &gains.joints {
            let known = g
                .joint
                .strip_prefix("joint")
                .and_then(|i| i.parse::<usize>().ok())
                .is_some_and(|i| i < joints && g.joint == format!("joint{i}"));
            if !known {
                return Err(HardwareError::Other(format!(
                    "gains for an unknown joint {:?} (this hardware has joint0..joint{})",
                    g.joint,
                    joints - 1
                )));
            }
        }
        Ok(())
    }

    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
        if goals.len() != self.goals.len() {
            return Err(HardwareError::Other(format!(
                "{} goals for {} joints",
                goals.len(),
                self.goals.len()
            )));
        }
        self.goals.copy_from_slice(goals);
        Ok(())
    }

    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        self.counter += 1;
        let n = states.len().min(self.goals.len());
        for (state, goal) in states.iter_mut().zip(&self.goals) {
            *state = JointState {
                position: goal.position,
                velocity: goal.velocity,
                effort: goal.effort,
                stamp_ns: self.counter,
                flags: 0,
                reserved: 0,
            };
        }
        Ok(n)
    }
}

impl HardwarePlugin for CounterHardware {
    const NAME: &'static str = "counter-hardware";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = CounterConfig;

    fn new(config: CounterConfig) -> Result<Self, PluginError> {
        if !(1..=MAX_JOINTS).contains(&config.joints) {
            return Err(PluginError(format!(
                "joints must be 1 to {MAX_JOINTS}, not {}",
                config.joints
            )));
        }
        Ok(CounterHardware {
            goals: vec![JointGoal::default(); config.joints],
            counter: 0,
            open: false,
        })
    }
}

servoscore_plugin_sdk::export_plugin!(hardware: CounterHardware);

#[cfg(test)]
mod tests {
    use super::*;
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    /// Counts the allocations of the current thread (tests run on several threads).
    struct Counting;

    thread_local! {
        static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
    }

    // SAFETY: forwards to the system allocator; counting touches only a const thread local.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
            // SAFETY: forwarded from the caller.
            unsafe { System.alloc(layout) }
        }

        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: forwarded from the caller.
            unsafe { System.dealloc(ptr, layout) }
        }
    }

    #[global_allocator]
    static COUNTING: Counting = Counting;

    fn allocations() -> usize {
        ALLOCATIONS.with(Cell::get)
    }

    #[test]
    fn the_control_calls_do_not_allocate() {
        let mut hw = CounterHardware::new(CounterConfig::default()).unwrap();
        let goals = [JointGoal::default(); 7];
        let mut states = [JointState::default(); 7];
        let before = allocations();
        for _ in 0..1000 {
            hw.write_goals(&goals).unwrap();
            hw.read_states(&mut states).unwrap();
        }
        assert_eq!(allocations(), before);
        // The counter does count: `describe` allocates.
        let _ = hw.describe();
        assert!(allocations() > before);
    }

    #[test]
    fn echoes_goals_with_a_counter_stamp() {
        let mut hw = CounterHardware::new(CounterConfig {
            joints: 3,
            ..CounterConfig::default()
        })
        .unwrap();
        let goals: Vec<JointGoal> = (0..3)
            .map(|i| JointGoal {
                position: i as f64 * 0.5,
                velocity: 1.0,
                ..JointGoal::default()
            })
            .collect();
        hw.write_goals(&goals).unwrap();
        let mut states = [JointState::default(); 4];
        assert_eq!(hw.read_states(&mut states).unwrap(), 3);
        assert_eq!(states[2].position, 1.0);
        assert_eq!(states[2].velocity, 1.0);
        assert_eq!(states[0].stamp_ns, 1);
        assert_eq!(states[3], JointState::default());
        hw.read_states(&mut states[..1]).unwrap();
        assert_eq!(states[0].stamp_ns, 2);
        assert!(hw.write_goals(&goals[..2]).is_err());
    }

    #[test]
    fn joint_count_is_checked() {
        assert!(
            CounterHardware::new(CounterConfig {
                joints: 0,
                ..CounterConfig::default()
            })
            .is_err()
        );
        let hw = CounterHardware::new(CounterConfig::default()).unwrap();
        assert_eq!(hw.describe().joints.len(), 7);
    }

    #[test]
    fn gains_for_unknown_joints_are_refused() {
        let mut hw = CounterHardware::new(CounterConfig {
            joints: 2,
            ..CounterConfig::default()
        })
        .unwrap();
        let gains = |name: &str| Gains {
            joints: vec![servoscore_plugin_sdk::JointGains {
                joint: name.into(),
                kp: 1.0,
                ki: 0.0,
                kd: 0.0,
                feedforward_velocity: 0.0,
                feedforward_acceleration: 0.0,
                lag_s: 0.0,
                prefilter: None,
                design: None,
            }],
        };
        hw.set_gains(&gains("joint1")).unwrap();
        for bad in ["joint2", "joint01", "elbow"] {
            assert!(hw.set_gains(&gains(bad)).is_err(), "{bad}");
        }
    }
}
