//! # The `sim` hardware plugin: a simulated arm (by default the Sciurus17 left arm)
//!
//! The arm is the rig's robot (`[hardware.config] robot`, a [`RobotSpec`] the engine fills from
//! the rig's `[robot]` table; none: the Sciurus17 left arm): its chain, link masses, limits,
//! rest pose, tool point and each joint's servo model, whose data ([`servoscore_robot::servo`])
//! the presets read.
//!
//! Per joint, the study's block diagram: the servo's own position PID in its raw units
//! (X series: KPP = P/128, KPI = I/65536, KPD = D/16, on the error in encoder pulses, output in
//! PWM units saturating at ±885 of a 12 V supply) → DC motor (L, R, Kt, Kv at the output shaft)
//! → mechanics. The encoder is quantised to 4096 pulses per turn with seeded noise. The physics
//! runs in sub-steps of at most 0.5 ms (2 kHz): the winding exactly, the mechanics with the
//! winding current's mean over the sub-step and the angle with the mean velocity (the
//! current at the sub-step's end would act half a sub-step early, which identification read
//! as less inertia and more damping); every `read_states` advances one host control period
//! (the rig's rate, default 200 Hz), on a simulated clock.
//!
//! Two parameter presets:
//! * `paper` — the study's Tables II and III, by the joint's servo model (the study's joint
//!   groups of the Sciurus17 are exactly its servo models): Kv 0.678 V·s/rad; Kt 2.409 / 1.783
//!   / 1.659 N·m/A, R 2.5 / 5.2 / 2.7 Ω for the XM540-W270 (joints 1–2) / XM430-W350 (3, 5, 6,
//!   7) / XM540-W150 (4), L 0.05 H; mechanics M(s) = A/(s² + B s + C) from torque to angle
//!   (about the starting angle) with A, B, C = 0.112, 1.985, 1.308 (XM540-W270), 0.264, 1.532,
//!   0.897 (XM430-W350), 0.137, 1.352, 0.805 (XM540-W150). On another arm these are only a
//!   stand-in: they were identified on the Sciurus17's links.
//! * `datasheet` — ROBOTIS' specifications at 12 V of the joint's servo model (the study's
//!   "XM540-W350" does not exist): Kt = stall torque / stall current, R = 12 V / stall current,
//!   Kv = 12 V / no-load speed; an assumed L = 1 mH (not published); inertia and gravity from
//!   the robot model's link masses in the current configuration plus an assumed reflected rotor
//!   inertia (see [`servoscore_robot::servo::ServoSpec::rotor_inertia`]); an assumed viscous
//!   friction of 0.05 N·m·s/rad.
//!
//! A joint whose servo model the simulator does not know is an error naming it (a URDF arm's
//! joints have none until the rig's `[robot.joints.<name>]` gives `servo_model`).
//!
//! With an `[otamatone]` table the simulated world holds the instrument ([`otamatone`]): the
//! fingertip (the arm's tool point) presses its stem with a contact stiffness, the reaction
//! acts on the arm, and the ribbon's sound at 44.1 kHz is the rig's audio input (`read_audio`).
//! Without it the arm moves in free space and has no audio.

pub mod otamatone;
pub mod reverb;

use nalgebra::Vector3;
use serde::Deserialize;
use servoscore_plugin_sdk::abi::{GOAL_EFFORT, STATE_FAULT};
use servoscore_plugin_sdk::guest::HardwarePlugin;
use servoscore_plugin_sdk::{
    Gains, Hardware, HardwareError, HardwareInfo, JointGoal, JointInfo, JointState, PluginError,
};
use servoscore_robot::servo::{self, ServoSpec};
use servoscore_robot::{Joint, RobotModel, RobotSpec};
use std::collections::VecDeque;

use otamatone::{AUDIO_RATE_HZ, Contact, Otamatone, OtamatoneWorld};

/// Encoder pulses per revolution.
pub const PULSES_PER_REV: f64 = 4096.0;
/// The PWM command's full scale.
pub use servoscore_robot::servo::PWM_LIMIT;
/// Supply voltage, V.
pub use servoscore_robot::servo::SUPPLY_V;
/// The longest physics sub-step, s.
pub const MAX_SUBSTEP_S: f64 = 0.0005;
/// The fastest host control rate the simulator takes, Hz (it reports it as `max_rate_hz`).
pub const MAX_RATE_HZ: f64 = 1000.0;
/// Factory Position P Gain register value.
pub const FACTORY_P: f64 = 800.0;

/// Motor and mechanics of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointParams {
    pub kt: f64,
    pub kv: f64,
    pub resistance: f64,
    pub inductance: f64,
    pub mechanics: Mechanics,
}

/// How torque becomes motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mechanics {
    /// θ'' = A τ − B θ' − C (θ − θ₀): the study's identified second-order model.
    Identified { a: f64, b: f64, c: f64 },
    /// (J + J_rotor) θ'' = τ − b θ' − τ_gravity, with J and gravity from the robot model and
    /// J_rotor the motor's rotor inertia reflected through the gear.
    Rigid { viscous: f64, rotor_inertia: f64 },
}

/// A parameter preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    Paper,
    Datasheet,
}

