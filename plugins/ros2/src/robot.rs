//! The simulated arm served as a ROS 2 robot (`servoscore ros2-sim`), behaving towards a
//! client as RT's Sciurus17 bringup does: a `JointTrajectoryController` on
//! `/<controller>/joint_trajectory` (validation, interpolation, replace on a new trajectory:
//! [`crate::jtc`]), `joint_state_broadcaster` on `/joint_states` at the controller rate, the
//! simulated otamatone's sound on an `audio_common` topic (`AudioDataStamped`, F32LE mono at
//! 44.1 kHz, and `AudioInfo` beside it), and `/clock` when asked for.
//!
//! Each controller update at time t samples the followed trajectory at t, hands that to the
//! simulated servos, and the simulator runs one period: so a trajectory point is reached one
//! period after the update that first sees it, as on the real controller.
//!
//! Wall-clock mode runs the updates at the rate on the system clock (ROS time); lock-step
//! (`--lock-step`) runs one update per trajectory received, on a simulated clock that starts at
//! 0, and answers each with that period's sound and the joint states at its end.

use std::net::IpAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration as StdDuration, Instant};

use ros2_client::{Node, Publisher, Subscription};
use servoscore_plugin_sdk::abi::GOAL_POSITION;
use servoscore_plugin_sdk::{Hardware, JointGoal, JointState};
use servoscore_sim::{Sim, SimConfig};

use crate::action::{GoalEvent, GoalServer};
use crate::client::ros_now_ns;
use crate::jtc::{ErrorCode, Trajectory};
use crate::msgs::{
    self, AudioData, AudioDataStamped, AudioInfo, Clock, Header, JointTrajectory, Time,
};
use crate::{Ros2Error, dds};

/// What `servoscore ros2-sim` serves, and where.
#[derive(Debug, Clone)]
pub struct RobotOptions {
    /// The simulated world (a rig's `[hardware.config]` of the `sim` plugin).
    pub sim: SimConfig,
    pub controller: String,
    pub namespace: String,
    pub joint_states: String,
    /// Where the sound goes (none: no sound); its `AudioInfo` goes to `audio_info` beside it.
    pub audio_topic: Option<String>,
    pub domain_id: u16,
    pub interfaces: Vec<IpAddr>,
    pub lock_step: bool,
    /// Publish `/clock` (the simulated time in lock-step, ROS time otherwise).
    pub clock: bool,
    /// The controller is loaded but not active (`ros2 control set_controller_state … inactive`):
    /// it refuses goals and ignores its topic.
    pub inactive: bool,
    /// The controller is deactivated this long after its first command (a goal or a
    /// trajectory on its topic), s: the running goal is aborted, the arm held where it is,
    /// and nothing is taken afterwards (as when someone switches the controller off mid-piece).
    pub deactivate_after_s: Option<f64>,
}

impl RobotOptions {
    /// The Sciurus17 bringup's names: `left_arm_controller`, `joint_states`, `audio_stamped`
    /// (relative: in the namespace, `/joint_states` in the root one).
    pub fn new(sim: SimConfig) -> RobotOptions {
        let audio = sim.otamatone.is_some().then(|| "audio_stamped".to_string());
        RobotOptions {
            sim,
            controller: "left_arm_controller".into(),
            namespace: "/".into(),
            joint_states: "joint_states".into(),
            audio_topic: audio,
            domain_id: 0,
            interfaces: Vec::new(),
            lock_step: false,
            clock: false,
            inactive: false,
            deactivate_after_s: None,
        }
    }
}

/// What a served session did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ServeStats {
    /// Controller updates (simulated periods).
    pub updates: u64,
    /// Trajectories followed and refused.
    pub trajectories: u64,
    pub refused: u64,
    pub last_refusal: Option<String>,
    /// Wall-clock mode: updates that started more than a period late.
    pub late: u64,
}

/// The simulated robot on the ROS 2 graph.
pub struct SimRobot {
    options: RobotOptions,
    _node: Node,
    sim: Sim,
    joints: Vec<String>,
    trajectories: Subscription<JointTrajectory>,
    /// The FollowJointTrajectory action (wall clock only: lock-step advances per topic message).
    goals: Option<GoalServer>,
    /// Whether the controller takes commands, and when it took its first (ROS time, ns).
    active: bool,
    first_command_ns: Option<i64>,
    events: Vec<GoalEvent>,
    states: Publisher<msgs::JointState>,
    audio: Option<(Publisher<AudioDataStamped>, Publisher<AudioInfo>)>,
    clock: Option<Publisher<Clock>>,
    following: Trajectory,
    desired: (Vec<f64>, Vec<f64>),
    servo_goals: Vec<JointGoal>,
    measured: Vec<JointState>,
    sound: Vec<f32>,
    period_ns: i64,
    /// ROS time of the next update, ns (lock-step: the simulated clock).
    now_ns: i64,
    /// The ROS time of the simulated time 0, ns (its sound's stamps count from it).
    origin_ns: i64,
    /// Sound samples published so far.
    samples: u64,
    stats: ServeStats,
}

