//! The reference prefilter: each joint's goals through the F(s) its gains carry
//! ([`JointGains::prefilter`]) before they are sent, so that hardware that applies kp, ki, kd to
//! the error (the `sim` plugin, Dynamixel X) runs a two-degree-of-freedom law exactly: I-PD,
//! u = (Ki/s)(r − y) − (Kp + Kd s) y, is PID on the error with r filtered by
//! Ki/(Kd s² + Kp s + Ki). That keeps the exact model matching of 1/G_yr while the feedback
//! keeps the I-PD's fast integral.
//!
//! The session filters the goals as it sends them ([`GoalFilter::apply`]), so a score, a
//! calibration's scale search and anything else that moves the arm are filtered alike, and a
//! whole plan handed to the hardware in advance is filtered the same way ([`GoalFilter::fresh`]).
//!
//! Invariants: a goal held still is reached exactly (F(0) = 1; the filter starts at rest at its
//! first goal), and a filtered goal never leaves its joint's limits (it is clamped there:
//! a filter with overshoot cannot carry the arm past a limit the plan kept).
//!
//! [`JointGains::prefilter`]: servoscore_plugin_sdk::JointGains::prefilter

use nalgebra::{DMatrix, DVector};
use servoscore_plugin_sdk::{Gains, JointInfo, Prefilter};

/// Why a gains file's prefilter cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the gains' prefilter for joint '{joint}': {reason}; tune the joint again (servoscore tune) or remove its prefilter"
)]
pub struct PrefilterError {
    pub joint: String,
    pub reason: String,
}

/// Every joint's prefilter (or none), discretised at the control rate, with its state.
#[derive(Debug, Clone, Default)]
pub struct GoalFilter {
    joints: Vec<Option<JointFilter>>,
    limits: Vec<(f64, f64)>,
}

impl GoalFilter {
    /// The filters of `gains` for the hardware's `joints` (matched by name; a joint without
    /// a prefilter passes its goals as they are), at `rate_hz`.
    pub fn new(gains: &Gains, joints: &[JointInfo], rate_hz: f64) -> Result<Self, PrefilterError> {
        let filters = joints
            .iter()
            .map(|info| {
                gains
                    .joints
                    .iter()
                    .find(|g| g.joint == info.name)
                    .and_then(|g| g.prefilter.as_ref())
                    .map(|f| {
                        JointFilter::new(f, 1.0 / rate_hz).map_err(|reason| PrefilterError {
                            joint: info.name.clone(),
                            reason,
                        })
                    })
                    .transpose()
            })
            .collect::<Result<_, _>>()?;
        Ok(GoalFilter {
            joints: filters,
            limits: joints
                .iter()
                .map(|j| (j.min_position, j.max_position))
                .collect(),
        })
    }

    /// True when no joint is filtered.
    pub fn is_identity(&self) -> bool {
        self.joints.iter().all(Option::is_none)
    }

    /// Filters one cycle's goals in place (joint by joint, in the hardware's order), each
    /// held inside its joint's limits.
    pub fn apply(&mut self, q: &mut [f64]) {
        for ((goal, filter), &(lo, hi)) in q.iter_mut().zip(&mut self.joints).zip(&self.limits) {
            if let Some(filter) = filter {
                let filtered = filter.next(*goal);
                *goal = if lo <= hi {
                    filtered.clamp(lo, hi)
                } else {
                    filtered
                };
            }
        }
    }

    /// The next [`apply`](Self::apply) starts at rest at its goals (after goals that were
    /// not positions, e.g. effort goals).
    pub fn restart(&mut self) {
        for filter in self.joints.iter_mut().flatten() {
            filter.last = None;
        }
    }

    /// The same filters at rest, their state untouched: what goals sent from now on would go
    /// through (a whole plan handed over before the first cycle).
    pub fn fresh(&self) -> GoalFilter {
        let mut fresh = self.clone();
        fresh.restart();
        fresh
    }
}