/// The parameters of a joint driven by `servo` under `preset`; `None` where the preset has no
/// model of it (the study identified only the Sciurus17's servos).
pub fn servo_params(preset: Preset, servo: &ServoSpec) -> Option<JointParams> {
    Some(match preset {
        Preset::Paper => {
            let study = servo.study?;
            let motor = servo.study_motor()?;
            JointParams {
                kt: motor.kt,
                kv: motor.kv,
                resistance: motor.resistance,
                inductance: motor.inductance,
                mechanics: Mechanics::Identified {
                    a: study.a,
                    b: study.b,
                    c: study.c,
                },
            }
        }
        Preset::Datasheet => JointParams {
            kt: servo.kt(),
            kv: servo.kv(),
            resistance: servo.resistance(),
            inductance: servo::ASSUMED_INDUCTANCE_H,
            mechanics: Mechanics::Rigid {
                viscous: 0.05,
                rotor_inertia: servo.reflected_rotor_inertia(),
            },
        },
    })
}

/// The servo on `joint`, or an error naming the joint and the servo models the simulator knows.
fn servo_of(joint: &Joint) -> Result<&'static ServoSpec, PluginError> {
    servo::spec(&joint.servo_model).ok_or_else(|| {
        let model = if joint.servo_model.is_empty() {
            "no servo model".to_string()
        } else {
            format!("servo model \"{}\"", joint.servo_model)
        };
        PluginError(format!(
            "joint {} has {model}, and the simulator knows only {}: give it in the rig's [robot.joints.{}] servo_model",
            joint.name,
            servo::known_models(),
            joint.name
        ))
    })
}

/// The parameters of `joint` (by its servo model) under `preset`.
pub fn joint_params_for(preset: Preset, joint: &Joint) -> Result<JointParams, PluginError> {
    let spec = servo_of(joint)?;
    servo_params(preset, spec).ok_or_else(|| {
        PluginError(format!(
            "joint {}: the paper preset has no model of the {} (the study identified the {})",
            joint.name,
            spec.model,
            servo::SERVOS
                .iter()
                .filter(|s| s.study.is_some())
                .map(|s| s.model)
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })
}

/// The motor of `joint` under `preset`, as a model file records it (`servoscore identify`).
pub fn motor_params_for(
    preset: Preset,
    joint: &Joint,
) -> Result<servoscore_plugin_sdk::MotorParams, PluginError> {
    let p = joint_params_for(preset, joint)?;
    Ok(servoscore_plugin_sdk::MotorParams {
        kt: p.kt,
        kv: p.kv,
        resistance: p.resistance,
        inductance: p.inductance,
        gear_ratio: Some(servo_of(joint)?.gear_ratio),
    })
}

/// The servo on the Sciurus17 left arm's joint `index` (0-based): XM540-W270 on joints 1–2,
/// XM540-W150 on joint 4, XM430-W350 on the rest (any later index too).
fn sciurus17_servo(index: usize) -> &'static ServoSpec {
    match index {
        0 | 1 => &servo::XM540_W270,
        3 => &servo::XM540_W150,
        _ => &servo::XM430_W350,
    }
}

/// The motor of the Sciurus17 left arm's joint `index` under `preset` (compatibility: prefer
/// [`motor_params_for`] with the rig's joint).
pub fn motor_params(preset: Preset, index: usize) -> servoscore_plugin_sdk::MotorParams {
    let p = joint_params(preset, index);
    servoscore_plugin_sdk::MotorParams {
        kt: p.kt,
        kv: p.kv,
        resistance: p.resistance,
        inductance: p.inductance,
        gear_ratio: Some(sciurus17_servo(index).gear_ratio),
    }
}

/// The parameters of the Sciurus17 left arm's joint `index` (0-based) under `preset`
/// (compatibility: prefer [`joint_params_for`] with the rig's joint).
pub fn joint_params(preset: Preset, index: usize) -> JointParams {
    servo_params(preset, sciurus17_servo(index))
        .expect("the study identified the Sciurus17's servos")
}

/// The simulator's configuration (`[hardware.config]` of a rig).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    #[serde(default = "default_preset")]
    pub preset: Preset,
    /// The host control rate, Hz.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// Seed of the sensor noise.
    #[serde(default)]
    pub seed: u64,
    /// Standard deviation of the encoder noise, pulses.
    #[serde(default = "default_noise")]
    pub noise_pulses: f64,
    /// The instrument in the simulated world, if any.
    #[serde(default)]
    pub otamatone: Option<OtamatoneWorld>,
    /// The arm (the rig's `[robot]` table, its paths absolute or relative to the current
    /// directory); none: the Sciurus17 left arm.
    #[serde(default)]
    pub robot: Option<RobotSpec>,
}

fn default_preset() -> Preset {
    Preset::Datasheet
}
fn default_rate() -> f64 {
    200.0
}
fn default_noise() -> f64 {
    0.5
}

impl Default for SimConfig {
    fn default() -> SimConfig {
        SimConfig {
            preset: default_preset(),
            rate_hz: default_rate(),
            seed: 0,
            noise_pulses: default_noise(),
            otamatone: None,
            robot: None,
        }
    }
}

