//! The method: plants in controller units, the reference model, the matching equations, the
//! closed loop and the checks that a design works.

use crate::lti;
use crate::poly;
use servoscore_plugin_sdk::JointModel;

/// Where the controller's terms act.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Structure {
    /// 1-DOF PID on the error: u = (Kp + Ki/s + Kd s)(r − y).
    Pid,
    /// PI on the error, D on the measurement: u = (Kp + Ki/s)(r − y) − Kd s y.
    PiD,
    /// I on the error, P and D on the measurement: u = (Ki/s)(r − y) − (Kp + Kd s) y.
    IPd,
}

impl Structure {
    /// The configuration name.
    pub fn name(self) -> &'static str {
        match self {
            Structure::Pid => "pid",
            Structure::PiD => "pi-d",
            Structure::IPd => "i-pd",
        }
    }

    /// The control law, in words.
    pub fn law(self) -> &'static str {
        match self {
            Structure::Pid => "u = (Kp + Ki/s + Kd s)(r − y)",
            Structure::PiD => "u = (Kp + Ki/s)(r − y) − Kd s y",
            Structure::IPd => "u = (Ki/s)(r − y) − (Kp + Kd s) y",
        }
    }
}

/// A third-order reference model 1/G_m3(s) = 1 + α1 (s/ωm) + α2 (s/ωm)² + (s/ωm)³.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Its name (`itae`, …, or `alpha` for explicit coefficients).
    pub name: String,
    pub alpha1: f64,
    pub alpha2: f64,
}

/// The ITAE optimum for 3rd order (the study's α; a numerical minimum of ∫ t |e| dt).
pub const ITAE_OPTIMUM: (f64, f64) = (2.171, 1.782);
/// Graham & Lathrop's 1953 table (analog-computer result).
pub const ITAE_GRAHAM_LATHROP: (f64, f64) = (2.15, 1.75);
/// (1 + s)³.
pub const BINOMIAL: (f64, f64) = (3.0, 3.0);
/// (1 + s)(1 + s + s²).
pub const BUTTERWORTH: (f64, f64) = (2.0, 2.0);

/// The 3rd-order Bessel (Thomson) polynomial s³ + 6s² + 15s + 15, rescaled s → k s with
/// k = 15^{1/3} so that its constant and cubic coefficients are 1: α1 = k, α2 = 6k²/15
/// (2.4662, 2.4329).
pub fn bessel() -> (f64, f64) {
    let k = 15f64.cbrt();
    (k, 6.0 * k * k / 15.0)
}

/// The coefficient-diagram (Manabe) polynomial 1 + α1 s + α2 s² + s³ with stability indices
/// γ1 = α1²/α2, γ2 = α2²/α1: α1 = (γ1² γ2)^{1/3}, α2 = α1²/γ1. Manabe's standard γ = (2.5, 2)
/// gives (2.3208, 2.1544).
pub fn cdm(gamma1: f64, gamma2: f64) -> (f64, f64) {
    let a1 = (gamma1 * gamma1 * gamma2).cbrt();
    (a1, a1 * a1 / gamma1)
}

impl Reference {
    /// A named standard form, or `None`.
    pub fn named(name: &str) -> Option<Reference> {
        let (alpha1, alpha2) = match name {
            "itae" => ITAE_OPTIMUM,
            "itae-gl" => ITAE_GRAHAM_LATHROP,
            "binomial" => BINOMIAL,
            "butterworth" => BUTTERWORTH,
            "bessel" => bessel(),
            "cdm" => cdm(2.5, 2.0),
            _ => return None,
        };
        Some(Reference {
            name: name.to_string(),
            alpha1,
            alpha2,
        })
    }

    /// The names [`Reference::named`] knows.
    pub const NAMES: [&'static str; 6] = [
        "itae",
        "itae-gl",
        "binomial",
        "butterworth",
        "bessel",
        "cdm",
    ];

    /// δ = (α1/ωm, α2/ωm², 1/ωm³).
    pub fn deltas(&self, wm: f64) -> [f64; 3] {
        [
            self.alpha1 / wm,
            self.alpha2 / (wm * wm),
            1.0 / (wm * wm * wm),
        ]
    }

    /// 1/G_m3 as a polynomial (ascending).
    pub fn inverse_polynomial(&self, wm: f64) -> Vec<f64> {
        let d = self.deltas(wm);
        vec![1.0, d[0], d[1], d[2]]
    }

