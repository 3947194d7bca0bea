//! The `ros2` hardware plugin: plays through a robot's own `JointTrajectoryController`.
//!
//! Thread rules as for every hardware plugin: `new`, `open`, `close`, `set_gains` on the setup
//! thread (they may block: `open` waits for the robot); `write_goals`, `read_states`,
//! `read_audio` on the control thread. DDS sends and receives on RustDDS's own threads; the
//! control-thread calls only hand messages over (a publish serialises and copies the message:
//! it allocates, which a DDS write cannot avoid).

use std::collections::VecDeque;
use std::net::IpAddr;
use std::time::{Duration as StdDuration, Instant};

use ros2_client::{Context, Node, Publisher, Subscription};
use serde::Deserialize;
use servoscore_plugin_sdk::abi::{GOAL_POSITION, STATE_STALE};
use servoscore_plugin_sdk::guest::HardwarePlugin;
use servoscore_plugin_sdk::{
    Gains, Hardware, HardwareError, HardwareInfo, JointGoal, JointInfo, JointState, PluginError,
};
use servoscore_robot::RobotSpec;

use crate::action::FollowClient;
use crate::msgs::{self, AudioDataStamped, Duration, JointTrajectory, JointTrajectoryPoint};
use crate::{Ros2Error, dds};
use ros2_client::RmwRequestId;
use ros2_client::action::{GoalId, GoalStatusEnum};

/// How goals reach the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interface {
    /// A piece (`play`) is one `FollowJointTrajectory` goal, on
    /// `/<controller>/follow_joint_trajectory`, stamped to start when the run's first cycle
    /// does; closed-loop studies, which decide each goal as they go, and the safe stop's lift
    /// stream on the topic as with `topic`.
    #[default]
    Action,
    /// Each cycle a one-point trajectory on `/<controller>/joint_trajectory`.
    Topic,
}

/// `[hardware.config]` of a rig with `plugin = "ros2"` (docs/ros2.md).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Config {
    /// The `JointTrajectoryController`'s name (its topics and action live under it).
    #[serde(default = "default_controller")]
    pub controller: String,
    #[serde(default)]
    pub interface: Interface,
    /// Where `joint_state_broadcaster` publishes (relative names resolve in `namespace`).
    #[serde(default = "default_joint_states")]
    pub joint_states: String,
    /// `ROS_DOMAIN_ID`.
    #[serde(default)]
    pub domain_id: u16,
    /// The node's namespace; relative topic names resolve in it.
    #[serde(default = "default_namespace")]
    pub namespace: String,
    /// The robot's sound, `audio_common_msgs/msg/AudioDataStamped` (mono F32LE or S16LE, as
    /// `audio_info` on the same namespace says); none: the rig's `[audio]` microphone or no
    /// sound.
    #[serde(default)]
    pub audio_topic: Option<String>,
    /// The control rate this rig runs at, Hz.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// How long `open` waits for the robot (joint states, the controller), and a cycle for
    /// its answer in lock-step, ms.
    #[serde(default = "default_timeout")]
    pub timeout_ms: f64,
    /// Joint states older than this are marked stale; for 3 × as long: the cycle fails, ms.
    #[serde(default = "default_stale")]
    pub stale_ms: f64,
    /// The robot's position step, rad (a Dynamixel X servo: 2π/4096 = 0.0015339807878856412):
    /// the engine then puts its goals on that grid itself, choosing per joint the step that puts
    /// the fingertip closest, instead of the robot rounding each joint on its own. 0: unknown.
    #[serde(default)]
    pub resolution_rad: f64,
    /// When each cycle's goal is due after the trajectory's stamp, ms. 0 (the default): the
    /// one-point trajectory's point is at `time_from_start` 0, so the controller commands it
    /// at its next update (position streaming); above 0 the trajectory is stamped with the
    /// cycle's ROS time and the controller interpolates towards the goal over this time (for
    /// controllers that refuse a first point at 0: docs/ros2.md).
    #[serde(default)]
    pub horizon_ms: f64,
    /// Send each goal's velocity with its position (the controller then interpolates cubic
    /// splines). A one-point trajectory ends with that velocity: Jazzy's controller refuses
    /// that unless its `allow_nonzero_velocity_at_trajectory_end` is true; false sends
    /// positions only.
    #[serde(default = "default_true")]
    pub velocities: bool,
    /// The simulated robot's clock (`servoscore ros2-sim --lock-step`; with `interface =
    /// "topic"`).
    #[serde(default)]
    pub lock_step: bool,
    /// `interface = "action"`: how far ahead of now the goal is stamped to start, ms — time for
    /// the whole trajectory to cross DDS and be accepted before its first point is due.
    #[serde(default = "default_start_lead")]
    pub start_lead_ms: f64,
    /// `interface = "action"`: the goal's points at this rate (thinned from the rig's, every
    /// n-th cycle and the last), for controllers that take fewer points; none: every cycle.
    #[serde(default)]
    pub goal_rate_hz: Option<f64>,
    /// Only these network interfaces for DDS (e.g. `["127.0.0.1"]`); empty: all, as ROS 2.
    #[serde(default)]
    pub interfaces: Vec<IpAddr>,
    /// The arm (filled by the engine from the rig's `[robot]`): joint names and limits.
    #[serde(default)]
    pub robot: Option<RobotSpec>,
    /// Ignored (the robot's own noise is real): accepted because studies pass one.
    #[serde(default)]
    pub seed: Option<u64>,
}