fn dds_error(options: &RobotOptions, what: &str, e: impl std::fmt::Debug) -> Ros2Error {
    Ros2Error::Dds {
        domain: options.domain_id,
        reason: format!("{what}: {e:?}"),
    }
}

impl SimRobot {
    pub fn new(options: RobotOptions) -> Result<SimRobot, Ros2Error> {
        let mut sim = Sim::new(&options.sim).map_err(|e| Ros2Error::Robot(e.0))?;
        sim.open().map_err(|e| Ros2Error::Robot(e.to_string()))?;
        let info = sim.describe();
        let joints: Vec<String> = info.joints.iter().map(|j| j.name.clone()).collect();
        let (_context, mut node) = dds::node(
            options.domain_id,
            &options.interfaces,
            &options.namespace,
            "servoscore_sim_robot",
        )?;
        let depth = 64;
        let topic = |node: &Node, name: &str, kind| {
            let name = dds::resolve(&options.namespace, name);
            node.create_topic(&dds::name(&name)?, kind, &dds::reliable(depth))
                .map_err(|e| dds_error(&options, &name, e))
        };
        let trajectory_name = format!("{}/joint_trajectory", options.controller);
        let t = topic(&node, &trajectory_name, msgs::joint_trajectory_type())?;
        let trajectories = node
            .create_subscription::<JointTrajectory>(&t, None)
            .map_err(|e| {
                dds_error(
                    &options,
                    &dds::resolve(&options.namespace, &trajectory_name),
                    e,
                )
            })?;
        let goals = if options.lock_step {
            None
        } else {
            let server = crate::action::server(&mut node, &options.namespace, &options.controller)
                .map_err(|e| dds_error(&options, "FollowJointTrajectory", e))?;
            let mut goals = GoalServer::new(server, joints.clone());
            goals.active_controller = !options.inactive;
            Some(goals)
        };
        let s = topic(&node, &options.joint_states, msgs::joint_state_type())?;
        let states = node
            .create_publisher::<msgs::JointState>(&s, None)
            .map_err(|e| dds_error(&options, &options.joint_states, e))?;
        let audio = match (&options.audio_topic, info.has_audio) {
            (Some(name), true) => {
                let a = topic(&node, name, msgs::audio_stamped_type())?;
                let info_name = match name.rsplit_once('/') {
                    Some((ns, _)) => format!("{ns}/audio_info"),
                    None => "audio_info".to_string(),
                };
                let info_name = dds::resolve(&options.namespace, &info_name);
                let i = node
                    .create_topic(
                        &dds::name(&info_name)?,
                        msgs::audio_info_type(),
                        &dds::latched(),
                    )
                    .map_err(|e| dds_error(&options, &info_name, e))?;
                Some((
                    node.create_publisher::<AudioDataStamped>(&a, None)
                        .map_err(|e| dds_error(&options, name, e))?,
                    node.create_publisher::<AudioInfo>(&i, None)
                        .map_err(|e| dds_error(&options, &info_name, e))?,
                ))
            }
            _ => None,
        };
        let clock = if options.clock {
            let c = topic(&node, "/clock", msgs::clock_type())?;
            Some(
                node.create_publisher::<Clock>(&c, None)
                    .map_err(|e| dds_error(&options, "/clock", e))?,
            )
        } else {
            None
        };
        let n = joints.len();
        let angles = sim.angles();
        let now_ns = if options.lock_step { 0 } else { ros_now_ns() };
        let period_ns = (1e9 / options.sim.rate_hz).round() as i64;
        Ok(SimRobot {
            following: Trajectory::hold(&angles, now_ns),
            desired: (angles, vec![0.0; n]),
            servo_goals: vec![JointGoal::default(); n],
            measured: vec![JointState::default(); n],
            sound: Vec::with_capacity(8192),
            period_ns,
            now_ns,
            origin_ns: now_ns,
            samples: 0,
            stats: ServeStats::default(),
            sim,
            joints,
            trajectories,
            goals,
            active: !options.inactive,
            first_command_ns: None,
            events: Vec::new(),
            states,
            audio,
            clock,
            options,
            _node: node,
        })
    }

