//! Keyframes → a smooth fingertip path on the stem → joint trajectories at the control rate.
//!
//! Between two keyframes the fingertip moves along the stem (y, mm) and along its normal (z, mm
//! above the surface; negative is pressed in) with minimum-jerk segments, so it is on the note's
//! position, pressed, at the note's onset and lifted at its release. A slide keeps the finger
//! pressed and follows the slide's start, duration and curve; vibrato oscillates along the stem.
//! Every sample is solved by IK (warm-started from the previous one), then the joint velocity
//! and acceleration are checked against the limits: a passage that is too fast is an error that
//! names the note, its line and column, the joint and the limit.

use nalgebra::Vector3;

use crate::plan::stem::{Stem, StemPoint};
use crate::robot::{IkOptions, RobotModel};
use servoscore_score::eval::Note;
use servoscore_score::keyframes::{Action, Keyframe};
use servoscore_score::syntax::ast::SlideCurve;

/// Settings of [`plan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryOptions {
    /// Samples per second (the host control rate).
    pub rate_hz: f64,
    /// Time before the first keyframe to start from the rest pose, s.
    pub lead_in_s: f64,
    /// Time after the last keyframe, s.
    pub tail_s: f64,
    /// The fraction of each joint's acceleration limit
    /// ([`RobotModel::acceleration_limits`] at the rest pose) a passage may use.
    pub acceleration_fraction: f64,
    /// The fingertip's largest acceleration off and back onto the stem between notes, m/s²: in a
    /// short gap the finger rises less than the stem's hover height.
    pub lift_acceleration: f64,
}

impl Default for TrajectoryOptions {
    fn default() -> TrajectoryOptions {
        TrajectoryOptions {
            rate_hz: 200.0,
            lead_in_s: 1.5,
            tail_s: 0.5,
            acceleration_fraction: 1.0,
            lift_acceleration: 40.0,
        }
    }
}

/// The planned motion.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrajectory {
    pub rate_hz: f64,
    /// Time of the first sample (negative: before the first beat), s.
    pub start_s: f64,
    /// The fingertip path, one point per sample.
    pub path: Vec<StemPoint>,
    /// Joint angles, one row per sample, inside the joint limits.
    pub joints: Vec<Vec<f64>>,
    /// The keyframes as played: the compiled ones, with the [`adjustments`](Self::adjustments).
    pub frames: Vec<Keyframe>,
    /// Notes let go early so that the arm reaches the next in time.
    pub adjustments: Vec<Adjustment>,
    /// Per joint, how much earlier its goals are sent than [`joints`](Self::joints) plans
    /// them, s (the tuned loop's lag, [`JointGains::lag_s`], when playing with feedforward):
    /// the goal of sample k is the plan at t_k + advance. Empty: none.
    ///
    /// [`JointGains::lag_s`]: servoscore_plugin_sdk::JointGains::lag_s
    pub advance_s: Vec<f64>,
}

/// The most a joint's goals are sent early, s: a lag beyond it is a model or tuning problem,
/// not something to hide by sending goals further ahead.
pub const MAX_ADVANCE_S: f64 = 0.25;

impl JointTrajectory {
    pub fn time_of(&self, sample: usize) -> f64 {
        self.start_s + sample as f64 / self.rate_hz
    }

    /// Per joint, the minimum-jerk move (size, rad; duration, s) whose peak velocity and
    /// acceleration are the trajectory's largest for that joint (from the samples' first and
    /// second differences): v = 1.875 Δ/T and a = 5.7735 Δ/T², so T = 3.0792 v/a and
    /// Δ = v T/1.875. What a tuner's actuator check should survive (`servoscore tune --score`).
    /// A joint that never moves gets (0, 0).
    pub fn largest_moves(&self) -> Vec<(f64, f64)> {
        let n = self.joints.first().map_or(0, Vec::len);
        let dt = 1.0 / self.rate_hz;
        (0..n)
            .map(|i| {
                let (mut v, mut a) = (0.0f64, 0.0f64);
                for w in self.joints.windows(3) {
                    let (q0, q1, q2) = (w[0][i], w[1][i], w[2][i]);
                    v = v.max(((q2 - q1) / dt).abs());
                    a = a.max(((q2 - 2.0 * q1 + q0) / (dt * dt)).abs());
                }
                if v <= 0.0 || a <= 0.0 {
                    return (0.0, 0.0);
                }
                let seconds = (5.7735 / 1.875) * v / a;
                (v * seconds / 1.875, seconds)
            })
            .collect()
    }

    /// Sends each joint's goals `lags_s` early (clamped to 0…[`MAX_ADVANCE_S`]; a negative
    /// lag is not delayed). Joints beyond `lags_s` are not advanced.
    pub fn advance_by(&mut self, lags_s: &[f64]) {
        self.advance_s = lags_s
            .iter()
            .map(|l| {
                if l.is_finite() {
                    l.clamp(0.0, MAX_ADVANCE_S)
                } else {
                    0.0
                }
            })
            .collect();
    }