/// One joint's F(s) = N(s)/D(s) in controllable canonical form, x' = A x + B u, y = C x + d u,
/// discretised exactly for an input that is linear between samples (goals are smooth and
/// sampled; holding them would add half a period of lag).
#[derive(Debug, Clone)]
struct JointFilter {
    phi: DMatrix<f64>,
    /// Response to the input at the period's start and to its change over the period.
    gamma_level: DVector<f64>,
    gamma_change: DVector<f64>,
    c: DVector<f64>,
    d: f64,
    /// The denominator's constant over its leading coefficient (the rest state is
    /// x = [u/a0, 0, …]).
    a0: f64,
    x: DVector<f64>,
    /// The goal of the previous cycle; `None`: start at rest.
    last: Option<f64>,
}

impl JointFilter {
    fn new(filter: &Prefilter, dt: f64) -> Result<JointFilter, String> {
        if let Some(problem) = filter.problem() {
            return Err(problem);
        }
        let n = filter.order();
        if n > 6 {
            return Err(format!("its denominator has degree {n}, more than 6"));
        }
        let lead = filter.denominator[n];
        let a: Vec<f64> = filter.denominator[..n].iter().map(|v| v / lead).collect();
        let b: Vec<f64> = (0..=n)
            .map(|k| filter.numerator.get(k).copied().unwrap_or(0.0) / lead)
            .collect();
        let d = b[n];
        let dim = n + 2;
        let mut m = DMatrix::zeros(dim, dim);
        for i in 0..n.saturating_sub(1) {
            m[(i, i + 1)] = 1.0;
        }
        if n > 0 {
            for (k, ak) in a.iter().enumerate() {
                m[(n - 1, k)] = -ak;
            }
            m[(n - 1, n)] = 1.0;
        }
        // The input as a ramp over the period: u' = change / dt.
        m[(n, n + 1)] = 1.0 / dt;
        let e = (m * dt).exp();
        if e.iter().any(|v| !v.is_finite()) {
            return Err(
                "it cannot be discretised (its poles are too fast for the control rate)".into(),
            );
        }
        let c = DVector::from_iterator(n, (0..n).map(|k| b[k] - d * a[k]));
        Ok(JointFilter {
            phi: e.view((0, 0), (n, n)).into_owned(),
            gamma_level: e.view((0, n), (n, 1)).column(0).into_owned(),
            gamma_change: e.view((0, n + 1), (n, 1)).column(0).into_owned(),
            c,
            d,
            a0: a.first().copied().unwrap_or(1.0),
            x: DVector::zeros(n),
            last: None,
        })
    }