    /// What it serves, for the ready line.
    pub fn describe(&self) -> String {
        let o = &self.options;
        let mut topics = vec![
            dds::resolve(&o.namespace, &format!("{}/joint_trajectory", o.controller)),
            dds::resolve(&o.namespace, &o.joint_states),
        ];
        if self.goals.is_some() {
            topics.insert(
                1,
                format!(
                    "{} (FollowJointTrajectory action)",
                    crate::action::action_name(&o.namespace, &o.controller)
                ),
            );
        }
        if self.audio.is_some()
            && let Some(a) = &o.audio_topic
        {
            topics.push(dds::resolve(&o.namespace, a));
        }
        if o.clock {
            topics.push("/clock".into());
        }
        format!(
            "the simulated arm as a ROS 2 robot on DDS domain {} ({}, {} Hz, {}{}): {}",
            o.domain_id,
            if o.interfaces.is_empty() {
                "all interfaces".to_string()
            } else {
                format!(
                    "interfaces {}",
                    o.interfaces
                        .iter()
                        .map(|i| i.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            },
            o.sim.rate_hz,
            if o.lock_step {
                "lock-step: one period per trajectory"
            } else {
                "wall clock"
            },
            if o.inactive {
                ", its controller inactive"
            } else {
                ""
            },
            topics.join(", ")
        )
    }

    /// Serves until `stop`, on the calling thread; `on_event` hears each refused trajectory
    /// and, once, why the loop runs without real-time priority.
    pub fn serve(
        &mut self,
        stop: &AtomicBool,
        mut on_event: impl FnMut(&str),
    ) -> Result<ServeStats, Ros2Error> {
        if let Err(why) = promote_update_thread() {
            on_event(&format!(
                "the controller loop runs at normal priority ({why}): on a busy machine its updates may be late"
            ));
        }
        if !self.options.lock_step {
            // Simulated time 0 is now: the sound's stamps count from here.
            self.now_ns = ros_now_ns();
            self.origin_ns = self.now_ns;
            self.following = Trajectory::hold(&self.desired.0, self.now_ns);
        }
        self.publish_info()?;
        self.publish_state()?;
        let period = StdDuration::from_nanos(self.period_ns as u64);
        let mut last_heard = Instant::now();
        let mut next = Instant::now();
        let mut last_info = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            if last_info.elapsed() > StdDuration::from_secs(1) {
                self.publish_info()?;
                last_info = Instant::now();
            }
            if self.options.lock_step {
                // One update per trajectory: two that arrive together are two cycles.
                let got = self.take_trajectories(&mut on_event, Some(1));
                if got == 0 {
                    // Idle: say where the arm is now and then, for a client that is starting.
                    if last_heard.elapsed() > StdDuration::from_millis(100) {
                        self.publish_state()?;
                        last_heard = Instant::now();
                    }
                    std::thread::sleep(StdDuration::from_micros(50));
                    continue;
                }
                last_heard = Instant::now();
                self.update()?;
            } else {
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                } else if now - next > period {
                    self.stats.late += 1;
                    if now - next > StdDuration::from_secs(1) {
                        // Stopped for a second (a suspended process): start the clock again.
                        next = now;
                    }
                }
                next += period;
                self.now_ns = ros_now_ns();
                self.take_trajectories(&mut on_event, None);
                self.take_goals()?;
                self.deactivate_when_due()?;
                self.update()?;
                self.after_update()?;
                for event in self.events.drain(..) {
                    on_event(&format!(
                        "{}: {}",
                        self.options.controller,
                        event_text(&event)
                    ));
                }
            }
        }
        Ok(self.stats.clone())
    }