    /// The goals of sample `k`: the plan itself, or, with an [`advance_s`](Self::advance_s),
    /// each joint's plan that much later, interpolated linearly between samples and held at
    /// the last one. Interpolating between planned angles keeps every goal inside the joint
    /// limits the plan keeps, and a joint held still stays exactly where the plan holds it
    /// (on the servo's step grid).
    pub fn goal_into(&self, k: usize, out: &mut Vec<f64>) {
        out.clear();
        let Some(row) = self.joints.get(k) else {
            return;
        };
        out.extend_from_slice(row);
        let last = self.joints.len() - 1;
        for (i, &advance) in self.advance_s.iter().enumerate().take(out.len()) {
            if advance <= 0.0 {
                continue;
            }
            let at = k as f64 + advance * self.rate_hz;
            let lo = (at.floor() as usize).min(last);
            let hi = (lo + 1).min(last);
            let f = (at - lo as f64).clamp(0.0, 1.0);
            let (a, b) = (self.joints[lo][i], self.joints[hi][i]);
            out[i] = if a == b { a } else { a + (b - a) * f };
        }
    }
}

/// Why a performance cannot be played.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error(
        "note {note} (line {line}, column {col}) is too fast for {joint}: it needs {value:.2} {unit}, the limit is {limit:.2} {unit}"
    )]
    TooFast {
        note: usize,
        line: usize,
        col: usize,
        joint: String,
        value: f64,
        limit: f64,
        unit: &'static str,
    },
    #[error(
        "note {note} (line {line}, column {col}) is out of the arm's reach: the fingertip stops {miss_mm:.1} mm short"
    )]
    Unreachable {
        note: usize,
        line: usize,
        col: usize,
        miss_mm: f64,
    },
}

/// Minimum-jerk blend from 0 to 1 over `x` in 0..1.
pub(crate) fn min_jerk(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
}

/// The cubic from 0 to 1 over `s` in 0..1 with slopes `m0` at 0 and `m1` at 1 (Hermite);
/// monotone for slopes in 0..3.
fn hermite(s: f64, m0: f64, m1: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    let (s2, s3) = (s * s, s * s * s);
    (s3 - 2.0 * s2 + s) * m0 + (3.0 * s2 - 2.0 * s3) + (s3 - s2) * m1
}

/// How fast the fingertip goes through the surface at `frames[i]` (a press or a release),
/// mm/s: the slower of the two moves that meet there (pressing in over the press-in time, and
/// the flight to or from the hover height), so that neither overshoots. Passing the surface
/// with speed, instead of coming to rest on it, makes the contact start and end at the
/// keyframe's time even when the arm follows a little off the plan: a finger that stops on the
/// ribbon grazes it and sounds it again.
fn surface_speed(frames: &[Keyframe], i: usize, stem: &Stem, lift_acceleration: f64) -> f64 {
    let Some(k) = frames.get(i) else {
        return 0.0;
    };
    let (pressed_span, depth, air_s, lift) = match k.action {
        Action::Press => {
            let Some(after) = frames.get(i + 1) else {
                return 0.0;
            };
            let Some(before) = i.checked_sub(1).map(|j| &frames[j]) else {
                return 0.0;
            };
            if before.action != Action::Move {
                return 0.0;
            }
            let lift = match i.checked_sub(2).map(|j| (j, &frames[j])) {
                Some((j, r)) if r.action == Action::Release => {
                    gap_lift_mm(frames, j, stem, lift_acceleration)
                }
                _ => stem.lift_mm,
            };
            (
                after.time_s - k.time_s,
                k.depth_mm,
                k.time_s - before.time_s,
                lift,
            )
        }
        Action::Release => {
            let Some(before) = i.checked_sub(1).map(|j| &frames[j]) else {
                return 0.0;
            };
            let (air_s, lift) = match frames.get(i + 1) {
                Some(m) if m.action == Action::Move => (
                    m.time_s - k.time_s,
                    gap_lift_mm(frames, i, stem, lift_acceleration),
                ),
                Some(other) => (other.time_s - k.time_s, stem.lift_mm),
                None => (LAST_LIFT_S, stem.lift_mm),
            };
            (k.time_s - before.time_s, before.depth_mm, air_s, lift)
        }
        _ => return 0.0,
    };
    let press_in = PRESS_IN_S.min(pressed_span / 3.0);
    if !(depth > 0.0 && press_in > 0.0 && air_s > 0.0 && lift > 0.0) {
        return 0.0;
    }
    (depth / press_in).min(lift / air_s)
}

/// How long the finger takes to rise to the hover height after the last release, s.
const LAST_LIFT_S: f64 = 0.05;

/// How long the finger takes to press into the ribbon after contact, and to come back to the
/// surface before it lets go, s (at most a third of the press).
pub const PRESS_IN_S: f64 = 0.030;

/// The fraction of a slide over which its speed builds up (and dies away at its end).
const SLIDE_EASE: f64 = 0.15;

/// Time warp of a slide: constant speed in the middle, speeding up from rest over the first
/// [`SLIDE_EASE`] and slowing to rest over the last (a trapezoidal speed profile). A slide's
/// curve then starts and ends at rest: an arm cannot change its speed in an instant.
fn ease_ends(y: f64) -> f64 {
    let b = SLIDE_EASE;
    let v = 1.0 / (1.0 - b);
    let y = y.clamp(0.0, 1.0);
    if y < b {
        v * y * y / (2.0 * b)
    } else if y > 1.0 - b {
        1.0 - v * (1.0 - y) * (1.0 - y) / (2.0 * b)
    } else {
        v * (y - b / 2.0)
    }
}