    /// A human description: "ITAE optimum (α1 = 2.171, α2 = 1.782)".
    pub fn describe(&self) -> String {
        let what = match self.name.as_str() {
            "itae" => "the ITAE optimum",
            "itae-gl" => "the ITAE form of Graham & Lathrop",
            "binomial" => "the binomial form",
            "butterworth" => "the Butterworth form",
            "bessel" => "the Bessel form",
            "cdm" => "the coefficient-diagram form (γ = 2.5, 2)",
            _ => "the form",
        };
        format!("{what} (α1 = {:.4}, α2 = {:.4})", self.alpha1, self.alpha2)
    }
}

/// Continuous-time gains in controller units (u per y, u per y·s, u·s per y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pid {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

impl Pid {
    /// The first negative gain, by name.
    pub fn negative(&self) -> Option<(&'static str, f64)> {
        [("Kp", self.kp), ("Ki", self.ki), ("Kd", self.kd)]
            .into_iter()
            .find(|(_, v)| v.is_nan() || *v < 0.0)
    }
}

/// The PMM gains matching 1/G_yr to 1 + δ1 s + δ2 s² + δ3 s³ through s³, given the first three
/// Maclaurin coefficients h of the inverse plant 1/P(s) (see the crate documentation).
pub fn gains(structure: Structure, h: [f64; 3], d: [f64; 3]) -> Pid {
    let [h0, h1, h2] = h;
    let [d1, d2, d3] = d;
    match structure {
        Structure::Pid => {
            let ki = h0 / d1;
            let kp = (h1 - ki * d2) / d1;
            let kd = (h2 - ki * d3 - kp * d2) / d1;
            Pid { kp, ki, kd }
        }
        Structure::PiD => {
            let ki = h0 / d1;
            let kp = (h2 - ki * d3) / d2;
            let kd = ki * d2 + kp * d1 - h1;
            Pid { kp, ki, kd }
        }
        Structure::IPd => {
            let ki = h2 / d3;
            let kp = d1 * ki - h0;
            let kd = d2 * ki - h1;
            Pid { kp, ki, kd }
        }
    }
}

/// A joint's plant P(s) = num(s)/den(s) from the controller's output u to its measurement y,
/// in the controller's units.
#[derive(Debug, Clone, PartialEq)]
pub struct Plant {
    pub num: Vec<f64>,
    pub den: Vec<f64>,
    /// What u is measured in (`N·m`, `V`, `PWM`).
    pub input_unit: &'static str,
    /// What y is measured in (`rad`, `count`).
    pub output_unit: &'static str,
    /// y units per rad.
    pub counts_per_rad: f64,
    /// The controller's output limit, in u units, if known.
    pub u_limit: Option<f64>,
    /// The controller's sample period, s, if the model gives one (`controller_period_s`).
    pub sample_period_s: Option<f64>,
}

/// The fastest reference model a sampled controller gets: ωm·T ≤ 0.3, i.e. at least ~21
/// controller periods per 2π/ωm (the usual 10–30 samples per closed-loop period). The matching is continuous-time; beyond this the sampling
/// and its delay (phase lag ωT at crossover) are no longer negligible.
pub const MAX_WM_TIMES_PERIOD: f64 = 0.3;