/// One joint's state.
#[derive(Debug, Clone, Copy, PartialEq)]
struct JointSim {
    params: JointParams,
    angle: f64,
    velocity: f64,
    current: f64,
    rest_angle: f64,
    goal_pulses: f64,
    effort_goal: Option<f64>,
    integral: f64,
    previous_error: f64,
    /// Raw P, I, D register values.
    gains: [f64; 3],
    /// Raw Feedforward 1st (velocity) and 2nd (acceleration) Gain register values.
    feedforward: [f64; 2],
    /// The goal's rate of change over the last host period, pulses per ms (what the X series'
    /// profile stage hands its feedforward when goals are streamed without a profile).
    goal_velocity: f64,
    /// Its change over the last host period, pulses per ms².
    goal_acceleration: f64,
}

/// The simulated arm.
pub struct Sim {
    model: RobotModel,
    /// The fingertip in the tip frame.
    tool: Vector3<f64>,
    joints: Vec<JointSim>,
    rate_hz: f64,
    time_s: f64,
    noise_pulses: f64,
    rng: u64,
    open: bool,
    instrument: Option<Otamatone>,
    /// The fingertip's contact with the stem at the last sub-step.
    contact: Contact,
    /// Sound not yet read by the host; at most [`AUDIO_BUFFER_S`] of it.
    audio: VecDeque<f32>,
    /// Audio samples due but not yet synthesised (fractions of a sample carry over).
    audio_due: f64,
    /// Samples dropped because the host did not read the audio in time.
    dropped_samples: u64,
}

/// How much unread sound the simulator keeps, s.
pub const AUDIO_BUFFER_S: f64 = 2.0;

fn to_pulses(angle: f64) -> f64 {
    angle * PULSES_PER_REV / std::f64::consts::TAU
}

fn to_angle(pulses: f64) -> f64 {
    pulses * std::f64::consts::TAU / PULSES_PER_REV
}

impl Sim {
    /// A simulated arm at its rest pose.
    pub fn new(config: &SimConfig) -> Result<Sim, PluginError> {
        if !(config.rate_hz > 0.0 && config.rate_hz <= MAX_RATE_HZ) {
            return Err(PluginError(format!(
                "rate_hz = {} must be in (0, 1000]",
                config.rate_hz
            )));
        }
        if !(config.noise_pulses >= 0.0 && config.noise_pulses.is_finite()) {
            return Err(PluginError("noise_pulses must not be negative".into()));
        }
        let instrument = config
            .otamatone
            .as_ref()
            .map(Otamatone::new)
            .transpose()
            .map_err(PluginError)?;
        let arm = match &config.robot {
            Some(spec) => spec.load(None),
            None => RobotSpec::default().load(None),
        }
        .map_err(|e| PluginError(format!("the simulated arm: {e}")))?;
        let model = arm.model;
        let mut joints = Vec::with_capacity(model.dof());
        for (joint, &angle) in model.joints.iter().zip(&model.init_pose) {
            joints.push(JointSim {
                params: joint_params_for(config.preset, joint)?,
                angle,
                velocity: 0.0,
                current: 0.0,
                rest_angle: angle,
                goal_pulses: to_pulses(angle),
                effort_goal: None,
                integral: 0.0,
                previous_error: 0.0,
                gains: [FACTORY_P, 0.0, 0.0],
                feedforward: [0.0, 0.0],
                goal_velocity: 0.0,
                goal_acceleration: 0.0,
            });
        }
        Ok(Sim {
            model,
            tool: arm.tool.translation.vector,
            joints,
            rate_hz: config.rate_hz,
            time_s: 0.0,
            noise_pulses: config.noise_pulses,
            rng: config.seed ^ 0x9E37_79B9_7F4A_7C15,
            open: false,
            instrument,
            contact: Contact::default(),
            audio: VecDeque::with_capacity((AUDIO_BUFFER_S * AUDIO_RATE_HZ) as usize),
            audio_due: 0.0,
            dropped_samples: 0,
        })
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The simulated arm's model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The fingertip in the tip frame (the arm's tool point).
    pub fn tool_point(&self) -> Vector3<f64> {
        self.tool
    }

    /// The motor and mechanics of joint `index`.
    pub fn params(&self, index: usize) -> Option<JointParams> {
        self.joints.get(index).map(|j| j.params)
    }

    /// Joint `index`'s mechanics linearised about the pose `q`, as M(s) = A / (s² + B s + C)
    /// from its motor's torque to its angle with the other joints held: what identification
    /// on this simulator should find there. Rigid mechanics: A = 1/(J(q) + J_rotor),
    /// B = viscous·A, C = −∂τ_gravity/∂q·A (negative where gravity tips the joint away);
    /// identified mechanics: their own A, B, C.
    pub fn linearised_mechanics(&self, index: usize, q: &[f64]) -> Option<[f64; 3]> {
        let joint = self.joints.get(index)?;
        match joint.params.mechanics {
            Mechanics::Identified { a, b, c } => Some([a, b, c]),
            Mechanics::Rigid {
                viscous,
                rotor_inertia,
            } => {
                let a = 1.0 / (self.model.axis_inertias(q)[index] + rotor_inertia);
                let g = Vector3::new(0.0, 0.0, -9.81);
                let h = 1e-6;
                let (mut up, mut down) = (q.to_vec(), q.to_vec());
                up[index] += h;
                down[index] -= h;
                let slope = (self.model.gravity_torques(&up, &g)[index]
                    - self.model.gravity_torques(&down, &g)[index])
                    / (2.0 * h);
                Some([a, viscous * a, -slope * a])
            }
        }
    }