/// Peak acceleration of a minimum-jerk move of unit length in unit time (10/√3).
const MIN_JERK_PEAK_ACCELERATION: f64 = 5.773_502_691_896_258;

/// How high the finger rises between the release at `frames[release]` and the next press, mm:
/// the stem's hover height, or less when the gap is too short to rise and come down again
/// within `lift_acceleration` (the rise ends at the `move` keyframe, the descent at the press).
fn gap_lift_mm(frames: &[Keyframe], release: usize, stem: &Stem, lift_acceleration: f64) -> f64 {
    let (Some(r), Some(m), Some(p)) = (
        frames.get(release),
        frames.get(release + 1),
        frames.get(release + 2),
    ) else {
        return stem.lift_mm;
    };
    if (m.action, p.action) != (Action::Move, Action::Press) {
        return stem.lift_mm;
    }
    let half = (m.time_s - r.time_s).min(p.time_s - m.time_s).max(0.0);
    let reachable_mm = lift_acceleration * half * half / MIN_JERK_PEAK_ACCELERATION * 1000.0;
    stem.lift_mm.min(reachable_mm)
}

/// The fingertip at time `t` between keyframes (in time order), and the note it serves.
///
/// * before a `press`: descending from the hover point, touching the surface (height 0) exactly
///   at the onset, then pressing in to the press depth within [`PRESS_IN_S`];
/// * pressed: held (with vibrato), or following a `slide`'s start, duration and curve;
/// * before a `release`: back at the surface exactly at the release time, so the sound stops
///   then; afterwards rising to the hover height (see [`gap_lift_mm`]) and travelling to the
///   next `move` point.
fn fingertip(
    t: f64,
    frames: &[Keyframe],
    stem: &Stem,
    lift_acceleration: f64,
) -> (StemPoint, usize) {
    let next = frames.partition_point(|k| k.time_s <= t);
    let Some(prev) = next.checked_sub(1).map(|i| &frames[i]) else {
        let first = &frames[0];
        let point = StemPoint {
            position_mm: first.position_mm,
            height_mm: stem.lift_mm,
        };
        return (point, first.note);
    };
    let blend = |a: f64, b: f64, x: f64| a + (b - a) * x;
    let Some(to) = frames.get(next) else {
        // After the last keyframe (a release): rise to the hover height.
        let v = surface_speed(frames, next - 1, stem, lift_acceleration);
        let point = StemPoint {
            position_mm: prev.position_mm,
            height_mm: stem.lift_mm
                * hermite(
                    (t - prev.time_s) / LAST_LIFT_S,
                    v * LAST_LIFT_S / stem.lift_mm.max(1e-9),
                    0.0,
                ),
        };
        return (point, prev.note);
    };
    let span = (to.time_s - prev.time_s).max(1e-9);
    let linear = (t - prev.time_s) / span;
    let x = min_jerk(linear);
    // The fingertip's height through the surface: from the surface (speed `v`, mm/s) to rest at
    // `height` over the span, at `s` of it.
    let off_surface = |height: f64, v: f64, s: f64| {
        if height > 0.0 {
            height * hermite(s, v * span / height, 0.0)
        } else {
            0.0
        }
    };
    // Between a release and the next press the finger travels along the stem over the whole gap
    // (rising to the hover height by the `move` keyframe, touching down at the press), which
    // halves the time-squared its acceleration scales with.
    let gap = |release: &Keyframe, press: &Keyframe| {
        min_jerk((t - release.time_s) / (press.time_s - release.time_s).max(1e-9))
    };
    let point = match (prev.action, to.action) {
        (Action::Move, Action::Press) => {
            let (position, lift) = match next.checked_sub(2).map(|i| (i, &frames[i])) {
                Some((i, release)) if release.action == Action::Release => (
                    blend(release.position_mm, to.position_mm, gap(release, to)),
                    gap_lift_mm(frames, i, stem, lift_acceleration),
                ),
                _ => (blend(prev.position_mm, to.position_mm, x), stem.lift_mm),
            };
            // Down from the hover height, through the surface at the onset.
            let v = surface_speed(frames, next, stem, lift_acceleration);
            StemPoint {
                position_mm: position,
                height_mm: off_surface(lift, v, 1.0 - linear),
            }
        }
        (Action::Press | Action::Slide, _) => {
            // Pressed from `prev` until `to`.
            let depth = prev.depth_mm;
            let press_in = PRESS_IN_S.min(span / 3.0);
            let since = t - prev.time_s;
            let until = to.time_s - t;
            let mut height = -depth;
            // In from the surface at the speed it came down with, out at the speed it rises.
            let slope = |v: f64| {
                if depth > 0.0 {
                    v * press_in / depth
                } else {
                    0.0
                }
            };
            if prev.action == Action::Press && since < press_in {
                let v = surface_speed(frames, next - 1, stem, lift_acceleration);
                height = blend(0.0, -depth, hermite(since / press_in, slope(v), 0.0));
            }
            if to.action == Action::Release && until < press_in {
                let v = surface_speed(frames, next, stem, lift_acceleration);
                height = blend(0.0, -depth, hermite(until / press_in, slope(v), 0.0));
            }
            let mut position = prev.position_mm;
            if let (Action::Slide, Some(slide)) = (to.action, &to.slide) {
                let y = ((t - slide.start_s) / slide.duration_s.max(1e-6)).clamp(0.0, 1.0);
                let y = ease_ends(y);
                let shape = match slide.curve {
                    SlideCurve::Linear => y,
                    SlideCurve::Exp => (1.0 - (-4.0 * y).exp()) / (1.0 - (-4.0f64).exp()),
                };
                position = blend(slide.from_mm, to.position_mm, shape);
                // The press deepens or eases toward the slide's end; the press-in above stays.
                height += (depth - to.depth_mm) * shape;
            }
            if let Some(v) = &prev.vibrato {
                let since = t - prev.time_s - v.delay_s;
                if since > 0.0 {
                    position +=
                        v.amplitude_mm * (2.0 * std::f64::consts::PI * v.rate_hz * since).sin();
                }
            }
            StemPoint {
                position_mm: position,
                height_mm: height,
            }
        }
        (Action::Release, Action::Move) => {
            let position = match frames.get(next + 1) {
                Some(press) if press.action == Action::Press => {
                    blend(prev.position_mm, press.position_mm, gap(prev, press))
                }
                _ => blend(prev.position_mm, to.position_mm, x),
            };
            let v = surface_speed(frames, next - 1, stem, lift_acceleration);
            StemPoint {
                position_mm: position,
                height_mm: off_surface(
                    gap_lift_mm(frames, next - 1, stem, lift_acceleration),
                    v,
                    linear,
                ),
            }
        }
        (Action::Release, _) => StemPoint {
            position_mm: blend(prev.position_mm, to.position_mm, x),
            height_mm: off_surface(
                stem.lift_mm,
                surface_speed(frames, next - 1, stem, lift_acceleration),
                linear,
            ),
        },
        _ => StemPoint {
            position_mm: blend(prev.position_mm, to.position_mm, x),
            height_mm: stem.lift_mm,
        },
    };
    let note = if matches!(prev.action, Action::Press | Action::Slide) {
        prev.note
    } else {
        to.note
    };
    (point, note)
}