fn default_controller() -> String {
    "left_arm_controller".into()
}
fn default_joint_states() -> String {
    "joint_states".into()
}
fn default_namespace() -> String {
    "/".into()
}
fn default_rate() -> f64 {
    200.0
}
fn default_true() -> bool {
    true
}
fn default_timeout() -> f64 {
    5000.0
}
fn default_stale() -> f64 {
    100.0
}
fn default_start_lead() -> f64 {
    300.0
}

/// The piece as one goal, while the run follows it.
struct Plan {
    /// The run's goals, cycle-major, `joints` per cycle.
    goals: Vec<JointGoal>,
    goal_id: GoalId,
    result_request: RmwRequestId,
    /// The cycle whose goal first differed from the plan (the safe stop): from then on the
    /// goals stream on the topic.
    abandoned_at: Option<u64>,
    /// The controller's verdict, once the goal ended.
    ended: Option<(GoalStatusEnum, msgs::FollowJointTrajectoryResult)>,
}

/// The live connection, made by `open`.
struct Link {
    context: Context,
    _node: Node,
    trajectory: Publisher<JointTrajectory>,
    /// `interface = "action"`: the controller's action, and the piece being followed.
    action: Option<FollowClient>,
    plan: Option<Plan>,
    states: Subscription<msgs::JointState>,
    audio: Option<Subscription<AudioDataStamped>>,
    info: Option<Subscription<msgs::AudioInfo>>,
    /// The message sent every cycle, its vectors reused.
    message: JointTrajectory,
    /// The newest joint state and when it arrived.
    latest: Option<(msgs::JointState, Instant)>,
    /// Where each of the robot's joints is in the state messages (by name), once known.
    index: Vec<usize>,
    /// The simulated clock: the stamp of the state before the first cycle, ns.
    first_stamp_ns: Option<i64>,
    cycles: u64,
    /// The joint names of the last message on the topic that was not this arm's.
    foreign: Option<Vec<String>>,
    /// Sound received before its AudioInfo: decoded once the format is known.
    undecoded: Vec<AudioDataStamped>,
    /// Sound received and not yet read, and its format.
    sound: VecDeque<f32>,
    decoded: Vec<f32>,
    audio_format: String,
    audio_rate_hz: f64,
    /// ROS time of the first cycle: sound before it is not the run's.
    audio_from_ns: Option<i64>,
    /// Sound samples received up to, ns of ROS time (lock-step waits for its period's).
    audio_until_ns: i64,
}

/// The `ros2` hardware plugin.
pub struct Ros2 {
    config: Ros2Config,
    joints: Vec<JointInfo>,
    epoch: Instant,
    link: Option<Link>,
}