    /// Joint angles, rad (exact, not as measured).
    pub fn angles(&self) -> Vec<f64> {
        self.joints.iter().map(|j| j.angle).collect()
    }

    /// The fingertip's contact with the instrument at the last sub-step.
    pub fn contact(&self) -> Contact {
        self.contact
    }

    /// The simulated instrument, if the world has one.
    pub fn instrument(&self) -> Option<&Otamatone> {
        self.instrument.as_ref()
    }

    /// Audio samples dropped because they were not read in time.
    pub fn dropped_samples(&self) -> u64 {
        self.dropped_samples
    }

    /// A standard normal sample (xorshift64* and Box–Muller): seeded, so runs repeat.
    fn gaussian(&mut self) -> f64 {
        let mut next = || {
            self.rng ^= self.rng >> 12;
            self.rng ^= self.rng << 25;
            self.rng ^= self.rng >> 27;
            (self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        };
        let (u, v) = (next().max(1e-300), next());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// Gravity torque on every joint for the current angles, N·m (rigid mechanics only).
    fn gravity(&self) -> Vec<f64> {
        self.model
            .gravity_torques(&self.angles(), &Vector3::new(0.0, 0.0, -9.81))
    }

    /// Advances the physics (and the instrument's sound) by `dt` seconds.
    pub fn advance(&mut self, dt: f64) {
        let q0 = self.angles();
        let inertia = self.model.axis_inertias(&q0);
        // The back-EMF and friction damp each joint at the rate c/J; the explicit sub-steps must
        // stay well inside its stability bound (h·c/J < 2), whatever the parameters.
        let fastest = self
            .joints
            .iter()
            .zip(&inertia)
            .map(|(joint, &j)| match joint.params.mechanics {
                Mechanics::Rigid {
                    viscous,
                    rotor_inertia,
                } => {
                    let p = joint.params;
                    (p.kt * p.kv / p.resistance + viscous) / (j + rotor_inertia)
                }
                Mechanics::Identified { b, .. } => b,
            })
            .fold(0.0, f64::max);
        let steps = (dt / MAX_SUBSTEP_S)
            .max(dt * fastest / 0.5)
            .ceil()
            .clamp(1.0, 1e6) as usize;
        let h = dt / steps as f64;
        // Gravity, inertia and the fingertip's Jacobian change slowly with the configuration:
        // once per call (one host period, a few ms) is enough, and it keeps the simulator fast.
        // Within the call the fingertip moves with the linearised kinematics p0 + J (q − q0).
        let gravity = self.gravity();
        let tip = self.tool;
        let kinematics = self.instrument.as_ref().map(|_| {
            (
                self.model.tool_position(&q0, &tip),
                self.model.jacobian(&q0, &tip),
            )
        });
        let mut contact_torque = [0.0; 16];
        let mut chunk = [0.0f32; 64];
        for _ in 0..steps {
            if let (Some(instrument), Some((p0, jacobian))) = (&self.instrument, &kinematics) {
                let mut p = *p0;
                for (i, joint) in self.joints.iter().enumerate() {
                    p += jacobian.column(i) * (joint.angle - q0[i]);
                }
                let contact = instrument.contact(&p);
                // The surface pushes the finger out along its normal: τ = Jᵀ F.
                let force = instrument.normal() * contact.force_n;
                for (i, torque) in contact_torque
                    .iter_mut()
                    .enumerate()
                    .take(self.joints.len())
                {
                    *torque = jacobian.column(i).dot(&force);
                }
                self.audio_due += h * AUDIO_RATE_HZ;
                let n = (self.audio_due.floor() as usize).min(chunk.len());
                self.audio_due -= n as f64;
                let previous = std::mem::replace(&mut self.contact, contact);
                if let Some(instrument) = &mut self.instrument {
                    instrument.synthesise(&previous, &contact, &mut chunk[..n]);
                }
                for &sample in &chunk[..n] {
                    if self.audio.len() == self.audio.capacity() {
                        self.audio.pop_front();
                        self.dropped_samples += 1;
                    }
                    self.audio.push_back(sample);
                }
            }
            for (i, joint) in self.joints.iter_mut().enumerate() {
                let p = joint.params;
                // The servo: current mode for effort goals, its position PID otherwise.
                let volts = match joint.effort_goal {
                    Some(effort) => {
                        joint.current = effort / p.kt;
                        None
                    }
                    None => {
                        let error = joint.goal_pulses - to_pulses(joint.angle);
                        joint.integral += error * h;
                        let derivative = (error - joint.previous_error) / h;
                        joint.previous_error = error;
                        let [kp, ki, kd] = joint.gains;
                        let [ff1, ff2] = joint.feedforward;
                        // Register values are per control period of the firmware (1 ms); the
                        // integral and derivative are scaled to it, and so are the goal's
                        // velocity and acceleration the feedforward terms take (K_FF = value/4).
                        let pwm = kp / 128.0 * error
                            + ki / 65536.0 * joint.integral * 1000.0
                            + kd / 16.0 * derivative * 0.001
                            + ff1 / 4.0 * joint.goal_velocity
                            + ff2 / 4.0 * joint.goal_acceleration;
                        Some(pwm.clamp(-PWM_LIMIT, PWM_LIMIT) / PWM_LIMIT * SUPPLY_V)
                    }
                };
                // The current the sub-step's mechanics feel: its mean over the sub-step. (The
                // value at the sub-step's end would act half a sub-step early, a lead that
                // identification reads as less inertia and more damping.)
                let mut mean_current = joint.current;
                if let Some(v) = volts {
                    // The winding, integrated exactly over the sub-step (it is stiff).
                    let steady = (v - p.kv * joint.velocity) / p.resistance;
                    let tau = p.inductance / p.resistance;
                    let decay = (-h / tau).exp();
                    mean_current = steady + (joint.current - steady) * (1.0 - decay) * tau / h;
                    joint.current = steady + (joint.current - steady) * decay;
                }
                let torque = p.kt * mean_current + contact_torque[i];
                let acceleration = match p.mechanics {
                    Mechanics::Identified { a, b, c } => {
                        a * torque - b * joint.velocity - c * (joint.angle - joint.rest_angle)
                    }
                    Mechanics::Rigid {
                        viscous,
                        rotor_inertia,
                    } => {
                        (torque - viscous * joint.velocity + gravity[i])
                            / (inertia[i] + rotor_inertia)
                    }
                };
                // The acceleration is constant over the sub-step: the angle moves with the mean
                // velocity (exact for it; the new velocity alone would lead by h/2).
                let before = joint.velocity;
                joint.velocity += acceleration * h;
                joint.angle += (before + joint.velocity) / 2.0 * h;
                // The hard stops.
                let limits = &self.model.joints[i];
                if joint.angle < limits.lower || joint.angle > limits.upper {
                    joint.angle = joint.angle.clamp(limits.lower, limits.upper);
                    joint.velocity = 0.0;
                }
            }
            self.time_s += h;
        }
    }
}

/// What a hardware plugin says of a robot model's joint: its name and limits, goals on a grid
/// of `resolution_rad` (0: continuous). The simulator's, and any plugin driving a robot model's
/// arm (the `ros2` plugin).
pub fn joint_info(joint: &Joint, resolution_rad: f64) -> JointInfo {
    JointInfo {
        name: joint.name.clone(),
        min_position: joint.lower,
        max_position: joint.upper,
        max_velocity: joint.velocity,
        max_effort: joint.effort,
        resolution_rad,
        effort_resolution: 0.0,
    }
}

impl Hardware for Sim {
    fn describe(&self) -> HardwareInfo {
        HardwareInfo {
            name: "sim".into(),
            joints: self
                .model
                .joints
                .iter()
                .map(|j| joint_info(j, to_angle(1.0)))
                .collect(),
            max_rate_hz: MAX_RATE_HZ,
            supports_effort: true,
            has_audio: self.instrument.is_some(),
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
        for g in &gains.joints {
            let Some(i) = self.model.joints.iter().position(|j| j.name == g.joint) else {
                return Err(HardwareError::Other(format!("no joint named {}", g.joint)));
            };
            let r = g.x_series();
            self.joints[i].gains = [r.p, r.i, r.d].map(f64::from);
            self.joints[i].feedforward = [r.ff1, r.ff2].map(f64::from);
        }
        Ok(())
    }

    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
        if goals.len() != self.joints.len() {
            return Err(HardwareError::Other(format!(
                "{} goals for {} joints",
                goals.len(),
                self.joints.len()
            )));
        }
        let period_ms = 1000.0 / self.rate_hz;
        for ((joint, goal), limits) in self.joints.iter_mut().zip(goals).zip(&self.model.joints) {
            if goal.mode == GOAL_EFFORT {
                joint.effort_goal = Some(goal.effort.clamp(-limits.effort, limits.effort));
                joint.goal_velocity = 0.0;
                joint.goal_acceleration = 0.0;
            } else {
                // The servo's own position limits: it never moves outside them.
                let pulses = to_pulses(limits.clamp(goal.position)).round();
                if joint.effort_goal.take().is_some() {
                    // Back from current mode: the goal starts where the joint is.
                    joint.goal_velocity = 0.0;
                    joint.goal_acceleration = 0.0;
                } else {
                    let velocity = (pulses - joint.goal_pulses) / period_ms;
                    joint.goal_acceleration = (velocity - joint.goal_velocity) / period_ms;
                    joint.goal_velocity = velocity;
                }
                joint.goal_pulses = pulses;
            }
        }
        Ok(())
    }

    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        self.advance(1.0 / self.rate_hz);
        let stamp_ns = (self.time_s * 1e9).round() as u64;
        let n = states.len().min(self.joints.len());
        for (i, state) in states.iter_mut().enumerate().take(n) {
            let noise = self.gaussian() * self.noise_pulses;
            let joint = self.joints[i];
            *state = JointState {
                position: to_angle((to_pulses(joint.angle) + noise).round()),
                velocity: joint.velocity,
                effort: joint.params.kt * joint.current,
                stamp_ns,
                flags: if joint.current.abs() * joint.params.kt > 2.0 * self.model.joints[i].effort
                {
                    STATE_FAULT
                } else {
                    0
                },
                reserved: 0,
            };
        }
        Ok(n)
    }

    fn read_audio(&mut self, samples: &mut [f32]) -> Result<(usize, f64), HardwareError> {
        self.read_audio_into(samples)
    }
}

impl Sim {
    fn read_audio_into(&mut self, samples: &mut [f32]) -> Result<(usize, f64), HardwareError> {
        if self.instrument.is_none() {
            return Err(HardwareError::Unsupported(
                "this simulated world has no instrument (add [hardware.config.otamatone])".into(),
            ));
        }
        let n = samples.len().min(self.audio.len());
        for (out, sample) in samples.iter_mut().zip(self.audio.drain(..n)) {
            *out = sample;
        }
        Ok((n, AUDIO_RATE_HZ))
    }
}

impl HardwarePlugin for Sim {
    const NAME: &'static str = "sim";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = SimConfig;