/// The most of a note's pressed time the planner may give to the move after it.
pub const MAX_BORROW_FRACTION: f64 = 0.5;
/// Each retry borrows this much more of the note's pressed time.
const BORROW_STEP: f64 = 0.1;

/// A note the planner let go early (or a glide it began early) so that the arm reaches the
/// next note in time.
#[derive(Debug, Clone, PartialEq)]
pub struct Adjustment {
    /// 1-based index, line and column of the note that was shortened.
    pub note: usize,
    pub line: usize,
    pub col: usize,
    /// How much earlier the finger leaves it, s.
    pub earlier_s: f64,
}

impl std::fmt::Display for Adjustment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "note {} (line {}, column {}) is let go {:.0} ms early so that the arm reaches the next note in time",
            self.note,
            self.line,
            self.col,
            self.earlier_s * 1000.0
        )
    }
}

/// Plans the joint trajectory of `frames` (the keyframes of `notes`) on `stem` for `arm`.
///
/// Where the move from one note to the next is too fast for the arm, the planner takes time
/// from the note before it, as a player would: its release (or the start of the glide out of
/// it) comes earlier, by up to [`MAX_BORROW_FRACTION`] of its pressed time. Only when that is
/// not enough is the passage an error. Every such change is listed in
/// [`JointTrajectory::adjustments`]; the keyframes actually played are in
/// [`JointTrajectory::frames`].
pub fn plan(
    frames: &[Keyframe],
    notes: &[Note],
    stem: &Stem,
    arm: &RobotModel,
    tool: &Vector3<f64>,
    options: &TrajectoryOptions,
) -> Result<JointTrajectory, TrajectoryError> {
    let mut frames = frames.to_vec();
    let original = frames.clone();
    loop {
        match plan_once(&frames, notes, stem, arm, tool, options) {
            Ok(mut trajectory) => {
                trajectory.adjustments = adjustments(&original, &frames, notes);
                trajectory.frames = frames;
                return Ok(trajectory);
            }
            Err((error @ TrajectoryError::TooFast { .. }, t)) => {
                // The acceleration at `t` is a second difference over the two samples before
                // it: the move at fault may have ended a sample or two earlier.
                let dt = 1.0 / options.rate_hz;
                let borrowed = [t - 2.0 * dt, t - dt, t]
                    .iter()
                    .any(|&at| borrow_time(&mut frames, &original, at));
                if !borrowed {
                    return Err(error);
                }
            }
            Err((error, _)) => return Err(error),
        }
    }
}

