//! Streams a joint trajectory to a hardware plugin and records what it measured.
//!
//! One control cycle per trajectory sample: write the joint goals, read the joint states, log
//! both. Against the simulator the clock is simulated (as fast as possible: the plugin advances
//! its own time per cycle); against real hardware it is the monotonic clock, and the loop's
//! jitter is measured. When the hardware has an audio input, the sound captured during each
//! cycle is appended to the log. The loop allocates nothing per cycle beyond the log's own
//! growth: goals, states and the audio buffer are made once.
//! A device fault or panic leads to a safe stop: the last measured position is held.

use std::time::{Duration, Instant};

use servoscore_plugin_sdk::{Gains, Hardware, HardwareError, JointGoal, JointState};

use crate::robot::RobotModel;
use crate::stem::Stem;
use crate::trajectory::JointTrajectory;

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
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// The hardware's audio input over the run (sample 0 at the first cycle's start), if any.
    pub audio: Vec<f32>,
    pub audio_rate_hz: Option<f64>,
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
    #[error(
        "safe stop at cycle {cycle} ({time_s:.3} s): {error}; the arm holds its last measured position"
    )]
    SafeStop {
        cycle: usize,
        time_s: f64,
        error: HardwareError,
        /// What was recorded up to the stop.
        log: Box<RunLog>,
    },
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

/// Opens `hardware`, sets `gains` (when given), runs `trajectory` and closes it.
pub fn execute(
    trajectory: &JointTrajectory,
    hardware: &mut dyn Hardware,
    gains: Option<&Gains>,
    clock: Clock,
) -> Result<RunLog, ExecError> {
    let n = trajectory.joints.first().map_or(0, Vec::len);
    let cycles = trajectory.joints.len();
    let mut log = RunLog {
        rate_hz: trajectory.rate_hz,
        start_s: trajectory.start_s,
        commanded: Vec::with_capacity(cycles),
        measured: Vec::with_capacity(cycles),
        stamps_ns: Vec::with_capacity(cycles),
        ..RunLog::default()
    };
    hardware.open().map_err(ExecError::Open)?;
    if let Some(gains) = gains
        && let Err(e) = hardware.set_gains(gains)
    {
        let _ = hardware.close();
        return Err(ExecError::Gains(e));
    }
    let has_audio = hardware.describe().has_audio;
    let mut chunk = vec![0.0f32; if has_audio { AUDIO_CHUNK } else { 0 }];
    let mut goals = vec![JointGoal::default(); n];
    let mut states = vec![JointState::default(); n];
    let period = Duration::from_secs_f64(1.0 / trajectory.rate_hz);
    let started = Instant::now();
    for (cycle, q) in trajectory.joints.iter().enumerate() {
        if clock == Clock::RealTime {
            let due = started + period * cycle as u32;
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            } else {
                log.max_jitter_s = log.max_jitter_s.max((now - due).as_secs_f64());
            }
        }
        goals_from(q, &mut goals);
        let mut result = hardware
            .write_goals(&goals)
            .and_then(|()| hardware.read_states(&mut states))
            .map(|_| ());
        // Drain the sound of this cycle.
        while has_audio && result.is_ok() {
            match hardware.read_audio(&mut chunk) {
                Ok((n, rate)) => {
                    if log.audio_rate_hz.is_none() {
                        log.audio_rate_hz = Some(rate);
                        log.audio
                            .reserve((rate * cycles as f64 / trajectory.rate_hz) as usize);
                    }
                    log.audio.extend_from_slice(&chunk[..n.min(chunk.len())]);
                    if n < chunk.len() {
                        break;
                    }
                }
                Err(e) => result = Err(e),
            }
        }
        if let Err(error) = result {
            // Safe stop: hold what was last measured (or commanded, before any measurement).
            let hold = log.measured.last().cloned().unwrap_or_else(|| q.clone());
            goals_from(&hold, &mut goals);
            let _ = hardware.write_goals(&goals);
            let _ = hardware.close();
            log.wall_s = started.elapsed().as_secs_f64();
            return Err(ExecError::SafeStop {
                cycle,
                time_s: trajectory.time_of(cycle),
                error,
                log: Box::new(log),
            });
        }
        log.commanded.push(q.clone());
        log.measured
            .push(states.iter().map(|s| s.position).collect());
        log.stamps_ns.push(states.first().map_or(0, |s| s.stamp_ns));
    }
    let _ = hardware.close();
    log.wall_s = started.elapsed().as_secs_f64();
    Ok(log)
}

/// The study's error norm of the fingertip path, sqrt(∫(commanded − measured)² dt), along the
/// stem (y) and along its normal (z), in mm·s^½, from the joint angles through forward
/// kinematics.
pub fn error_norm(
    log: &RunLog,
    arm: &RobotModel,
    stem: &Stem,
    tool: &nalgebra::Vector3<f64>,
) -> (f64, f64) {
    let dt = 1.0 / log.rate_hz;
    let (mut y, mut z) = (0.0, 0.0);
    for (commanded, measured) in log.commanded.iter().zip(&log.measured) {
        let c = stem.coordinates(&arm.tool_position(commanded, tool));
        let m = stem.coordinates(&arm.tool_position(measured, tool));
        y += (c.position_mm - m.position_mm).powi(2) * dt;
        z += (c.height_mm - m.height_mm).powi(2) * dt;
    }
    (y.sqrt(), z.sqrt())
}