impl Ros2 {
    pub fn new(config: Ros2Config) -> Result<Ros2, Ros2Error> {
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0 && config.rate_hz <= 1000.0) {
            return Err(Ros2Error::Config(format!(
                "rate_hz = {} must be above 0 and at most 1000",
                config.rate_hz
            )));
        }
        for (key, value) in [
            ("timeout_ms", config.timeout_ms),
            ("stale_ms", config.stale_ms),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(Ros2Error::Config(format!(
                    "{key} = {value} must be above 0"
                )));
            }
        }
        if config.domain_id > 232 {
            return Err(Ros2Error::Config(format!(
                "domain_id = {} must be 0–232 (the ROS_DOMAIN_ID the robot uses)",
                config.domain_id
            )));
        }
        if !(config.resolution_rad.is_finite() && (0.0..0.1).contains(&config.resolution_rad)) {
            return Err(Ros2Error::Config(format!(
                "resolution_rad = {} must be 0 (unknown) or a step below 0.1 rad",
                config.resolution_rad
            )));
        }
        if !(config.horizon_ms.is_finite() && (0.0..=1000.0).contains(&config.horizon_ms)) {
            return Err(Ros2Error::Config(format!(
                "horizon_ms = {} must be 0–1000",
                config.horizon_ms
            )));
        }
        if config.lock_step && config.interface == Interface::Action {
            return Err(Ros2Error::Config(
                "lock_step = true runs one period per topic message: set interface = \"topic\" with it".into(),
            ));
        }
        if !(config.start_lead_ms.is_finite() && (0.0..=10_000.0).contains(&config.start_lead_ms)) {
            return Err(Ros2Error::Config(format!(
                "start_lead_ms = {} must be 0–10000",
                config.start_lead_ms
            )));
        }
        if let Some(rate) = config.goal_rate_hz
            && !(rate.is_finite() && rate > 0.0 && rate <= config.rate_hz)
        {
            return Err(Ros2Error::Config(format!(
                "goal_rate_hz = {rate} must be above 0 and at most rate_hz ({})",
                config.rate_hz
            )));
        }
        dds::name(&format!("{}/joint_trajectory", config.controller))?;
        dds::name(&config.joint_states)?;
        let arm = config
            .robot
            .clone()
            .unwrap_or_default()
            .load(None)
            .map_err(|e| Ros2Error::Config(format!("the robot: {e}")))?;
        let joints = arm
            .model
            .joints
            .iter()
            .map(|j| servoscore_sim::joint_info(j, config.resolution_rad))
            .collect();
        Ok(Ros2 {
            config,
            joints,
            epoch: Instant::now(),
            link: None,
        })
    }

    fn period_ns(&self) -> i64 {
        (1e9 / self.config.rate_hz).round() as i64
    }

    fn timeout(&self) -> StdDuration {
        StdDuration::from_secs_f64(self.config.timeout_ms / 1000.0)
    }

    fn domain(&self) -> String {
        format!("DDS domain {}", self.config.domain_id)
    }

    fn joint_states_topic(&self) -> String {
        dds::resolve(&self.config.namespace, &self.config.joint_states)
    }

    fn trajectory_topic(&self) -> String {
        dds::resolve(
            &self.config.namespace,
            &format!("{}/joint_trajectory", self.config.controller),
        )
    }

    /// Takes every joint state that has arrived; the newest is kept.
    fn take_states(joints: &[JointInfo], link: &mut Link) {
        while let Ok(Some((state, _))) = link.states.take() {
            // Another publisher on the topic (a gripper, a second arm) is not this arm.
            if covers(joints, &state) {
                link.latest = Some((state, Instant::now()));
            } else {
                link.foreign = Some(state.name);
            }
        }
    }

    /// Takes the sound that has arrived. Nothing is decoded before the capture node's
    /// AudioInfo says the format (its defaults differ between nodes: guessing would turn
    /// S16LE into noise).
    fn take_audio(link: &mut Link) -> Result<(), HardwareError> {
        if let Some(info) = &link.info {
            while let Ok(Some((info, _))) = info.take() {
                if info.channels != 1 {
                    return Err(HardwareError::Other(format!(
                        "the robot's audio has {} channels; servoscore reads mono (set the capture node's channels = 1)",
                        info.channels
                    )));
                }
                if info.coding_format != "wave" {
                    return Err(HardwareError::Other(format!(
                        "the robot's audio is coded as {:?}; servoscore reads raw PCM (set the capture node's format to wave)",
                        info.coding_format
                    )));
                }
                if info.sample_rate == 0 {
                    return Err(HardwareError::Other(
                        "the robot's AudioInfo gives a sample rate of 0".into(),
                    ));
                }
                link.audio_format = info.sample_format;
                link.audio_rate_hz = f64::from(info.sample_rate);
            }
        }
        let Some(audio) = &link.audio else {
            return Ok(());
        };
        while let Ok(Some((chunk, _))) = audio.take() {
            link.undecoded.push(chunk);
        }
        if link.audio_rate_hz <= 0.0 {
            return Ok(());
        }
        for chunk in std::mem::take(&mut link.undecoded) {
            link.decoded.clear();
            msgs::decode_audio(&link.audio_format, &chunk.audio.data, &mut link.decoded)
                .map_err(HardwareError::Other)?;
            let start = chunk.header.stamp.nanos();
            let n = link.decoded.len();
            link.audio_until_ns = start + (n as f64 * 1e9 / link.audio_rate_hz) as i64;
            let Some(from) = link.audio_from_ns else {
                continue;
            };
            // Sound from before the first cycle is not the run's: cut it off. After that the
            // chunks follow each other in order (a lost chunk would shift the later sound).
            let skip = if start < from {
                (((from - start) as f64) * link.audio_rate_hz / 1e9).round() as usize
            } else {
                0
            };
            if skip < n {
                link.sound.extend(&link.decoded[skip..]);
            }
        }
        Ok(())
    }

    fn fill(&self, link: &mut Link, states: &mut [JointState]) -> Result<usize, HardwareError> {
        let Some((state, arrived)) = &link.latest else {
            return Err(HardwareError::Other(format!(
                "no joint states on {} ({})",
                self.joint_states_topic(),
                self.domain()
            )));
        };
        let holds = link.index.len() == self.joints.len()
            && self
                .joints
                .iter()
                .zip(&link.index)
                .all(|(j, &k)| state.name.get(k) == Some(&j.name) && k < state.position.len());
        if !holds {
            link.index = index_of(&self.joints, state).map_err(HardwareError::Other)?;
        }
        let age = arrived.elapsed().as_secs_f64() * 1000.0;
        if !self.config.lock_step && age > 3.0 * self.config.stale_ms {
            return Err(HardwareError::Other(format!(
                "the joint states on {} are {age:.0} ms old (nothing new for {:.0} ms): is the robot's joint_state_broadcaster still running?",
                self.joint_states_topic(),
                3.0 * self.config.stale_ms
            )));
        }
        let stale = !self.config.lock_step && age > self.config.stale_ms;
        let stamp_ns = self.epoch.elapsed().as_nanos() as u64;
        let n = states.len().min(self.joints.len());
        for (j, out) in states.iter_mut().enumerate().take(n) {
            let k = link.index[j];
            *out = JointState {
                position: state.position[k],
                velocity: state.velocity.get(k).copied().unwrap_or(0.0),
                effort: state.effort.get(k).copied().unwrap_or(0.0),
                stamp_ns,
                flags: if stale { STATE_STALE } else { 0 },
                reserved: 0,
            };
        }
        Ok(n)
    }
}

