//! One joint's design: the gains at a given ωm, the checks, and the search for ωm.

use crate::pmm::{self, Failure, Pid, Plant, Reference, Structure};
use servoscore_plugin_sdk::{GainsDesign, JointGains, JointModel, Prefilter};

/// How ωm is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wm {
    /// This ωm, rad/s.
    Fixed(f64),
    /// The fastest ωm in the search range that works.
    Auto,
}

/// What the actuator check drives the tuned loop with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TestMove {
    /// A reference step of this size, rad (the PID's derivative impulse excepted): the
    /// hardest case, which no planned trajectory asks for.
    Step { rad: f64 },
    /// A minimum-jerk move of `rad` in `seconds`: the shape of the engine's trajectories (a
    /// score's largest move per joint is what `servoscore tune --score` gives).
    MinJerk { rad: f64, seconds: f64 },
}

impl std::fmt::Display for TestMove {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TestMove::Step { rad } => write!(f, "a {rad} rad step"),
            TestMove::MinJerk { rad, seconds } => {
                write!(f, "a {rad:.4} rad move in {seconds:.3} s")
            }
        }
    }
}

/// Everything a design needs besides the joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub structure: Structure,
    pub reference: Reference,
    pub wm: Wm,
    /// The move the actuator check uses, unless [`moves`](Self::moves) names the joint.
    pub test_move: TestMove,
    /// Per joint, by name: the move its actuator check uses.
    pub moves: std::collections::BTreeMap<String, TestMove>,
    /// The range `auto` searches, rad/s.
    pub wm_range: (f64, f64),
    /// Upper limits of the returned (hardware-unit) gains, if any.
    pub gain_limits: Option<[f64; 3]>,
    /// Velocity and acceleration feedforward from the inverse model (u_ff = h1 ṙ + h2 r̈).
    pub feedforward: bool,
    /// Upper limit of both feedforward gains as returned (hardware units), if any.
    pub feedforward_limit: Option<f64>,
    /// The longest integral time Kp/Ki a design may have, s: where the matching gives a slower
    /// integral (Ki = h0/δ1 is proportional to the joint's spring, ~0 on a joint with none),
    /// Ki is raised to Kp/this, and the loop is checked as it then is. `None`: the matched Ki.
    pub max_integral_time_s: Option<f64>,
    /// Where Ki was raised, restore the matching with a prefilter
    /// ([`pmm::restoring_prefilter`]); off, the raised loop keeps the moments it has.
    pub restore_moments: bool,
}

impl Settings {
    /// The move joint `joint`'s actuator check uses.
    pub fn test_move(&self, joint: &str) -> TestMove {
        self.moves.get(joint).copied().unwrap_or(self.test_move)
    }
}

/// One joint's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    pub joint: String,
    pub wm: f64,
    /// Continuous-time gains in controller units.
    pub continuous: Pid,
    /// The gains as the hardware takes them (time unit T = `controller_period_s`:
    /// ki = Ki·T, kd = Kd/T).
    pub gains: JointGains,
    /// Peak |u| for the test move, in u units (when the hardware has limits).
    pub actuator_peak: Option<f64>,
    pub plant: Plant,
    /// The continuous feedforward gains (u per y/s, u per y/s²), zero without feedforward.
    pub feedforward: [f64; 2],
    /// The plant has a negative spring (C < 0: unstable on its own, e.g. gravity tipping the
    /// joint over): PID and PI-D cannot match s¹ (it would need Ki = h0/δ1 < 0), so they
    /// match s² and s³ with Ki = |h0|/δ1, and the loop is checked on the true plant.
    pub unstable_plant: bool,
    /// Ki was raised to Kp / [`Settings::max_integral_time_s`] (the matched one was slower).
    pub integral_raised: bool,
}

/// The continuous gains and the hardware's for one ωm, with the first reason it does not
/// work, if any.
pub struct Evaluation {
    pub continuous: Pid,
    pub hardware: [f64; 3],
    pub actuator_peak: Option<f64>,
    pub failure: Option<Failure>,
    /// See [`Design::unstable_plant`].
    pub unstable_plant: bool,
    /// See [`Design::integral_raised`].
    pub integral_raised: bool,
    /// The reference prefilter the hardware's goals go through (see [`pmm::prefilter`]).
    pub prefilter: Option<pmm::Filter>,
}

/// The time unit of the hardware controller's I and D gains, s.
pub fn period(model: &JointModel) -> f64 {
    model.controller_period_s.unwrap_or(1.0)
}

