//! Test helpers written independently of the crate's own polynomial and simulation code: the
//! plant from the joint's parameters by hand, series division, and RK4 simulations of the
//! physical loop (mechanics, winding, controller) and of the reference model.
#![allow(dead_code)]

use servoscore_plugin_sdk::{ActuatorLimits, JointModel, MotorParams};
use servoscore_tuner_pmm::{Pid, Structure};

pub const PULSES_PER_RAD: f64 = 4096.0 / std::f64::consts::TAU;

/// (A, B, C, Kt, R) of the study's three joint groups.
pub const PAPER: [(f64, f64, f64, f64, f64); 3] = [
    (0.112, 1.985, 1.308, 2.409, 2.5),
    (0.264, 1.532, 0.897, 1.783, 5.2),
    (0.137, 1.352, 0.805, 1.659, 2.7),
];

pub const FORMS: [&str; 6] = [
    "itae",
    "itae-gl",
    "binomial",
    "butterworth",
    "bessel",
    "cdm",
];
pub const STRUCTURES: [&str; 3] = ["pid", "pi-d", "i-pd"];

/// A joint model: `motor` adds the study's motor (Kv 0.678, L 0.05 H), `limits` 12 V / 885
/// PWM, `sim_units` 4096/2π counts per rad and a 1 ms controller period.
pub fn paper_model(group: usize, motor: bool, limits: bool, sim_units: bool) -> JointModel {
    let (a, b, c, kt, r) = PAPER[group];
    JointModel {
        joint: format!("group{}", group + 1),
        a,
        b,
        c,
        motor: motor.then_some(MotorParams {
            kt,
            kv: 0.678,
            resistance: r,
            inductance: 0.05,
            gear_ratio: Some(1.0),
        }),
        limits: limits.then_some(ActuatorLimits {
            supply_voltage: 12.0,
            pwm_limit: 885.0,
            current_limit: 10.0,
        }),
        servo_model: None,
        counts_per_rad: sim_units.then_some(PULSES_PER_RAD),
        controller_period_s: sim_units.then_some(0.001),
    }
}

/// The plant in the controller's units, built by hand: (num, den), ascending powers.
pub fn plant_polynomials(m: &JointModel) -> (Vec<f64>, Vec<f64>) {
    let n = m.counts_per_rad.unwrap_or(1.0);
    let g = m.limits.map_or(1.0, |l| l.supply_voltage / l.pwm_limit);
    match m.motor {
        None => (vec![n * m.a], vec![m.c, m.b, 1.0]),
        Some(p) => {
            let (l, r) = (p.inductance, p.resistance);
            // (L s + R)(s² + B s + C) + Kt Kv A s
            let den = vec![
                r * m.c,
                r * m.b + l * m.c + p.kt * p.kv * m.a,
                r + l * m.b,
                l,
            ];
            (vec![n * g * p.kt * m.a], den)
        }
    }
}

pub fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

pub fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
    (0..a.len().max(b.len()))
        .map(|i| a.get(i).unwrap_or(&0.0) + b.get(i).unwrap_or(&0.0))
        .collect()
}

/// Maclaurin coefficients of num/den.
pub fn series(num: &[f64], den: &[f64], n: usize) -> Vec<f64> {
    let mut c: Vec<f64> = Vec::with_capacity(n);
    for k in 0..n {
        let mut v = *num.get(k).unwrap_or(&0.0);
        for j in 1..=k {
            v -= den.get(j).unwrap_or(&0.0) * c[k - j];
        }
        c.push(v / den[0]);
    }
    c
}

/// The closed loop y/r: (numerator, denominator), from the plant and the structure's law.
pub fn closed_loop(num: &[f64], den: &[f64], s: Structure, g: &Pid) -> (Vec<f64>, Vec<f64>) {
    let path = match s {
        Structure::Pid => vec![g.ki, g.kp, g.kd],
        Structure::PiD => vec![g.ki, g.kp],
        Structure::IPd => vec![g.ki],
    };
    let mut sden = vec![0.0];
    sden.extend_from_slice(den);
    (mul(num, &path), add(&sden, &mul(num, &[g.ki, g.kp, g.kd])))
}

/// Roots of a polynomial (ascending) through nalgebra's eigenvalues of its companion matrix.
pub fn roots(p: &[f64]) -> Vec<nalgebra::Complex<f64>> {
    let mut p = p.to_vec();
    while p.last() == Some(&0.0) {
        p.pop();
    }
    let n = p.len() - 1;
    let m = nalgebra::DMatrix::from_fn(n, n, |i, j| {
        if i == 0 {
            -p[n - 1 - j] / p[n]
        } else if i == j + 1 {
            1.0
        } else {
            0.0
        }
    });
    m.complex_eigenvalues().iter().copied().collect()
}