    /// Takes the trajectories that arrived (at most `most`); the newest valid one is followed.
    /// How many came.
    fn take_trajectories(&mut self, on_event: &mut impl FnMut(&str), most: Option<usize>) -> usize {
        let mut count = 0;
        while most.is_none_or(|m| count < m)
            && let Ok(Some((msg, _))) = self.trajectories.take()
        {
            count += 1;
            if !self.active {
                // Said once (a client streams 200 a second): the rest are counted.
                let text = format!(
                    "{}: ignores the trajectories on its topic: the controller is not active",
                    self.options.controller
                );
                if self.stats.last_refusal.as_ref() != Some(&text) {
                    on_event(&text);
                    self.stats.last_refusal = Some(text);
                }
                self.stats.refused += 1;
                continue;
            }
            self.first_command_ns.get_or_insert(self.now_ns);
            let current = (&self.desired.0[..], &self.desired.1[..]);
            match Trajectory::accept(&msg, &self.joints, self.now_ns, current) {
                Ok(t) => {
                    self.following = t;
                    self.stats.trajectories += 1;
                }
                Err(refused) => {
                    self.stats.refused += 1;
                    let text = format!(
                        "{}: refused a trajectory: {refused}",
                        self.options.controller
                    );
                    on_event(&text);
                    self.stats.last_refusal = Some(text);
                }
            }
        }
        count
    }

    /// Takes the action's requests: an accepted goal is followed from now on, a canceled one
    /// leaves the arm held where it is commanded.
    fn take_goals(&mut self) -> Result<(), Ros2Error> {
        let Some(goals) = &mut self.goals else {
            return Ok(());
        };
        let mut hold = false;
        let current = (&self.desired.0[..], &self.desired.1[..]);
        if let Some(t) = goals.poll(self.now_ns, current, &mut hold, &mut self.events)? {
            self.following = t;
            self.stats.trajectories += 1;
            self.first_command_ns.get_or_insert(self.now_ns);
        } else if hold {
            self.following = Trajectory::hold(&self.desired.0, self.now_ns);
        }
        for event in &self.events {
            if let GoalEvent::Rejected(why) = event {
                self.stats.refused += 1;
                self.stats.last_refusal = Some(format!(
                    "{}: rejected a goal: {why}",
                    self.options.controller
                ));
            }
        }
        Ok(())
    }

    /// `deactivate_after_s` after the first command: the controller stops taking any.
    fn deactivate_when_due(&mut self) -> Result<(), Ros2Error> {
        let (Some(after), Some(first)) = (self.options.deactivate_after_s, self.first_command_ns)
        else {
            return Ok(());
        };
        if !self.active || self.now_ns < first + (after * 1e9) as i64 {
            return Ok(());
        }
        self.active = false;
        self.following = Trajectory::hold(&self.desired.0, self.now_ns);
        if let Some(goals) = &mut self.goals {
            goals.active_controller = false;
            goals.abort(
                self.now_ns,
                ErrorCode::InvalidGoal,
                "the controller was deactivated",
                &mut self.events,
            )?;
        }
        Ok(())
    }

    /// The action's feedback after an update, and the goal's end once its last point is due.
    fn after_update(&mut self) -> Result<(), Ros2Error> {
        let Some(goals) = &mut self.goals else {
            return Ok(());
        };
        if !goals.following() {
            return Ok(());
        }
        let point = |positions: Vec<f64>, velocities: Vec<f64>| msgs::JointTrajectoryPoint {
            positions,
            velocities,
            ..Default::default()
        };
        let actual: Vec<f64> = self.measured.iter().map(|s| s.position).collect();
        let feedback = msgs::FollowJointTrajectoryFeedback {
            header: Header {
                stamp: Time::from_nanos(self.now_ns),
                frame_id: String::new(),
            },
            joint_names: self.joints.clone(),
            error: point(
                self.desired
                    .0
                    .iter()
                    .zip(&actual)
                    .map(|(d, a)| d - a)
                    .collect(),
                Vec::new(),
            ),
            desired: point(self.desired.0.clone(), self.desired.1.clone()),
            actual: point(actual, self.measured.iter().map(|s| s.velocity).collect()),
            ..Default::default()
        };
        // Feedback every fourth update (20 ms at 200 Hz): enough to watch, little traffic.
        let publish = self.stats.updates.is_multiple_of(4);
        goals.after_update(self.now_ns, &feedback, publish, &mut self.events)
    }

    /// One controller update at `now_ns`, one simulated period, and what it measured.
    fn update(&mut self) -> Result<(), Ros2Error> {
        let (p, v) = &mut self.desired;
        self.following.sample(self.now_ns, p, v);
        for (goal, (&p, &v)) in self.servo_goals.iter_mut().zip(p.iter().zip(v.iter())) {
            *goal = JointGoal {
                position: p,
                velocity: v,
                effort: 0.0,
                mode: GOAL_POSITION,
                reserved: 0,
            };
        }
        let robot = |e: servoscore_plugin_sdk::HardwareError| Ros2Error::Robot(e.to_string());
        self.sim.write_goals(&self.servo_goals).map_err(robot)?;
        self.sim.read_states(&mut self.measured).map_err(robot)?;
        self.sound.clear();
        if self.audio.is_some() {
            let mut chunk = [0f32; 1024];
            loop {
                let (n, _) = self.sim.read_audio(&mut chunk).map_err(robot)?;
                self.sound.extend_from_slice(&chunk[..n]);
                if n < chunk.len() {
                    break;
                }
            }
        }
        self.stats.updates += 1;
        if self.options.lock_step {
            self.now_ns += self.period_ns;
        }
        self.publish_sound()?;
        self.publish_state()
    }

