//! Streams a joint trajectory to a hardware plugin and records what it measured.
//!
//! One control cycle per trajectory sample: write the joint goals, read the joint states, log
//! both. Against the simulator the clock is simulated (as fast as possible: the plugin advances
//! its own time per cycle); against real hardware it is the monotonic clock, and the loop's
//! jitter is measured. When the hardware has an audio input, the sound captured during each
//! cycle is appended to the log. The loop allocates nothing per cycle beyond the log's own
//! growth: goals, states and the audio buffer are made once.
//! A device fault (an error, or a joint state flagged as faulted), a panic in the plugin, or an
//! interrupt (Ctrl-C) leads to a safe stop: from the last measured position the finger is lifted
//! clear of the instrument over [`LIFT_S`], and the arm holds there.
//!
//! The lift is a sequence of goal writes that does not depend on reads: every step is written
//! on the clock whatever the reads say (the fault that stopped the run may be the reads
//! themselves), a write that fails is tried again at the next step, and the joint the stop is
//! about is kept where it was measured while the others lift (so that the lift holds whether or
//! not that servo still moves). Reads only confirm it, where they work: after the lift the
//! states are read (a few tries) and the fingertip's height above the stem computed from the
//! measured angles. What is known is the stop's [`FingerState`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::run::microphone::{Microphone, MicrophoneStats};
use crate::run::realtime::{Deadlines, Lateness, Priority};
use servoscore_capture::CaptureConfig;

use servoscore_plugin_sdk::abi::{
    GOAL_POSITION, STATE_FAULT, STATE_OVERHEAT, STATE_OVERLOAD, STATE_VOLTAGE,
};
use servoscore_plugin_sdk::{Gains, Hardware, HardwareError, JointGoal, JointState};

use crate::plan::prefilter::GoalFilter;
use crate::plan::trajectory::JointTrajectory;

/// Which clock paces the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// The hardware keeps its own (simulated) time: run as fast as possible.
    Simulated,
    /// Wall-clock pacing at the trajectory's rate.
    RealTime,
}

/// Everything commanded and measured during a run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunLog {
    pub rate_hz: f64,
    /// Score time of the first cycle, s.
    pub start_s: f64,
    pub commanded: Vec<Vec<f64>>,
    pub measured: Vec<Vec<f64>>,
    pub stamps_ns: Vec<u64>,
    /// Largest lateness of a cycle against its schedule, s (0 on a simulated clock).
    pub max_jitter_s: f64,
    /// How late each cycle started against its absolute deadline, and the missed periods (a
    /// real-time clock only; empty on a simulated one).
    pub lateness: Lateness,
    /// What the control thread got from the scheduler (a real-time clock only).
    pub priority: Option<Priority>,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// Cycles whose write or read failed alone (their measurement repeats the one before).
    pub failed_cycles: Vec<usize>,
    /// The hardware's audio input over the run (sample 0 at the first cycle's start), if any.
    pub audio: Vec<f32>,
    pub audio_rate_hz: Option<f64>,
    /// What the rig's microphone did, when the audio came from it (not from the hardware).
    pub microphone: Option<MicrophoneStats>,
    /// On a real-time clock: when the first cycle started (sample 0 of the audio), as
    /// `CLOCK_MONOTONIC` ns, the clock other programs on the machine can compare with.
    pub first_cycle_monotonic_ns: Option<i64>,
}

impl RunLog {
    /// Score time of cycle `cycle`'s command, s (its measurement is one period later).
    pub fn time_of(&self, cycle: usize) -> f64 {
        self.start_s + cycle as f64 / self.rate_hz
    }
}

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExecError {
    #[error("the hardware could not start: {0}")]
    Open(HardwareError),
    #[error("the hardware refused the gains: {0}")]
    Gains(HardwareError),
    #[error("{0}")]
    Prefilter(#[from] crate::plan::prefilter::PrefilterError),
    #[error("the rig's microphone ([audio]): {0}")]
    Microphone(String),
    /// Before any motion: the hardware would not take the whole planned trajectory.
    #[error("the hardware refused the planned trajectory: {0}")]
    Plan(HardwareError),
    #[error("safe stop at cycle {cycle} ({time_s:.3} s): {reason}; {finger}")]
    SafeStop {
        cycle: usize,
        time_s: f64,
        reason: StopReason,
        /// What the safe stop knows of the finger afterwards.
        finger: Box<FingerState>,
        /// What was recorded up to the stop.
        log: Box<RunLog>,
    },
}

/// What the safe stop knows of the finger when it is done: only what a measurement showed is
/// said to be so.
#[derive(Debug, Clone, PartialEq)]
pub enum FingerState {
    /// The lift's goals were written and the angles measured after it put the fingertip
    /// `height_mm` above the stem (at least [`CLEAR_MM`]).
    LiftedConfirmed { height_mm: f64 },
    /// Every goal of the lift reached the hardware, but no measurement came back to check it:
    /// `joints` did not answer (empty when the hardware's error names none); `error` is the
    /// hardware's last one.
    LiftedNotConfirmed { joints: Vec<String>, error: String },
    /// Every goal of the lift reached the hardware and the reads after it worked, but the stop
    /// came from the bus (failed or late cycles), so their fingertip, `height_mm` above the
    /// stem and short of [`CLEAR_MM`], may be a late answer to a request from before the lift:
    /// nothing is claimed either way.
    LiftedMeasuredLate { height_mm: f64 },
    /// The finger could not be lifted: the goals did not reach the hardware, or the fingertip
    /// was measured short of [`CLEAR_MM`] above the stem after the lift (`height_mm`, the last
    /// measurement); `why` says which.
    NotLifted { why: String, height_mm: Option<f64> },
}

impl std::fmt::Display for FingerState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FingerState::LiftedConfirmed { height_mm } => write!(
                f,
                "the finger was lifted (confirmed: {height_mm:.1} mm above the stem)"
            ),
            FingerState::LiftedNotConfirmed { joints, error } if joints.is_empty() => write!(
                f,
                "the finger was lifted but not confirmed: the hardware did not answer ({error})"
            ),
            FingerState::LiftedNotConfirmed { joints, .. } => write!(
                f,
                "the finger was lifted but not confirmed: {} did not answer",
                joint_list(joints)
            ),
            FingerState::LiftedMeasuredLate { height_mm } => write!(
                f,
                "the finger was lifted but not confirmed: after the lift the fingertip was measured {}, but the bus had failed or fallen behind, so that reading may answer a request from before the lift",
                height_words(*height_mm)
            ),
            FingerState::NotLifted { why, .. } => {
                write!(f, "the finger could not be lifted: {why}")
            }
        }
    }
}

/// "joint a", "joints a and b", "joints a, b and c".
fn joint_list(joints: &[String]) -> String {
    match joints {
        [] => "no joint".into(),
        [one] => format!("joint {one}"),
        [rest @ .., last] => format!("joints {} and {last}", rest.join(", ")),
    }
}

