//! The emulated servos' motors: the simulator's joints (`servoscore_sim::Sim`), driven in real
//! time from the control tables.
//!
//! Until a servo's torque is first turned on its joint stays where the emulator started it, the
//! rest pose (as an arm resting on its stand at power-on); after that, torque off frees it.
//!
//! The simulator runs at 1 kHz here (every millisecond of wall time, one
//! `read_states`), so Present Position, Velocity and Current are at most a millisecond old, as
//! a real servo's are. Each joint's goal follows its table: torque off (or a shutdown) is a
//! zero-current goal (the motor is free and the arm falls under gravity), current mode is Goal
//! Current × 2.69 mA × the torque constant, position mode is Goal Position. A Goal Position
//! write hands the simulator the new goals at once, as the `sim` plugin's `write_goals` does
//! once per host cycle, so its feedforward sees the goal's rate of change per host period; the
//! feedforward registers are scaled by (1 ms / host period) and its square to stay per host
//! period in a simulator stepping each millisecond.
//!
//! A joint that the simulator flags as overloaded (more than twice its effort limit) for 5 ms
//! in a row gets the Overload Error bit, as a stalled servo does.

use nalgebra::Vector3;
use servoscore_dynamixel::model::{
    AMPS_PER_CURRENT_UNIT, D_SCALE, FF_SCALE, I_SCALE, P_SCALE, RAD_S_PER_VELOCITY_UNIT,
    hardware_error,
};
use servoscore_plugin_sdk::abi::{GOAL_EFFORT, GOAL_POSITION, STATE_FAULT};
use servoscore_plugin_sdk::{Gains, Hardware, JointGains, JointGoal, JointState};
use servoscore_robot::RobotModel;
use servoscore_sim::otamatone::OtamatoneWorld;
use servoscore_sim::{Sim, SimConfig};

use crate::bus::Servos;
use crate::table::address;

/// The simulator's step, s.
pub const STEP_S: f64 = 0.001;

/// Where the fingertip is relative to the simulated otamatone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Finger {
    /// Along the stem from its top, mm.
    pub position_mm: f64,
    /// Above the surface along its normal, mm (negative: pressed into it).
    pub height_mm: f64,
    /// The press force, N.
    pub force_n: f64,
}

impl Finger {
    /// Whether the finger touches the instrument at all.
    pub fn pressing(&self) -> bool {
        self.force_n > 0.0
    }
}

/// The simulated arm behind the servos (the world's robot: its `robot` spec, by default the
/// Sciurus17 left arm).
pub struct World {
    sim: Sim,
    model: RobotModel,
    /// The fingertip in the tip frame.
    tool: Vector3<f64>,
    instrument: Option<OtamatoneWorld>,
    /// Sim joint of each servo (the rig's joint names in the robot model).
    joint_of: Vec<usize>,
    kt: Vec<f64>,
    goals: Vec<JointGoal>,
    states: Vec<JointState>,
    /// Consecutive overloaded steps per joint.
    overloaded_ms: Vec<u32>,
    host_period_ms: f64,
    audio: Vec<f32>,
    time_s: f64,
}

impl World {
    /// The world `config` with the servos of `servos` on its joints; `host_rate_hz` is the
    /// rig's control rate. Errors name a joint the robot model lacks.
    pub fn new(config: &SimConfig, servos: &Servos, host_rate_hz: f64) -> Result<World, String> {
        let mut config = config.clone();
        config.rate_hz = 1.0 / STEP_S;
        let sim = Sim::new(&config).map_err(|e| format!("the simulated world: {}", e.0))?;
        let model = sim.model().clone();
        let tool = sim.tool_point();
        let mut joint_of = Vec::new();
        let mut kt = Vec::new();
        for s in &servos.servos {
            let Some(j) = model.joints.iter().position(|m| m.name == s.joint.name) else {
                let names: Vec<&str> = model.joints.iter().map(|m| m.name.as_str()).collect();
                return Err(format!(
                    "servo {} drives joint {}, which the simulated arm lacks (it has {})",
                    s.joint.id,
                    s.joint.name,
                    names.join(", ")
                ));
            };
            joint_of.push(j);
            // The simulator's own torque constant, so that an effort means the same torque.
            kt.push(sim.params(j).expect("a joint of the simulated arm").kt);
        }
        let n = model.joints.len();
        let rest = model.init_pose.clone();
        let mut world = World {
            sim,
            instrument: config.otamatone.clone(),
            joint_of,
            kt,
            goals: rest
                .iter()
                .map(|&q| JointGoal {
                    position: q,
                    ..JointGoal::default()
                })
                .collect(),
            states: vec![JointState::default(); n],
            overloaded_ms: vec![0; n],
            host_period_ms: 1000.0 / host_rate_hz,
            audio: vec![0.0; 4096],
            time_s: 0.0,
            model,
            tool,
        };
        world.set_gains(servos);
        Ok(world)
    }