    fn next(&mut self, u: f64) -> f64 {
        match self.last {
            None => {
                self.x.fill(0.0);
                if !self.x.is_empty() {
                    self.x[0] = u / self.a0;
                }
            }
            Some(previous) => {
                self.x = &self.phi * &self.x
                    + &self.gamma_level * previous
                    + &self.gamma_change * (u - previous);
            }
        }
        self.last = Some(u);
        self.c.dot(&self.x) + self.d * u
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servoscore_plugin_sdk::JointGains;

    fn joint(name: &str, lo: f64, hi: f64) -> JointInfo {
        JointInfo {
            name: name.into(),
            min_position: lo,
            max_position: hi,
            max_velocity: 1.0,
            max_effort: 1.0,
            resolution_rad: 0.0,
            effort_resolution: 0.0,
        }
    }

    fn gains(prefilter: Option<Prefilter>) -> Gains {
        Gains {
            joints: vec![JointGains {
                joint: "j".into(),
                kp: 1.0,
                ki: 1.0,
                kd: 0.0,
                feedforward_velocity: 0.0,
                feedforward_acceleration: 0.0,
                lag_s: 0.0,
                prefilter,
                design: None,
            }],
        }
    }

    /// Ki/(Kd s² + Kp s + Ki) with ωn = 20 rad/s, ζ = 0.5: y(t) of a unit step in closed form.
    #[test]
    fn a_second_order_filter_follows_its_continuous_step_response() {
        let (wn, zeta): (f64, f64) = (20.0, 0.5);
        let f = Prefilter {
            numerator: vec![1.0],
            denominator: vec![1.0, 2.0 * zeta / wn, 1.0 / (wn * wn)],
        };
        let rate = 200.0;
        let mut filter =
            GoalFilter::new(&gains(Some(f)), &[joint("j", -10.0, 10.0)], rate).unwrap();
        assert!(!filter.is_identity());
        // At rest at 0, then a ramp to 1 over one period and 1 from there (the input linear
        // between samples is what the discretisation assumes).
        let mut q = [0.0];
        filter.apply(&mut q);
        assert_eq!(q[0], 0.0);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let step = |t: f64| {
            if t <= 0.0 {
                return 0.0;
            }
            1.0 - (-zeta * wn * t).exp() * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin())
        };
        let dt = 1.0 / rate;
        // The response to a ramp of one period is the step response averaged over it.
        let ramp = |t: f64| {
            let n = 2000;
            (0..n)
                .map(|i| step(t - dt * (i as f64 + 0.5) / n as f64))
                .sum::<f64>()
                / n as f64
        };
        let mut worst: f64 = 0.0;
        let mut peak: f64 = 0.0;
        for k in 1..200 {
            let mut q = [1.0];
            filter.apply(&mut q);
            worst = worst.max((q[0] - ramp(k as f64 * dt)).abs());
            peak = peak.max(q[0]);
        }
        assert!(worst < 1e-6, "{worst}");
        // ζ = 0.5 overshoots by 16.3 %; after 3 s (e^−30) it has settled on the goal.
        assert!((peak - 1.163).abs() < 0.002, "{peak}");
        let mut q = [1.0];
        for _ in 0..400 {
            q = [1.0];
            filter.apply(&mut q);
        }
        assert!((q[0] - 1.0).abs() < 1e-9, "{}", q[0]);
    }

    #[test]
    fn a_filtered_goal_stays_inside_the_joint_limits_and_unfiltered_joints_pass() {
        let f = Prefilter {
            numerator: vec![1.0],
            denominator: vec![1.0, 0.05, 1.0 / 400.0],
        };
        let joints = [joint("j", -0.5, 0.5), joint("other", -1.0, 1.0)];
        let mut filter = GoalFilter::new(&gains(Some(f)), &joints, 200.0).unwrap();
        let mut rows: Vec<Vec<f64>> = (0..100)
            .map(|k| vec![if k == 0 { 0.0 } else { 0.5 }, 0.25])
            .collect();
        let mut fresh = filter.fresh();
        for row in &mut rows {
            fresh.apply(row);
        }
        assert!(rows.iter().all(|r| r[0] <= 0.5 && r[1] == 0.25));
        assert!(
            rows.iter().any(|r| r[0] == 0.5),
            "the overshoot is clamped at the limit"
        );
        // `fresh` leaves the session's own filter as it was: the same goals again.
        let mut again: Vec<Vec<f64>> = (0..100)
            .map(|k| vec![if k == 0 { 0.0 } else { 0.5 }, 0.25])
            .collect();
        for row in &mut again {
            filter.apply(row);
        }
        assert_eq!(rows, again);
    }

    #[test]
    fn a_bad_prefilter_names_the_joint() {
        let bad = Prefilter {
            numerator: vec![2.0],
            denominator: vec![1.0, 0.1],
        };
        let e = GoalFilter::new(&gains(Some(bad)), &[joint("j", -1.0, 1.0)], 200.0).unwrap_err();
        assert_eq!(e.joint, "j");
        assert!(e.to_string().contains("F(0) = 1"), "{e}");
        let none = GoalFilter::new(&gains(None), &[joint("j", -1.0, 1.0)], 200.0).unwrap();
        assert!(none.is_identity());
    }
}