/// Continuous gains → the hardware's: kp = Kp, ki = Ki·T, kd = Kd/T.
pub fn to_hardware(g: &Pid, period_s: f64) -> [f64; 3] {
    [g.kp, g.ki * period_s, g.kd / period_s]
}

/// The first three Maclaurin coefficients of 1/P the matching uses: the plant's, with h0
/// made positive for an unstable plant under PID or PI-D (see [`Design::unstable_plant`]).
pub fn matched_h(plant: &Plant, structure: Structure) -> ([f64; 3], bool) {
    let h = plant.h();
    let unstable = h[0] < 0.0;
    match structure {
        Structure::Pid | Structure::PiD if unstable => ([-h[0], h[1], h[2]], true),
        _ => (h, unstable),
    }
}

/// The feedforward of `settings` on `plant`: u_ff = h1 ṙ + h2 r̈, the inverse model without its
/// spring (the integral holds the static load), continuous units (u per y/s, u per y/s²).
pub fn feedforward(plant: &Plant, settings: &Settings) -> [f64; 2] {
    if settings.feedforward {
        let h = plant.h();
        [h[1], h[2]]
    } else {
        [0.0, 0.0]
    }
}

/// The design at `wm`, checked: every gain ≥ 0, the closed loop stable, the gains within
/// `gain_limits`, the actuator within its limit for `test_move` (when the plant has one).
pub fn evaluate(
    plant: &Plant,
    period_s: f64,
    settings: &Settings,
    test_move: TestMove,
    wm: f64,
) -> Evaluation {
    let (h, unstable_plant) = matched_h(plant, settings.structure);
    let mut continuous = pmm::gains(settings.structure, h, settings.reference.deltas(wm));
    let integral_raised = settings
        .max_integral_time_s
        .is_some_and(|ti| continuous.kp > 0.0 && continuous.ki < continuous.kp / ti);
    if let Some(ti) = settings.max_integral_time_s
        && integral_raised
    {
        // A matched Ki this small takes many seconds to take up a static load (the arm's
        // weight, the ribbon pushing back): a press held for a second ends elsewhere than a
        // short one. The s¹ moment is given up for it; stability is checked below.
        continuous.ki = continuous.kp / ti;
    }
    let hardware = to_hardware(&continuous, period_s);
    // Where the feedback does not match the reference (an integral raised for load
    // rejection; a negative spring, which PID and PI-D match only in s² and s³), the goals
    // follow the reference model through a prefilter.
    let mismatched = integral_raised || (unstable_plant && settings.structure != Structure::IPd);
    let following = mismatched && settings.restore_moments && continuous.ki > 0.0;
    let prefilter = if following {
        pmm::restoring_prefilter(plant, &continuous, settings.reference.deltas(wm))
    } else {
        pmm::prefilter(settings.structure, &continuous)
    };
    let mut out = Evaluation {
        continuous,
        hardware,
        actuator_peak: None,
        failure: None,
        unstable_plant,
        integral_raised,
        prefilter,
    };
    if let Some(period_s) = plant.sample_period_s
        && wm * period_s > pmm::MAX_WM_TIMES_PERIOD
    {
        out.failure = Some(Failure::Sampling { period_s });
        return out;
    }
    if let Some((gain, value)) = continuous.negative() {
        out.failure = Some(Failure::Negative { gain, value });
        return out;
    }
    if !crate::poly::hurwitz_stable(&plant.characteristic(&continuous)) {
        out.failure = Some(Failure::Unstable);
        return out;
    }
    if let Some(limits) = settings.gain_limits {
        for ((gain, value), limit) in ["kp", "ki", "kd"].into_iter().zip(hardware).zip(limits) {
            if value > limit {
                out.failure = Some(Failure::GainLimit { gain, value, limit });
                return out;
            }
        }
    }
    if let Some(limit) = plant.u_limit {
        let peak = match test_move {
            TestMove::Step { rad } => {
                let step = rad * plant.counts_per_rad;
                // Cheap first: the jump at 0⁺ alone may already be too much.
                let jump = match settings.structure {
                    Structure::Pid | Structure::PiD => continuous.kp * step,
                    Structure::IPd => 0.0,
                };
                if jump > limit {
                    Some(jump)
                } else {
                    pmm::actuator_peak(
                        plant,
                        settings.structure,
                        &continuous,
                        &settings.reference,
                        wm,
                        step,
                    )
                }
            }
            TestMove::MinJerk { rad, seconds } if following => pmm::actuator_peak_following(
                plant,
                &continuous,
                feedforward(plant, settings),
                settings.reference.deltas(wm),
                rad * plant.counts_per_rad,
                seconds,
                20.0 * settings.reference.alpha1 / wm,
            ),
            TestMove::MinJerk { rad, seconds } => pmm::actuator_peak_for_move(
                plant,
                &continuous,
                feedforward(plant, settings),
                out.prefilter.as_ref(),
                rad * plant.counts_per_rad,
                seconds,
                20.0 * settings.reference.alpha1 / wm,
            ),
        };
        match peak {
            None => out.failure = Some(Failure::Unstable),
            Some(peak) => {
                out.actuator_peak = Some(peak);
                if peak > limit {
                    out.failure = Some(Failure::Actuator {
                        peak,
                        limit,
                        test_move,
                    });
                }
            }
        }
    }
    out
}

