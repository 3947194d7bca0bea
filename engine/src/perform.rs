//! The whole performance, top to bottom: score → notes → keyframes → joint trajectory →
//! hardware → measurements → report.
//!
//! [`perform`] is the one pipeline `servoscore play`, the benchmark and the tests share: it
//! compiles the score on the rig's instrument, places the stem, checks that the arm reaches it
//! before anything moves, plans the joint trajectory, sets the gains (from `--gains`, or the
//! rig's controller-tuning plugin), streams the trajectory to the rig's hardware and analyses
//! what came back ([`crate::judge::report`]).

use std::path::Path;

use nalgebra::Vector3;
use servoscore_plugin_sdk::Gains;

use crate::judge::report::{self, Report};
use crate::plan::stem::{Stem, StemError};
use crate::plan::trajectory::{self, JointTrajectory, TrajectoryError, TrajectoryOptions};
use crate::rig::setup::{RigSetup, SetupError};
use crate::rig::{Rig, RigError};
use crate::robot::RobotModel;
use crate::run::executor::{self, ExecError, RunLog};
use servoscore_score::diagnostic::{Diagnostic, SourceFile};
use servoscore_score::{CompileOptions, Compiled};

/// Settings of [`perform`].
#[derive(Debug, Clone, Default)]
pub struct PerformOptions<'a> {
    /// A calibration file overriding the rig's.
    pub calibration: Option<&'a Path>,
    /// Gains overriding the rig's controller-tuning plugin.
    pub gains: Option<Gains>,
    pub compile: CompileOptions,
    /// Overrides the simulator's seed (`seed` in the hardware's config), if given.
    pub seed: Option<u64>,
    /// Set (by Ctrl-C) to stop the performance safely.
    pub interrupt: Option<&'a std::sync::atomic::AtomicBool>,
    /// Overrides the rig's `[control] feedforward`: on, each joint's goals are sent its gains'
    /// `lag_s` early and the gains' feedforward terms reach the servos; off, neither.
    pub feedforward: Option<bool>,
}

/// Everything a performance produced.
#[derive(Debug, Clone)]
pub struct Performed {
    pub compiled: Compiled,
    /// The arm that played (the rig's) and its tool point in the last link's frame, m.
    pub arm: RobotModel,
    pub tool: Vector3<f64>,
    pub stem: Stem,
    pub trajectory: JointTrajectory,
    pub gains: Gains,
    pub log: RunLog,
    /// The pitch track of the run's audio, in score time.
    pub heard: report::Heard,
    pub report: Report,
    /// Warnings of the compilation (errors stop it: [`PerformError::Score`]).
    pub diagnostics: Vec<Diagnostic>,
}

impl Performed {
    /// Writes the report, the audio, the run log and the plots into `dir` (created if needed),
    /// each file atomically; returns the paths written.
    pub fn write_outputs(
        &self,
        dir: &Path,
        title: &str,
    ) -> Result<Vec<std::path::PathBuf>, report::OutputError> {
        report::write_outputs(
            dir,
            title,
            &report::Outputs {
                report: &self.report,
                log: &self.log,
                heard: &self.heard,
                trajectory: &self.trajectory,
                notes: &self.compiled.timeline.notes,
                stem: &self.stem,
                arm: &self.arm,
                tool: &self.tool,
            },
        )
    }
}