/// Continuous gains from the hardware's (ki = Ki·T, kd = Kd/T).
pub fn continuous(m: &JointModel, kp: f64, ki: f64, kd: f64) -> Pid {
    let t = m.controller_period_s.unwrap_or(1.0);
    Pid {
        kp,
        ki: ki / t,
        kd: kd * t,
    }
}

/// A right-hand side: f(t, x, dx) writes x' into dx.
pub type Rhs<'a> = &'a dyn Fn(f64, &[f64], &mut [f64]);

/// One RK4 step of x' = f(t, x).
pub fn rk4(x: &mut [f64], t: f64, dt: f64, f: Rhs) {
    let n = x.len();
    let mut k = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut tmp = vec![0.0; n];
    f(t, x, &mut k[0]);
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * dt * k[0][i];
    }
    f(t + 0.5 * dt, &tmp, &mut k[1]);
    for i in 0..n {
        tmp[i] = x[i] + 0.5 * dt * k[1][i];
    }
    f(t + 0.5 * dt, &tmp, &mut k[2]);
    for i in 0..n {
        tmp[i] = x[i] + dt * k[2][i];
    }
    f(t + dt, &tmp, &mut k[3]);
    for i in 0..n {
        x[i] += dt / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    }
}

/// A simulated run of the physical loop: angle θ (rad) and controller output u over time.
pub struct Run {
    pub t: Vec<f64>,
    pub theta: Vec<f64>,
    pub u: Vec<f64>,
}

/// The physical loop: mechanics θ'' = A τ − B θ' − C θ; with a motor L i' = V − Kv θ' − R i,
/// τ = Kt i, V = u·supply/pwm (or u); without one τ = u. The controller works on counts
/// (θ·counts_per_rad) with the structure's law and continuous gains. The reference is r(t)
/// (rad) with derivative rdot(t); `kick`: a step of `kick` rad at t = 0 seen by PID's derivative
/// (its Dirac impulse Kd·n·kick enters as a jump of the state it drives).
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    m: &JointModel,
    s: Structure,
    g: &Pid,
    r: &dyn Fn(f64) -> f64,
    rdot: &dyn Fn(f64) -> f64,
    kick: f64,
    dt: f64,
    end: f64,
) -> Run {
    let n = m.counts_per_rad.unwrap_or(1.0);
    let gain = m.limits.map_or(1.0, |l| l.supply_voltage / l.pwm_limit);
    let (a, b, c) = (m.a, m.b, m.c);
    let control = |t: f64, x: &[f64]| -> f64 {
        let (theta, omega, z) = (x[0], x[1], x[3]);
        let e = n * (r(t) - theta);
        let edot = n * (rdot(t) - omega);
        match s {
            Structure::Pid => g.kp * e + g.ki * z + g.kd * edot,
            Structure::PiD => g.kp * e + g.ki * z - g.kd * n * omega,
            Structure::IPd => g.ki * z - g.kp * n * theta - g.kd * n * omega,
        }
    };
    let f = |t: f64, x: &[f64], dx: &mut [f64]| {
        let u = control(t, x);
        let torque = match m.motor {
            None => u,
            Some(p) => p.kt * x[2],
        };
        dx[0] = x[1];
        dx[1] = a * torque - b * x[1] - c * x[0];
        dx[2] = match m.motor {
            None => 0.0,
            Some(p) => (gain * u - p.kv * x[1] - p.resistance * x[2]) / p.inductance,
        };
        dx[3] = n * (r(t) - x[0]);
    };
    let mut x = vec![0.0; 4];
    if s == Structure::Pid && kick != 0.0 {
        let impulse = g.kd * n * kick;
        match m.motor {
            None => x[1] = a * impulse,
            Some(p) => x[2] = gain * impulse / p.inductance,
        }
    }
    let steps = (end / dt).round() as usize;
    let mut run = Run {
        t: Vec::with_capacity(steps + 1),
        theta: Vec::with_capacity(steps + 1),
        u: Vec::with_capacity(steps + 1),
    };
    let mut t = 0.0;
    for k in 0..=steps {
        run.t.push(t);
        run.theta.push(x[0]);
        run.u.push(control(t, &x));
        if k < steps {
            rk4(&mut x, t, dt, &f);
            t += dt;
        }
    }
    run
}