/// Puts every sample where the finger stands still (the same fingertip point as the sample
/// before or after it: a held note, a rest on the ribbon) on the servos' step grids, `steps[i]`
/// rad per step for joint `i` (0: continuous), through [`RobotModel::snap_to_steps`] weighted
/// by [`Stem::snap_metric`]: the press lands where the map says to within ~20 µm along the
/// stem instead of the tenths of a millimetre that each servo rounding its own goal leaves.
/// Moving samples are left to the servos' own rounding, so that no joint chatters between
/// steps while the arm moves.
pub fn snap_still_samples(
    trajectory: &mut JointTrajectory,
    arm: &RobotModel,
    tool: &Vector3<f64>,
    stem: &Stem,
    steps: &[f64],
) {
    if !steps.iter().any(|&s| s > 0.0) {
        return;
    }
    let metric = stem.snap_metric();
    let n = trajectory.joints.len().min(trajectory.path.len());
    let still: Vec<bool> = (0..n)
        .map(|k| {
            let same = |j: usize| trajectory.path.get(j) == Some(&trajectory.path[k]);
            (k > 0 && same(k - 1)) || same(k + 1)
        })
        .collect();
    let mut last: Option<(Vec<f64>, Vec<f64>)> = None;
    for (q, still) in trajectory.joints.iter_mut().zip(still) {
        if !still {
            continue;
        }
        let snapped = match &last {
            Some((from, to)) if from == q => to.clone(),
            _ => arm.snap_to_steps(q, tool, steps, &metric),
        };
        last = Some((q.clone(), snapped.clone()));
        *q = snapped;
    }
}

/// Gives the move that is too fast at time `t` more time, from the note before it; false when
/// that note has nothing more to give.
fn borrow_time(frames: &mut [Keyframe], original: &[Keyframe], t: f64) -> bool {
    let next = frames.partition_point(|k| k.time_s <= t);
    // The keyframe that ends the pressed time to borrow from, and the press that began it.
    let (end, press) = match (frames.get(next).map(|k| k.action), next.checked_sub(1)) {
        // In a gap: release → move → press.
        (Some(Action::Move), Some(i)) if frames[i].action == Action::Release => {
            (i, i.checked_sub(1))
        }
        (Some(Action::Press), Some(i)) if frames[i].action == Action::Move => {
            match i.checked_sub(1) {
                Some(r) if frames[r].action == Action::Release => (r, r.checked_sub(1)),
                _ => return false,
            }
        }
        // Lifting off a held note toward the gap after it.
        (Some(Action::Release), Some(i)) => (next, Some(i)),
        // In a glide or slide out of a held note.
        (Some(Action::Slide), Some(i)) => (next, Some(i)),
        _ => return false,
    };
    let Some(press) = press else { return false };
    if !matches!(frames[press].action, Action::Press | Action::Slide) {
        return false;
    }
    let held = |k: &Keyframe, held_from: f64| match k.action {
        Action::Slide => k.slide.as_ref().map_or(k.time_s, |s| s.start_s) - held_from,
        _ => k.time_s - held_from,
    };
    let pressed_at = frames[press].time_s;
    let original_held = held(&original[end], original[press].time_s);
    let step = original_held * BORROW_STEP;
    let floor = pressed_at + original_held * (1.0 - MAX_BORROW_FRACTION);
    match frames[end].action {
        Action::Release => {
            let release = frames[end].time_s - step;
            if release < floor || end + 2 >= frames.len() {
                return false;
            }
            // The move keyframe keeps its place in the gap, in proportion.
            let press_next = frames[end + 2].time_s;
            let (old_release, old_move) = (frames[end].time_s, frames[end + 1].time_s);
            let share = (old_move - old_release) / (press_next - old_release).max(1e-9);
            frames[end].time_s = release;
            frames[end + 1].time_s = release + (press_next - release) * share;
            true
        }
        Action::Slide => {
            let Some(slide) = frames[end].slide.as_mut() else {
                return false;
            };
            let start = slide.start_s - step;
            if start < floor {
                return false;
            }
            slide.duration_s += slide.start_s - start;
            slide.start_s = start;
            true
        }
        _ => false,
    }
}

/// The notes whose pressed time `planned` shortened, against `original`.
fn adjustments(original: &[Keyframe], planned: &[Keyframe], notes: &[Note]) -> Vec<Adjustment> {
    original
        .iter()
        .zip(planned)
        .enumerate()
        .filter_map(|(i, (before, after))| {
            let earlier_s = match (before.action, &before.slide, &after.slide) {
                (Action::Release, _, _) => before.time_s - after.time_s,
                (Action::Slide, Some(b), Some(a)) => b.start_s - a.start_s,
                _ => 0.0,
            };
            // The note shortened is the one pressed before this keyframe.
            let held = original[..i]
                .iter()
                .rev()
                .find(|k| matches!(k.action, Action::Press | Action::Slide))?;
            (earlier_s > 1e-9).then(|| {
                let note = notes.get(held.note);
                Adjustment {
                    note: note.map_or(held.note + 1, |n| n.index + 1),
                    line: note.map_or(0, |n| n.line),
                    col: note.map_or(0, |n| n.col),
                    earlier_s,
                }
            })
        })
        .collect()
}