/// Where each joint of the robot model is in a joint-state message, by name.
fn index_of(joints: &[JointInfo], state: &msgs::JointState) -> Result<Vec<usize>, String> {
    joints
        .iter()
        .map(|j| {
            state
                .name
                .iter()
                .position(|n| *n == j.name)
                .filter(|&k| k < state.position.len())
                .ok_or_else(|| {
                    format!(
                        "the robot's joint states have no joint {} (they name {}); the rig's [robot] must be the robot's arm",
                        j.name,
                        state.name.join(", ")
                    )
                })
        })
        .collect()
}

/// Whether a joint-state message holds every joint of the arm, with a position for each.
fn covers(joints: &[JointInfo], state: &msgs::JointState) -> bool {
    joints.iter().all(|j| {
        state
            .name
            .iter()
            .position(|n| *n == j.name)
            .is_some_and(|k| k < state.position.len())
    })
}

fn fail(e: impl std::fmt::Display) -> HardwareError {
    HardwareError::Other(e.to_string())
}

impl Hardware for Ros2 {
    fn describe(&self) -> HardwareInfo {
        HardwareInfo {
            name: "ros2".into(),
            joints: self.joints.clone(),
            max_rate_hz: self.config.rate_hz,
            supports_effort: false,
            has_audio: self.config.audio_topic.is_some(),
            simulated: self.config.lock_step,
        }
    }

    fn open(&mut self) -> Result<(), HardwareError> {
        let c = &self.config;
        let (context, mut node) =
            dds::node(c.domain_id, &c.interfaces, &c.namespace, "servoscore").map_err(fail)?;
        let depth = 64;
        let namespace = c.namespace.clone();
        let topic = |node: &Node, name: &str, kind| {
            let name = dds::resolve(&namespace, name);
            node.create_topic(
                &dds::name(&name).map_err(fail)?,
                kind,
                &dds::reliable(depth),
            )
            .map_err(|e| fail(format!("topic {name}: {e:?}")))
        };
        let trajectory_topic = self.trajectory_topic();
        let t = topic(&node, &trajectory_topic, msgs::joint_trajectory_type())?;
        let trajectory = node
            .create_publisher::<JointTrajectory>(&t, None)
            .map_err(|e| fail(format!("{trajectory_topic}: {e:?}")))?;
        let s = topic(&node, &c.joint_states, msgs::joint_state_type())?;
        let states = node
            .create_subscription::<msgs::JointState>(&s, None)
            .map_err(|e| fail(format!("{}: {e:?}", self.joint_states_topic())))?;
        let (audio, info) = match &c.audio_topic {
            Some(name) => {
                let a = topic(&node, name, msgs::audio_stamped_type())?;
                let info_name = match name.rsplit_once('/') {
                    Some((ns, _)) => format!("{ns}/audio_info"),
                    None => "audio_info".to_string(),
                };
                let i = node
                    .create_topic(
                        &dds::name(&dds::resolve(&namespace, &info_name)).map_err(fail)?,
                        msgs::audio_info_type(),
                        &dds::latched(),
                    )
                    .map_err(|e| fail(format!("topic {info_name}: {e:?}")))?;
                (
                    Some(
                        node.create_subscription::<AudioDataStamped>(&a, None)
                            .map_err(|e| fail(format!("{name}: {e:?}")))?,
                    ),
                    Some(
                        node.create_subscription::<msgs::AudioInfo>(&i, None)
                            .map_err(|e| fail(format!("{info_name}: {e:?}")))?,
                    ),
                )
            }
            None => (None, None),
        };
        let action = match c.interface {
            Interface::Action => {
                Some(crate::action::client(&mut node, &c.namespace, &c.controller).map_err(fail)?)
            }
            Interface::Topic => None,
        };
        let mut link = Link {
            context,
            _node: node,
            trajectory,
            action,
            plan: None,
            states,
            audio,
            info,
            message: JointTrajectory {
                joint_names: self.joints.iter().map(|j| j.name.clone()).collect(),
                points: vec![JointTrajectoryPoint {
                    positions: vec![0.0; self.joints.len()],
                    velocities: if c.velocities {
                        vec![0.0; self.joints.len()]
                    } else {
                        Vec::new()
                    },
                    time_from_start: Duration::from_secs_f64(c.horizon_ms / 1000.0),
                    ..Default::default()
                }],
                ..Default::default()
            },
            latest: None,
            foreign: None,
            undecoded: Vec::new(),
            index: Vec::new(),
            first_stamp_ns: None,
            cycles: 0,
            sound: VecDeque::new(),
            decoded: Vec::new(),
            audio_format: String::new(),
            audio_rate_hz: 0.0,
            audio_from_ns: None,
            audio_until_ns: i64::MIN,
        };
        // The robot: its joint states, then its controller listening.
        let began = Instant::now();
        while link.latest.is_none() {
            if began.elapsed() > self.timeout() {
                if let Some(names) = &link.foreign {
                    let heard = msgs::JointState {
                        name: names.clone(),
                        ..Default::default()
                    };
                    return Err(fail(
                        index_of(&self.joints, &heard)
                            .err()
                            .unwrap_or_else(|| "joint states without positions".into()),
                    ));
                }
                return Err(fail(format!(
                    "no joint states on {} within {:.1} s ({}, namespace {}): is the robot's bringup running with its joint_state_broadcaster, on the same ROS_DOMAIN_ID?",
                    self.joint_states_topic(),
                    self.timeout().as_secs_f64(),
                    self.domain(),
                    c.namespace
                )));
            }
            std::thread::sleep(StdDuration::from_millis(5));
            Self::take_states(&self.joints, &mut link);
        }
        let (state, _) = link.latest.as_ref().expect("waited for above");
        link.index = index_of(&self.joints, state).map_err(fail)?;
        let dds_trajectory = dds::dds_topic(&c.namespace, &trajectory_topic);
        while dds::readers_on(&link.context, &dds_trajectory) == 0 {
            if began.elapsed() > self.timeout() {
                let seen = dds::reader_topics(&link.context);
                return Err(fail(format!(
                    "no controller listens on {trajectory_topic} within {:.1} s ({}): is {} loaded and active (`ros2 control list_controllers`)? Topics with readers: {}",
                    self.timeout().as_secs_f64(),
                    self.domain(),
                    c.controller,
                    if seen.is_empty() {
                        "none".to_string()
                    } else {
                        seen.join(", ")
                    }
                )));
            }
            std::thread::sleep(StdDuration::from_millis(5));
        }
        if link.action.is_some() {
            // The action's server: its goal requests read, its answers written (a request
            // sent before both are matched is lost).
            let (asks, answers) = (
                crate::action::goal_request_topic(&c.namespace, &c.controller),
                crate::action::goal_reply_topic(&c.namespace, &c.controller),
            );
            while dds::readers_on(&link.context, &asks) == 0
                || dds::writers_on(&link.context, &answers) == 0
            {
                if began.elapsed() > self.timeout() {
                    return Err(fail(format!(
                        "no FollowJointTrajectory action on {} within {:.1} s ({}), though {} listens on its topic: set interface = \"topic\" for a controller without the action",
                        crate::action::action_name(&c.namespace, &c.controller),
                        self.timeout().as_secs_f64(),
                        self.domain(),
                        c.controller
                    )));
                }
                std::thread::sleep(StdDuration::from_millis(5));
            }
        }
        Self::take_states(&self.joints, &mut link);
        Self::take_audio(&mut link)?;
        link.first_stamp_ns = link.latest.as_ref().map(|(s, _)| s.header.stamp.nanos());
        self.link = Some(link);
        Ok(())
    }