impl Plant {
    /// The plant of `model` in controller units:
    /// * M(s) = A / (s² + B s + C), torque (N·m) → angle (rad);
    /// * with `motor`: voltage in, θ/V = Kt M / ((L s + R) + Kt Kv s M), i.e.
    ///   num = Kt A, den = (L s + R)(s² + B s + C) + Kt Kv A s;
    /// * with `limits` (needs `motor`): u in PWM units, V = u · supply_voltage / pwm_limit;
    /// * with `counts_per_rad`: y in counts, y = counts_per_rad · θ.
    ///
    /// So num is multiplied by (supply_voltage / pwm_limit) · counts_per_rad, and 1/P(s) is
    /// divided by it.
    pub fn from_model(model: &JointModel) -> Result<Plant, String> {
        let j = &model.joint;
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("joint {j}: {name} = {v} is not a number"))
            }
        };
        let a = finite("a", model.a)?;
        let b = finite("b", model.b)?;
        let c = finite("c", model.c)?;
        if a <= 0.0 {
            return Err(format!(
                "joint {j}: a = {a} must be positive (M(s) = A/(s² + B s + C))"
            ));
        }
        let mechanics = vec![c, b, 1.0];
        let (mut num, mut den, mut input_unit) = (vec![a], mechanics.clone(), "N·m");
        if let Some(m) = &model.motor {
            for (name, v) in [
                ("kt", m.kt),
                ("kv", m.kv),
                ("resistance", m.resistance),
                ("inductance", m.inductance),
            ] {
                if finite(name, v)? < 0.0 {
                    return Err(format!(
                        "joint {j}: motor {name} = {v} must not be negative"
                    ));
                }
            }
            if m.kt <= 0.0 || m.resistance <= 0.0 {
                return Err(format!(
                    "joint {j}: motor kt and resistance must be positive (kt = {}, resistance = {})",
                    m.kt, m.resistance
                ));
            }
            num = vec![m.kt * a];
            den = poly::add(
                &poly::mul(&[m.resistance, m.inductance], &mechanics),
                &[0.0, m.kt * m.kv * a],
            );
            input_unit = "V";
        }
        let mut u_limit = None;
        if let Some(l) = &model.limits {
            if model.motor.is_none() {
                return Err(format!(
                    "joint {j}: limits give the controller's output in PWM units, a voltage; \
                     turning it into torque needs the motor (kt, kv, resistance, inductance)"
                ));
            }
            let good = |v: f64| v > 0.0 && v.is_finite();
            if !(good(l.supply_voltage) && good(l.pwm_limit)) {
                return Err(format!(
                    "joint {j}: limits supply_voltage = {} and pwm_limit = {} must be positive",
                    l.supply_voltage, l.pwm_limit
                ));
            }
            num = poly::scale(&num, l.supply_voltage / l.pwm_limit);
            input_unit = "PWM";
            u_limit = Some(l.pwm_limit);
        }
        let mut counts_per_rad = 1.0;
        let mut output_unit = "rad";
        if let Some(n) = model.counts_per_rad {
            if !(n > 0.0 && n.is_finite()) {
                return Err(format!(
                    "joint {j}: counts_per_rad = {n} must be a positive number"
                ));
            }
            num = poly::scale(&num, n);
            counts_per_rad = n;
            output_unit = "count";
        }
        Ok(Plant {
            num,
            den: poly::trim(&den),
            input_unit,
            output_unit,
            counts_per_rad,
            u_limit,
            sample_period_s: model
                .controller_period_s
                .filter(|t| *t > 0.0 && t.is_finite()),
        })
    }

    /// The first `n` Maclaurin coefficients of 1/P(s) = den/num.
    pub fn inverse_series(&self, n: usize) -> Vec<f64> {
        poly::series_div(&self.den, &self.num, n)
    }

    /// h0, h1, h2.
    pub fn h(&self) -> [f64; 3] {
        let h = self.inverse_series(3);
        [h[0], h[1], h[2]]
    }

    /// The closed loop's characteristic polynomial s·den + num·(Kd s² + Kp s + Ki) — the same
    /// for all three structures — with a factor s divided out when Ki = 0 (the integrator is
    /// then absent).
    pub fn characteristic(&self, g: &Pid) -> Vec<f64> {
        let p = self.loop_denominator(g);
        if g.ki == 0.0 && p[0] == 0.0 {
            poly::trim(&p[1..])
        } else {
            poly::trim(&p)
        }
    }

    /// s·den + num·(Kd s² + Kp s + Ki): the denominator of every transfer function of the
    /// tuned loop (u = (Rr r − Ry y)/s, Ry = Kd s² + Kp s + Ki, whatever the structure).
    pub fn loop_denominator(&self, g: &Pid) -> Vec<f64> {
        poly::add(
            &poly::shift(&self.den),
            &poly::mul(&self.num, &[g.ki, g.kp, g.kd]),
        )
    }

    /// y/r of the tuned loop: (numerator, denominator).
    pub fn closed_loop(&self, structure: Structure, g: &Pid) -> (Vec<f64>, Vec<f64>) {
        let num = poly::mul(&self.num, &reference_path(structure, g));
        poly::cancel_s(&num, &self.loop_denominator(g))
    }

    /// u/r of the tuned loop as a reference step sees it: for PID the derivative of the error's
    /// jump (a Dirac impulse Kd·Δ·δ(t)) is left out, so that u/r is the PI-D one; see
    /// [`actuator_peak`].
    pub fn control_path(&self, structure: Structure, g: &Pid) -> (Vec<f64>, Vec<f64>) {
        let reference_path = match structure {
            Structure::Pid | Structure::PiD => vec![g.ki, g.kp],
            Structure::IPd => vec![g.ki],
        };
        let num = poly::mul(&self.den, &reference_path);
        poly::cancel_s(&num, &self.loop_denominator(g))
    }
}

