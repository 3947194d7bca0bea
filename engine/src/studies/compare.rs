//! Factory gains, PMM gains and PMM with feedforward, played side by side on one rig
//! (`servoscore compare`).
//!
//! The three runs share the score, the rig, the calibration and the seed; only the gains and
//! the feedforward differ:
//!
//! 1. **factory**: the servos' own gains (the `default` tuner), no feedforward;
//! 2. **PMM**: partial model matching on the identified model (the `pmm` tuner: PID, the
//!    integral raised to Kp/3 s where the matched one is slower and a reference prefilter that
//!    keeps the matching exact there, the servos' register bounds, the PWM check on the
//!    score's largest move of each joint), feedback only;
//! 3. **PMM + feedforward**: the same feedback gains with the inverse model's velocity and
//!    acceleration feedforward, and every joint's goals sent its loop's lag early.
//!
//! Each is judged by the report's measures: the study's error norm along and across the stem,
//! the onset errors (mean and worst), the notes that ran together, the notes in tune.

use servoscore_plugin_sdk::{Gains, IdentifiedModel};

use crate::perform::{self, PerformError, PerformOptions, Performed};
use crate::plugins::{self, PluginSource};
use crate::rig::Rig;
use servoscore_score::diagnostic::SourceFile;

/// The three ways of playing, in the order they are compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Factory,
    Pmm,
    PmmFeedforward,
}

impl Control {
    pub const ALL: [Control; 3] = [Control::Factory, Control::Pmm, Control::PmmFeedforward];

    /// The name in tables and folder names.
    pub fn name(self) -> &'static str {
        match self {
            Control::Factory => "factory",
            Control::Pmm => "pmm",
            Control::PmmFeedforward => "pmm-ff",
        }
    }

    /// What it is, in words.
    pub fn describe(self) -> &'static str {
        match self {
            Control::Factory => "factory gains",
            Control::Pmm => "PMM",
            Control::PmmFeedforward => "PMM + feedforward",
        }
    }

    fn feedforward(self) -> bool {
        self == Control::PmmFeedforward
    }
}

/// One run of the comparison.
pub struct Run {
    pub control: Control,
    pub gains: Gains,
    /// What was played (up to the stop, for a run that stopped); `None` where the tuner found
    /// no gains for this world (`stopped` says why).
    pub performed: Option<Performed>,
    /// Why the run stopped safely before the end, with when, or why it could not be tuned: the
    /// other runs still play, and the table says so.
    pub stopped: Option<String>,
}

