//! Streams a joint trajectory to a hardware plugin and records what it measured.
//!
//! One control cycle per trajectory sample: write the joint goals, read the joint states, log
//! both. Against the simulator the clock is simulated (as fast as possible: the plugin advances
//! its own time per cycle); against real hardware it is the monotonic clock, and the loop's
//! jitter is measured. The loop allocates nothing: goals and states live in buffers made once.
//! A device fault or panic leads to a safe stop: the last measured position is held.

use std::time::{Duration, Instant};

use servoscore_plugin_sdk::{Hardware, HardwareError, JointGoal, JointState};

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
}

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExecError {
    #[error("the hardware could not start: {0}")]
    Open(HardwareError),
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

/// Runs `trajectory` on `hardware`.
pub fn execute(
    trajectory: &JointTrajectory,
    hardware: &mut dyn Hardware,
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
        let result = hardware
            .write_goals(&goals)
            .and_then(|()| hardware.read_states(&mut states));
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
        let d = arm.tool_position(commanded, tool) - arm.tool_position(measured, tool);
        y += (d.dot(&stem.along) * 1000.0).powi(2) * dt;
        z += (d.dot(&stem.normal) * 1000.0).powi(2) * dt;
    }
    (y.sqrt(), z.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plugins::rig::Rig;
    use nalgebra::Vector3;

    fn mary_on_the_simulator(seed: u64) -> (RunLog, (f64, f64)) {
        let mary =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scores/mary.score"))
                .unwrap();
        let (_, trajectory) = crate::trajectory::tests::planned(&mary);
        let trajectory = trajectory.unwrap();
        let rig = Rig::builtin();
        let stem = Stem::from_placement(rig.instrument.placement.as_ref().unwrap()).unwrap();
        let arm = RobotModel::sciurus17_left_arm();
        let hardware = rig.hardware.unwrap();
        let config = hardware
            .config_toml
            .replace("seed = 0", &format!("seed = {seed}"));
        let mut sim = crate::plugins::hardware(&hardware.source, &config).unwrap();
        let log = execute(&trajectory, &mut *sim, Clock::Simulated).unwrap();
        let norm = error_norm(&log, &arm, &stem, &Vector3::zeros());
        (log, norm)
    }

    #[test]
    fn mary_runs_on_the_simulator_and_the_same_seed_repeats() {
        let (log, (y, z)) = mary_on_the_simulator(1);
        eprintln!("Mary on the simulator: error norm y {y:.2} mm·s^½, z {z:.2} mm·s^½");
        // 24 s of music plus the lead-in and tail at 200 Hz.
        assert!(
            log.commanded.len() > 200 * 24,
            "{} cycles",
            log.commanded.len()
        );
        assert_eq!(log.commanded.len(), log.measured.len());
        // The simulated clock advanced one period per cycle.
        assert_eq!(log.stamps_ns[199], 1_000_000_000);
        assert!(
            y.is_finite() && z.is_finite() && y > 0.0 && z > 0.0,
            "{y} {z}"
        );
        let (again, norm_again) = mary_on_the_simulator(1);
        assert_eq!(log.measured, again.measured);
        assert_eq!((y, z), norm_again);
    }
}