/// The joints (indices into `names`) that `text` names: a name counts where it stands alone,
/// not inside a longer word (`l_arm_joint1` is not in `l_arm_joint12`).
pub fn joints_named(text: &str, names: &[String]) -> Vec<usize> {
    let word = |c: char| c.is_alphanumeric() || c == '_';
    names
        .iter()
        .enumerate()
        .filter(|(_, name)| {
            !name.is_empty()
                && text.match_indices(name.as_str()).any(|(at, _)| {
                    let before = text[..at].chars().next_back();
                    let after = text[at + name.len()..].chars().next();
                    !before.is_some_and(word) && !after.is_some_and(word)
                })
        })
        .map(|(j, _)| j)
        .collect()
}

/// Why a run stopped safely.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StopReason {
    /// The hardware failed `cycles` cycles in a row (the last error given).
    #[error("{error} ({cycles} cycle(s) in a row failed)")]
    Hardware { error: HardwareError, cycles: u32 },
    /// A joint reports a fault bit (`STATE_FAULT`, `STATE_OVERLOAD`, …).
    #[error("joint {name} (#{joint}) reports {what}")]
    JointFault {
        joint: usize,
        name: String,
        what: String,
    },
    /// A joint is further from its goal than the watchdog allows.
    #[error(
        "joint {name} (#{joint}) is {error_rad:.3} rad from its goal, beyond the following-error limit {limit_rad} rad{}",
        following_hint(*.lag_s)
    )]
    FollowingError {
        joint: usize,
        name: String,
        error_rad: f64,
        limit_rad: f64,
        /// How far the joint's tuned loop lags a moving goal, s (its gains' `lag_s`; 0:
        /// unknown).
        lag_s: f64,
    },
    /// The real-time loop ended a cycle whose hardware I/O worked `late_s` behind its
    /// schedule, beyond the watchdog's `limit_s`: its goals reached the arm that late (and the
    /// cycles after it would go at once, the piece played faster than planned to catch up), and
    /// a measurement that took that long may answer an earlier request.
    #[error(
        "the control loop fell {late_s:.2} s behind its schedule (cycle {cycle}), beyond the limit {limit_s} s: a servo answering late or a machine too busy for the rate; check the bus and the warnings above, or raise [control] max_late_s in the rig file"
    )]
    Late {
        cycle: usize,
        late_s: f64,
        limit_s: f64,
    },
    #[error("interrupted")]
    Interrupted,
}

impl StopReason {
    /// The joint the stop is about (an index into `names`, the hardware's joints): the one that
    /// reports a fault or lags, or the first one a hardware error names; `None` for an
    /// interrupt or an error that names no joint.
    pub fn joint(&self, names: &[String]) -> Option<usize> {
        match self {
            StopReason::JointFault { joint, .. } | StopReason::FollowingError { joint, .. } => {
                Some(*joint)
            }
            StopReason::Hardware { error, .. } => {
                joints_named(&error.to_string(), names).first().copied()
            }
            StopReason::Interrupted | StopReason::Late { .. } => None,
        }
    }

    /// Whether the stop came from the bus itself (a failed or a late cycle): its reads after
    /// the stop may then be late answers to requests from before the lift.
    fn bus_unreliable(&self) -> bool {
        matches!(self, StopReason::Hardware { .. } | StopReason::Late { .. })
    }
}

/// When the executor stops a run by itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Watchdog {
    /// Failed cycles in a row (a write or a read the hardware could not do, after its own
    /// retries within the cycle) that stop the run; a cycle that fails alone is logged with the
    /// last measurement and the run goes on.
    pub max_failed_cycles: u32,
    /// The largest |goal − measured| of a joint under a position goal, rad; beyond it the run
    /// stops (a stalled, blocked or runaway joint). `None`: not checked.
    pub max_following_error_rad: Option<f64>,
    /// How far behind its schedule a real-time cycle may end (its hardware I/O having worked),
    /// s; beyond it the run stops. `None`: not checked. Failed cycles are the other watchdog's:
    /// the limit must be above what `max_failed_cycles − 1` failed cycles cost (their reads'
    /// timeouts and retries), so that a cycle that fails alone does not stop the run.
    pub max_late_s: Option<f64>,
}

impl Default for Watchdog {
    fn default() -> Watchdog {
        Watchdog {
            max_failed_cycles: 3,
            max_following_error_rad: Some(DEFAULT_MAX_FOLLOWING_ERROR_RAD),
            max_late_s: Some(DEFAULT_MAX_LATE_S),
        }
    }
}

/// The default lateness limit, s: well above what two failed cycles of the shipped rigs cost
/// (a Dynamixel bus's 4 × 20 ms, a ROS 2 robot's 3 × 100 ms of silence, each) and a busy
/// machine's stalls, and short of a performance that has lost its time.
pub const DEFAULT_MAX_LATE_S: f64 = 1.0;

/// What to do about a following-error stop: a loop whose lag is a good part of a second is
/// too slow for the motion (a heavy arm under gains held by its registers, the `paper` preset's
/// world), otherwise the arm could not keep up.
fn following_hint(lag_s: f64) -> String {
    if lag_s > 0.05 {
        format!(
            "; its tuned loop lags a moving goal by {lag_s:.2} s (the gains' lag_s), too slow for this motion: play with feedforward (the goals are then sent that much early), slow the score down, or let the watchdog allow it with [control] max_following_error_rad = 0 in the rig file"
        )
    } else {
        "; the arm could not keep up with its plan: check the joint's gains and load, or raise [control] max_following_error_rad in the rig file".to_string()
    }
}

/// The default following-error limit, rad (about 17°): twice the worst a planned trajectory
/// asked of the servos' factory gains in the example scores (0.146 rad, joint 3 in
/// folk-variations' fast runs; PMM gains stay under 0.03), short of a blocked arm's damage.
pub const DEFAULT_MAX_FOLLOWING_ERROR_RAD: f64 = 0.3;

/// The fault bits of a joint state, in words; `None` when there are none.
pub fn fault_bits(flags: u32) -> Option<String> {
    let names: Vec<&str> = [
        (STATE_FAULT, "a fault"),
        (STATE_OVERLOAD, "an overload"),
        (STATE_OVERHEAT, "overheating"),
        (STATE_VOLTAGE, "an input-voltage error"),
    ]
    .into_iter()
    .filter(|(bit, _)| flags & bit != 0)
    .map(|(_, name)| name)
    .collect();
    (!names.is_empty()).then(|| names.join(" and "))
}

/// How long the safe stop takes to lift the finger, s.
pub const LIFT_S: f64 = 0.4;

/// How long, at most, the safe stop reads the states after the lift to see the finger clear
/// (it stops as soon as the fingertip is within [`SETTLED_MM`] of the lift's height), s.
pub const CONFIRM_S: f64 = 1.0;

/// Failed reads after the lift after which the safe stop gives up confirming it.
pub const CONFIRM_TRIES: u32 = 5;

/// The fingertip this high above the stem, or higher, counts as lifted clear of it, mm.
pub const CLEAR_MM: f64 = 5.0;

/// Within this of the lifted pose's height the fingertip counts as arrived, mm.
pub const SETTLED_MM: f64 = 2.0;

/// Where the safe stop takes the arm, and how it checks from measured angles that the finger
/// got there ([`crate::rig::setup::RigSetup::safety`] makes the one every run uses, from the
/// arm model, the stem and the tool).
pub trait Lift: Send + Sync {
    /// Joint angles with the finger lifted clear of the instrument from joint angles `q`; the
    /// joints in `held` (indices) keep their angles in `q` and the others do the lift.
    fn lifted(&self, q: &[f64], held: &[usize]) -> Vec<f64>;
    /// The fingertip's height above the instrument's surface at joint angles `q`, mm
    /// (negative: pressed into it).
    fn height_mm(&self, q: &[f64]) -> f64;
}