    fn close(&mut self) -> Result<(), HardwareError> {
        // The controller holds the last point it was sent: nothing to undo.
        self.link = None;
        Ok(())
    }

    fn set_gains(&mut self, gains: &Gains) -> Result<(), HardwareError> {
        // The factory gains (P 800, the rest 0) are what the robot's servos run with anyway;
        // other gains cannot be applied through a JointTrajectoryController: say so.
        let tuned: Vec<&str> = gains
            .joints
            .iter()
            .filter(|g| {
                let x = g.x_series();
                (x.p, x.i, x.d, x.ff1, x.ff2) != (servoscore_sim::FACTORY_P as u16, 0, 0, 0, 0)
            })
            .map(|g| g.joint.as_str())
            .collect();
        if !tuned.is_empty() {
            log::warn!(
                "the robot's controllers keep their own gains: the tuned gains of {} are not sent over ROS 2 (set them in the robot's hardware configuration)",
                tuned.join(", ")
            );
        }
        Ok(())
    }

    fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
        let lock_step = self.config.lock_step;
        let horizon = self.config.horizon_ms > 0.0;
        let period_ns = self.period_ns();
        let controller = &self.config.controller;
        let Some(link) = self.link.as_mut() else {
            return Err(fail("the ROS 2 link is not open"));
        };
        if goals.len() != self.joints.len() {
            return Err(fail(format!(
                "{} goals for {} joints",
                goals.len(),
                self.joints.len()
            )));
        }
        // The cycle's ROS time: the simulated clock's in lock-step.
        let now = if lock_step {
            link.first_stamp_ns.unwrap_or(0) + link.cycles as i64 * period_ns
        } else {
            ros_now_ns()
        };
        if link.cycles == 0 {
            // The run's sound starts with its first cycle.
            link.audio_from_ns = Some(now);
            link.sound.clear();
        }
        if let Some(plan) = &mut link.plan
            && plan.abandoned_at.is_none()
        {
            let k = link.cycles as usize;
            let n = goals.len();
            let planned = plan.goals.get(k * n..(k + 1) * n);
            let same = planned.is_some_and(|p| {
                p.iter()
                    .zip(goals)
                    .all(|(a, b)| a.position == b.position && a.mode == b.mode)
            });
            let action = link
                .action
                .as_ref()
                .expect("a plan is sent through the action");
            if plan.ended.is_none()
                && let Ok(Some(ended)) = action.receive_result(plan.result_request)
            {
                plan.ended = Some(ended);
            }
            if same {
                if let Some((status, result)) = &plan.ended
                    && *status != GoalStatusEnum::Succeeded
                {
                    // The piece is not over but the controller stopped following it.
                    return Err(fail(format!(
                        "{controller} ended the piece's goal at cycle {k} ({:.3} s in): {} — {}",
                        k as f64 * period_ns as f64 * 1e-9,
                        status_words(*status),
                        result_words(result)
                    )));
                }
                link.cycles += 1;
                return Ok(());
            }
            // Another goal than the plan's (the safe stop's lift, or the plan ran out): stop
            // the goal, then stream from here.
            plan.abandoned_at = Some(link.cycles);
            if plan.ended.is_none() {
                action
                    .cancel_goal(plan.goal_id)
                    .map_err(|e| fail(format!("canceling {controller}'s goal: {e:?}")))?;
            }
        }
        let point = &mut link.message.points[0];
        for (j, (goal, info)) in goals.iter().zip(&self.joints).enumerate() {
            if goal.mode != GOAL_POSITION {
                return Err(HardwareError::Unsupported(
                    "effort goals over ROS 2 (the JointTrajectoryController takes positions)"
                        .into(),
                ));
            }
            point.positions[j] = goal.position.clamp(info.min_position, info.max_position);
            if let Some(v) = point.velocities.get_mut(j) {
                *v = goal.velocity;
            }
        }
        link.message.header.stamp = if horizon {
            msgs::Time::from_nanos(now)
        } else {
            msgs::Time::ZERO
        };
        link.trajectory
            .publish(link.message.clone())
            .map_err(|e| fail(format!("{controller}'s joint_trajectory topic: {e:?}")))?;
        link.cycles += 1;
        Ok(())
    }

    fn follow_plan(
        &mut self,
        goals: &[JointGoal],
        joints: usize,
        rate_hz: f64,
    ) -> Result<bool, HardwareError> {
        let (timeout, domain) = (self.timeout(), self.domain());
        let Some(link) = self.link.as_mut() else {
            return Err(fail("the ROS 2 link is not open"));
        };
        let Some(action) = &link.action else {
            return Ok(false);
        };
        if joints != self.joints.len() || goals.is_empty() || !goals.len().is_multiple_of(joints) {
            return Err(fail(format!(
                "a plan of {} goals for {joints} joints ({} here)",
                goals.len(),
                self.joints.len()
            )));
        }
        if goals.iter().any(|g| g.mode != GOAL_POSITION) {
            return Err(HardwareError::Unsupported(
                "effort goals over ROS 2 (the JointTrajectoryController takes positions)".into(),
            ));
        }
        let c = &self.config;
        let controller = &c.controller;
        let stamp_ns = ros_now_ns() + (c.start_lead_ms * 1e6) as i64;
        let goal = msgs::FollowJointTrajectoryGoal {
            trajectory: plan_trajectory(
                goals,
                &self.joints,
                rate_hz,
                c.goal_rate_hz,
                c.velocities,
                stamp_ns,
            ),
            ..Default::default()
        };
        let (points, seconds) = (
            goal.trajectory.points.len(),
            goal.trajectory
                .points
                .last()
                .map_or(0.0, |p| p.time_from_start.secs_f64()),
        );
        let (request, goal_id) = action
            .send_goal(goal)
            .map_err(|e| fail(format!("sending {controller} the piece's goal: {e:?}")))?;
        let began = Instant::now();
        let accepted = loop {
            match action.receive_goal_response(request) {
                Ok(Some(response)) => break response.accepted,
                Ok(None) => {}
                Err(e) => {
                    return Err(fail(format!("{controller}'s answer to the goal: {e:?}")));
                }
            }
            if began.elapsed() > timeout {
                // It may still come and be taken: cancel it before giving up.
                let _ = action.cancel_goal(goal_id);
                return Err(fail(format!(
                    "{controller} did not answer the piece's goal ({points} points, {seconds:.1} s) within {:.1} s ({domain})",
                    timeout.as_secs_f64(),
                )));
            }
            std::thread::sleep(StdDuration::from_micros(200));
        };
        if !accepted {
            return Err(fail(format!(
                "{controller} rejected the piece's goal ({points} points over {seconds:.1} s): a JointTrajectoryController rejects goals while it is not active (`ros2 control list_controllers`) and goals whose joints or points it cannot follow; its log says which"
            )));
        }
        let result_request = action
            .request_result(goal_id)
            .map_err(|e| fail(format!("asking {controller} for the goal's result: {e:?}")))?;
        link.plan = Some(Plan {
            goals: goals.to_vec(),
            goal_id,
            result_request,
            abandoned_at: None,
            ended: None,
        });
        // The first cycle is the goal's start: wait for it.
        let wait_ns = stamp_ns - ros_now_ns();
        if wait_ns > 0 {
            std::thread::sleep(StdDuration::from_nanos(wait_ns as u64));
        }
        Ok(true)
    }

    fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
        let timeout = self.timeout();
        let period = self.period_ns();
        let lock_step = self.config.lock_step;
        let has_audio = self.config.audio_topic.is_some();
        let audio_topic = self
            .config
            .audio_topic
            .as_deref()
            .map(|a| dds::resolve(&self.config.namespace, a))
            .unwrap_or_default();
        let mut link = self
            .link
            .take()
            .ok_or_else(|| fail("the ROS 2 link is not open"))?;
        let result = (|| {
            if lock_step {
                // The robot answers each trajectory with the state at the end of its period.
                let due = link.first_stamp_ns.unwrap_or(0) + link.cycles as i64 * period;
                let began = Instant::now();
                loop {
                    Self::take_states(&self.joints, &mut link);
                    if has_audio {
                        Self::take_audio(&mut link)?;
                    }
                    let stamp = link
                        .latest
                        .as_ref()
                        .map_or(i64::MIN, |(s, _)| s.header.stamp.nanos());
                    // A period's sound ends within a sample of its end (220 or 221 samples
                    // of 44.1 kHz make 5 ms).
                    let sample_ns = (1e9 / link.audio_rate_hz.max(1.0)) as i64 + 1;
                    if stamp >= due && (!has_audio || link.audio_until_ns + sample_ns >= due) {
                        break;
                    }
                    if began.elapsed() > timeout {
                        let missing = if stamp >= due {
                            format!(
                                "its joint states came, but not its sound on {}{}",
                                audio_topic,
                                if link.audio_rate_hz <= 0.0 {
                                    " (no AudioInfo heard: does its world have an instrument?)"
                                } else {
                                    ""
                                }
                            )
                        } else {
                            format!(
                                "its last joint state is at {:.3} s, this cycle's is due at {:.3} s",
                                stamp as f64 * 1e-9,
                                due as f64 * 1e-9
                            )
                        };
                        return Err(fail(format!(
                            "the simulated robot did not answer cycle {} within {:.1} s ({missing}): is `servoscore ros2-sim --lock-step` still running, at this rig's rate_hz ({} Hz)?",
                            link.cycles,
                            timeout.as_secs_f64(),
                            1e9 / period as f64
                        )));
                    }
                    std::thread::sleep(StdDuration::from_micros(50));
                }
            } else {
                Self::take_states(&self.joints, &mut link);
            }
            self.fill(&mut link, states)
        })();
        self.link = Some(link);
        result
    }

    fn read_audio(&mut self, samples: &mut [f32]) -> Result<(usize, f64), HardwareError> {
        let Some(link) = self.link.as_mut() else {
            return Err(fail("the ROS 2 link is not open"));
        };
        if link.audio.is_none() {
            return Err(HardwareError::Unsupported(
                "this rig names no audio_topic".into(),
            ));
        }
        Self::take_audio(link)?;
        let n = samples.len().min(link.sound.len());
        for (out, s) in samples.iter_mut().zip(link.sound.drain(..n)) {
            *out = s;
        }
        // Before the AudioInfo nothing was decoded (n is 0): any rate will do.
        let rate = if link.audio_rate_hz > 0.0 {
            link.audio_rate_hz
        } else {
            44_100.0
        };
        Ok((n, rate))
    }
}