/// One planning pass over `frames`; a failure comes with the time it happened at.
fn plan_once(
    frames: &[Keyframe],
    notes: &[Note],
    stem: &Stem,
    arm: &RobotModel,
    tool: &Vector3<f64>,
    options: &TrajectoryOptions,
) -> Result<JointTrajectory, (TrajectoryError, f64)> {
    let dt = 1.0 / options.rate_hz;
    let rest_q = arm.init_pose.clone();
    let Some(first) = frames.first() else {
        return Ok(JointTrajectory {
            rate_hz: options.rate_hz,
            start_s: 0.0,
            path: Vec::new(),
            joints: Vec::new(),
            frames: Vec::new(),
            adjustments: Vec::new(),
            advance_s: Vec::new(),
        });
    };
    let start_s = first.time_s - options.lead_in_s;
    let end_s = frames.last().expect("non-empty").time_s + options.tail_s;
    let samples = ((end_s - start_s) / dt).ceil() as usize + 1;
    let ik = IkOptions::default();
    let mut path = Vec::with_capacity(samples);
    let mut joints: Vec<Vec<f64>> = Vec::with_capacity(samples);
    let describe = |note: usize| {
        notes
            .get(note)
            .map_or((note + 1, 0, 0), |n| (n.index + 1, n.line, n.col))
    };
    // The lead-in moves from the rest pose to the hover point of the first note in joint space
    // (a straight line in the stem's coordinates could pass anywhere).
    let hover = stem.target(first.position_mm, stem.lift_mm);
    let first_q = arm.ik(&hover, tool, &rest_q, &rest_q, &ik);
    if !first_q.reached() {
        let (note, line, col) = describe(first.note);
        return Err((
            TrajectoryError::Unreachable {
                note,
                line,
                col,
                miss_mm: first_q.error_m * 1000.0,
            },
            first.time_s,
        ));
    }
    let acceleration_limits: Vec<f64> = arm
        .acceleration_limits(&rest_q)
        .iter()
        .map(|a| a * options.acceleration_fraction)
        .collect();
    let mut q = rest_q.clone();
    for s in 0..samples {
        let t = start_s + s as f64 * dt;
        let (point, note) = fingertip(t, frames, stem, options.lift_acceleration);
        if t < first.time_s {
            let x = min_jerk((t - start_s) / (first.time_s - start_s));
            q = rest_q
                .iter()
                .zip(&first_q.q)
                .map(|(a, b)| a + (b - a) * x)
                .collect();
        } else {
            let target = stem.target(point.position_mm, point.height_mm);
            let solution = arm.ik(&target, tool, &q, &rest_q, &ik);
            if !solution.reached() {
                let (note, line, col) = describe(note);
                return Err((
                    TrajectoryError::Unreachable {
                        note,
                        line,
                        col,
                        miss_mm: solution.error_m * 1000.0,
                    },
                    t,
                ));
            }
            q = solution.q;
        }
        // Velocity and acceleration by finite differences against the limits.
        if let Some(prev) = joints.last() {
            for (j, joint) in arm.joints.iter().enumerate() {
                let velocity = (q[j] - prev[j]) / dt;
                let acceleration = joints
                    .len()
                    .checked_sub(2)
                    .map(|k| (q[j] - 2.0 * prev[j] + joints[k][j]) / (dt * dt));
                let (value, limit, unit) = if velocity.abs() > joint.velocity {
                    (velocity.abs(), joint.velocity, "rad/s")
                } else if let Some(a) = acceleration.filter(|a| a.abs() > acceleration_limits[j]) {
                    (a.abs(), acceleration_limits[j], "rad/s²")
                } else {
                    continue;
                };
                let (note, line, col) = describe(note);
                return Err((
                    TrajectoryError::TooFast {
                        note,
                        line,
                        col,
                        joint: joint.name.clone(),
                        value,
                        limit,
                        unit,
                    },
                    t,
                ));
            }
        }
        path.push(point);
        joints.push(q.clone());
    }
    Ok(JointTrajectory {
        rate_hz: options.rate_hz,
        start_s,
        path,
        joints,
        frames: Vec::new(),
        adjustments: Vec::new(),
        advance_s: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::Rig;
    use servoscore_score::{CompileOptions, SourceFile};

    /// Compiles `score` on the built-in rig; with the rig's stem and the arm.
    fn compiled(score: &str) -> (servoscore_score::Compiled, Stem, RobotModel) {
        let rig = Rig::builtin();
        let mut instrument = rig.instrument(None).unwrap();
        let source = SourceFile::new("t.score", score);
        let outcome =
            servoscore_score::compile(&source, &mut *instrument, CompileOptions::default());
        let compiled = outcome.compiled.expect("compiles");
        let stem = Stem::from_placement(rig.instrument.placement.as_ref().unwrap()).unwrap();
        (compiled, stem, rig.arm.model)
    }

    /// Compiles `score` on the built-in rig and plans it.
    fn planned(
        score: &str,
    ) -> (
        servoscore_score::Compiled,
        Result<JointTrajectory, TrajectoryError>,
    ) {
        let (compiled, stem, arm) = compiled(score);
        let plan = plan(
            &compiled.keyframes,
            &compiled.timeline.notes,
            &stem,
            &arm,
            &Rig::builtin().arm.tool_point(),
            &TrajectoryOptions::default(),
        );
        (compiled, plan)
    }

    #[test]
    fn mary_is_playable_and_the_finger_is_on_each_note_at_its_onset() {
        let mary =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../scores/mary.score"))
                .unwrap();
        let (compiled, plan) = planned(&mary);
        let plan = plan.expect("Mary is within the arm's limits");
        let arm = Rig::builtin().arm.model;
        for row in &plan.joints {
            for (q, joint) in row.iter().zip(&arm.joints) {
                assert!(*q >= joint.lower && *q <= joint.upper);
            }
        }
        for k in compiled
            .keyframes
            .iter()
            .filter(|k| k.action == Action::Press)
        {
            // Touching the surface exactly at the onset, pressed in fully PRESS_IN_S later.
            let sample = ((k.time_s - plan.start_s) * plan.rate_hz).round() as usize;
            let p = plan.path[sample];
            assert!(
                (p.position_mm - k.position_mm).abs() < 1e-6,
                "{p:?} vs {k:?}"
            );
            assert!(p.height_mm.abs() < 1e-6, "{p:?} vs {k:?}");
            let pressed = plan.path[sample + (PRESS_IN_S * plan.rate_hz).round() as usize];
            assert!(
                (pressed.height_mm + k.depth_mm).abs() < 1e-6,
                "{pressed:?} vs {k:?}"
            );
        }
        // Back at the surface exactly when the note is let go.
        for k in compiled
            .keyframes
            .iter()
            .filter(|k| k.action == Action::Release)
        {
            let sample = ((k.time_s - plan.start_s) * plan.rate_hz).round() as usize;
            if (plan.time_of(sample) - k.time_s).abs() < 1e-9 {
                assert!(
                    plan.path[sample].height_mm.abs() < 1e-6,
                    "{:?} vs {k:?}",
                    plan.path[sample]
                );
            }
        }
    }

    #[test]
    fn a_passage_too_fast_for_the_arm_names_its_note() {
        // 64th notes leaping across the whole stem at a very fast tempo.
        let (_, plan) = planned("\\tempo 4=400 o3 d64 d''' d d''' d d''' d d''' |");
        let err = plan.unwrap_err();
        let text = err.to_string();
        assert!(text.contains("is too fast for l_arm_joint"), "{text}");
        assert!(text.contains("(line 1, column"), "{text}");
    }

    /// A leap of a fifth in a short gap is too fast as written; the planner lets the note
    /// before it go early (as a player would), says so, and the finger still presses the next
    /// note exactly at its onset.
    #[test]
    fn a_leap_too_fast_as_written_borrows_time_from_the_note_before_it() {
        let score = "\\tempo 4=112 o4 e4 a,2 |";
        let (compiled, stem, arm) = compiled(score);
        let options = TrajectoryOptions::default();
        let as_written = plan_once(
            &compiled.keyframes,
            &compiled.timeline.notes,
            &stem,
            &arm,
            &Rig::builtin().arm.tool_point(),
            &options,
        );
        assert!(
            matches!(as_written, Err((TrajectoryError::TooFast { .. }, _))),
            "the leap should be too fast as written"
        );
        let (_, plan) = planned(score);
        let plan = plan.expect("playable once the first note lets go early");
        assert_eq!(plan.adjustments.len(), 1, "{:?}", plan.adjustments);
        let adjustment = &plan.adjustments[0];
        assert_eq!(
            (adjustment.note, adjustment.line, adjustment.col),
            (1, 1, 17)
        );
        let release = |frames: &[Keyframe]| {
            frames
                .iter()
                .find(|k| k.action == Action::Release)
                .unwrap()
                .time_s
        };
        let earlier = release(&compiled.keyframes) - release(&plan.frames);
        assert!((earlier - adjustment.earlier_s).abs() < 1e-12);
        let pressed_for = release(&compiled.keyframes) - compiled.keyframes[1].time_s;
        assert!(earlier > 0.0 && earlier <= MAX_BORROW_FRACTION * pressed_for + 1e-9);
        assert!(adjustment.to_string().contains("let go"), "{adjustment}");
        // The second note is still touched at its onset (to within a sample of the grid).
        let press = plan
            .frames
            .iter()
            .rfind(|k| k.action == Action::Press)
            .unwrap();
        let sample = ((press.time_s - plan.start_s) * plan.rate_hz).round() as usize;
        // It passes through the surface (with speed) within a sample of the onset.
        assert!(
            (sample - 1..=sample)
                .any(|k| plan.path[k].height_mm >= 0.0 && plan.path[k + 1].height_mm <= 0.0),
            "{:?}",
            &plan.path[sample - 1..=sample + 1]
        );
    }

    #[test]
    fn the_finger_goes_through_the_surface_at_each_press_and_release_without_resting_on_it() {
        let (_, plan) = planned("\\tempo 4=100 o4 c4 e g8 e | c2 r4 g |");
        let plan = plan.unwrap();
        let dt = 1.0 / plan.rate_hz;
        for k in plan
            .frames
            .iter()
            .filter(|k| matches!(k.action, Action::Press | Action::Release))
        {
            let height = |t: f64| {
                let (p, _) = fingertip(t, &plan.frames, &stem_of_builtin(), 40.0);
                p.height_mm
            };
            assert!(height(k.time_s).abs() < 1e-9, "{k:?}");
            // Through the surface with speed (mm/s), not coming to rest on it.
            let speed = (height(k.time_s + 0.001) - height(k.time_s - 0.001)).abs() / 0.002;
            assert!(speed > 20.0, "{:?} at {}: {speed} mm/s", k.action, k.time_s);
            // In or out, as the keyframe says, and never back through it within a sample.
            let (before, after) = (height(k.time_s - dt), height(k.time_s + dt));
            match k.action {
                Action::Press => assert!(before > 0.0 && after < 0.0, "{before} {after}"),
                _ => assert!(before < 0.0 && after > 0.0, "{before} {after}"),
            }
        }
    }

    fn stem_of_builtin() -> Stem {
        let rig = Rig::builtin();
        Stem::from_placement(rig.instrument.placement.as_ref().unwrap()).unwrap()
    }

    #[test]
    fn advanced_goals_are_the_plan_earlier_inside_the_same_range() {
        let (_, plan) = planned("\\tempo 4=100 o4 c4 g e c |");
        let mut plan = plan.unwrap();
        let n = plan.joints[0].len();
        let mut goal = Vec::new();
        plan.goal_into(10, &mut goal);
        assert_eq!(goal, plan.joints[10], "no advance: the plan itself");
        // Joint 0 a sample and a half early, joint 1 not at all, a negative lag not delayed,
        // and a lag beyond MAX_ADVANCE_S clamped.
        let mut lags = vec![0.0; n];
        lags[0] = 1.5 / plan.rate_hz;
        lags[2] = -0.01;
        lags[3] = 10.0;
        plan.advance_by(&lags);
        assert_eq!(plan.advance_s[3], MAX_ADVANCE_S);
        for k in [0, 100, plan.joints.len() / 2, plan.joints.len() - 1] {
            plan.goal_into(k, &mut goal);
            let at = |j: usize| plan.joints[j.min(plan.joints.len() - 1)][0];
            let expected = at(k + 1) + 0.5 * (at(k + 2) - at(k + 1));
            assert!((goal[0] - expected).abs() < 1e-12, "sample {k}");
            assert_eq!(goal[1], plan.joints[k][1]);
            assert_eq!(goal[2], plan.joints[k][2]);
            let shift = (MAX_ADVANCE_S * plan.rate_hz).round() as usize;
            assert_eq!(
                goal[3],
                plan.joints[(k + shift).min(plan.joints.len() - 1)][3]
            );
        }
        // The last goal is the plan's last sample: it ends where the plan ends.
        plan.goal_into(plan.joints.len() - 1, &mut goal);
        assert_eq!(&goal, plan.joints.last().unwrap());
        plan.goal_into(plan.joints.len(), &mut goal);
        assert!(goal.is_empty());
    }

    #[test]
    fn largest_moves_match_the_peaks_of_a_minimum_jerk_move() {
        // One joint moving 0.3 rad by minimum jerk in 0.4 s, sampled at 1 kHz.
        let rate = 1000.0;
        let joints: Vec<Vec<f64>> = (0..=600)
            .map(|k| vec![0.3 * min_jerk(k as f64 / rate / 0.4), 1.0])
            .collect();
        let plan = JointTrajectory {
            rate_hz: rate,
            start_s: 0.0,
            path: Vec::new(),
            joints,
            frames: Vec::new(),
            adjustments: Vec::new(),
            advance_s: Vec::new(),
        };
        let moves = plan.largest_moves();
        assert!((moves[0].0 - 0.3).abs() < 0.003, "{moves:?}");
        assert!((moves[0].1 - 0.4).abs() < 0.004, "{moves:?}");
        assert_eq!(moves[1], (0.0, 0.0));
    }

    /// A random melody in the otamatone's range: (note, octave mark, duration) triples.
    fn melody() -> impl proptest::strategy::Strategy<Value = String> {
        use proptest::prelude::*;
        let note = (
            prop::sample::select(vec!["c", "d", "e", "f", "g", "a", "b", "c'", "d'"]),
            prop::sample::select(vec!["", "#", "b"]),
            prop::sample::select(vec!["4", "8", "16", "2", "8.", "4-.", "4->"]),
        );
        (
            60u32..200,
            prop::collection::vec(note, 1..12),
            prop::bool::ANY,
        )
            .prop_map(|(tempo, notes, slurred)| {
                let body: Vec<String> = notes
                    .iter()
                    .map(|(n, accidental, d)| {
                        let (letter, octave) = n.split_at(1);
                        format!("{letter}{accidental}{octave}{d}")
                    })
                    .collect();
                let body = body.join(" ");
                let body = if slurred && notes.len() > 1 {
                    let (first, rest) = body.split_once(' ').unwrap();
                    format!("{first}( {rest})")
                } else {
                    body
                };
                format!("\\tempo 4={tempo} o4 {body}")
            })
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        /// Whatever melody is played, every commanded joint angle is inside its limits, and a
        /// passage the arm cannot follow is an error, never a trajectory.
        #[test]
        fn no_commanded_joint_ever_leaves_its_limits(score in melody()) {
            let (_, plan) = planned(&score);
            let arm = Rig::builtin().arm.model;
            match plan {
                Ok(plan) => {
                    for row in &plan.joints {
                        for (q, joint) in row.iter().zip(&arm.joints) {
                            proptest::prop_assert!(
                                *q >= joint.lower && *q <= joint.upper,
                                "{} = {q} in {score}", joint.name
                            );
                        }
                    }
                }
                Err(e) => {
                    let text = e.to_string();
                    proptest::prop_assert!(text.contains("too fast") || text.contains("reach"), "{text}");
                }
            }
        }
    }
}