/// The lift a [`Safety`] carries.
pub type LiftFn = std::sync::Arc<dyn Lift>;

/// What the executor needs to stop safely.
#[derive(Default, Clone)]
pub struct Safety<'a> {
    /// Set (by Ctrl-C, say) to stop the run at the next cycle.
    pub interrupt: Option<&'a AtomicBool>,
    /// Where the finger goes when the run stops, and how to check it got there; without it
    /// the arm holds where it was measured last.
    pub lift: Option<LiftFn>,
    pub watchdog: Watchdog,
}

impl std::fmt::Debug for Safety<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Safety")
            .field("interrupt", &self.interrupt)
            .field("lift", &self.lift.is_some())
            .field("watchdog", &self.watchdog)
            .finish()
    }
}

fn goals_from(q: &[f64], goals: &mut [JointGoal]) {
    for (goal, &position) in goals.iter_mut().zip(q) {
        *goal = JointGoal {
            position,
            ..JointGoal::default()
        };
    }
}

/// Audio read per call of `read_audio`, samples.
const AUDIO_CHUNK: usize = 4096;

/// Paces the safe stop's cycles: on a real-time clock cycle k is due `k` periods after the
/// start (a late one goes at once); on a simulated clock there is nothing to wait for.
struct Pacer {
    clock: Clock,
    period: Duration,
    began: Instant,
    cycles: u32,
}

impl Pacer {
    fn new(clock: Clock, rate_hz: f64) -> Pacer {
        Pacer {
            clock,
            period: Duration::from_secs_f64(1.0 / rate_hz),
            began: Instant::now(),
            cycles: 0,
        }
    }

    fn wait(&mut self) {
        self.cycles += 1;
        if self.clock == Clock::RealTime {
            let due = self.began + self.period * self.cycles;
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }
}

/// "3.2 mm above the stem", "1.5 mm below the stem's surface".
fn height_words(height_mm: f64) -> String {
    if height_mm >= 0.0 {
        format!("{height_mm:.1} mm above the stem")
    } else {
        format!("{:.1} mm below the stem's surface", -height_mm)
    }
}

/// The safe stop's lift: from `hold` (the angles measured last) the finger is lifted over
/// [`LIFT_S`], `held` joints kept where they are, every step written whatever the reads say
/// (a failed write is tried again at the next step); then the states are read to confirm it.
/// `names`: the joints' names, for the outcome. `bus_unreliable`: the stop came from the bus
/// (see [`StopReason::bus_unreliable`]), so a measurement short of clear is not taken as the
/// truth.
#[allow(clippy::too_many_arguments)]
fn lift_and_hold(
    hold: &[f64],
    held: &[usize],
    bus_unreliable: bool,
    hardware: &mut dyn Hardware,
    safety: &Safety<'_>,
    clock: Clock,
    rate_hz: f64,
    goals: &mut [JointGoal],
    states: &mut [JointState],
    names: &[String],
) -> FingerState {
    let mut pacer = Pacer::new(clock, rate_hz);
    let Some(lift) = &safety.lift else {
        // Nothing to lift with: hold where the arm was measured last.
        goals_from(hold, goals);
        let mut error = None;
        for _ in 0..CONFIRM_TRIES {
            match hardware.write_goals(goals) {
                Ok(()) => {
                    return FingerState::NotLifted {
                        why: "this run has no lift; the arm was told to hold where it was measured last"
                            .into(),
                        height_mm: None,
                    };
                }
                Err(e) => error = Some(e),
            }
            pacer.wait();
        }
        return FingerState::NotLifted {
            why: format!(
                "this run has no lift, and the hold could not be written either ({})",
                error.map_or_else(String::new, |e| e.to_string())
            ),
            height_mm: None,
        };
    };
    let lifted = lift.lifted(hold, held);
    let steps = (LIFT_S * rate_hz).ceil().max(1.0) as usize;
    let at = |step: usize| -> Vec<f64> {
        let x = crate::plan::trajectory::min_jerk(step as f64 / steps as f64);
        hold.iter()
            .zip(&lifted)
            .map(|(a, b)| a + (b - a) * x)
            .collect()
    };
    // The lift: step 0 is the hold, step `steps` the lifted pose.
    let mut written: Option<usize> = None;
    let mut write_error: Option<HardwareError> = None;
    for step in 0..=steps {
        goals_from(&at(step), goals);
        match hardware.write_goals(goals) {
            Ok(()) => written = Some(step),
            Err(e) => write_error = Some(e),
        }
        // A simulated hardware keeps its time by its reads; a real one needs none to move, and a
        // read that fails costs its timeouts: on a real-time clock the lift is writes alone.
        if clock == Clock::Simulated {
            let _ = hardware.read_states(states);
        }
        pacer.wait();
    }
    // The confirmation: the lifted pose written again (a write that failed gets more tries),
    // the states read until the fingertip is there, for at most CONFIRM_S.
    let mut lifted_written = written == Some(steps);
    let target_mm = lift.height_mm(&lifted);
    let mut measured: Option<f64> = None;
    let mut read_error: Option<HardwareError> = None;
    let mut failed_reads = 0;
    let mut angles = vec![0.0; states.len()];
    goals_from(&lifted, goals);
    // At most CONFIRM_S: counted in cycles on a simulated clock, on the wall clock on a real
    // one too (a read that waits out its timeouts takes far longer than a period).
    let confirm_until = Instant::now() + Duration::from_secs_f64(CONFIRM_S);
    for _ in 0..(CONFIRM_S * rate_hz).ceil().max(1.0) as usize {
        if clock == Clock::RealTime && Instant::now() >= confirm_until {
            break;
        }
        match hardware.write_goals(goals) {
            Ok(()) => lifted_written = true,
            Err(e) => write_error = Some(e),
        }
        match hardware.read_states(states) {
            Ok(_) => {
                for (a, s) in angles.iter_mut().zip(states.iter()) {
                    *a = s.position;
                }
                let height = lift.height_mm(&angles);
                measured = Some(height);
                if height >= target_mm - SETTLED_MM {
                    break;
                }
            }
            Err(e) => {
                read_error = Some(e);
                failed_reads += 1;
                if failed_reads >= CONFIRM_TRIES {
                    break;
                }
            }
        }
        pacer.wait();
    }
    let held_words = || {
        if held.is_empty() {
            String::new()
        } else {
            let held: Vec<String> = held.iter().filter_map(|&j| names.get(j).cloned()).collect();
            format!(
                " (the lift kept {} where it was measured and moved the others)",
                joint_list(&held)
            )
        }
    };
    // A measurement short of clear says the lift failed only when every read after the lift
    // worked: a servo that answers late may be answering an earlier request (the reading from
    // before the lift took effect).
    match measured {
        Some(height_mm) if height_mm >= CLEAR_MM => FingerState::LiftedConfirmed { height_mm },
        Some(height_mm) if bus_unreliable && lifted_written && failed_reads == 0 => {
            FingerState::LiftedMeasuredLate { height_mm }
        }
        Some(height_mm) if failed_reads == 0 => FingerState::NotLifted {
            why: format!(
                "after the lift the fingertip was still measured {}{}",
                height_words(height_mm),
                held_words()
            ),
            height_mm: Some(height_mm),
        },
        _ => {
            let error =
                read_error.map_or_else(|| "no state was read".to_string(), |e| e.to_string());
            let silent: Vec<String> = joints_named(&error, names)
                .into_iter()
                .map(|j| names[j].clone())
                .collect();
            if lifted_written {
                return FingerState::LiftedNotConfirmed {
                    joints: silent,
                    error,
                };
            }
            let write_error = write_error.map_or_else(String::new, |e| e.to_string());
            let unconfirmed = if !silent.is_empty() {
                format!(
                    "{} did not answer, so nothing could be confirmed",
                    joint_list(&silent)
                )
            } else if error == write_error {
                "nothing could be read back either, so nothing about the finger could be confirmed"
                    .to_string()
            } else {
                format!(
                    "nothing could be read back either ({error}), so nothing about the finger could be confirmed"
                )
            };
            FingerState::NotLifted {
                height_mm: None,
                why: match written {
                    None => format!(
                        "none of the lift's goals reached the hardware ({write_error}); {unconfirmed}"
                    ),
                    Some(step) => format!(
                        "the hardware took the lift's goals only up to step {step} of {steps} ({} as planned), then {write_error}; {unconfirmed}",
                        height_words(lift.height_mm(&at(step)))
                    ),
                },
            }
        }
    }
}

/// An open connection to the hardware, one control cycle at a time: what [`execute`] streams a
/// whole trajectory through, and what a closed loop (the scale search, [`crate::studies::calibrate`])
/// drives cycle by cycle, deciding each goal from what it has measured.
///
/// Every [`step`](Session::step) writes one set of joint goals, reads the joint states and
/// drains the audio of that cycle into the [`RunLog`]; a failing step is answered by
/// [`stop`](Session::stop), the safe stop. Thread rules: a session lives on the thread that
/// opened it (the hardware's own rule); only the interrupt flag is shared.
pub struct Session<'h, 's> {
    hardware: &'h mut dyn Hardware,
    clock: Clock,
    safety: Safety<'s>,
    has_audio: bool,
    chunk: Vec<f32>,
    /// The rig's microphone, when the hardware has no audio and the rig an `[audio]`.
    microphone: Option<Microphone>,
    goals: Vec<JointGoal>,
    states: Vec<JointState>,
    period: Duration,
    started: Instant,
    deadlines: Deadlines,
    log: RunLog,
    joint_names: Vec<String>,
    failed_in_a_row: u32,
    /// The gains' reference prefilters, applied to every position goal as it is sent.
    prefilter: GoalFilter,
    filtered: Vec<f64>,
    /// Each joint's tuned loop lag (its gains' `lag_s`, 0 without), for what a following-error
    /// stop says.
    lags: Vec<f64>,
}

impl std::fmt::Debug for Session<'_, '_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("clock", &self.clock)
            .field("cycles", &self.log.commanded.len())
            .finish_non_exhaustive()
    }
}