/// The actuator's peak |u| for a reference step of `step` (y units), the larger of
/// * the tuned loop's own u(t) for the step (exact, sampled; for 1-DOF PID without the Dirac
///   impulse Kd·Δ·δ(t) of the derivative of the error's jump, which a digital servo delivers as
///   a single control period clipped at its PWM limit and which the engine's smooth
///   trajectories never ask for; the proportional jump Kp·Δ at t = 0⁺ is counted), and
/// * the u the plant needs to follow the reference model's step response,
///   u_m = (1/P)·G_m3·Δ/s (its jump at 0⁺ is Δ·h3·ωm³ when the plant has the L/R pole).
///
/// `None` when the loop is not stable.
pub fn actuator_peak(
    plant: &Plant,
    structure: Structure,
    g: &Pid,
    reference: &Reference,
    wm: f64,
    step: f64,
) -> Option<f64> {
    let (num, den) = plant.control_path(structure, g);
    let horizon = 20.0 * reference.alpha1 / wm;
    let own = lti::step_response(&num, &den, step, horizon)?.peak();
    let demand = lti::step_response(
        &plant.den,
        &poly::mul(&plant.num, &reference.inverse_polynomial(wm)),
        step,
        horizon,
    )?
    .peak();
    Some(own.max(demand))
}

/// The references each structure feeds its controller: u = (Rr(s) r − Ry(s) y)/s with
/// Ry = Kd s² + Kp s + Ki always, Rr the part that also acts on r.
fn reference_path(structure: Structure, g: &Pid) -> Vec<f64> {
    match structure {
        Structure::Pid => vec![g.ki, g.kp, g.kd],
        Structure::PiD => vec![g.ki, g.kp],
        Structure::IPd => vec![g.ki],
    }
}

/// A reference prefilter F(s) = numerator/denominator (ascending in s, F(0) = 1).
pub type Filter = (Vec<f64>, Vec<f64>);

/// The prefilter F(s) = Rr/Ry that makes PID on the error act as `structure` (see
/// [`reference_path`]), scaled to F(0) = 1. `None` for PID, which needs none, and for a loop
/// without an integral (F(0) would not be 1).
pub fn prefilter(structure: Structure, g: &Pid) -> Option<Filter> {
    if structure == Structure::Pid || !(g.ki > 0.0 && g.ki.is_finite()) {
        return None;
    }
    let per_ki = |p: &[f64]| -> Vec<f64> { p.iter().map(|v| v / g.ki).collect() };
    Some((
        per_ki(&reference_path(structure, g)),
        per_ki(&[g.ki, g.kp, g.kd]),
    ))
}

/// The prefilter of a design whose feedback does not match the reference (an integral raised
/// for load rejection): exact model following, F(s) = G_m(s)/G_yr,pid(s) =
/// (s·den + num·Ry) / (num·Ry·(1 + δ1 s + δ2 s² + δ3 s³)), scaled to F(0) = 1. PID on the error
/// with the goal through F gives y/r = G_m on the model: every moment matched, not only
/// c1..c3, and the actuator does what the reference model asks of the plant,
/// u/r = G_m/P, whatever the feedback (which is then free to reject loads). Its poles are
/// the reference model's and Ry's roots (stable for positive gains). `None` without an
/// integral (F(0) would not be 1). The structure does not matter: F replaces its own filter.
pub fn restoring_prefilter(plant: &Plant, g: &Pid, d: [f64; 3]) -> Option<Filter> {
    if !(g.ki > 0.0 && g.ki.is_finite()) {
        return None;
    }
    let ry = [g.ki, g.kp, g.kd];
    let numerator = plant.loop_denominator(g);
    let denominator = poly::mul(&poly::mul(&plant.num, &ry), &[1.0, d[0], d[1], d[2]]);
    let scale = numerator[0];
    if !(scale.is_finite() && scale != 0.0) {
        return None;
    }
    let per = |p: &[f64]| -> Vec<f64> { p.iter().map(|v| v / scale).collect() };
    Some((poly::trim(&per(&numerator)), poly::trim(&per(&denominator))))
}