/// The piece as a `JointTrajectory` stamped to start at `stamp_ns`: cycle k's positions at
/// `time_from_start` k / `rate_hz` (every n-th cycle at `goal_rate_hz`, and the last), from
/// cycle 1 (the controller moves from where it is to the first point; a first point at 0 is
/// refused by some controllers), clamped to the joint limits; with `velocities`, the
/// velocity of each point from its neighbours (0 at the end, where the piece rests).
fn plan_trajectory(
    goals: &[JointGoal],
    joints: &[JointInfo],
    rate_hz: f64,
    goal_rate_hz: Option<f64>,
    velocities: bool,
    stamp_ns: i64,
) -> JointTrajectory {
    let n = joints.len();
    let cycles = goals.len() / n;
    let step = goal_rate_hz.map_or(1, |r| ((rate_hz / r).round() as usize).max(1));
    let position = |k: usize, j: usize| {
        goals[k * n + j]
            .position
            .clamp(joints[j].min_position, joints[j].max_position)
    };
    let mut picked: Vec<usize> = (1..cycles).step_by(step).collect();
    if cycles > 1 && picked.last() != Some(&(cycles - 1)) {
        picked.push(cycles - 1);
    }
    if picked.is_empty() {
        picked.push(0);
    }
    let points = picked
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            let velocities = if velocities {
                (0..n)
                    .map(|j| {
                        if i + 1 == picked.len() {
                            return 0.0;
                        }
                        let before = if i == 0 { 0 } else { picked[i - 1] };
                        let after = picked[i + 1];
                        (position(after, j) - position(before, j)) * rate_hz
                            / (after - before) as f64
                    })
                    .collect()
            } else {
                Vec::new()
            };
            JointTrajectoryPoint {
                positions: (0..n).map(|j| position(k, j)).collect(),
                velocities,
                time_from_start: Duration::from_secs_f64(k as f64 / rate_hz),
                ..Default::default()
            }
        })
        .collect();
    JointTrajectory {
        header: msgs::Header {
            stamp: msgs::Time::from_nanos(stamp_ns),
            frame_id: String::new(),
        },
        joint_names: joints.iter().map(|j| j.name.clone()).collect(),
        points,
    }
}