impl<'h, 's> Session<'h, 's> {
    /// Opens `hardware` to run at `rate_hz` and sets `gains` (when given); the first cycle is at
    /// score time `start_s`.
    pub fn open(
        hardware: &'h mut dyn Hardware,
        gains: Option<&Gains>,
        clock: Clock,
        safety: Safety<'s>,
        rate_hz: f64,
        start_s: f64,
    ) -> Result<Session<'h, 's>, ExecError> {
        hardware.open().map_err(ExecError::Open)?;
        if let Some(gains) = gains
            && let Err(e) = hardware.set_gains(gains)
        {
            let _ = hardware.close();
            return Err(ExecError::Gains(e));
        }
        let info = hardware.describe();
        let prefilter = match gains.map(|g| GoalFilter::new(g, &info.joints, rate_hz)) {
            Some(Err(e)) => {
                let _ = hardware.close();
                return Err(ExecError::Prefilter(e));
            }
            Some(Ok(filter)) => filter,
            None => GoalFilter::default(),
        };
        let (has_audio, joints) = (info.has_audio, info.joints.len());
        let lags = info
            .joints
            .iter()
            .map(|j| {
                gains
                    .and_then(|g| g.joints.iter().find(|g| g.joint == j.name))
                    .map_or(0.0, |g| g.lag_s)
            })
            .collect();
        let joint_names = info.joints.iter().map(|j| j.name.clone()).collect();
        Ok(Session {
            hardware,
            clock,
            safety,
            has_audio,
            chunk: vec![0.0f32; if has_audio { AUDIO_CHUNK } else { 0 }],
            microphone: None,
            goals: vec![JointGoal::default(); joints],
            states: vec![JointState::default(); joints],
            period: Duration::from_secs_f64(1.0 / rate_hz),
            started: Instant::now(),
            deadlines: Deadlines::new(),
            log: RunLog {
                rate_hz,
                start_s,
                ..RunLog::default()
            },
            joint_names,
            failed_in_a_row: 0,
            prefilter,
            filtered: Vec::with_capacity(joints),
            lags,
        })
    }

    /// Listens through `audio` (the rig's `[audio]`) when the hardware has no audio of its own;
    /// with audio of its own, or `None`, nothing changes. Waits until the device delivers.
    /// `[control]`: on the thread that runs the loop, before the first step.
    pub fn listen(&mut self, audio: Option<&CaptureConfig>) -> Result<(), ExecError> {
        let Some(config) = audio.filter(|_| !self.has_audio) else {
            return Ok(());
        };
        match Microphone::open(config) {
            Ok(microphone) => {
                self.log.audio_rate_hz = Some(microphone.rate_hz());
                self.microphone = Some(microphone);
                // The wait for the device is no lateness of the loop: its deadlines start now.
                self.deadlines = Deadlines::new();
                Ok(())
            }
            Err(e) => {
                let _ = self.hardware.close();
                Err(ExecError::Microphone(e.to_string()))
            }
        }
    }

    /// Hands the whole trajectory to hardware that executes one itself
    /// ([`Hardware::follow_plan`]: a ROS 2 `FollowJointTrajectory` goal); the steps must then
    /// send the same goals, cycle by cycle. Whether the hardware follows it. `[control]`: on
    /// the thread that runs the loop, after [`listen`](Session::listen), before the first step.
    pub fn follow_plan(&mut self, trajectory: &JointTrajectory) -> Result<bool, ExecError> {
        let joints = self.goals.len();
        let mut plan = vec![JointGoal::default(); trajectory.joints.len() * joints];
        let mut q = Vec::new();
        // The steps will send these goals through the session's prefilter from rest: so does
        // the plan.
        let mut filter = self.prefilter.fresh();
        for (k, cycle) in plan.chunks_exact_mut(joints.max(1)).enumerate() {
            trajectory.goal_into(k, &mut q);
            filter.apply(&mut q);
            goals_from(&q, cycle);
        }
        match self.hardware.follow_plan(&plan, joints, self.log.rate_hz) {
            Ok(followed) => {
                // The wait for the hardware is no lateness of the loop: its deadlines start now.
                self.deadlines = Deadlines::new();
                Ok(followed)
            }
            Err(e) => {
                let _ = self.hardware.close();
                Err(ExecError::Plan(e))
            }
        }
    }