/// c1..c3 of 1/G_yr(s) = 1 + c1 s + c2 s² + c3 s³ + … of PID on the error with the goal through
/// `prefilter` (without feedforward): y/r = F · num·Ry / (s·den + num·Ry). With the
/// structure's own prefilter that is the structure's law; the matching sets c to δ.
pub fn realised_moments(plant: &Plant, g: &Pid, prefilter: Option<&Filter>) -> [f64; 3] {
    // 1/G_pid = 1 + s·(1/P)/Ry: from h and the gains directly, without the cancellation of
    // expanding the polynomials (δ3 = 1/ωm³ is 10⁻⁸ at ωm = 300).
    let [h0, h1, h2] = plant.h();
    if !(g.ki != 0.0 && g.ki.is_finite()) {
        // No integral: the polynomials (a factor s cancels where the plant has no spring).
        let (pn, pd) = plant.closed_loop(Structure::Pid, g);
        let (num, den) = match prefilter {
            Some((fnum, fden)) => poly::cancel_s(&poly::mul(fnum, &pn), &poly::mul(fden, &pd)),
            None => (pn, pd),
        };
        if num.first().is_none_or(|v| *v == 0.0) || den.is_empty() {
            return [f64::NAN; 3];
        }
        let c = poly::series_div(&den, &num, 4);
        return [c[1] / c[0], c[2] / c[0], c[3] / c[0]];
    }
    let q1 = h0 / g.ki;
    let q2 = (h1 - g.kp * q1) / g.ki;
    let q3 = (h2 - g.kp * q2 - g.kd * q1) / g.ki;
    let pid = [1.0, q1, q2, q3];
    let inverse_filter = match prefilter {
        Some((num, den)) if num.first().is_some_and(|v| *v != 0.0) => poly::series_div(den, num, 4),
        Some(_) => return [f64::NAN; 3],
        None => vec![1.0, 0.0, 0.0, 0.0],
    };
    let c = poly::mul(&inverse_filter, &pid);
    [c[1], c[2], c[3]]
}

/// Ry + s·F_ff = Kd s² + Kp s + Ki + f1 s² + f2 s³: what PID on the error with feedforward
/// on its goal applies to that goal (times 1/s).
fn with_feedforward(g: &Pid, ff: [f64; 2]) -> Vec<f64> {
    poly::add(&[g.ki, g.kp, g.kd], &[0.0, 0.0, ff[0], ff[1]])
}

/// The tuned loop's u/r with feedforward u_ff = f1 ṙ_f + f2 r̈_f on the goal the hardware is
/// sent, r_f = F r (F = 1 without a prefilter): PID hardware gives
/// u = Ry (r_f − y)/s + F_ff r_f, i.e. u/r = F (Ry + s F_ff)·den / (s·den + Ry·num).
fn control_with_feedforward(
    plant: &Plant,
    g: &Pid,
    ff: [f64; 2],
    prefilter: Option<&Filter>,
) -> (Vec<f64>, Vec<f64>) {
    let num = poly::mul(&plant.den, &with_feedforward(g, ff));
    let den = plant.loop_denominator(g);
    match prefilter {
        None => poly::cancel_s(&num, &den),
        Some((fnum, fden)) => poly::cancel_s(&poly::mul(fnum, &num), &poly::mul(fden, &den)),
    }
}

/// The peak |u| of the tuned loop (with feedforward `ff`, continuous units) for a
/// minimum-jerk reference move of `size` (y units) in `seconds`, everything counted: the
/// derivative acts on a smooth error here. `None` when the loop is not stable.
pub fn actuator_peak_for_move(
    plant: &Plant,
    g: &Pid,
    ff: [f64; 2],
    prefilter: Option<&Filter>,
    size: f64,
    seconds: f64,
    horizon: f64,
) -> Option<f64> {
    let (num, den) = control_with_feedforward(plant, g, ff, prefilter);
    move_peak(&num, &den, size, seconds, horizon)
}