fn status_words(status: GoalStatusEnum) -> &'static str {
    match status {
        GoalStatusEnum::Aborted => "aborted",
        GoalStatusEnum::Canceled => "canceled (by another client, or preempted by a new goal)",
        GoalStatusEnum::Succeeded => "succeeded early",
        GoalStatusEnum::Unknown => "unknown to the controller",
        GoalStatusEnum::Accepted | GoalStatusEnum::Executing | GoalStatusEnum::Canceling => {
            "still running"
        }
    }
}

fn result_words(result: &msgs::FollowJointTrajectoryResult) -> String {
    let code = match result.error_code {
        0 => "SUCCESSFUL",
        -1 => "INVALID_GOAL",
        -2 => "INVALID_JOINTS",
        -3 => "OLD_HEADER_TIMESTAMP",
        -4 => "PATH_TOLERANCE_VIOLATED",
        -5 => "GOAL_TOLERANCE_VIOLATED",
        _ => "an unknown error code",
    };
    if result.error_string.is_empty() {
        format!("error_code {} ({code})", result.error_code)
    } else {
        format!(
            "error_code {} ({code}): {}",
            result.error_code, result.error_string
        )
    }
}

/// ROS time now (the system clock), ns.
pub fn ros_now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

impl HardwarePlugin for Ros2 {
    const NAME: &'static str = "ros2";
    const VERSION: &'static str = env!("CARGO_PKG_VERSION");
    type Config = Ros2Config;