/// The search grid: 24 points per decade over the range, both ends included.
fn grid(range: (f64, f64)) -> Vec<f64> {
    let (lo, hi) = range;
    let n = ((hi / lo).log10() * 24.0).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| lo * (hi / lo).powf(i as f64 / n as f64))
        .collect()
}

/// Bisection (geometric) between a working `good` and a failing `bad` ωm; returns a working ωm
/// within 1e-6 (relative) of the boundary.
fn boundary(works: &dyn Fn(f64) -> bool, good: f64, bad: f64) -> f64 {
    bracket(works, good, bad).0
}

/// [`boundary`]'s working ωm and the failing one beside it.
fn bracket(works: &dyn Fn(f64) -> bool, mut good: f64, mut bad: f64) -> (f64, f64) {
    while (good / bad - 1.0).abs() > 1e-7 {
        let mid = (good * bad).sqrt();
        if works(mid) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    (good, bad)
}

/// The working ωm range found on the grid (refined at both ends), or `None`.
pub fn working_range(
    plant: &Plant,
    period_s: f64,
    settings: &Settings,
    test_move: TestMove,
) -> Option<(f64, f64)> {
    let works = |wm: f64| {
        evaluate(plant, period_s, settings, test_move, wm)
            .failure
            .is_none()
    };
    let points = grid(settings.wm_range);
    let first = points.iter().position(|&w| works(w))?;
    let last = points.iter().rposition(|&w| works(w))?;
    let lo = if first == 0 {
        points[0]
    } else {
        boundary(&works, points[first], points[first - 1])
    };
    let hi = if last + 1 == points.len() {
        points[last]
    } else {
        boundary(&works, points[last], points[last + 1])
    };
    Some((lo, hi))
}

/// The fastest working ωm on the grid, refined, and what bound it (the first check the
/// failing ωm just above it fails, or the search range's end), or `None`.
pub fn fastest(
    plant: &Plant,
    period_s: f64,
    settings: &Settings,
    test_move: TestMove,
) -> Option<(f64, String)> {
    let works = |wm: f64| {
        evaluate(plant, period_s, settings, test_move, wm)
            .failure
            .is_none()
    };
    let points = grid(settings.wm_range);
    let last = points.iter().rposition(|&w| works(w))?;
    Some(if last + 1 == points.len() {
        (
            points[last],
            format!(
                "the search range's end (wm_max = {} rad/s)",
                settings.wm_range.1
            ),
        )
    } else {
        let (good, bad) = bracket(&works, points[last], points[last + 1]);
        let failure = evaluate(plant, period_s, settings, test_move, bad).failure;
        let why = failure.map_or("a check".to_string(), |f| f.to_string());
        (good, format!("{why} (just above this ωm)"))
    })
}

fn what(settings: &Settings) -> String {
    format!(
        "{} to {}",
        settings.structure.name(),
        settings.reference.describe()
    )
}

/// One joint's design. Where a raised integral's design finds no ωm, the other choice of
/// prefilter is tried: without the model-following prefilter where it asks more of the
/// actuator than it has (a fast move on a light joint: u = G_m r / P), or with it where the
/// loop alone would (with feedforward, the PID's zeros on a fast move); the design says which
/// and why in `wm_bound`.
pub fn design(model: &JointModel, settings: &Settings) -> Result<Design, String> {
    match design_as(model, settings) {
        Err(why) if settings.max_integral_time_s.is_some() => {
            let other = Settings {
                restore_moments: !settings.restore_moments,
                ..settings.clone()
            };
            let mut d = design_as(model, &other).map_err(|_| why.clone())?;
            if !d.integral_raised {
                return Err(why);
            }
            let what = if settings.restore_moments {
                "without the model-following prefilter, which no ωm allowed"
            } else {
                "with the model-following prefilter: without it no ωm works"
            };
            if let Some(design) = &mut d.gains.design {
                design.wm_bound = Some(format!(
                    "{}; {what} ({why})",
                    design.wm_bound.as_deref().unwrap_or("ωm as given")
                ));
            }
            Ok(d)
        }
        result => result,
    }
}

fn design_as(model: &JointModel, settings: &Settings) -> Result<Design, String> {
    let plant = Plant::from_model(model)?;
    let j = &model.joint;
    let period_s = period(model);
    if !(period_s > 0.0 && period_s.is_finite()) {
        return Err(format!(
            "joint {j}: controller_period_s = {period_s} must be a positive number"
        ));
    }
    let (lo, hi) = settings.wm_range;
    let test_move = settings.test_move(j);
    let (wm, wm_bound) = match settings.wm {
        Wm::Fixed(wm) => {
            let e = evaluate(&plant, period_s, settings, test_move, wm);
            if let Some(failure) = e.failure {
                let advice = match working_range(&plant, period_s, settings, test_move) {
                    Some((a, b)) if b < wm => {
                        format!("the largest wm that works is {b:.4} rad/s (works from {a:.4})")
                    }
                    Some((a, b)) => {
                        format!("the smallest wm that works is {a:.4} rad/s (works up to {b:.4})")
                    }
                    None => format!("no wm in [{lo}, {hi}] rad/s works"),
                };
                return Err(format!(
                    "joint {j}: wm = {wm} rad/s gives {failure} ({}); {advice}",
                    what(settings)
                ));
            }
            (wm, None)
        }
        Wm::Auto => match fastest(&plant, period_s, settings, test_move) {
            Some((wm, bound)) => (wm, Some(bound)),
            None => {
                // Why, at each decade of the range and its ends.
                let mut points = vec![lo];
                let mut w = 10f64.powf(lo.log10().floor() + 1.0);
                while w < hi {
                    points.push(w);
                    w *= 10.0;
                }
                points.push(hi);
                let reasons: Vec<String> = points
                    .iter()
                    .map(|&w| {
                        let f = evaluate(&plant, period_s, settings, test_move, w).failure;
                        format!(
                            "{w} rad/s: {}",
                            f.map_or("works".to_string(), |f| f.to_string())
                        )
                    })
                    .collect();
                return Err(format!(
                    "joint {j}: no wm in [{lo}, {hi}] rad/s works ({}); at {}",
                    what(settings),
                    reasons.join(", ")
                ));
            }
        },
    };
    let e = evaluate(&plant, period_s, settings, test_move, wm);
    debug_assert!(e.failure.is_none());
    let [kp, ki, kd] = e.hardware;
    let mut ff = feedforward(&plant, settings);
    // Hardware units: per (count/T) and per (count/T²).
    let ff_hardware = [ff[0] / period_s, ff[1] / (period_s * period_s)];
    // A feedforward gain beyond its register is held at the limit: part of the inverse model
    // is still better than none, and `tune` says which joint lost how much.
    let ff_hardware = match settings.feedforward_limit {
        Some(limit) => ff_hardware.map(|v| v.min(limit)),
        None => ff_hardware,
    };
    if ff_hardware.iter().any(|v| *v < 0.0) {
        return Err(format!(
            "joint {j}: the inverse model gives a negative feedforward ({:.4}, {:.4}); \
             check the model's b and motor constants, or tune without feedforward",
            ff_hardware[0], ff_hardware[1]
        ));
    }
    ff = [
        ff_hardware[0] * period_s,
        ff_hardware[1] * period_s * period_s,
    ];
    let lag_s = pmm::ramp_lag(&plant, &e.continuous, ff, e.prefilter.as_ref());
    let loop_moments = pmm::realised_moments(&plant, &e.continuous, e.prefilter.as_ref());
    let prefilter = e
        .prefilter
        .clone()
        .map(|(numerator, denominator)| Prefilter {
            numerator,
            denominator,
        });
    Ok(Design {
        joint: j.clone(),
        wm,
        continuous: e.continuous,
        gains: JointGains {
            joint: j.clone(),
            kp,
            ki,
            kd,
            feedforward_velocity: ff_hardware[0],
            feedforward_acceleration: ff_hardware[1],
            lag_s,
            prefilter,
            design: Some(GainsDesign {
                structure: format!(
                    "{}: {}",
                    settings.structure.name(),
                    settings.structure.law()
                ),
                wm_rad_s: wm,
                wm_bound,
                reference_moments: settings.reference.deltas(wm),
                loop_moments,
                integral_floor_s: settings.max_integral_time_s.filter(|_| e.integral_raised),
            }),
        },
        actuator_peak: e.actuator_peak,
        feedforward: ff,
        unstable_plant: e.unstable_plant,
        integral_raised: e.integral_raised,
        plant,
    })
}