/// [`actuator_peak_for_move`] under exact model following ([`restoring_prefilter`] with the
/// reference's `d`): u/r = G_m (Ry + s F_ff) / (P Ry) = den (Ry + s F_ff) / (num Ry Δ), the
/// loop's own denominator cancelled (as a polynomial product it is a pole-zero pair the
/// step response's solver cannot tell from an unstable loop).
pub fn actuator_peak_following(
    plant: &Plant,
    g: &Pid,
    ff: [f64; 2],
    d: [f64; 3],
    size: f64,
    seconds: f64,
    horizon: f64,
) -> Option<f64> {
    let reference = [1.0, d[0], d[1], d[2]];
    let (num, den) = if ff == [0.0, 0.0] {
        (plant.den.clone(), poly::mul(&plant.num, &reference))
    } else {
        (
            poly::mul(&plant.den, &with_feedforward(g, ff)),
            poly::mul(&poly::mul(&plant.num, &[g.ki, g.kp, g.kd]), &reference),
        )
    };
    move_peak(&num, &den, size, seconds, horizon)
}

/// The peak |u| of u/r = num/den for a minimum-jerk move of `size` in `seconds`.
fn move_peak(num: &[f64], den: &[f64], size: f64, seconds: f64, horizon: f64) -> Option<f64> {
    let input = |t: f64| lti::min_jerk(size, seconds, t);
    lti::smooth_input_peak(num, den, &input, seconds, seconds + horizon)
}

/// How far the tuned loop (with feedforward `ff`) lags behind a ramp, s: the s¹ coefficient
/// of e/r = 1 − y/r. The hardware runs PID on the goal it is sent, r_f = F r, with the
/// feedforward on r_f, so the lag is the PID loop's (with feedforward),
/// [s·den + Ry·num − (Ry + s F)·num] / [s·den + Ry·num] at s¹, plus the prefilter's own,
/// F's denominator s¹ minus its numerator's (Kp/Ki for I-PD's, 0 for PI-D's). With an integral
/// and the matching the PID part is h0/Ki, = δ1 under PID whether or not there is
/// feedforward: u_ff leaves out the spring h0. 0 when the loop has no integral (a ramp's error
/// then grows without bound: there is no single lag).
pub fn ramp_lag(plant: &Plant, g: &Pid, ff: [f64; 2], prefilter: Option<&Filter>) -> f64 {
    if g.ki == 0.0 {
        return 0.0;
    }
    let s1 = |p: &[f64]| p.get(1).copied().unwrap_or(0.0);
    let filter_lag = prefilter.map_or(0.0, |(n, d)| s1(d) - s1(n));
    pid_ramp_lag(plant, g, ff) + filter_lag
}

/// [`ramp_lag`] of PID on the error with feedforward on the goal.
fn pid_ramp_lag(plant: &Plant, g: &Pid, ff: [f64; 2]) -> f64 {
    let den = plant.loop_denominator(g);
    let num = poly::add(
        &den,
        &poly::scale(&poly::mul(&plant.num, &with_feedforward(g, ff)), -1.0),
    );
    let (num, den) = poly::cancel_s(&num, &den);
    if den.is_empty() || den[0] == 0.0 {
        return 0.0;
    }
    let lag = poly::series_div(&num, &den, 2)[1];
    if lag.is_finite() { lag } else { 0.0 }
}

/// Why a design does not work.
#[derive(Debug, Clone, PartialEq)]
pub enum Failure {
    Negative {
        gain: &'static str,
        value: f64,
    },
    Unstable,
    Actuator {
        peak: f64,
        limit: f64,
        test_move: crate::design::TestMove,
    },
    GainLimit {
        gain: &'static str,
        value: f64,
        limit: f64,
    },
    /// ωm too fast for the controller's sample period ([`MAX_WM_TIMES_PERIOD`]).
    Sampling {
        period_s: f64,
    },
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Negative { gain, value } => write!(f, "{gain} = {value:.4} < 0"),
            Failure::Unstable => write!(f, "an unstable closed loop"),
            Failure::Actuator {
                peak,
                limit,
                test_move,
            } => write!(
                f,
                "a PWM peak of {peak:.0} beyond the limit ±{limit} for {test_move}"
            ),
            Failure::GainLimit { gain, value, limit } => {
                write!(f, "{gain} = {value:.4} beyond its limit {limit}")
            }
            Failure::Sampling { period_s } => write!(
                f,
                "a reference too fast for a controller sampled every {} ms (wm·T must stay ≤ {MAX_WM_TIMES_PERIOD}: wm ≤ {:.1} rad/s)",
                period_s * 1000.0,
                MAX_WM_TIMES_PERIOD / period_s
            ),
        }
    }
}