    fn new(config: SimConfig) -> Result<Self, PluginError> {
        Sim::new(&config)
    }

    /// The keys of [`SimConfig`] (docs/plugins.md §6 describes each), for
    /// `servoscore plugins check sim`.
    fn config_schema() -> Option<Vec<servoscore_plugin_sdk::ConfigKey>> {
        use servoscore_plugin_sdk::ConfigKey;
        Some(vec![
            ConfigKey::new(
                "preset",
                "string",
                "\"datasheet\" (motors from ROBOTIS' data) or \"paper\" (the study's joint models)",
            )
            .with_default("\"datasheet\""),
            ConfigKey::new("rate_hz", "number", "the control rate, Hz, in (0, 10000]")
                .with_default(format!("{:?}", default_rate())),
            ConfigKey::new("seed", "integer", "seed of the encoder noise").with_default("0"),
            ConfigKey::new(
                "noise_pulses",
                "number",
                "standard deviation of the encoder noise, pulses (4096 a turn)",
            )
            .with_default(format!("{:?}", default_noise())),
            ConfigKey::new(
                "otamatone",
                "table",
                "the instrument in the simulated world (top, toward, normal, length_mm, …); none: free space",
            ),
            ConfigKey::new(
                "robot",
                "table",
                "the arm: the rig's [robot], put here by the engine; none: the Sciurus17 left arm",
            ),
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::JointGains;

    fn quiet(preset: Preset) -> Sim {
        Sim::new(&SimConfig {
            preset,
            noise_pulses: 0.0,
            ..SimConfig::default()
        })
        .unwrap()
    }

    /// The paper preset under a constant effort follows its own closed form: the winding is
    /// bypassed (current mode), so θ'' + B θ' + C θ = A τ, underdamped for joint 1.
    #[test]
    fn effort_step_matches_the_closed_form() {
        let mut sim = quiet(Preset::Paper);
        let tau = 0.5;
        let mut goals = vec![JointGoal::default(); 7];
        for (g, q) in goals.iter_mut().zip(sim.angles()) {
            g.position = q;
        }
        goals[0] = JointGoal {
            effort: tau,
            mode: GOAL_EFFORT,
            ..JointGoal::default()
        };
        sim.write_goals(&goals).unwrap();
        let (a, b, c) = (0.112f64, 1.985f64, 1.308f64);
        let wn = c.sqrt();
        let zeta = b / (2.0 * wn);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let steady = a * tau / c;
        let mut states = vec![JointState::default(); 7];
        for step in 1..=400 {
            sim.read_states(&mut states).unwrap();
            let t = step as f64 / 200.0;
            let expected = steady
                * (1.0
                    - (-zeta * wn * t).exp()
                        * ((wd * t).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * t).sin()));
            let got = sim.angles()[0];
            assert!(
                (got - expected).abs() < 1e-4,
                "t = {t}: {got} vs {expected}"
            );
        }
    }

    #[test]
    fn factory_gains_hold_a_position_step_within_a_degree() {
        let mut sim = quiet(Preset::Datasheet);
        let mut goals: Vec<JointGoal> = sim
            .angles()
            .iter()
            .map(|&q| JointGoal {
                position: q,
                ..JointGoal::default()
            })
            .collect();
        goals[0].position += 0.2;
        sim.write_goals(&goals).unwrap();
        let mut states = vec![JointState::default(); 7];
        for _ in 0..400 {
            sim.read_states(&mut states).unwrap();
        }
        let error = (sim.angles()[0] - goals[0].position).abs();
        assert!(
            error < 1f64.to_radians(),
            "joint 1 settles {error} rad from its goal"
        );
    }

    /// The worst lag of joint 3 behind a goal ramping at `speed` rad/s for 0.5 s, rad, with
    /// these gains.
    fn ramp_error(gains: &JointGains, speed: f64) -> f64 {
        let mut sim = quiet(Preset::Datasheet);
        sim.set_gains(&Gains {
            joints: vec![gains.clone()],
        })
        .unwrap();
        let start = sim.angles();
        let mut goals: Vec<JointGoal> = start
            .iter()
            .map(|&q| JointGoal {
                position: q,
                ..JointGoal::default()
            })
            .collect();
        let mut states = vec![JointState::default(); 7];
        let mut worst = 0.0f64;
        for k in 1..=100 {
            let goal = start[2] + speed * k as f64 / 200.0;
            goals[2].position = goal;
            sim.write_goals(&goals).unwrap();
            sim.read_states(&mut states).unwrap();
            if k > 40 {
                worst = worst.max((goal - sim.angles()[2]).abs());
            }
        }
        worst
    }

    #[test]
    fn feedforward_gains_take_the_goal_s_velocity_and_cut_the_lag() {
        // Joint 3 (an XM430-W350 on a light link): P only, then with velocity feedforward of
        // about what its back-EMF needs (Kv = 12 V / 46 rpm ≈ 2.49 V·s/rad: 2.49 · 885/12 PWM
        // per rad/s, 0.6519 rad/s per pulse/ms → ≈ 285 PWM per pulse/ms).
        let plain = JointGains {
            joint: "l_arm_joint3".into(),
            kp: 20.0,
            ki: 0.0,
            kd: 0.0,
            feedforward_velocity: 0.0,
            feedforward_acceleration: 0.0,
            lag_s: 0.0,
            prefilter: None,
            design: None,
        };
        let with = JointGains {
            feedforward_velocity: 285.0,
            ..plain.clone()
        };
        let (e0, e1) = (ramp_error(&plain, 0.5), ramp_error(&with, 0.5));
        assert!(e0 > 0.002, "{e0}");
        assert!(
            e1 < 0.25 * e0,
            "with feedforward {e1} rad, without {e0} rad"
        );
        // The registers: value × 4, clamped to 16383.
        let mut sim = quiet(Preset::Datasheet);
        sim.set_gains(&Gains {
            joints: vec![JointGains {
                feedforward_velocity: 285.0,
                feedforward_acceleration: 5000.0,
                ..plain
            }],
        })
        .unwrap();
        assert_eq!(sim.joints[2].feedforward, [1140.0, 16383.0]);
    }

    #[test]
    fn the_same_seed_gives_the_same_run() {
        let run = |seed| {
            let mut sim = Sim::new(&SimConfig {
                seed,
                ..SimConfig::default()
            })
            .unwrap();
            let mut states = vec![JointState::default(); 7];
            let mut out = Vec::new();
            for _ in 0..50 {
                sim.read_states(&mut states).unwrap();
                out.push(states[2].position);
            }
            out
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn goals_outside_the_limits_are_held_at_the_limits() {
        let mut sim = quiet(Preset::Datasheet);
        let goals: Vec<JointGoal> = (0..7)
            .map(|_| JointGoal {
                position: 10.0,
                ..JointGoal::default()
            })
            .collect();
        sim.write_goals(&goals).unwrap();
        let mut states = vec![JointState::default(); 7];
        for _ in 0..200 {
            sim.read_states(&mut states).unwrap();
        }
        for (q, j) in sim
            .angles()
            .iter()
            .zip(&RobotModel::sciurus17_left_arm().joints)
        {
            assert!(*q >= j.lower && *q <= j.upper, "{} = {q}", j.name);
        }
    }

    /// The generic 6-axis arm of `rigs/robots/generic6.urdf`, its servos given by joint name.
    fn generic6(rest: &str) -> RobotSpec {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../rigs/robots/generic6.urdf"
        );
        let text = format!(
            "urdf = \"{path}\"\nbase_link = \"base_link\"\ntip_link = \"tool_link\"\n{rest}\n\
             [joints.joint1]\nservo_model = \"XM540-W270\"\n[joints.joint2]\nservo_model = \"XM540-W270\"\n\
             [joints.joint3]\nservo_model = \"XM540-W150\"\n[joints.joint4]\nservo_model = \"XM430-W350\"\n\
             [joints.joint5]\nservo_model = \"XM430-W350\"\n[joints.joint6]\nservo_model = \"XM430-W350\"\n"
        );
        toml::from_str(&text).unwrap()
    }

    #[test]
    fn a_urdf_arm_simulates_and_holds_its_rest_pose() {
        let rest = [0.0, 0.6, 1.2, 0.0, 1.0, 0.0];
        for preset in [Preset::Datasheet, Preset::Paper] {
            let config = SimConfig {
                preset,
                noise_pulses: 0.0,
                robot: Some(generic6("rest = [0.0, 0.6, 1.2, 0.0, 1.0, 0.0]")),
                ..SimConfig::default()
            };
            let mut sim = Sim::new(&config).unwrap();
            let info = sim.describe();
            assert_eq!(info.joints.len(), 6);
            assert_eq!(info.joints[1].name, "joint2");
            assert_eq!(
                (info.joints[1].max_velocity, info.joints[1].max_effort),
                (6.0, 10.0)
            );
            assert_eq!(sim.angles(), rest);
            // Bent forward, gravity pulls on the shoulder, the elbow and the wrist.
            let gravity = sim.gravity();
            assert!(
                gravity[1].abs() > 0.5 && gravity[2].abs() > 0.2,
                "{gravity:?}"
            );
            let goals: Vec<JointGoal> = rest
                .iter()
                .map(|&q| JointGoal {
                    position: q,
                    ..JointGoal::default()
                })
                .collect();
            let mut states = vec![JointState::default(); 6];
            for _ in 0..400 {
                sim.write_goals(&goals).unwrap();
                sim.read_states(&mut states).unwrap();
                assert!(states.iter().all(|s| s.flags & STATE_FAULT == 0));
            }
            // The factory gains (P only) hold it within a couple of degrees, still: the shoulder
            // sags the most, ~1.3 N·m of gravity on the XM540-W270's ~49 N·m/rad at P = 800.
            for (i, (q, r)) in sim.angles().iter().zip(rest).enumerate() {
                assert!(
                    (q - r).abs() < 2.5f64.to_radians(),
                    "{preset:?}: joint{} at {q}, rest {r}",
                    i + 1
                );
            }
            assert!(
                sim.joints.iter().all(|j| j.velocity.abs() < 1e-3),
                "{preset:?}: still moving"
            );
        }
    }

    #[test]
    fn a_joint_without_a_known_servo_model_is_named() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../rigs/robots/generic6.urdf"
        );
        let config = SimConfig {
            robot: Some(RobotSpec::urdf(path, "base_link", "tool_link")),
            ..SimConfig::default()
        };
        let err = Sim::new(&config).err().unwrap();
        assert_eq!(
            err.0,
            "joint joint1 has no servo model, and the simulator knows only XM540-W270, XM430-W350, XM540-W150: give it in the rig's [robot.joints.joint1] servo_model"
        );
        let mut spec = generic6("");
        spec.joints.get_mut("joint4").unwrap().servo_model = Some("XL330-M288".into());
        let err = Sim::new(&SimConfig {
            robot: Some(spec),
            ..SimConfig::default()
        })
        .err()
        .unwrap();
        assert!(
            err.0.starts_with(
                "joint joint4 has servo model \"XL330-M288\", and the simulator knows only"
            ),
            "{}",
            err.0
        );
        // A [robot] table that does not load is the simulated arm's error.
        let config: SimConfig =
            toml::from_str("[robot]\nmodel = \"sciurus17_middle_arm\"").unwrap();
        let err = Sim::new(&config).err().unwrap();
        assert!(
            err.0
                .starts_with("the simulated arm: [robot] model = \"sciurus17_middle_arm\""),
            "{}",
            err.0
        );
        assert!(toml::from_str::<SimConfig>("[robot]\nmodle = \"x\"").is_err());
    }

    /// The study's joint groups are the servo models: by joint or by index, the same numbers.
    #[test]
    fn the_left_arm_s_parameters_come_from_its_servo_models_unchanged() {
        let arm = RobotModel::sciurus17_left_arm();
        for preset in [Preset::Paper, Preset::Datasheet] {
            for (i, joint) in arm.joints.iter().enumerate() {
                assert_eq!(
                    joint_params_for(preset, joint).unwrap(),
                    joint_params(preset, i)
                );
                assert_eq!(
                    motor_params_for(preset, joint).unwrap(),
                    motor_params(preset, i)
                );
            }
        }
        // The published numbers (the paper preset is the study's tables).
        let p = joint_params(Preset::Paper, 3);
        assert_eq!(
            (p.kt, p.resistance, p.kv, p.inductance),
            (1.659, 2.7, 0.678, 0.05)
        );
        assert_eq!(
            p.mechanics,
            Mechanics::Identified {
                a: 0.137,
                b: 1.352,
                c: 0.805
            }
        );
        let d = joint_params(Preset::Datasheet, 0);
        assert_eq!((d.kt, d.resistance), (10.6 / 4.4, 12.0 / 4.4));
        assert_eq!(
            d.mechanics,
            Mechanics::Rigid {
                viscous: 0.05,
                rotor_inertia: 1e-7 * 272.5f64.powi(2)
            }
        );
        assert_eq!(motor_params(Preset::Datasheet, 3).gear_ratio, Some(152.3));
        let sim = quiet(Preset::Datasheet);
        assert_eq!(sim.params(3), Some(joint_params(Preset::Datasheet, 3)));
        assert_eq!(sim.tool_point(), Vector3::zeros());
    }

    /// The fingertip is the arm's tool point: with the stem 2 mm above where the tool is at rest,
    /// the finger presses it; without the tool (the tip 20 mm away) it does not.
    #[test]
    fn the_fingertip_is_the_tool_point() {
        let arm = RobotModel::sciurus17_left_arm();
        let tool = Vector3::new(0.0, 0.02, 0.0);
        let p = arm.tool_position(&arm.init_pose, &tool);
        let top = p - Vector3::y() * 0.075 + Vector3::z() * 0.002;
        let world = format!(
            "top = [{}, {}, {}]\ntoward = [{}, {}, {}]\nnormal = [0.0, 0.0, 1.0]\nlength_mm = 150\n",
            top.x,
            top.y,
            top.z,
            top.x,
            top.y + 0.1,
            top.z
        );
        let press = |robot: &str| {
            let config: SimConfig = toml::from_str(&format!(
                "noise_pulses = 0.0\n[robot]\n{robot}\n[otamatone]\n{world}"
            ))
            .unwrap();
            let mut sim = Sim::new(&config).unwrap();
            let mut states = vec![JointState::default(); 7];
            sim.read_states(&mut states).unwrap();
            sim.contact()
        };
        let with = press("model = \"sciurus17_left_arm\"\ntool = { xyz = [0.0, 0.02, 0.0] }");
        assert!(
            with.force_n > 3.0 && (with.position_mm - 75.0).abs() < 1.0,
            "{with:?}"
        );
        let without = press("model = \"sciurus17_left_arm\"");
        assert_eq!(without.force_n, 0.0, "{without:?}");
    }
}