    /// Makes room in the log for `cycles` more cycles (so that a long run does not reallocate).
    pub fn reserve(&mut self, cycles: usize) {
        self.log.commanded.reserve(cycles);
        self.log.measured.reserve(cycles);
        self.log.stamps_ns.reserve(cycles);
        if self.clock == Clock::RealTime {
            self.log.lateness.reserve(cycles);
        }
        if let Some(m) = &self.microphone {
            let samples = m.rate_hz() * cycles as f64 / self.log.rate_hz;
            self.log
                .audio
                .reserve(samples as usize + m.rate_hz() as usize);
        }
    }

    /// The log so far.
    pub fn log(&self) -> &RunLog {
        &self.log
    }

    /// The joint angles measured last (none before the first step).
    pub fn measured(&self) -> Option<&[f64]> {
        self.log.measured.last().map(Vec::as_slice)
    }

    /// One control cycle: waits for its slot (real-time clock), sends `q` (through the gains'
    /// prefilters, [`GoalFilter`]), reads the states and
    /// the cycle's sound. Fails, with nothing logged for this cycle, on an interrupt, a hardware
    /// error or a joint that reports a fault; answer that with [`stop`](Session::stop).
    pub fn step(&mut self, q: &[f64]) -> Result<(), StopReason> {
        if self.prefilter.is_identity() {
            goals_from(q, &mut self.goals);
        } else {
            // Through the gains' prefilter, without allocating in the loop.
            let mut filtered = std::mem::take(&mut self.filtered);
            filtered.clear();
            filtered.extend_from_slice(q);
            self.prefilter.apply(&mut filtered);
            goals_from(&filtered, &mut self.goals);
            self.filtered = filtered;
        }
        self.cycle()
    }

    /// One control cycle with whole goals (position or effort per joint, as
    /// [`JointGoal::mode`] says); otherwise as [`step`](Session::step). The log's commanded
    /// angle of an effort goal is its `position` field.
    pub fn step_goals(&mut self, goals: &[JointGoal]) -> Result<(), StopReason> {
        // Whole goals go as they are; position goals after them start the prefilter anew.
        self.prefilter.restart();
        for (mine, goal) in self.goals.iter_mut().zip(goals) {
            *mine = *goal;
        }
        self.cycle()
    }

    /// The joint states read in the last cycle (defaults before the first).
    pub fn states(&self) -> &[JointState] {
        &self.states
    }

    fn cycle(&mut self) -> Result<(), StopReason> {
        let cycle = self.log.commanded.len();
        if self.clock == Clock::RealTime {
            // Absolute deadlines: cycle k is due k periods after the start, however late the
            // cycles before it were, so lateness never accumulates.
            let offset = self.period * cycle as u32;
            self.deadlines.sleep_until(offset);
            let late = self.deadlines.anchor().elapsed().saturating_sub(offset);
            self.log.lateness.record(late, self.period);
            self.log.max_jitter_s = self.log.max_jitter_s.max(late.as_secs_f64());
        }
        if self
            .safety
            .interrupt
            .is_some_and(|i| i.load(Ordering::Relaxed))
        {
            return Err(StopReason::Interrupted);
        }
        let name = |names: &[String], joint: usize| {
            names
                .get(joint)
                .cloned()
                .unwrap_or_else(|| format!("#{joint}"))
        };
        if cycle == 0 && self.clock == Clock::RealTime {
            let now = Instant::now();
            self.log.first_cycle_monotonic_ns = Some(servoscore_capture::clock::monotonic_ns(now));
            if let Some(m) = &mut self.microphone {
                m.start(now);
            }
        }
        match self
            .hardware
            .write_goals(&self.goals)
            .and_then(|()| self.hardware.read_states(&mut self.states))
        {
            Ok(_) => {
                self.failed_in_a_row = 0;
                if self.clock == Clock::RealTime
                    && let Some(limit_s) = self.safety.watchdog.max_late_s
                {
                    let late_s = (self.deadlines.anchor().elapsed().as_secs_f64()
                        - self.period.as_secs_f64() * cycle as f64)
                        .max(0.0);
                    if late_s > limit_s {
                        return Err(StopReason::Late {
                            cycle,
                            late_s,
                            limit_s,
                        });
                    }
                }
            }
            Err(error) => {
                self.failed_in_a_row += 1;
                if self.failed_in_a_row >= self.safety.watchdog.max_failed_cycles.max(1) {
                    return Err(StopReason::Hardware {
                        error,
                        cycles: self.failed_in_a_row,
                    });
                }
                // One bad cycle: the states keep the last measurement, the log says so.
                log::warn!("cycle {cycle}: {error}; going on with the last measurement");
                self.log.failed_cycles.push(cycle);
            }
        }
        if let Some((joint, what)) = self
            .states
            .iter()
            .enumerate()
            .find_map(|(j, s)| fault_bits(s.flags).map(|what| (j, what)))
        {
            return Err(StopReason::JointFault {
                joint,
                name: name(&self.joint_names, joint),
                what,
            });
        }
        if let Some(limit) = self.safety.watchdog.max_following_error_rad
            && cycle > 0
            && let Some((joint, error_rad)) = self
                .goals
                .iter()
                .zip(&self.states)
                .enumerate()
                .filter(|(_, (g, _))| g.mode == GOAL_POSITION)
                .map(|(j, (g, s))| (j, (g.position - s.position).abs()))
                .find(|(_, e)| *e > limit)
        {
            return Err(StopReason::FollowingError {
                joint,
                name: name(&self.joint_names, joint),
                error_rad,
                limit_rad: limit,
                lag_s: self.lags.get(joint).copied().unwrap_or(0.0),
            });
        }
        // Drain the sound of this cycle.
        while self.has_audio {
            let (n, rate) = self
                .hardware
                .read_audio(&mut self.chunk)
                .map_err(|error| StopReason::Hardware { error, cycles: 1 })?;
            if self.log.audio_rate_hz.is_none() {
                self.log.audio_rate_hz = Some(rate);
                let cycles = self.log.commanded.capacity() as f64;
                self.log
                    .audio
                    .reserve((rate * cycles / self.log.rate_hz) as usize);
            }
            self.log
                .audio
                .extend_from_slice(&self.chunk[..n.min(self.chunk.len())]);
            if n < self.chunk.len() {
                break;
            }
        }
        if let Some(m) = &mut self.microphone {
            m.drain(&mut self.log.audio)
                .map_err(|e| StopReason::Hardware {
                    error: HardwareError::Other(format!("the rig's microphone: {e}")),
                    cycles: 1,
                })?;
        }
        self.log
            .commanded
            .push(self.goals.iter().map(|g| g.position).collect());
        self.log
            .measured
            .push(self.states.iter().map(|s| s.position).collect());
        self.log
            .stamps_ns
            .push(self.states.first().map_or(0, |s| s.stamp_ns));
        Ok(())
    }

