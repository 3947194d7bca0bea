//! One joint's design: the gains at a given ωm, the checks, and the search for ωm.

use crate::pmm::{self, Failure, Pid, Plant, Reference, Structure};
use servoscore_plugin_sdk::{JointGains, JointModel};

/// How ωm is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wm {
    /// This ωm, rad/s.
    Fixed(f64),
    /// The fastest ωm in the search range that works.
    Auto,
}

/// Everything a design needs besides the joint.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub structure: Structure,
    pub reference: Reference,
    pub wm: Wm,
    /// The reference step the actuator check uses, rad.
    pub step_rad: f64,
    /// The range `auto` searches, rad/s.
    pub wm_range: (f64, f64),
    /// Upper limits of the returned (hardware-unit) gains, if any.
    pub gain_limits: Option<[f64; 3]>,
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
    /// Peak |u| for the step, in u units (when the hardware has limits).
    pub actuator_peak: Option<f64>,
    pub plant: Plant,
}

/// The continuous gains and the hardware's for one ωm, with the first reason it does not
/// work, if any.
pub struct Evaluation {
    pub continuous: Pid,
    pub hardware: [f64; 3],
    pub actuator_peak: Option<f64>,
    pub failure: Option<Failure>,
}

/// The time unit of the hardware controller's I and D gains, s.
pub fn period(model: &JointModel) -> f64 {
    model.controller_period_s.unwrap_or(1.0)
}

/// Continuous gains → the hardware's: kp = Kp, ki = Ki·T, kd = Kd/T.
pub fn to_hardware(g: &Pid, period_s: f64) -> [f64; 3] {
    [g.kp, g.ki * period_s, g.kd / period_s]
}

/// The design at `wm`, checked: every gain ≥ 0, the closed loop stable, the actuator within
/// its limit for the step (when the plant has one), the gains within `gain_limits`.
pub fn evaluate(plant: &Plant, period_s: f64, settings: &Settings, wm: f64) -> Evaluation {
    let continuous = pmm::gains(settings.structure, plant.h(), settings.reference.deltas(wm));
    let hardware = to_hardware(&continuous, period_s);
    let mut out = Evaluation {
        continuous,
        hardware,
        actuator_peak: None,
        failure: None,
    };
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
        let step = settings.step_rad * plant.counts_per_rad;
        // Cheap first: the jump at 0⁺ alone may already be too much.
        let jump = match settings.structure {
            Structure::Pid | Structure::PiD => continuous.kp * step,
            Structure::IPd => 0.0,
        };
        let peak = if jump > limit {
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
        };
        match peak {
            None => out.failure = Some(Failure::Unstable),
            Some(peak) => {
                out.actuator_peak = Some(peak);
                if peak > limit {
                    out.failure = Some(Failure::Actuator {
                        peak,
                        limit,
                        step_rad: settings.step_rad,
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
fn boundary(works: &dyn Fn(f64) -> bool, mut good: f64, mut bad: f64) -> f64 {
    while (good / bad - 1.0).abs() > 1e-7 {
        let mid = (good * bad).sqrt();
        if works(mid) {
            good = mid;
        } else {
            bad = mid;
        }
    }
    good
}

/// The working ωm range found on the grid (refined at both ends), or `None`.
pub fn working_range(plant: &Plant, period_s: f64, settings: &Settings) -> Option<(f64, f64)> {
    let works = |wm: f64| evaluate(plant, period_s, settings, wm).failure.is_none();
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

/// The fastest working ωm on the grid, refined, or `None`.
pub fn fastest(plant: &Plant, period_s: f64, settings: &Settings) -> Option<f64> {
    let works = |wm: f64| evaluate(plant, period_s, settings, wm).failure.is_none();
    let points = grid(settings.wm_range);
    let last = points.iter().rposition(|&w| works(w))?;
    Some(if last + 1 == points.len() {
        points[last]
    } else {
        boundary(&works, points[last], points[last + 1])
    })
}

fn what(settings: &Settings) -> String {
    format!(
        "{} to {}",
        settings.structure.name(),
        settings.reference.describe()
    )
}

/// One joint's design.
pub fn design(model: &JointModel, settings: &Settings) -> Result<Design, String> {
    let plant = Plant::from_model(model)?;
    let j = &model.joint;
    let period_s = period(model);
    if !(period_s > 0.0 && period_s.is_finite()) {
        return Err(format!(
            "joint {j}: controller_period_s = {period_s} must be a positive number"
        ));
    }
    let (lo, hi) = settings.wm_range;
    let wm = match settings.wm {
        Wm::Fixed(wm) => {
            let e = evaluate(&plant, period_s, settings, wm);
            if let Some(failure) = e.failure {
                let advice = match working_range(&plant, period_s, settings) {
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
            wm
        }
        Wm::Auto => match fastest(&plant, period_s, settings) {
            Some(wm) => wm,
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
                        let f = evaluate(&plant, period_s, settings, w).failure;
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
    let e = evaluate(&plant, period_s, settings, wm);
    debug_assert!(e.failure.is_none());
    let [kp, ki, kd] = e.hardware;
    Ok(Design {
        joint: j.clone(),
        wm,
        continuous: e.continuous,
        gains: JointGains {
            joint: j.clone(),
            kp,
            ki,
            kd,
            feedforward_velocity: 0.0,
            feedforward_acceleration: 0.0,
        },
        actuator_peak: e.actuator_peak,
        plant,
    })
}