/// Why a performance did not happen (or stopped).
#[derive(Debug, thiserror::Error)]
pub enum PerformError {
    /// The score has errors; render them with the score's [`SourceFile`].
    #[error("the score has errors")]
    Score(Vec<Diagnostic>),
    #[error("{}", .0.render())]
    Rig(RigError),
    #[error("{0}")]
    Setup(#[from] SetupError),
    #[error("{0}")]
    Stem(#[from] StemError),
    #[error("{0}")]
    Trajectory(#[from] TrajectoryError),
    #[error("{0}")]
    Exec(#[from] ExecError),
    /// The run stopped safely part way (a fault, the watchdog, Ctrl-C): what was played up to
    /// there, analysed like a whole run, and why it stopped.
    /// The report's `stop` says the same.
    #[error("the performance stopped safely at {time_s:.3} s (cycle {cycle}): {reason}; {finger}")]
    Stopped {
        performed: Box<Performed>,
        cycle: usize,
        time_s: f64,
        reason: executor::StopReason,
        /// What the safe stop knows of the finger.
        finger: Box<executor::FingerState>,
    },
}

/// A performance planned and ready to run: the compiled score, the rig set up (hardware
/// created, not yet opened), and the joint trajectory with its goals advanced when playing
/// with feedforward.
pub struct Planned {
    pub compiled: Compiled,
    pub setup: RigSetup,
    pub trajectory: JointTrajectory,
    /// Warnings of the compilation.
    pub diagnostics: Vec<Diagnostic>,
}

/// Compiles `source` on the rig's instrument, sets the rig up, checks the reach and plans the
/// trajectory: everything of [`perform`] before the arm moves.
pub fn plan(
    source: &SourceFile,
    rig: &Rig,
    options: &PerformOptions<'_>,
) -> Result<Planned, PerformError> {
    let mut instrument = rig
        .instrument(options.calibration)
        .map_err(PerformError::Rig)?;
    let outcome = servoscore_score::compile(source, &mut *instrument, options.compile);
    let Some(compiled) = outcome.compiled else {
        return Err(PerformError::Score(outcome.diagnostics));
    };
    let mut setup = RigSetup::new(rig, options.gains.as_ref(), options.seed)?;
    let deepest = compiled
        .keyframes
        .iter()
        .map(|k| k.depth_mm)
        .fold(0.0, f64::max);
    setup
        .stem
        .check_reach(&setup.arm, &setup.tool, deepest, 5.0)?;
    let mut trajectory = trajectory::plan(
        &compiled.keyframes,
        &compiled.timeline.notes,
        &setup.stem,
        &setup.arm,
        &setup.tool,
        &TrajectoryOptions {
            rate_hz: setup.rate_hz,
            ..TrajectoryOptions::default()
        },
    )?;
    trajectory::snap_still_samples(
        &mut trajectory,
        &setup.arm,
        &setup.tool,
        &setup.stem,
        &setup.steps,
    );
    if options.feedforward.unwrap_or(rig.control.feedforward) {
        let lags: Vec<f64> = setup
            .arm
            .joints
            .iter()
            .map(|j| {
                setup
                    .gains
                    .joints
                    .iter()
                    .find(|g| g.joint == j.name)
                    .map_or(0.0, |g| g.lag_s)
            })
            .collect();
        trajectory.advance_by(&lags);
    } else {
        for g in &mut setup.gains.joints {
            g.feedforward_velocity = 0.0;
            g.feedforward_acceleration = 0.0;
        }
    }
    Ok(Planned {
        compiled,
        setup,
        trajectory,
        diagnostics: outcome.diagnostics,
    })
}

/// Plays `source` on `rig`.
pub fn perform(
    source: &SourceFile,
    rig: &Rig,
    options: &PerformOptions<'_>,
) -> Result<Performed, PerformError> {
    let started = std::time::Instant::now();
    let Planned {
        compiled,
        mut setup,
        trajectory,
        diagnostics,
    } = plan(source, rig, options)?;
    let safety = setup.safety(options.interrupt);
    let (log, stopped) = match executor::execute(
        &trajectory,
        &mut *setup.hardware,
        Some(&setup.gains),
        setup.clock,
        &safety,
        setup.microphone.as_ref(),
    ) {
        Ok(log) => (log, None),
        Err(ExecError::SafeStop {
            cycle,
            time_s,
            reason,
            finger,
            log,
        }) => (*log, Some((cycle, time_s, reason, finger))),
        Err(e) => return Err(e.into()),
    };
    let heard = report::hear(&log, &compiled.instrument);
    let (arm, stem, tool) = (&setup.arm, &setup.stem, &setup.tool);
    let mut report = report::analyse(&compiled, &trajectory, &log, &heard, arm, stem, tool);
    report.wall_s = started.elapsed().as_secs_f64();
    if let Some((cycle, time_s, reason, finger)) = &stopped {
        let names: Vec<String> = arm.joints.iter().map(|j| j.name.clone()).collect();
        let joint = reason.joint(&names).map(|j| names[j].clone());
        report.stop = Some(report::StopReport::new(
            *cycle, *time_s, reason, joint, finger,
        ));
    }
    let performed = Performed {
        compiled,
        arm: setup.arm,
        tool: setup.tool,
        stem: setup.stem,
        trajectory,
        gains: setup.gains,
        log,
        heard,
        report,
        diagnostics,
    };
    match stopped {
        None => Ok(performed),
        Some((cycle, time_s, reason, finger)) => Err(PerformError::Stopped {
            performed: Box::new(performed),
            cycle,
            time_s,
            reason,
            finger,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::IkOptions;
    use servoscore_listen::{DetectorSettings, PitchDetector};
    use servoscore_plugin_sdk::{Hardware, JointGoal, JointState};
    use servoscore_sim::{Sim, SimConfig};

    fn mary() -> SourceFile {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scores/mary.score"))
                .unwrap();
        SourceFile::new("mary.score", text)
    }

    /// The sound the simulator makes while the finger is held pressed is the stem law's pitch at
    /// the contact point, as the report's estimator hears it.
    #[test]
    fn a_held_press_sounds_the_stem_law_at_its_contact_point() {
        let rig = Rig::builtin();
        let config: SimConfig = toml::from_str(&rig.hardware.unwrap().config_toml).unwrap();
        let stem = Stem::from_placement(rig.instrument.placement.as_ref().unwrap()).unwrap();
        let (arm, tool) = (&rig.arm.model, rig.arm.tool_point());
        for position_mm in [10.0, 75.0, 140.0] {
            let mut sim = Sim::new(&config).unwrap();
            let target = stem.target(position_mm, -3.0);
            let q = arm
                .ik(
                    &target,
                    &tool,
                    &arm.init_pose,
                    &arm.init_pose,
                    &IkOptions::default(),
                )
                .q;
            let mut states = vec![JointState::default(); 7];
            let mut audio = vec![0.0f32; 44_100];
            let mut heard = Vec::new();
            // Two seconds to get there, one second held.
            for cycle in 0..600 {
                let x = (cycle as f64 / 400.0).min(1.0);
                let goals: Vec<JointGoal> = arm
                    .init_pose
                    .iter()
                    .zip(&q)
                    .map(|(rest, q)| JointGoal {
                        position: rest + (q - rest) * x,
                        ..JointGoal::default()
                    })
                    .collect();
                sim.write_goals(&goals).unwrap();
                sim.read_states(&mut states).unwrap();
                let (n, rate) = sim.read_audio(&mut audio).unwrap();
                assert_eq!(rate, 44_100.0);
                if cycle >= 500 {
                    heard.extend_from_slice(&audio[..n]);
                }
            }
            let contact = sim.contact();
            let instrument = sim.instrument().unwrap();
            assert!(instrument.sounds(&contact), "{contact:?}");
            let law = instrument.hz_at(contact.position_mm);
            let mut detector = PitchDetector::new(DetectorSettings::otamatone(44_100.0)).unwrap();
            let window = detector.window();
            let estimate = detector.estimate(&heard[heard.len() - window..]);
            let (hz, confidence) = (estimate.hz, estimate.confidence);
            let cents = 1200.0 * (hz / law).log2();
            assert!(
                cents.abs() < 2.0 && confidence > 0.9,
                "{position_mm} mm: heard {hz:.2} Hz, the law gives {law:.2} Hz at {:.2} mm ({cents:+.2} cents)",
                contact.position_mm
            );
        }
    }

    #[test]
    fn mary_is_heard_note_by_note_and_the_same_seed_gives_the_same_report() {
        let rig = Rig::builtin();
        let run = |seed| {
            let options = PerformOptions {
                seed: Some(seed),
                ..PerformOptions::default()
            };
            let mut performed = perform(&mary(), &rig, &options).unwrap();
            performed.report.wall_s = 0.0;
            performed
        };
        let first = run(1);
        let report = &first.report;
        eprintln!("{}", report::to_table(report));
        assert_eq!(report.notes.len(), 26);
        assert_eq!(report.summary.heard, 26, "every note sounds");
        assert_eq!(
            report.summary.separated, 26,
            "every note is struck on its own"
        );
        // The simulated otamatone is 1.5–2 % off the nominal calibration: flat by 26–57 cents.
        for note in &report.notes {
            let cents = note.cents_error.unwrap();
            assert!((-70.0..-20.0).contains(&cents), "{note:?}");
            assert!(note.onset_error_ms.unwrap().abs() < 100.0, "{note:?}");
        }
        assert!(report.error_norm_mm.y > 0.0 && report.error_norm_mm.z > 0.0);
        // 24 s of music plus the lead-in and tail at 200 Hz; the audio covers the whole run.
        assert!(first.log.commanded.len() > 200 * 24);
        assert_eq!(first.log.stamps_ns[199], 1_000_000_000);
        let expected = (first.log.commanded.len() as f64 * 44_100.0 / 200.0) as usize;
        assert!(
            first.log.audio.len().abs_diff(expected) <= 1,
            "{}",
            first.log.audio.len()
        );
        let again = run(1);
        assert_eq!(report, &again.report);
        assert_eq!(first.log.audio, again.log.audio);
        assert_ne!(report, &run(2).report, "the seed changes the sensor noise");
    }

    #[test]
    fn an_unreachable_stem_is_refused_before_anything_moves() {
        let text = crate::rig::BUILTIN_RIG_TOML
            .replacen("top = [0.25, 0.10, 0.15]", "top = [0.95, 0.10, 0.15]", 1)
            .replacen(
                "toward = [0.25, 0.30, 0.15]",
                "toward = [0.95, 0.30, 0.15]",
                1,
            );
        let rig = Rig::parse(&SourceFile::new("far.toml", text), Path::new(".")).unwrap();
        let err = perform(&mary(), &rig, &PerformOptions::default()).unwrap_err();
        assert!(err.to_string().contains("out of the arm's reach"), "{err}");
    }

    #[test]
    fn feedforward_on_advances_each_joint_by_its_lag_and_off_removes_it() {
        let gains = Gains {
            joints: vec![servoscore_plugin_sdk::JointGains {
                joint: "l_arm_joint2".into(),
                kp: 6.25,
                ki: 0.0,
                kd: 0.0,
                feedforward_velocity: 300.0,
                feedforward_acceleration: 1000.0,
                lag_s: 0.02,
                prefilter: None,
                design: None,
            }],
        };
        let options = |feedforward| PerformOptions {
            gains: Some(gains.clone()),
            feedforward,
            ..PerformOptions::default()
        };
        // The rig's default is on.
        let on = plan(&mary(), &Rig::builtin(), &options(None)).unwrap();
        assert_eq!(
            on.trajectory.advance_s,
            vec![0.0, 0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(on.setup.gains.joints[0].feedforward_velocity, 300.0);
        let off = plan(&mary(), &Rig::builtin(), &options(Some(false))).unwrap();
        assert!(off.trajectory.advance_s.is_empty());
        let g = &off.setup.gains.joints[0];
        assert_eq!(
            (g.feedforward_velocity, g.feedforward_acceleration),
            (0.0, 0.0)
        );
        // The rig can say off, and the command line on again.
        let text = crate::rig::BUILTIN_RIG_TOML.replacen(
            "\nfeedforward = true",
            "\nfeedforward = false",
            1,
        );
        let rig = Rig::parse(&SourceFile::new("off.toml", text), Path::new(".")).unwrap();
        assert!(!rig.control.feedforward);
        assert!(
            plan(&mary(), &rig, &options(None))
                .unwrap()
                .trajectory
                .advance_s
                .is_empty()
        );
        let again = plan(&mary(), &rig, &options(Some(true))).unwrap();
        assert_eq!(again.trajectory.advance_s[1], 0.02);
        // The goals sent are the plan 20 ms (4 samples) later for that joint only.
        let mut goal = Vec::new();
        again.trajectory.goal_into(300, &mut goal);
        assert_eq!(goal[1], again.trajectory.joints[304][1]);
        assert_eq!(goal[0], again.trajectory.joints[300][0]);
    }

    #[test]
    fn gains_for_a_joint_the_robot_lacks_are_refused() {
        let options = PerformOptions {
            gains: Some(Gains {
                joints: vec![servoscore_plugin_sdk::JointGains {
                    joint: "r_arm_joint1".into(),
                    kp: 1.0,
                    ki: 0.0,
                    kd: 0.0,
                    feedforward_velocity: 0.0,
                    feedforward_acceleration: 0.0,
                    lag_s: 0.0,
                    prefilter: None,
                    design: None,
                }],
            }),
            ..PerformOptions::default()
        };
        let err = perform(&mary(), &Rig::builtin(), &options).unwrap_err();
        assert!(err.to_string().contains("'r_arm_joint1'"), "{err}");
    }
}