    /// The safe stop after a failed step: from what was measured last (or `fallback`, before any
    /// measurement) the finger is lifted (the joint `reason` is about kept where it is) and the
    /// lift checked by reading the states; the hardware is closed. The error says what is known
    /// of the finger ([`FingerState`]).
    pub fn stop(mut self, reason: StopReason, fallback: &[f64]) -> ExecError {
        let cycle = self.log.commanded.len();
        let hold = self
            .log
            .measured
            .last()
            .cloned()
            .unwrap_or_else(|| fallback.to_vec());
        let held: Vec<usize> = reason.joint(&self.joint_names).into_iter().collect();
        let finger = lift_and_hold(
            &hold,
            &held,
            reason.bus_unreliable(),
            self.hardware,
            &self.safety,
            self.clock,
            self.log.rate_hz,
            &mut self.goals,
            &mut self.states,
            &self.joint_names,
        );
        if let Err(e) = self.hardware.close() {
            log::warn!("closing the hardware after the safe stop: {e}");
        }
        self.log.microphone = self.microphone.as_ref().map(Microphone::stats);
        self.log.wall_s = self.started.elapsed().as_secs_f64();
        ExecError::SafeStop {
            cycle,
            time_s: self.log.time_of(cycle),
            reason,
            finger: Box::new(finger),
            log: Box::new(self.log),
        }
    }

    /// Closes the hardware → everything commanded and measured.
    pub fn finish(mut self) -> RunLog {
        let _ = self.hardware.close();
        self.log.microphone = self.microphone.as_ref().map(Microphone::stats);
        self.log.wall_s = self.started.elapsed().as_secs_f64();
        self.log
    }
}

/// Opens `hardware`, sets `gains` (when given), listens through `audio` (the rig's `[audio]`,
/// used when the hardware has no audio of its own), runs `trajectory` and closes it. On a
/// real-time clock the loop runs on its own thread, with real-time priority where the system
/// allows ([`crate::run::realtime`]).
pub fn execute(
    trajectory: &JointTrajectory,
    hardware: &mut dyn Hardware,
    gains: Option<&Gains>,
    clock: Clock,
    safety: &Safety<'_>,
    audio: Option<&CaptureConfig>,
) -> Result<RunLog, ExecError> {
    if clock == Clock::Simulated {
        return run_trajectory(trajectory, hardware, gains, clock, safety, audio, None);
    }
    std::thread::scope(|scope| {
        std::thread::Builder::new()
            .name("servoscore-control".into())
            .spawn_scoped(scope, || {
                let priority = crate::run::realtime::promote_current_thread();
                run_trajectory(
                    trajectory,
                    hardware,
                    gains,
                    clock,
                    safety,
                    audio,
                    Some(priority),
                )
            })
            .map_or_else(
                |e| {
                    Err(ExecError::Open(HardwareError::Other(format!(
                        "cannot start the control thread: {e}"
                    ))))
                },
                |thread| {
                    thread
                        .join()
                        .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
                },
            )
    })
}