/// Why the comparison could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    #[error("{0}")]
    Perform(#[from] PerformError),
    #[error("the {tuner} tuner refused the model: {reason}")]
    Tuning { tuner: &'static str, reason: String },
    #[error("{0}")]
    Plugin(#[from] crate::plugins::PluginError),
}

/// Each joint's test move for the `pmm` tuner: (joint name, (size in rad, duration in s)).
pub type JointMoves = Vec<(String, (f64, f64))>;

/// The `pmm` tuner's configuration for servos like the X series': gains inside its registers
/// and, for each joint in `moves` (name, (rad, s)), the actuator check on that move.
pub fn pmm_config(moves: &[(String, (f64, f64))], feedforward: bool) -> String {
    // PID with the integral raised to Kp/3 s where the matched one is slower (PID's
    // Ki = h0/δ1 is ~0 on a joint with no spring: minutes to take up a static load), and the
    // prefilter that keeps the matching exact there. (I-PD's integral is fast by itself, but
    // its Ki = h2 ωm³ is beyond the X series' register wherever its Kd is ≥ 0 on this arm.)
    let mut config = String::from("gain_limits = \"dynamixel-x\"\nmax_integral_time_s = 3.0\n");
    if feedforward {
        config.push_str("feedforward = true\nrestore_moments = false\n");
    }
    config.push_str(&moves_table(moves));
    config
}

/// The `pmm` tuner's `[moves]` table (empty without moves; it goes last in a configuration).
pub fn moves_table(moves: &[(String, (f64, f64))]) -> String {
    if moves.is_empty() {
        return String::new();
    }
    let mut table = String::from("[moves]\n");
    for (joint, (rad, seconds)) in moves {
        table.push_str(&format!("{joint} = [{rad:?}, {seconds:?}]\n"));
    }
    table
}

/// Each joint's largest move in `source` as planned on `rig` (see
/// [`JointTrajectory::largest_moves`](crate::plan::trajectory::JointTrajectory::largest_moves)); joints
/// that do not move are left out.
pub fn largest_moves(
    source: &SourceFile,
    rig: &Rig,
    options: &PerformOptions<'_>,
) -> Result<JointMoves, PerformError> {
    let planned = perform::plan(source, rig, options)?;
    Ok(planned
        .setup
        .arm
        .joints
        .iter()
        .zip(planned.trajectory.largest_moves())
        .filter(|(_, (rad, _))| *rad > 0.0)
        .map(|(joint, m)| (joint.name.clone(), m))
        .collect())
}

/// The gains of `control` for `model` (the factory's need no model).
pub fn gains_for(
    control: Control,
    model: &IdentifiedModel,
    moves: &[(String, (f64, f64))],
) -> Result<Gains, CompareError> {
    let (name, config) = match control {
        Control::Factory => ("default", String::new()),
        Control::Pmm | Control::PmmFeedforward => ("pmm", pmm_config(moves, control.feedforward())),
    };
    let tuner = plugins::tuner(&PluginSource::Builtin(name.into()), &config)?;
    tuner
        .compute_gains(model)
        .map_err(|e| CompareError::Tuning {
            tuner: name,
            reason: e.0,
        })
}

/// Plays `source` on `rig` once per [`Control`], with the gains tuned on `model`. `options`'
/// `gains` and `feedforward` are ignored: they are what is compared. `progress` hears each
/// run as it starts.
pub fn compare(
    source: &SourceFile,
    rig: &Rig,
    model: &IdentifiedModel,
    options: &PerformOptions<'_>,
    progress: &mut dyn FnMut(Control),
) -> Result<Vec<Run>, CompareError> {
    let plan_options = PerformOptions {
        gains: None,
        feedforward: Some(false),
        ..options.clone()
    };
    let moves = largest_moves(source, rig, &plan_options)?;
    let mut runs = Vec::with_capacity(Control::ALL.len());
    for control in Control::ALL {
        let gains = match gains_for(control, model, &moves) {
            Ok(gains) => gains,
            // A world whose arm no gains can play this way (the `paper` preset's, slow and
            // heavy, under feedforward within the PWM limit) is a result too.
            Err(CompareError::Tuning { tuner, reason }) => {
                runs.push(Run {
                    control,
                    gains: Gains::default(),
                    performed: None,
                    stopped: Some(format!(
                        "could not be tuned: the {tuner} tuner refused the model: {reason}"
                    )),
                });
                continue;
            }
            Err(e) => return Err(e),
        };
        progress(control);
        let played = perform::perform(
            source,
            rig,
            &PerformOptions {
                gains: Some(gains.clone()),
                feedforward: Some(control.feedforward()),
                ..options.clone()
            },
        );
        // A run that stops safely (a watchdog's limit) is one result of the comparison, not
        // the end of it; an interrupt still ends it.
        let (performed, stopped) = match played {
            Ok(performed) => (performed, None),
            Err(PerformError::Stopped {
                performed,
                time_s,
                reason,
                ..
            }) if !matches!(reason, crate::run::executor::StopReason::Interrupted) => (
                *performed,
                Some(format!("stopped safely at {time_s:.3} s: {reason}")),
            ),
            Err(e) => return Err(e.into()),
        };
        runs.push(Run {
            control,
            gains,
            performed: Some(performed),
            stopped,
        });
    }
    Ok(runs)
}

/// What the comparison must show (issue 6's targets), each with whether it holds.
pub fn verdicts(runs: &[Run]) -> Vec<(String, bool)> {
    let played: Vec<(String, bool)> = runs
        .iter()
        .map(|r| match &r.stopped {
            None => (format!("{} played to the end", r.control.describe()), true),
            Some(why) => (
                format!("{} played to the end: it {why}", r.control.describe()),
                false,
            ),
        })
        .collect();
    let find = |c: Control| {
        runs.iter()
            .find(|r| r.control == c)
            .and_then(|r| r.performed.as_ref())
            .map(|p| &p.report)
    };
    let (Some(factory), Some(pmm), Some(ff)) = (
        find(Control::Factory),
        find(Control::Pmm),
        find(Control::PmmFeedforward),
    ) else {
        return played;
    };
    let together = |r: &crate::judge::report::Report| r.summary.notes - r.summary.separated;
    let mean = ff.summary.mean_abs_onset_ms.unwrap_or(f64::INFINITY);
    let worst = ff.summary.max_abs_onset_ms.unwrap_or(f64::INFINITY);
    let mut verdicts = vec![
        (
            format!(
                "PMM below the factory gains on both axes (y {:.2} < {:.2}, z {:.2} < {:.2})",
                pmm.error_norm_mm.y,
                factory.error_norm_mm.y,
                pmm.error_norm_mm.z,
                factory.error_norm_mm.z
            ),
            pmm.error_norm_mm.y < factory.error_norm_mm.y
                && pmm.error_norm_mm.z < factory.error_norm_mm.z,
        ),
        (
            format!("no notes run together with PMM ({})", together(pmm)),
            together(pmm) == 0,
        ),
        (
            format!(
                "PMM + feedforward at most a quarter of the factory error norm in y ({:.2} ≤ {:.2})",
                ff.error_norm_mm.y,
                factory.error_norm_mm.y / 4.0
            ),
            ff.error_norm_mm.y <= factory.error_norm_mm.y / 4.0,
        ),
        (
            format!("PMM + feedforward mean onset error ≤ 20 ms ({mean:.1})"),
            mean <= 20.0,
        ),
        (
            format!("PMM + feedforward worst onset error ≤ 50 ms ({worst:.1})"),
            worst <= 50.0,
        ),
    ];
    verdicts.extend(played);
    verdicts
}

/// The comparison as a Markdown table (also readable as plain text).
pub fn to_table(runs: &[Run]) -> String {
    let mut out = String::from(
        "| gains | error norm y | error norm z | onset mean | onset worst | run together | in tune | y, t ≥ 0 | z, t ≥ 0 |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let ms = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.1} ms"));
    for run in runs {
        let Some(performed) = &run.performed else {
            out.push_str(&format!(
                "| {} (not tuned) | – | – | – | – | – | – | – | – |\n",
                run.control.describe()
            ));
            continue;
        };
        let r = &performed.report;
        let name = match &run.stopped {
            Some(_) => format!("{} (stopped)", run.control.describe()),
            None => run.control.describe().to_string(),
        };
        out.push_str(&format!(
            "| {} | {:.2} mm·s^½ | {:.2} mm·s^½ | {} | {} | {} of {} | {} of {} | {:.2} mm·s^½ | {:.2} mm·s^½ |\n",
            name,
            r.error_norm_mm.y,
            r.error_norm_mm.z,
            ms(r.summary.mean_abs_onset_ms),
            ms(r.summary.max_abs_onset_ms),
            r.summary.notes - r.summary.separated,
            r.summary.notes,
            r.summary.in_tune,
            r.summary.notes,
            r.error_norm_mm.piece_y,
            r.error_norm_mm.piece_z
        ));
    }
    out
}