    fn stamp(&self) -> Time {
        Time::from_nanos(if self.options.lock_step {
            self.now_ns
        } else {
            ros_now_ns()
        })
    }

    fn publish_state(&mut self) -> Result<(), Ros2Error> {
        let stamp = self.stamp();
        let state = msgs::JointState {
            header: Header {
                stamp,
                frame_id: String::new(),
            },
            name: self.joints.clone(),
            position: self.measured_or_desired(|s| s.position, true),
            velocity: self.measured_or_desired(|s| s.velocity, false),
            effort: self.measured.iter().map(|s| s.effort).collect(),
        };
        self.states
            .publish(state)
            .map_err(|e| dds_error(&self.options, &self.options.joint_states, e))?;
        if let Some(clock) = &self.clock {
            clock
                .publish(Clock { clock: stamp })
                .map_err(|e| dds_error(&self.options, "/clock", e))?;
        }
        Ok(())
    }

    /// Before the first update nothing was measured: the arm is where it rests.
    fn measured_or_desired(&self, f: impl Fn(&JointState) -> f64, position: bool) -> Vec<f64> {
        if self.stats.updates == 0 {
            if position {
                self.desired.0.clone()
            } else {
                vec![0.0; self.joints.len()]
            }
        } else {
            self.measured.iter().map(f).collect()
        }
    }

    fn publish_sound(&mut self) -> Result<(), Ros2Error> {
        let Some((audio, _)) = &self.audio else {
            return Ok(());
        };
        if self.sound.is_empty() {
            return Ok(());
        }
        let start_ns = self.origin_ns
            + (self.samples as f64 * 1e9 / servoscore_sim::otamatone::AUDIO_RATE_HZ) as i64;
        self.samples += self.sound.len() as u64;
        audio
            .publish(AudioDataStamped {
                header: Header {
                    stamp: Time::from_nanos(start_ns),
                    frame_id: String::new(),
                },
                audio: AudioData {
                    data: msgs::f32le_bytes(&self.sound),
                },
            })
            .map_err(|e| dds_error(&self.options, "the sound's topic", e))
    }

    fn publish_info(&mut self) -> Result<(), Ros2Error> {
        let Some((_, info)) = &self.audio else {
            return Ok(());
        };
        let rate = servoscore_sim::otamatone::AUDIO_RATE_HZ as u32;
        info.publish(AudioInfo {
            channels: 1,
            sample_rate: rate,
            sample_format: "F32LE".into(),
            bitrate: rate * 32,
            coding_format: "wave".into(),
        })
        .map_err(|e| dds_error(&self.options, "audio_info", e))
    }
}

/// What an action event says in the robot's log.
fn event_text(event: &GoalEvent) -> String {
    match event {
        GoalEvent::Accepted { points, seconds } => {
            format!("accepted a goal of {points} points ({seconds:.2} s)")
        }
        GoalEvent::Rejected(why) => format!("rejected a goal: {why}"),
        GoalEvent::Canceled => "a goal was canceled".into(),
        GoalEvent::Succeeded => "a goal succeeded".into(),
        GoalEvent::Aborted(why) => format!("aborted its goal: {why}"),
    }
}

/// The SCHED_FIFO priority of the update loop: ros2_control_node's default `thread_priority`.
const UPDATE_PRIORITY: i32 = 50;

/// Asks for real-time priority for the calling thread, as ros2_control_node does for its
/// controller_manager loop (it only sleeps between updates, so it cannot starve the machine).
fn promote_update_thread() -> Result<(), String> {
    #[cfg(target_os = "linux")]
    {
        let param = libc::sched_param {
            sched_priority: UPDATE_PRIORITY,
        };
        // SAFETY: a plain system call on the calling thread with valid arguments.
        let rc =
            unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
        if rc != 0 {
            return Err(format!(
                "SCHED_FIFO refused: {}",
                std::io::Error::from_raw_os_error(rc)
            ));
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    Err("real-time priority is only asked for on Linux".into())
}