    fn new(config: Ros2Config) -> Result<Self, PluginError> {
        Ros2::new(config).map_err(|e| PluginError(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joints(n: usize) -> Vec<JointInfo> {
        (0..n)
            .map(|j| JointInfo {
                name: format!("j{j}"),
                min_position: -1.0,
                max_position: 1.0,
                max_velocity: 5.0,
                max_effort: 1.0,
                resolution_rad: 0.0,
                effort_resolution: 0.0,
            })
            .collect()
    }

    fn goals(positions: &[[f64; 2]]) -> Vec<JointGoal> {
        positions
            .iter()
            .flat_map(|cycle| {
                cycle.iter().map(|&position| JointGoal {
                    position,
                    ..JointGoal::default()
                })
            })
            .collect()
    }

    /// Cycle k at k / rate from cycle 1, clamped into the limits, velocities from the
    /// neighbours and 0 at the end, stamped as asked.
    #[test]
    fn the_plan_becomes_one_trajectory_from_its_second_cycle_inside_the_limits() {
        let plan = goals(&[[0.0, 0.0], [0.1, -0.2], [0.3, -0.4], [2.0, -0.4]]);
        let t = plan_trajectory(&plan, &joints(2), 100.0, None, true, 7_000_000_123);
        assert_eq!(t.header.stamp.nanos(), 7_000_000_123);
        assert_eq!(t.joint_names, ["j0", "j1"]);
        let times: Vec<f64> = t
            .points
            .iter()
            .map(|p| (p.time_from_start.secs_f64() * 1000.0).round())
            .collect();
        assert_eq!(times, [10.0, 20.0, 30.0]);
        assert_eq!(t.points[0].positions, [0.1, -0.2]);
        // 2.0 is beyond the joint's 1.0.
        assert_eq!(t.points[2].positions, [1.0, -0.4]);
        // (0.3 - 0.0) / 0.02 s and (-0.4 - 0.0) / 0.02 s.
        let v = &t.points[0].velocities;
        assert!(
            (v[0] - 15.0).abs() < 1e-9 && (v[1] + 20.0).abs() < 1e-9,
            "{v:?}"
        );
        assert_eq!(t.points[2].velocities, [0.0, 0.0]);
    }

    /// At a lower goal rate every n-th cycle is kept, and always the last; without velocities
    /// the points carry positions only.
    #[test]
    fn a_lower_goal_rate_thins_the_points_and_keeps_the_last() {
        let plan: Vec<[f64; 2]> = (0..10).map(|k| [k as f64 * 0.01, 0.0]).collect();
        let t = plan_trajectory(&goals(&plan), &joints(2), 200.0, Some(50.0), false, 0);
        let times: Vec<f64> = t
            .points
            .iter()
            .map(|p| (p.time_from_start.secs_f64() * 1000.0).round())
            .collect();
        assert_eq!(times, [5.0, 25.0, 45.0]);
        assert!(t.points.iter().all(|p| p.velocities.is_empty()));
        assert_eq!(t.points[2].positions, [0.09, 0.0]);
    }
}