/// The reference model's response to a step of `size`: y''' = ωm³(r − y) − α1 ωm² y' − α2 ωm y''.
pub fn reference_step(alpha: (f64, f64), wm: f64, size: f64, dt: f64, end: f64) -> Vec<f64> {
    let (a1, a2) = alpha;
    let f = |_t: f64, x: &[f64], dx: &mut [f64]| {
        dx[0] = x[1];
        dx[1] = x[2];
        dx[2] = wm.powi(3) * (size - x[0]) - a1 * wm * wm * x[1] - a2 * wm * x[2];
    };
    let steps = (end / dt).round() as usize;
    let mut x = vec![0.0; 3];
    let mut out = Vec::with_capacity(steps + 1);
    let mut t = 0.0;
    for k in 0..=steps {
        out.push(x[0]);
        if k < steps {
            rk4(&mut x, t, dt, &f);
            t += dt;
        }
    }
    out
}

/// Double-double arithmetic (about 32 digits), for series whose terms cancel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dd(pub f64, pub f64);

fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

fn quick(s: f64, e: f64) -> Dd {
    let hi = s + e;
    Dd(hi, e - (hi - s))
}

impl std::ops::Add for Dd {
    type Output = Dd;
    fn add(self, y: Dd) -> Dd {
        let (s, e) = two_sum(self.0, y.0);
        quick(s, e + self.1 + y.1)
    }
}

impl std::ops::Neg for Dd {
    type Output = Dd;
    fn neg(self) -> Dd {
        Dd(-self.0, -self.1)
    }
}

impl std::ops::Sub for Dd {
    type Output = Dd;
    fn sub(self, y: Dd) -> Dd {
        self + -y
    }
}

impl std::ops::Mul for Dd {
    type Output = Dd;
    fn mul(self, y: Dd) -> Dd {
        let p = self.0 * y.0;
        let e = self.0.mul_add(y.0, -p);
        quick(p, e + self.0 * y.1 + self.1 * y.0)
    }
}

impl std::ops::Div for Dd {
    type Output = Dd;
    fn div(self, y: Dd) -> Dd {
        let q1 = self.0 / y.0;
        let r = self - y * Dd(q1, 0.0);
        let q2 = r.0 / y.0;
        let r = r - y * Dd(q2, 0.0);
        let q3 = r.0 / y.0;
        quick(q1, q2) + Dd(q3, 0.0)
    }
}

pub fn dd(v: &[f64]) -> Vec<Dd> {
    v.iter().map(|&x| Dd(x, 0.0)).collect()
}

pub fn mul_dd(a: &[Dd], b: &[Dd]) -> Vec<Dd> {
    let mut out = vec![Dd(0.0, 0.0); a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] = out[i + j] + *x * *y;
        }
    }
    out
}

pub fn add_dd(a: &[Dd], b: &[Dd]) -> Vec<Dd> {
    let zero = Dd(0.0, 0.0);
    (0..a.len().max(b.len()))
        .map(|i| *a.get(i).unwrap_or(&zero) + *b.get(i).unwrap_or(&zero))
        .collect()
}

/// Maclaurin coefficients of num/den in double-double.
pub fn series_dd(num: &[Dd], den: &[Dd], n: usize) -> Vec<f64> {
    let zero = Dd(0.0, 0.0);
    let mut c: Vec<Dd> = Vec::with_capacity(n);
    for k in 0..n {
        let mut v = *num.get(k).unwrap_or(&zero);
        for j in 1..=k {
            v = v - *den.get(j).unwrap_or(&zero) * c[k - j];
        }
        c.push(v / den[0]);
    }
    c.iter().map(|x| x.0 + x.1).collect()
}

/// 1/G_yr's Maclaurin coefficients (through s³) of the loop on num/den, in double-double: the
/// plant's coefficients and the gains are taken as exact.
pub fn inverse_closed_loop_series(num: &[f64], den: &[f64], s: Structure, g: &Pid) -> Vec<f64> {
    let path = match s {
        Structure::Pid => vec![g.ki, g.kp, g.kd],
        Structure::PiD => vec![g.ki, g.kp],
        Structure::IPd => vec![g.ki],
    };
    let (num, den) = (dd(num), dd(den));
    let cn = mul_dd(&num, &dd(&path));
    let mut sden = vec![Dd(0.0, 0.0)];
    sden.extend_from_slice(&den);
    let cd = add_dd(&sden, &mul_dd(&num, &dd(&[g.ki, g.kp, g.kd])));
    series_dd(&cd, &cn, 4)
}