/// The loop of [`execute`], on the calling thread; `priority` (what that thread got from the
/// scheduler) goes into the log, so a stop's log has it too.
fn run_trajectory(
    trajectory: &JointTrajectory,
    hardware: &mut dyn Hardware,
    gains: Option<&Gains>,
    clock: Clock,
    safety: &Safety<'_>,
    audio: Option<&CaptureConfig>,
    priority: Option<Priority>,
) -> Result<RunLog, ExecError> {
    let mut session = Session::open(
        hardware,
        gains,
        clock,
        safety.clone(),
        trajectory.rate_hz,
        trajectory.start_s,
    )?;
    session.log.priority = priority;
    session.listen(audio)?;
    session.follow_plan(trajectory)?;
    session.reserve(trajectory.joints.len());
    let mut q = Vec::new();
    for k in 0..trajectory.joints.len() {
        trajectory.goal_into(k, &mut q);
        if let Err(reason) = session.step(&q) {
            return Err(session.stop(reason, &q));
        }
    }
    Ok(session.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::{HardwareInfo, JointInfo};

    /// A one-joint device that follows its goals exactly (unless `stuck`), fails its reads
    /// on cycles `fail_from..fail_from + fail_for`, reports an overload from cycle `overload_at`,
    /// and remembers every goal it was sent.
    struct Flaky {
        fail_from: usize,
        fail_for: usize,
        overload_at: usize,
        stuck: bool,
        cycle: usize,
        position: f64,
        goals: Vec<f64>,
        closed: bool,
    }

    impl Flaky {
        fn new() -> Flaky {
            Flaky {
                fail_from: usize::MAX,
                fail_for: 0,
                overload_at: usize::MAX,
                stuck: false,
                cycle: 0,
                position: 0.0,
                goals: Vec::new(),
                closed: false,
            }
        }
    }

    impl Hardware for Flaky {
        fn describe(&self) -> HardwareInfo {
            HardwareInfo {
                name: "flaky".into(),
                joints: vec![JointInfo {
                    name: "j".into(),
                    min_position: -1.0,
                    max_position: 1.0,
                    max_velocity: 1.0,
                    max_effort: 1.0,
                    resolution_rad: 0.0,
                    effort_resolution: 0.0,
                }],
                max_rate_hz: 1000.0,
                supports_effort: false,
                has_audio: false,
                simulated: true,
            }
        }
        fn open(&mut self) -> Result<(), HardwareError> {
            Ok(())
        }
        fn close(&mut self) -> Result<(), HardwareError> {
            self.closed = true;
            Ok(())
        }
        fn set_gains(&mut self, _: &Gains) -> Result<(), HardwareError> {
            Ok(())
        }
        fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
            self.goals.push(goals[0].position);
            if !self.stuck {
                self.position = goals[0].position;
            }
            Ok(())
        }
        fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
            self.cycle += 1;
            if (self.fail_from..self.fail_from.saturating_add(self.fail_for)).contains(&self.cycle)
            {
                return Err(HardwareError::Fault("overload".into()));
            }
            states[0].position = self.position;
            states[0].flags = if self.cycle >= self.overload_at {
                servoscore_plugin_sdk::abi::STATE_OVERLOAD
            } else {
                0
            };
            Ok(1)
        }
    }

    fn ramp() -> JointTrajectory {
        JointTrajectory {
            rate_hz: 100.0,
            start_s: 0.0,
            path: Vec::new(),
            joints: (0..100).map(|k| vec![k as f64 * 0.001]).collect(),
            frames: Vec::new(),
            adjustments: Vec::new(),
            advance_s: Vec::new(),
        }
    }

    fn safe_stop(err: ExecError) -> (usize, StopReason, Box<RunLog>) {
        match err {
            ExecError::SafeStop {
                cycle, reason, log, ..
            } => (cycle, reason, log),
            other => panic!("{other}"),
        }
    }

    /// A lift of 0.5 rad on the one joint; the "fingertip" is 100 mm per rad high.
    struct Up;

    impl Lift for Up {
        fn lifted(&self, q: &[f64], held: &[usize]) -> Vec<f64> {
            q.iter()
                .enumerate()
                .map(|(j, q)| if held.contains(&j) { *q } else { q + 0.5 })
                .collect()
        }
        fn height_mm(&self, q: &[f64]) -> f64 {
            q[0] * 100.0
        }
    }

    fn lifting() -> Safety<'static> {
        Safety {
            interrupt: None,
            lift: Some(std::sync::Arc::new(Up)),
            watchdog: Watchdog::default(),
        }
    }

    #[test]
    fn failed_cycles_in_a_row_lift_the_finger_from_the_last_measured_position_and_hold() {
        let mut device = Flaky {
            fail_from: 30,
            fail_for: 3,
            ..Flaky::new()
        };
        let err = execute(
            &ramp(),
            &mut device,
            None,
            Clock::Simulated,
            &lifting(),
            None,
        )
        .unwrap_err();
        let ExecError::SafeStop { finger, .. } = &err else {
            panic!("{err}")
        };
        assert!(
            matches!(**finger, FingerState::LiftedConfirmed { height_mm } if (height_mm - 52.8).abs() < 1e-9),
            "{err}"
        );
        assert!(
            err.to_string()
                .ends_with("; the finger was lifted (confirmed: 52.8 mm above the stem)"),
            "{err}"
        );
        let (cycle, reason, log) = safe_stop(err);
        // Reads 30 and 31 fail and are logged with the last measurement; read 32 is the third.
        assert_eq!(cycle, 31);
        assert_eq!(
            reason,
            StopReason::Hardware {
                error: HardwareError::Fault("overload".into()),
                cycles: 3
            }
        );
        assert!(
            reason.to_string().contains("3 cycle(s) in a row"),
            "{reason}"
        );
        assert_eq!(log.measured.len(), 31);
        assert_eq!(log.failed_cycles, vec![29, 30]);
        assert_eq!(log.measured[29], log.measured[28]);
        // After the stop: hold the last measurement (0.028), then rise smoothly to 0.528, and
        // the lifted pose again while it is confirmed (at once: the device follows exactly).
        let after = &device.goals[32..];
        let steps = (LIFT_S * 100.0) as usize;
        assert!((after[0] - 0.028).abs() < 1e-12, "{after:?}");
        assert!((after[steps] - 0.528).abs() < 1e-12, "{after:?}");
        assert!(after.windows(2).all(|w| w[1] >= w[0]), "{after:?}");
        assert_eq!(after.len(), 1 + steps + 1);
        assert!(device.closed);
    }

    /// A two-joint device (l_arm_joint1, l_arm_joint3) that follows its goals, but never
    /// answers a read again from read `silent_from` on (the error names l_arm_joint3), and fails
    /// the writes listed in `failed_writes` (counted from 1). `goals`: joint 0's goals taken.
    struct Silent {
        silent_from: usize,
        failed_writes: Vec<usize>,
        writes: usize,
        reads: usize,
        position: [f64; 2],
        goals: Vec<f64>,
    }

    impl Hardware for Silent {
        fn describe(&self) -> HardwareInfo {
            let mut info = Flaky::new().describe();
            let joint = info.joints[0].clone();
            info.joints = ["l_arm_joint1", "l_arm_joint3"]
                .map(|name| JointInfo {
                    name: name.into(),
                    ..joint.clone()
                })
                .to_vec();
            info
        }
        fn open(&mut self) -> Result<(), HardwareError> {
            Ok(())
        }
        fn close(&mut self) -> Result<(), HardwareError> {
            Ok(())
        }
        fn set_gains(&mut self, _: &Gains) -> Result<(), HardwareError> {
            Ok(())
        }
        fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
            self.writes += 1;
            if self.failed_writes.contains(&self.writes) {
                return Err(HardwareError::Other("write failed on /dev/pts/9".into()));
            }
            self.goals.push(goals[0].position);
            self.position = [goals[0].position, goals[1].position];
            Ok(())
        }
        fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
            self.reads += 1;
            if self.reads >= self.silent_from {
                return Err(HardwareError::Other(
                    "servo 12 (l_arm_joint3) did not answer the Sync Read".into(),
                ));
            }
            states[0].position = self.position[0];
            states[1].position = self.position[1];
            Ok(2)
        }
    }

    fn silent_from(read: usize, failed_writes: Vec<usize>) -> Silent {
        Silent {
            silent_from: read,
            failed_writes,
            writes: 0,
            reads: 0,
            position: [0.0; 2],
            goals: Vec::new(),
        }
    }

    /// [`ramp`] on joint 0 of two, joint 1 at 0.2 rad.
    fn ramp2() -> JointTrajectory {
        let mut trajectory = ramp();
        for q in &mut trajectory.joints {
            q.push(0.2);
        }
        trajectory
    }

    #[test]
    fn a_servo_that_stops_answering_is_still_lifted_to_the_end_and_the_stop_says_it_is_not_confirmed()
     {
        let mut device = silent_from(30, Vec::new());
        let err = execute(
            &ramp2(),
            &mut device,
            None,
            Clock::Simulated,
            &lifting(),
            None,
        )
        .unwrap_err();
        let ExecError::SafeStop { finger, .. } = &err else {
            panic!("{err}")
        };
        assert!(
            matches!(&**finger, FingerState::LiftedNotConfirmed { joints, .. } if joints == &["l_arm_joint3"]),
            "{finger:?}"
        );
        assert!(
            err.to_string().ends_with(
                "; the finger was lifted but not confirmed: joint l_arm_joint3 did not answer"
            ),
            "{err}"
        );
        // Every step of the lift written although no read answered, and the lifted pose again
        // while it was to be confirmed; the joint that did not answer kept where it was.
        let steps = (LIFT_S * 100.0) as usize;
        let after = &device.goals[32..];
        assert_eq!(after.len(), 1 + steps + CONFIRM_TRIES as usize, "{after:?}");
        assert!((after[0] - 0.028).abs() < 1e-12, "{after:?}");
        assert!(after.windows(2).all(|w| w[1] >= w[0]), "{after:?}");
        assert!(after[steps..].iter().all(|&g| (g - 0.528).abs() < 1e-12));
        assert_eq!(device.position[1], 0.2);
        let names = ["l_arm_joint1".to_string(), "l_arm_joint3".to_string()];
        let (_, reason, _) = safe_stop(err);
        assert_eq!(reason.joint(&names), Some(1));
        assert_eq!(
            joints_named("servo 10 (l_arm_joint1x) and l_arm_joint3", &names),
            [1]
        );
    }

    #[test]
    fn a_write_that_fails_during_the_lift_is_tried_again_and_one_that_never_goes_through_is_said() {
        // Writes 33–40 (the hold and the first steps of the lift) fail: the lift goes on.
        let mut device = silent_from(30, (33..41).collect());
        let err = execute(
            &ramp2(),
            &mut device,
            None,
            Clock::Simulated,
            &lifting(),
            None,
        )
        .unwrap_err();
        assert!(
            err.to_string().ends_with(
                "the finger was lifted but not confirmed: joint l_arm_joint3 did not answer"
            ),
            "{err}"
        );
        assert!((device.goals.last().unwrap() - 0.528).abs() < 1e-12);
        // From write 33 on nothing goes through: nothing was lifted and nothing confirmed.
        let mut device = silent_from(30, (33..10_000).collect());
        let err = execute(
            &ramp2(),
            &mut device,
            None,
            Clock::Simulated,
            &lifting(),
            None,
        )
        .unwrap_err();
        assert!(
            err.to_string().ends_with(
                "; the finger could not be lifted: none of the lift's goals reached the hardware (write failed on /dev/pts/9); joint l_arm_joint3 did not answer, so nothing could be confirmed"
            ),
            "{err}"
        );
        // Writes up to step 10 of 40, then none: said, with the height planned there.
        let mut device = silent_from(30, (44..10_000).collect());
        let err = execute(
            &ramp2(),
            &mut device,
            None,
            Clock::Simulated,
            &lifting(),
            None,
        )
        .unwrap_err();
        assert!(
            err.to_string().contains(
                "the finger could not be lifted: the hardware took the lift's goals only up to step 10 of 40 (8.0 mm above the stem as planned), then write failed on /dev/pts/9;"
            ),
            "{err}"
        );
    }

    #[test]
    fn a_lift_measured_short_of_clear_is_not_called_lifted() {
        // The joint does not move at all: the lift is written, the reads say it is still there.
        let mut device = Flaky {
            stuck: true,
            overload_at: 20,
            ..Flaky::new()
        };
        let err = execute(
            &ramp(),
            &mut device,
            None,
            Clock::Simulated,
            &lifting(),
            None,
        )
        .unwrap_err();
        let message = err.to_string();
        assert!(
            message.contains("reports an overload; the finger could not be lifted: after the lift the fingertip was still measured 0.0 mm above the stem (the lift kept joint j where it was measured and moved the others)"),
            "{message}"
        );
    }

    #[test]
    fn a_cycle_that_fails_alone_is_logged_and_the_run_goes_on() {
        let mut device = Flaky {
            fail_from: 50,
            fail_for: 2,
            ..Flaky::new()
        };
        let log = execute(
            &ramp(),
            &mut device,
            None,
            Clock::Simulated,
            &Safety::default(),
            None,
        )
        .unwrap();
        assert_eq!(log.measured.len(), 100);
        assert_eq!(log.failed_cycles, vec![49, 50]);
        // With one allowed, the first failure stops it.
        let mut device = Flaky {
            fail_from: 50,
            fail_for: 1,
            ..Flaky::new()
        };
        let safety = Safety {
            watchdog: Watchdog {
                max_failed_cycles: 1,
                ..Watchdog::default()
            },
            ..Safety::default()
        };
        let err = execute(&ramp(), &mut device, None, Clock::Simulated, &safety, None).unwrap_err();
        assert_eq!(safe_stop(err).0, 49);
    }

    #[test]
    fn a_fault_bit_or_a_joint_left_behind_stops_the_run_naming_the_joint() {
        let mut device = Flaky {
            overload_at: 20,
            ..Flaky::new()
        };
        let err = execute(
            &ramp(),
            &mut device,
            None,
            Clock::Simulated,
            &Safety::default(),
            None,
        )
        .unwrap_err();
        let (cycle, reason, _) = safe_stop(err);
        assert_eq!(cycle, 19);
        assert!(
            matches!(&reason, StopReason::JointFault { joint: 0, name, what } if name == "j" && what == "an overload"),
            "{reason}"
        );
        // A joint that does not move: stopped once its goal is 0.05 rad away.
        let mut device = Flaky {
            stuck: true,
            ..Flaky::new()
        };
        let safety = Safety {
            watchdog: Watchdog {
                max_following_error_rad: Some(0.05),
                ..Watchdog::default()
            },
            ..Safety::default()
        };
        let err = execute(&ramp(), &mut device, None, Clock::Simulated, &safety, None).unwrap_err();
        let (cycle, reason, _) = safe_stop(err);
        assert_eq!(cycle, 51, "{reason}");
        assert!(
            reason.to_string().contains("following-error limit 0.05"),
            "{reason}"
        );
    }

    #[test]
    fn an_interrupt_stops_at_the_next_cycle() {
        let mut device = Flaky::new();
        let interrupt = AtomicBool::new(true);
        let safety = Safety {
            interrupt: Some(&interrupt),
            lift: None,
            watchdog: Watchdog::default(),
        };
        let err = execute(&ramp(), &mut device, None, Clock::Simulated, &safety, None).unwrap_err();
        assert!(
            matches!(
                err,
                ExecError::SafeStop {
                    cycle: 0,
                    reason: StopReason::Interrupted,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("interrupted"), "{err}");
        assert!(device.closed);
    }

    /// A one-joint real-time device whose reads, from read `slow_from` on, take `delay` each
    /// and answer the position of read `slow_from` (a servo answering an earlier request).
    struct Late {
        slow_from: usize,
        delay: Duration,
        reads: usize,
        position: f64,
        stale: Option<f64>,
    }

    impl Hardware for Late {
        fn describe(&self) -> HardwareInfo {
            HardwareInfo {
                simulated: false,
                ..Flaky::new().describe()
            }
        }
        fn open(&mut self) -> Result<(), HardwareError> {
            Ok(())
        }
        fn close(&mut self) -> Result<(), HardwareError> {
            Ok(())
        }
        fn set_gains(&mut self, _: &Gains) -> Result<(), HardwareError> {
            Ok(())
        }
        fn write_goals(&mut self, goals: &[JointGoal]) -> Result<(), HardwareError> {
            self.position = goals[0].position;
            Ok(())
        }
        fn read_states(&mut self, states: &mut [JointState]) -> Result<usize, HardwareError> {
            self.reads += 1;
            states[0].position = if self.reads >= self.slow_from {
                std::thread::sleep(self.delay);
                *self.stale.get_or_insert(self.position)
            } else {
                self.position
            };
            Ok(1)
        }
    }

    #[test]
    fn a_loop_that_falls_behind_stops_and_a_late_reading_after_the_lift_is_not_taken_as_the_truth()
    {
        // Every read from the 20th on takes 100 ms at 100 Hz: the loop falls behind without
        // end (however busy the machine) until the watchdog's 0.2 s stops it.
        let mut device = Late {
            slow_from: 20,
            delay: Duration::from_millis(100),
            reads: 0,
            position: 0.0,
            stale: None,
        };
        let safety = Safety {
            watchdog: Watchdog {
                max_late_s: Some(0.2),
                ..Watchdog::default()
            },
            ..lifting()
        };
        let err = execute(&ramp(), &mut device, None, Clock::RealTime, &safety, None).unwrap_err();
        let ExecError::SafeStop { reason, finger, .. } = &err else {
            panic!("{err}")
        };
        let StopReason::Late {
            cycle,
            late_s,
            limit_s,
        } = *reason
        else {
            panic!("{err}")
        };
        assert!(cycle >= 20 && late_s > 0.2 && limit_s == 0.2, "{err}");
        // The lift went out; the reads after it answer the pressing position (1.9 mm): not
        // claimed as the finger's.
        assert!((device.position - 0.5).abs() < 0.05, "{}", device.position);
        assert!(
            matches!(**finger, FingerState::LiftedMeasuredLate { height_mm } if (height_mm - 1.9).abs() < 1e-9),
            "{err}"
        );
        assert!(
            err.to_string().contains("the control loop fell ")
                && err.to_string().ends_with(
                    "the finger was lifted but not confirmed: after the lift the fingertip was measured 1.9 mm above the stem, but the bus had failed or fallen behind, so that reading may answer a request from before the lift"
                ),
            "{err}"
        );
        // The same device on the simulated clock has no lateness: the piece plays to its end.
        let mut device = Late {
            delay: Duration::ZERO,
            ..device
        };
        device.reads = 0;
        device.stale = None;
        assert!(execute(&ramp(), &mut device, None, Clock::Simulated, &safety, None).is_ok());
    }
}