    /// The tick each servo stands at in the rest pose (where the simulated arm starts).
    pub fn rest_ticks(&self, servos: &Servos) -> Vec<i32> {
        servos
            .servos
            .iter()
            .zip(&self.joint_of)
            .map(|(s, &j)| s.joint.tick(self.model.init_pose[j]))
            .collect()
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Whether the world has an instrument (and so sound).
    pub fn has_audio(&self) -> bool {
        self.instrument.is_some()
    }

    /// Hands the simulator every joint's goal from the tables. Joints without a servo hold
    /// their rest pose.
    pub fn apply_goals(&mut self, servos: &Servos) {
        for (k, s) in servos.servos.iter().enumerate() {
            let j = self.joint_of[k];
            let t = &s.table;
            let mode = t.get(address::OPERATING_MODE);
            self.goals[j] = if s.supported && !s.torque_on() {
                // On its stand: where it started.
                JointGoal {
                    position: self.model.init_pose[j],
                    mode: GOAL_POSITION,
                    ..JointGoal::default()
                }
            } else if !s.torque_on() || !matches!(mode, 0 | 3 | 4 | 5) {
                // Torque off, or a mode the emulator does not drive (velocity, PWM): free.
                JointGoal {
                    mode: GOAL_EFFORT,
                    ..JointGoal::default()
                }
            } else if mode == 0 {
                let amps = t.get(address::GOAL_CURRENT) as f64 * AMPS_PER_CURRENT_UNIT;
                JointGoal {
                    effort: amps * self.kt[k] * f64::from(s.joint.direction),
                    mode: GOAL_EFFORT,
                    ..JointGoal::default()
                }
            } else {
                JointGoal {
                    position: s.joint.angle(t.get(address::GOAL_POSITION) as i32),
                    mode: GOAL_POSITION,
                    ..JointGoal::default()
                }
            };
        }
        // The simulator takes exactly one goal per joint.
        let _ = self.sim.write_goals(&self.goals);
    }

    /// Hands the simulator the tables' gains.
    pub fn set_gains(&mut self, servos: &Servos) {
        let ratio = STEP_S * 1000.0 / self.host_period_ms;
        let gains = Gains {
            joints: servos
                .servos
                .iter()
                .map(|s| {
                    let g = |a| s.table.get(a) as f64;
                    JointGains {
                        joint: s.joint.name.clone(),
                        kp: g(address::POSITION_P_GAIN) / P_SCALE,
                        ki: g(address::POSITION_I_GAIN) / I_SCALE,
                        kd: g(address::POSITION_D_GAIN) / D_SCALE,
                        feedforward_velocity: g(address::FEEDFORWARD_1ST_GAIN) / FF_SCALE * ratio,
                        feedforward_acceleration: g(address::FEEDFORWARD_2ND_GAIN) / FF_SCALE
                            * ratio
                            * ratio,
                        lag_s: 0.0,
                        prefilter: None,
                        design: None,
                    }
                })
                .collect(),
        };
        let _ = self.sim.set_gains(&gains);
    }

    /// One millisecond of physics: the present values into the tables, overloads flagged.
    /// Returns whether a servo shut down (its goal must change). The sound of the step is
    /// passed to `sound`.
    pub fn step(
        &mut self,
        servos: &mut Servos,
        tick_ms: u64,
        mut sound: impl FnMut(&[f32]),
    ) -> bool {
        let _ = self.sim.read_states(&mut self.states);
        self.time_s += STEP_S;
        if self.instrument.is_some() {
            while let Ok((n, _)) = self.sim.read_audio(&mut self.audio) {
                sound(&self.audio[..n]);
                if n < self.audio.len() {
                    break;
                }
            }
        }
        let mut shutdown = false;
        for (k, s) in servos.servos.iter_mut().enumerate() {
            let j = self.joint_of[k];
            let state = self.states[j];
            let direction = f64::from(s.joint.direction);
            let t = &mut s.table;
            let tick = s.joint.tick(state.position);
            let velocity = (state.velocity * direction / RAD_S_PER_VELOCITY_UNIT).round();
            let current = (state.effort / self.kt[k] * direction / AMPS_PER_CURRENT_UNIT)
                .round()
                .clamp(-32768.0, 32767.0);
            t.set(address::PRESENT_POSITION, i64::from(tick));
            t.set(address::POSITION_TRAJECTORY, t.get(address::GOAL_POSITION));
            t.set(address::PRESENT_VELOCITY, velocity as i64);
            t.set(address::PRESENT_CURRENT, current as i64);
            t.set(address::REALTIME_TICK, (tick_ms % 32768) as i64);
            let moving = velocity.abs() > t.get(24) as f64;
            t.set(address::MOVING, i64::from(moving));
            let in_position = (t.get(address::GOAL_POSITION) - i64::from(tick)).abs() <= 1;
            t.set(address::MOVING_STATUS, i64::from(in_position));
            self.overloaded_ms[j] = if state.flags & STATE_FAULT != 0 {
                self.overloaded_ms[j] + 1
            } else {
                0
            };
            if self.overloaded_ms[j] >= 5 {
                shutdown |= s.raise(hardware_error::OVERLOAD);
            }
        }
        shutdown
    }

    /// The fingertip against the instrument, if the world has one.
    pub fn finger(&self) -> Option<Finger> {
        let world = self.instrument.as_ref()?;
        let p = self.model.tool_position(&self.sim.angles(), &self.tool);
        let top = Vector3::from(world.top);
        let along = (Vector3::from(world.toward) - top).normalize();
        let n = Vector3::from(world.normal);
        let normal = (n - along * n.dot(&along)).normalize();
        let r = p - top;
        let contact = self.sim.contact();
        Some(Finger {
            position_mm: r.dot(&along) * 1000.0,
            height_mm: r.dot(&normal) * 1000.0,
            force_n: contact.force_n,
        })
    }

    /// The joint angles of the simulated arm, rad (exact).
    pub fn angles(&self) -> Vec<f64> {
        self.sim.angles()
    }
}
