//! System identification of one joint: M(s) = A / (s² + B s + C) from torque to angle.
//!
//! The study modelled each joint's mechanics as a second-order transfer function from the
//! servo's torque to the joint angle and identified A, B and C by nonlinear least squares. This
//! module fits that model to a record of input (torque, one value per control period, held
//! between samples) and output (the measured angle, relative to where it started, at rest) by
//! **output error**, as MATLAB's `tfest` does: the model is simulated from the input alone, with
//! the exact zero-order-hold discretisation of its state equations, and its parameters minimise
//! the squared difference between the simulated and the measured angle. Output error is what
//! makes encoder noise and quantisation harmless: they enter only the residual, never the
//! regressors, so the estimate is unbiased.
//!
//! * The output is linear in A, in a constant torque offset (the holding torque measured a
//!   little off) and in the initial angle and velocity, so for any (B, C) those are a
//!   projection (variable projection); the search runs over (ln B, C): the damping positive,
//!   the stiffness of either sign (negative where gravity pulls a joint away from its pose).
//!   A closed-loop record is fitted in short windows, each with its own initial state
//!   (multiple shooting), so that a joint with no restoring force does not drift the fit away.
//! * Start: the best point of a grid over ln B and C (robust where an equation-error estimate
//!   from differentiated noisy angles is not), then Levenberg–Marquardt on the residual with a
//!   finite-difference Jacobian.
//! * Reported: the parameters, their standard errors (from the Jacobian of all three at the
//!   optimum, scaled by the residual variance), and the normalised root-mean-square fit,
//!   `100 · (1 − ‖y − ŷ‖ / ‖y − mean(y)‖)` %, as `tfest` reports it.

use std::sync::atomic::AtomicBool;

use nalgebra::{Matrix2, Matrix3, Matrix6, Vector2};
use serde::{Deserialize, Serialize};
use servoscore_plugin_sdk::abi::GOAL_EFFORT;
use servoscore_plugin_sdk::{ActuatorLimits, Gains, IdentifiedModel, JointGoal, JointModel};

use servoscore_score::diagnostic::{Diagnostic, SourceFile};

use crate::rig::Rig;
use crate::rig::setup::{RigSetup, SetupError};
use crate::run::executor::{ExecError, Session, StopReason};

/// One joint's second-order model and how well it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct SecondOrderFit {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    /// Standard errors of `a`, `b`, `c`.
    pub a_se: f64,
    pub b_se: f64,
    pub c_se: f64,
    /// Normalised root-mean-square fit, % (100 = perfect).
    pub fit_percent: f64,
    /// The model's output for the record's input, rad.
    pub simulated: Vec<f64>,
}

/// Why a record cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error(
        "the record has {samples} samples; identification needs at least {min} (a longer excitation)"
    )]
    TooShort { samples: usize, min: usize },
    #[error("the input and output records differ in length ({input} and {output} samples)")]
    Lengths { input: usize, output: usize },
    #[error(
        "the joint did not move (the output varies by {range_rad:e} rad): the excitation was too weak or the joint is blocked"
    )]
    NoMotion { range_rad: f64 },
    #[error("the record holds a value that is not a number (sample {index})")]
    NotFinite { index: usize },
}

/// The fewest samples worth fitting.
pub const MIN_SAMPLES: usize = 50;

/// How a record's input behaves between its samples: what the discretisation assumes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputHold {
    /// Sample `k` is the input held over the period that ends at it: a torque goal, which the
    /// servo applies from the cycle it is sent in to the next (exact for open-loop records).
    Zoh,
    /// The samples are instants of a smoothly varying input: the servo's own torque in closed
    /// loop, measured once per host period while its controller runs at 1 kHz. Holding such a
    /// sample over the period before it shifts the input by half a period, which in a feedback
    /// loop (torque ≈ −K·angle − D·velocity) reads as less damping and less inertia: at 200 Hz
    /// the wrist's A came out 50 % high and B 3–5× low. Between samples the input is the cubic
    /// through them (Catmull–Rom within each window), whose error is of fourth order in the
    /// period.
    Cubic,
}

/// Exact discretisation of x' = [[0, 1], [−c, −b]] x + [0, a] u over `dt` for an input that is
/// a cubic in σ = τ/dt over the period: x(dt) = Φ x(0) + Σⱼ Γⱼ pⱼ for u = Σⱼ pⱼ σʲ.
fn discretise(a: f64, b: f64, c: f64, dt: f64) -> (Matrix2<f64>, [Vector2<f64>; 4]) {
    // The input as a chain of integrators w0' = w1/dt, w1' = w2/dt, w2' = w3/dt, u = w0: from
    // w = e3, e2, e1, e0 the input is σ³/6, σ²/2, σ, 1, and exp(M dt)'s columns for them are
    // the responses.
    let mut m = Matrix6::zeros();
    m[(0, 1)] = 1.0;
    m[(1, 0)] = -c;
    m[(1, 1)] = -b;
    m[(1, 2)] = a;
    m[(2, 3)] = 1.0 / dt;
    m[(3, 4)] = 1.0 / dt;
    m[(4, 5)] = 1.0 / dt;
    let e = (m * dt).exp();
    let column = |j: usize| Vector2::new(e[(0, j)], e[(1, j)]);
    (
        Matrix2::new(e[(0, 0)], e[(0, 1)], e[(1, 0)], e[(1, 1)]),
        [column(2), column(3), column(4) * 2.0, column(5) * 6.0],
    )
}

/// The model's angle for `input` (torque held over each period ending at its sample), from
/// rest at 0: `out[k]` is the angle at the end of period `k`.
pub fn simulate(a: f64, b: f64, c: f64, input: &[f64], dt: f64, out: &mut Vec<f64>) {
    let (phi, gamma) = discretise(a, b, c, dt);
    out.clear();
    let mut x = Vector2::zeros();
    for &u in input {
        x = phi * x + gamma[0] * u;
        out.push(x[0]);
    }
}

/// The input over the period ending at each sample, as the coefficients of a cubic in σ
/// (see [`discretise`]); a window's first sample has none (its state is free).
fn input_polynomials(input: &[f64], windows: &[(usize, usize)], hold: InputHold) -> Vec<[f64; 4]> {
    let mut coefficients = vec![[0.0; 4]; input.len()];
    for &(s, e) in windows {
        let u = &input[s..e];
        // Catmull–Rom slopes (per period), one-sided at the window's ends.
        let slope = |k: usize| match k {
            0 => u[1] - u[0],
            k if k + 1 == u.len() => u[k] - u[k - 1],
            k => (u[k + 1] - u[k - 1]) / 2.0,
        };
        for k in 1..u.len() {
            coefficients[s + k] = match hold {
                InputHold::Zoh => [u[k], 0.0, 0.0, 0.0],
                InputHold::Cubic => {
                    let (u0, u1, m0, m1) = (u[k - 1], u[k], slope(k - 1), slope(k));
                    [
                        u0,
                        m0,
                        3.0 * (u1 - u0) - 2.0 * m0 - m1,
                        2.0 * (u0 - u1) + m0 + m1,
                    ]
                }
            };
        }
    }
    coefficients
}

/// A record prepared for fitting: the output, the input's polynomials and the windows (each
/// with its own free initial state at its first sample).
struct Prepared<'a> {
    output: &'a [f64],
    polynomials: Vec<[f64; 4]>,
    windows: Vec<(usize, usize)>,
    dt: f64,
}

/// For (b, c), the best linear part of the model over the record's windows: a (the gain) and
/// a·offset (a constant torque offset: the holding torque measured a little off) shared by all
/// windows, and each window's own initial angle and velocity (free responses). With one window
/// this is the plain output-error model started from an unknown state; with short windows it
/// is multiple shooting, which keeps a fit bounded for a joint with no restoring force (a free
/// or unstable M), whose simulation over a whole record would drift away. `fixed_a` fixes a.
/// Returns (a, a·offset, the model's output, the squared residual); samples outside every
/// window are not fitted (the model's output there is the measurement).
///
/// The projections are orthogonal (Gram–Schmidt, each twice), never through normal
/// equations: where the joint is unstable (C < 0) a window's responses to the input, to the
/// offset and to its initial angle grow alike and are nearly parallel, and ⟨u, v⟩ −
/// ⟨u, F⟩ (FᵀF)⁻¹ ⟨F, v⟩ lost so many digits to cancellation that the residual's rounding
/// noise swamped the search's finite-difference Jacobian: on the datasheet elbow
/// (C ≈ −38 /s²) Levenberg–Marquardt crawled and ran out of iterations at B 3× the truth,
/// its cost still 60 % above the minimum's.
fn solve(b: f64, c: f64, record: &Prepared<'_>, fixed_a: Option<f64>) -> (f64, f64, Vec<f64>, f64) {
    let (phi, gamma) = discretise(1.0, b, c, record.dt);
    let output = record.output;
    // Over all windows, each off its own free responses: the responses to the input (r0) and
    // to a unit offset (r1), and the output.
    let total: usize = record.windows.iter().map(|(s, e)| e - s).sum();
    let mut p0 = Vec::with_capacity(total);
    let mut p1 = Vec::with_capacity(total);
    let mut py = Vec::with_capacity(total);
    for &(s, e) in &record.windows {
        let n = e - s;
        let mut r = [
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        ];
        let mut x = [
            Vector2::zeros(),
            Vector2::zeros(),
            Vector2::new(1.0, 0.0),
            Vector2::new(0.0, 1.0),
        ];
        for k in s..e {
            if k > s {
                let p = &record.polynomials[k];
                x[0] = phi * x[0]
                    + gamma[0] * p[0]
                    + gamma[1] * p[1]
                    + gamma[2] * p[2]
                    + gamma[3] * p[3];
                x[1] = phi * x[1] + gamma[0];
                x[2] = phi * x[2];
                x[3] = phi * x[3];
            }
            for (r, x) in r.iter_mut().zip(&x) {
                r.push(x[0]);
            }
        }
        let [r0, r1, f1, f2] = r;
        let mut free = Vec::with_capacity(2);
        extend_basis(&mut free, f1);
        extend_basis(&mut free, f2);
        for (mut v, out) in [
            (r0, &mut p0),
            (r1, &mut p1),
            (output[s..e].to_vec(), &mut py),
        ] {
            project_off(&mut v, &free);
            out.extend_from_slice(&v);
        }
    }
    // The shared linear part, by least squares on the projected columns (a QR of them).
    let (a, ad) = match fixed_a {
        Some(a) => {
            let target: Vec<f64> = py.iter().zip(&p0).map(|(y, r0)| y - a * r0).collect();
            let n1 = dot(&p1, &p1);
            (
                a,
                if n1 > 0.0 {
                    dot(&p1, &target) / n1
                } else {
                    0.0
                },
            )
        }
        None => {
            let mut basis = Vec::with_capacity(2);
            let r11 = extend_basis(&mut basis, p0.clone());
            // The offset's column less its part along the input's: r12 that part, r22 the rest.
            let r12 = basis.first().map_or(0.0, |q| dot(q, &p1));
            let r22 = extend_basis(&mut basis, p1.clone());
            let mut rest = py.clone();
            let mut z = [0.0; 2];
            for (z, q) in z.iter_mut().zip(&basis) {
                *z = dot(q, &rest);
                axpy(-*z, q, &mut rest);
            }
            match (r11, r22) {
                (Some(r11), Some(r22)) => {
                    let ad = z[1] / r22;
                    ((z[0] - r12 * ad) / r11, ad)
                }
                (Some(r11), None) => (z[0] / r11, 0.0),
                (None, Some(r22)) => (0.0, z[0] / r22),
                (None, None) => (0.0, 0.0),
            }
        }
    };
    // The residual y − model within the windows: the output less the forced response, off
    // the free responses.
    let mut model = output.to_vec();
    let mut ssr = 0.0;
    let mut k = 0;
    for &(s, e) in &record.windows {
        for (m, y) in model[s..e].iter_mut().zip(&output[s..e]) {
            let residual = py[k] - a * p0[k] - ad * p1[k];
            ssr += residual * residual;
            *m = y - residual;
            k += 1;
        }
    }
    (a, ad, model, ssr)
}

fn dot(u: &[f64], v: &[f64]) -> f64 {
    u.iter().zip(v).map(|(a, b)| a * b).sum()
}

/// v += α u.
fn axpy(alpha: f64, u: &[f64], v: &mut [f64]) {
    for (v, u) in v.iter_mut().zip(u) {
        *v += alpha * u;
    }
}

/// `v` less its part in the span of the orthonormal `basis` (modified Gram–Schmidt, twice: one
/// pass can leave a part of order ε‖v‖ / ‖P v‖ behind where `v` lies almost in the span).
fn project_off(v: &mut [f64], basis: &[Vec<f64>]) {
    for _ in 0..2 {
        for q in basis {
            let d = dot(q, v);
            axpy(-d, q, v);
        }
    }
}

/// Adds `v`, made orthogonal to the orthonormal `basis` and normalised, to it and returns its
/// norm after the projection; `None` (nothing added) where nothing of `v` is left beyond
/// rounding.
fn extend_basis(basis: &mut Vec<Vec<f64>>, mut v: Vec<f64>) -> Option<f64> {
    let before = dot(&v, &v).sqrt();
    project_off(&mut v, basis);
    let norm = dot(&v, &v).sqrt();
    if !(norm > 1e-12 * before && norm > f64::MIN_POSITIVE) {
        return None;
    }
    v.iter_mut().for_each(|x| *x /= norm);
    basis.push(v);
    Some(norm)
}

/// Fits M(s) = A/(s² + B s + C) to `input` (torque held over each period) and `output` (angle
/// relative to the start) sampled every `dt` seconds; see the [module documentation](self).
/// Besides A, B and C the fit estimates a constant torque offset and each window's initial
/// angle and velocity: `window` samples per window (multiple shooting), or `None` for the
/// whole record as one.
pub fn fit_second_order(
    input: &[f64],
    output: &[f64],
    dt: f64,
    window: Option<usize>,
) -> Result<SecondOrderFit, FitError> {
    let n = output.len();
    let w = window.unwrap_or(n).clamp(MIN_SAMPLES.min(n), n.max(1));
    let windows: Vec<(usize, usize)> = (0..n).step_by(w).map(|s| (s, (s + w).min(n))).collect();
    fit_windows(input, output, dt, &windows, InputHold::Zoh)
}

/// [`fit_second_order`] over given `windows` (each `(first, end)` sample, with its own free
/// initial state at its first sample; windows shorter than 10 samples are left out) and the
/// input between samples as `hold` says. A closed-loop record is cut where its position goal
/// steps: within a window the goal is constant and the servo's torque smooth.
pub fn fit_windows(
    input: &[f64],
    output: &[f64],
    dt: f64,
    windows: &[(usize, usize)],
    hold: InputHold,
) -> Result<SecondOrderFit, FitError> {
    if input.len() != output.len() {
        return Err(FitError::Lengths {
            input: input.len(),
            output: output.len(),
        });
    }
    if output.len() < MIN_SAMPLES {
        return Err(FitError::TooShort {
            samples: output.len(),
            min: MIN_SAMPLES,
        });
    }
    if let Some(index) = input.iter().chain(output).position(|x| !x.is_finite()) {
        return Err(FitError::NotFinite {
            index: index % output.len(),
        });
    }
    let (lo, hi) = output
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &y| {
            (l.min(y), h.max(y))
        });
    if hi - lo <= 1e-9 {
        return Err(FitError::NoMotion { range_rad: hi - lo });
    }
    let windows = usable_windows(windows, output.len());
    let n: usize = windows.iter().map(|(s, e)| e - s).sum();
    if n < MIN_SAMPLES {
        return Err(FitError::TooShort {
            samples: n,
            min: MIN_SAMPLES,
        });
    }
    let record = Prepared {
        output,
        polynomials: input_polynomials(input, &windows, hold),
        windows,
        dt,
    };
    // The search runs over (ln b, c): the damping is positive, the stiffness may be negative
    // (gravity pulling a joint away from an upright pose, which a closed-loop record can show).
    let cost = |p: [f64; 2]| solve(p[0].exp(), p[1], &record, None).3;
    let residual = |p: [f64; 2]| -> Vec<f64> {
        let (_, _, model, _) = solve(p[0].exp(), p[1], &record, None);
        model.iter().zip(output).map(|(m, y)| m - y).collect()
    };

    // The grid: B from 0.01 to 1000 /s (16 points, logarithmic), C 0 and ±0.001 to ±10⁴ /s²
    // (10 points each way, logarithmic); Levenberg–Marquardt does the rest.
    let stiffnesses: Vec<f64> = std::iter::once(0.0)
        .chain((0..10).flat_map(|j| {
            let c = 10f64.powf(-3.0 + j as f64 * 7.0 / 9.0);
            [c, -c]
        }))
        .collect();
    let mut best = ([0.0; 2], f64::INFINITY);
    for i in 0..16 {
        for &c in &stiffnesses {
            let p = [(0.01f64).ln() + i as f64 / 15.0 * (1e5f64).ln(), c];
            let s = cost(p);
            if s < best.1 {
                best = (p, s);
            }
        }
    }

    // Levenberg–Marquardt on (ln b, c), the linear part projected out. A step is taken only
    // within a decade beyond the grid (B 10⁻³ to 10⁴ /s, |C| up to 10⁵ /s²), shorter steps
    // tried otherwise (the matrix exponential of B = 10⁴⁴ /s does not finish).
    let inside = |q: [f64; 2]| (1e-3f64.ln()..=1e4f64.ln()).contains(&q[0]) && q[1].abs() <= 1e5;
    let (mut p, mut ssr) = best;
    let mut lambda = 1e-2;
    for _ in 0..60 {
        let r = residual(p);
        let columns: Vec<Vec<f64>> = (0..2)
            .map(|k| {
                let h = if k == 0 {
                    1e-6
                } else {
                    1e-6 * p[1].abs().max(1e-3)
                };
                let mut q = p;
                q[k] += h;
                residual(q)
                    .iter()
                    .zip(&r)
                    .map(|(a, b)| (a - b) / h)
                    .collect()
            })
            .collect();
        let jtj = Matrix2::new(
            dot(&columns[0], &columns[0]),
            dot(&columns[0], &columns[1]),
            dot(&columns[1], &columns[0]),
            dot(&columns[1], &columns[1]),
        );
        let jtr = Vector2::new(dot(&columns[0], &r), dot(&columns[1], &r));
        let mut improved = false;
        for _ in 0..20 {
            let damped = jtj + Matrix2::from_diagonal(&jtj.diagonal()) * lambda;
            let Some(mut step) = damped.try_inverse().map(|m| -(m * jtr)) else {
                lambda *= 10.0;
                continue;
            };
            // At most a factor e in B a step: where the cost hardly depends on B the
            // Gauss–Newton step is far too long (from B = 0.01 /s it asked for 10¹² /s).
            if step[0].abs() > 1.0 {
                step /= step[0].abs();
            }
            let q = [p[0] + step[0], p[1] + step[1]];
            if !inside(q) {
                lambda *= 4.0;
                continue;
            }
            let s = cost(q);
            if s < ssr {
                let gain = (ssr - s) / ssr.max(f64::MIN_POSITIVE);
                p = q;
                ssr = s;
                lambda = (lambda / 3.0).max(1e-12);
                improved = gain > 1e-12;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }

    let (b, c) = (p[0].exp(), p[1]);
    let (a, _, simulated, ssr) = solve(b, c, &record, None);

    // Standard errors of (a, b, c) from the Jacobian of the output with the linear nuisance
    // (offset, initial states) re-fitted at each point (the variable-projection Jacobian).
    let params = [a, b, c];
    let jac: Vec<Vec<f64>> = (0..3)
        .map(|k| {
            let h = 1e-6 * params[k].abs().max(1e-9);
            let mut q = params;
            q[k] += h;
            let (_, _, model, _) = solve(q[1], q[2], &record, Some(q[0]));
            model
                .iter()
                .zip(&simulated)
                .map(|(s, y)| (s - y) / h)
                .collect()
        })
        .collect();
    let jtj = Matrix3::from_fn(|r, k| dot(&jac[r], &jac[k]));
    let free = 2 + 2 * record.windows.len();
    let sigma2 = ssr / (n.saturating_sub(3 + free).max(1)) as f64;
    let se = jtj
        .try_inverse()
        .map(|cov: Matrix3<f64>| [0usize, 1, 2].map(|k| (cov[(k, k)] * sigma2).max(0.0).sqrt()))
        .unwrap_or([f64::INFINITY; 3]);
    let mean = output.iter().sum::<f64>() / output.len() as f64;
    let spread = output
        .iter()
        .map(|y| (y - mean).powi(2))
        .sum::<f64>()
        .sqrt();
    let fit_percent = 100.0 * (1.0 - ssr.sqrt() / spread);
    Ok(SecondOrderFit {
        a,
        b,
        c,
        a_se: se[0],
        b_se: se[1],
        c_se: se[2],
        fit_percent,
        simulated,
    })
}

/// A deterministic excitation: random torque steps of ±`amplitude` held 0.2–0.5 s, plus a
/// multisine of a third of it at 0.3, 0.9 and 2.1 Hz, `samples` long at `dt`. Persistently
/// exciting for a second-order model: the steps fill the low frequencies, the sines the middle.
pub fn excitation(amplitude: f64, samples: usize, dt: f64, seed: u64) -> Vec<f64> {
    let tau = std::f64::consts::TAU;
    random_steps(amplitude, samples, dt, seed)
        .into_iter()
        .enumerate()
        .map(|(k, level)| {
            let t = k as f64 * dt;
            let sines =
                (tau * 0.3 * t).sin() + (tau * 0.9 * t + 1.0).sin() + (tau * 2.1 * t + 2.0).sin();
            level + amplitude / 3.0 * sines / 3.0
        })
        .collect()
}

/// Random steps of ±`amplitude` held 0.2–0.5 s, `samples` long at `dt` (seeded): the
/// closed-loop excitation, whose position goal is constant between steps.
pub fn random_steps(amplitude: f64, samples: usize, dt: f64, seed: u64) -> Vec<f64> {
    let mut state = seed
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407)
        | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = Vec::with_capacity(samples);
    let mut level = amplitude;
    let mut left = 0usize;
    for _ in 0..samples {
        if left == 0 {
            level = if next() < 0.5 { -amplitude } else { amplitude };
            left = ((0.2 + 0.3 * next()) / dt).round().max(1.0) as usize;
        }
        left -= 1;
        out.push(level);
    }
    out
}

/// The `windows` of a record of `samples` that a fit uses: cut at its end, those of at least
/// 10 samples (a shorter one is mostly its own free state).
fn usable_windows(windows: &[(usize, usize)], samples: usize) -> Vec<(usize, usize)> {
    windows
        .iter()
        .map(|&(s, e)| (s, e.min(samples)))
        .filter(|(s, e)| *e >= *s + 10)
        .collect()
}

/// The windows of a record driven by `goals`: from each sample whose period began with a new
/// goal (the step's transient, whose torque between samples is unknown, left to the window's
/// free initial state) to the next. (Starting each window two samples later, for a bus whose
/// readings lag a cycle, made the fit much less certain on the simulator: the transient right
/// after a step carries most of what the record says.)
fn windows_between_steps(goals: &[f64]) -> Vec<(usize, usize)> {
    let mut starts: Vec<usize> = std::iter::once(0)
        .chain((1..goals.len()).filter(|&k| goals[k] != goals[k - 1]))
        .collect();
    starts.push(goals.len());
    starts.windows(2).map(|w| (w[0], w[1])).collect()
}

/// How long a quantised window goes on after its reading has settled, s.
pub const SETTLED_TAIL_S: f64 = 0.1;

/// The `windows` of a closed-loop record whose input (the servo's measured torque) is read in
/// steps of `quantum` (N·m; 0: exact, the windows as they are), each ended [`SETTLED_TAIL_S`]
/// after its reading has settled within one step of where it stays (at least 10 samples
/// kept).
///
/// After a step the servo holds the joint with a torque below a step or two of the reading,
/// which then stays on one level, or flickers between two, for the rest of the hold. What the
/// reading leaves out there is no noise that averages away: it is a persistent error of up to
/// half a step, which the model integrates twice into its angle. On a joint with little
/// restoring force, over a hold of a few hundred milliseconds, that is several encoder steps,
/// and the fit bent A and B to explain them: the datasheet wrist (l_arm_joint5, 8 s) through
/// the emulated Dynamixel bus, Present Current counting 2.69 mA (4.8 mN·m), came out A 112 and
/// B 15.5 where the simulator's exact torques gave 198 and 9.3 (truth 193, 9.6); the
/// simulator's own record with its torques rounded to that step gave A 120 and B 15.0, and
/// even to a quarter of it A 113. The transient, where the torque is many steps and the
/// reading follows it, is what the record can say; ended a tenth of a second after the
/// reading settles, the wrist through the bus gives A 200 ± 11, B 9.2 ± 0.7 (simulator 206,
/// 8.7), the shoulder (l_arm_joint2) A 33.6 ± 1.1 (33.7).
pub fn settled_windows(
    input: &[f64],
    windows: &[(usize, usize)],
    quantum: f64,
    dt: f64,
) -> Vec<(usize, usize)> {
    if quantum.is_nan() || quantum <= 0.0 {
        return windows.to_vec();
    }
    let tail = (SETTLED_TAIL_S / dt).round() as usize;
    windows
        .iter()
        .map(|&(s, e)| {
            let e = e.min(input.len());
            if e <= s {
                return (s, e);
            }
            let last = input[e - 1];
            // The first sample from which the reading stays within one step of its last value
            // (a little slack for the rounding of step multiples).
            let mut settled = e;
            while settled > s && (input[settled - 1] - last).abs() <= quantum * (1.0 + 1e-6) {
                settled -= 1;
            }
            (s, e.min((settled + tail).max(s + 10)))
        })
        .collect()
}

// ---------------------------------------------------------------- the model file

/// A joint model file: what `servoscore identify` writes and `servoscore tune --model` reads.
///
/// ```toml
/// rig = "sim"
/// date = "2026-12-14T03:00:00Z"
/// not_identified = []
///
/// [[joints]]                 # one per joint: the SDK's JointModel
/// joint = "l_arm_joint1"
/// a = 0.112                  # M(s) = a / (s² + b s + c), torque (N·m) → angle (rad)
/// b = 1.985
/// c = 1.308
/// servo_model = "XM540-W270"
/// [joints.motor]             # kt N·m/A, kv V·s/rad, resistance Ω, inductance H, gear_ratio
/// [joints.limits]            # supply_voltage V, pwm_limit, current_limit A
///
/// [[fit]]                    # how each joint was identified: standard errors, fit %, …
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// The rig it was identified on.
    pub rig: String,
    /// When, RFC 3339 UTC.
    pub date: String,
    /// Joints that could not be identified, with the reason.
    #[serde(default)]
    pub not_identified: Vec<String>,
    pub joints: Vec<JointModel>,
    #[serde(default)]
    pub fit: Vec<FitRecord>,
}

/// How one joint's model was fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitRecord {
    pub joint: String,
    pub a_se: f64,
    pub b_se: f64,
    pub c_se: f64,
    /// Normalised root-mean-square fit, %.
    pub fit_percent: f64,
    pub samples: usize,
    pub dt_s: f64,
    pub amplitude_nm: f64,
    pub excitation: String,
}

impl ModelFile {
    /// The file's text (TOML), with a header saying what it is.
    pub fn to_toml_string(&self) -> String {
        let body = crate::files::toml_for_people(self).unwrap_or_default();
        format!(
            "# servoscore joint model: M(s) = a / (s² + b s + c) per joint, from torque (N·m) to angle (rad)\n# written by `servoscore identify`; read by `servoscore tune --model`\n\n{body}"
        )
    }

    /// Reads a model file; an error is a diagnostic with the place in the file it is about.
    pub fn parse(source: &SourceFile) -> Result<ModelFile, Diagnostic> {
        let text = source.text();
        let file: ModelFile = toml::from_str(text).map_err(|e| {
            crate::files::toml_diagnostic(
                &e,
                "model file",
                "a model file has rig, date and [[joints]] tables with joint, a, b, c (and optional motor, limits, servo_model); `servoscore identify` writes one",
            )
        })?;
        if file.joints.is_empty() {
            return Err(
                Diagnostic::error(0..0, "model file: no [[joints]]").with_help(
                    "a model file lists each joint as a [[joints]] table with joint, a, b, c",
                ),
            );
        }
        let place = |joint: &str| crate::files::quoted_span(text, joint);
        // The line `field = …` in the joint's tables (from its name to the next [[joints]]),
        // or the joint's name where the field is not written there.
        let field = |joint: &str, name: &str| {
            let at = place(joint);
            let region_end = text[at.end..].find("[[").map_or(text.len(), |k| at.end + k);
            let mut offset = at.end;
            for line in text[at.end..region_end].split_inclusive('\n') {
                let trimmed = line.trim_start();
                let key = trimmed.split(['=', ' ', '\t']).next().unwrap_or("");
                if key == name && trimmed[key.len()..].trim_start().starts_with('=') {
                    let start = offset + (line.len() - trimmed.len());
                    return start..start + line.trim_end().len() - (line.len() - trimmed.len());
                }
                offset += line.len();
            }
            at
        };
        let mut seen = std::collections::HashSet::new();
        for j in &file.joints {
            if !seen.insert(j.joint.as_str()) {
                return Err(Diagnostic::error(
                    place(&j.joint),
                    format!("joint '{}' is listed twice", j.joint),
                )
                .with_help("keep one [[joints]] table per joint"));
            }
            let bad = |name: &str, what: String| {
                Err(Diagnostic::error(field(&j.joint, name), format!("joint '{}': {what}", j.joint))
                    .with_help("M(s) = a / (s² + b s + c) needs a > 0 (the inverse inertia) and b ≥ 0 (damping), and c (the stiffness; negative where gravity pulls the joint away) finite; identify the joint again"))
            };
            for (name, value) in [("a", j.a), ("b", j.b), ("c", j.c)] {
                if !value.is_finite() {
                    return bad(name, format!("{name} = {value} is not a number"));
                }
            }
            if j.a <= 0.0 {
                return bad("a", format!("a = {} is not positive", j.a));
            }
            if j.b < 0.0 {
                return bad("b", format!("b = {} must not be negative", j.b));
            }
            let positive = |name: &str, value: f64, what: &str| {
                if value.is_finite() && value > 0.0 {
                    Ok(())
                } else {
                    Err(Diagnostic::error(
                        field(&j.joint, name),
                        format!(
                            "joint '{}': {name} = {value} must be a positive number",
                            j.joint
                        ),
                    )
                    .with_help(what.to_string()))
                }
            };
            if let Some(m) = &j.motor {
                let help = "[joints.motor] holds the motor at the output: kt N·m/A, kv V·s/rad, resistance Ω, inductance H, gear_ratio (optional)";
                for (name, value) in [
                    ("kt", m.kt),
                    ("kv", m.kv),
                    ("resistance", m.resistance),
                    ("inductance", m.inductance),
                ] {
                    positive(name, value, help)?;
                }
                if let Some(ratio) = m.gear_ratio {
                    positive("gear_ratio", ratio, help)?;
                }
            }
            if let Some(l) = &j.limits {
                let help = "[joints.limits] holds supply_voltage V, pwm_limit (885 on a Dynamixel X) and current_limit A";
                for (name, value) in [
                    ("supply_voltage", l.supply_voltage),
                    ("pwm_limit", l.pwm_limit),
                    ("current_limit", l.current_limit),
                ] {
                    positive(name, value, help)?;
                }
            }
            if let Some(n) = j.counts_per_rad {
                positive(
                    "counts_per_rad",
                    n,
                    "encoder counts per radian of the controller's error (Dynamixel X: 4096/2π ≈ 651.9), or leave it out for radians",
                )?;
            }
            if let Some(t) = j.controller_period_s {
                positive(
                    "controller_period_s",
                    t,
                    "the time unit of the controller's I and D gains in seconds (Dynamixel X: 0.001), or leave it out for 1 s",
                )?;
            }
        }
        Ok(file)
    }

    /// The joints' models, as a tuner takes them.
    pub fn model(&self) -> IdentifiedModel {
        IdentifiedModel {
            joints: self.joints.clone(),
        }
    }
}

// ---------------------------------------------------------------- on the rig

/// Settings of [`identify`].
#[derive(Debug, Clone)]
pub struct IdentifyOptions<'a> {
    /// The joints to identify, by name; empty: all.
    pub joints: Vec<String>,
    /// Gains for the joints that hold still (default: the rig's tuner's).
    pub gains: Option<Gains>,
    /// Overrides the simulator's seed.
    pub seed: Option<u64>,
    /// How long each joint is excited, s.
    pub seconds: f64,
    /// The torque steps' size, as a fraction of the joint's effort limit.
    pub amplitude_fraction: f64,
    /// How far from where it started a joint may move before its excitation is stopped, rad.
    pub safe_band_rad: f64,
    /// Set (by Ctrl-C) to stop safely.
    pub interrupt: Option<&'a AtomicBool>,
    /// Excite with torque goals where the hardware takes them (open loop, the input known
    /// exactly) instead of position steps (closed loop, the servo's measured torque the
    /// input). Off by default: on the datasheet arm a shoulder driven open loop is held only
    /// by gravity and the other joints' servos, which give with it, and its fit came out 7 %
    /// off in A and C with no damping at all; closed loop its own servo holds it and the fit
    /// is within 5 %.
    pub open_loop: bool,
}

impl Default for IdentifyOptions<'_> {
    fn default() -> Self {
        IdentifyOptions {
            joints: Vec::new(),
            gains: None,
            seed: None,
            seconds: 30.0,
            amplitude_fraction: 0.08,
            safe_band_rad: 0.1,
            interrupt: None,
            open_loop: false,
        }
    }
}

/// One joint identified on the rig.
#[derive(Debug, Clone)]
pub struct IdentifiedJoint {
    pub joint: String,
    /// The arm's pose about which it was excited (every joint's angle goal, rad): the model
    /// is the joint's mechanics linearised there.
    pub pose: Vec<f64>,
    /// How it was excited (open loop with torque goals, or closed loop).
    pub excitation: String,
    pub fit: SecondOrderFit,
    /// The torque applied about the holding torque, N·m, per control period.
    pub input: Vec<f64>,
    /// The measured angle relative to its start, rad.
    pub output: Vec<f64>,
    /// The samples the fit used, as `(first, end)` windows each with its own free initial
    /// state (one window for the whole record in open loop).
    pub windows: Vec<(usize, usize)>,
    /// How the fit took the input between samples.
    pub hold: InputHold,
    pub dt: f64,
    pub amplitude_nm: f64,
}

/// The identification data of `joints` as CSV, so that a user can refit it elsewhere: one row
/// per joint and sample with the time since the record's start (s), the input torque (N·m,
/// about the holding torque), the measured angle from the start (rad), the fitted model's
/// angle, the fit window the sample belongs to (empty: not fitted; each window starts from
/// its own free state) and how the input is taken between samples (`zoh`: held over the
/// period that ends at the sample; `cubic`: the Catmull–Rom cubic through the samples).
pub fn data_csv(joints: &[IdentifiedJoint]) -> String {
    let mut out =
        String::from("joint,time_s,input_nm,output_rad,model_rad,window,input_between_samples\n");
    for j in joints {
        let hold = match j.hold {
            InputHold::Zoh => "zoh",
            InputHold::Cubic => "cubic",
        };
        let mut window = vec![None; j.output.len()];
        for (w, &(s, e)) in usable_windows(&j.windows, j.output.len())
            .iter()
            .enumerate()
        {
            for slot in window.iter_mut().take(e).skip(s) {
                *slot = Some(w);
            }
        }
        for (k, (u, y)) in j.input.iter().zip(&j.output).enumerate() {
            let model = j.fit.simulated.get(k).copied().unwrap_or(f64::NAN);
            let w = window[k].map_or(String::new(), |w| w.to_string());
            out.push_str(&format!(
                "{},{},{:e},{:e},{:e},{w},{hold}\n",
                j.joint,
                (k + 1) as f64 * j.dt,
                u,
                y,
                model
            ));
        }
    }
    out
}

/// What [`identify`] tells its progress callback as each joint finishes: the joint, or its name
/// and why it could not be identified.
pub type JointOutcome<'a> = Result<&'a IdentifiedJoint, (&'a str, &'a str)>;

/// What [`identify`] measured.
#[derive(Debug, Clone)]
pub struct IdentifyRun {
    pub joints: Vec<IdentifiedJoint>,
    /// Joints that could not be identified, with the reason.
    pub failed: Vec<(String, String)>,
    /// The model file's content.
    pub model: ModelFile,
}

/// Why identification did not happen.
#[derive(Debug, thiserror::Error)]
pub enum IdentifyError {
    #[error("{0}")]
    Setup(#[from] SetupError),
    #[error("no joint named '{joint}' (the arm's joints: {joints})")]
    UnknownJoint { joint: String, joints: String },
    #[error("{0}; no model was written")]
    Stopped(ExecError),
    #[error("no joint could be identified:\n  {}", .0.iter().map(|(j, why)| format!("{j}: {why}")).collect::<Vec<_>>().join("\n  "))]
    NoneIdentified(Vec<(String, String)>),
}

/// Identifies each joint of `rig` (see the [module documentation](self)): the arm holds its
/// rest pose; one joint at a time switches to torque goals, the torque that held it plus
/// [`excitation`] steps, while the others hold; its measured angle and the applied torque are
/// fitted. A joint that leaves [`IdentifyOptions::safe_band_rad`] of its start (no restoring
/// force: gravity, no spring) is taken back to position control at once and reported. `progress`
/// hears of each joint as it finishes.
pub fn identify(
    rig: &Rig,
    options: &IdentifyOptions<'_>,
    progress: &mut dyn FnMut(JointOutcome<'_>),
) -> Result<IdentifyRun, IdentifyError> {
    let mut setup = RigSetup::new(rig, options.gains.as_ref(), options.seed)?;
    let info = setup.hardware.describe();
    let arm = &setup.arm;
    let names: Vec<&str> = arm.joints.iter().map(|j| j.name.as_str()).collect();
    for j in &options.joints {
        if !names.contains(&j.as_str()) {
            return Err(IdentifyError::UnknownJoint {
                joint: j.clone(),
                joints: names.join(", "),
            });
        }
    }
    let chosen: Vec<usize> = (0..names.len())
        .filter(|&i| options.joints.is_empty() || options.joints.iter().any(|j| j == names[i]))
        .collect();
    let rest = arm.init_pose.clone();
    let safety = setup.safety(options.interrupt);
    let rate = setup.rate_hz;
    let dt = 1.0 / rate;
    let mut session = Session::open(
        &mut *setup.hardware,
        Some(&setup.gains),
        setup.clock,
        safety,
        rate,
        0.0,
    )
    .map_err(IdentifyError::Stopped)?;
    let hold_goals = |q: &[f64]| -> Vec<JointGoal> {
        q.iter()
            .map(|&position| JointGoal {
                position,
                ..JointGoal::default()
            })
            .collect()
    };
    let run_cycles = |session: &mut Session<'_, '_>, goals: &[JointGoal], n: usize| {
        for _ in 0..n {
            session.step_goals(goals)?;
        }
        Ok::<(), StopReason>(())
    };
    let stop = |session: Session<'_, '_>, reason: StopReason| {
        IdentifyError::Stopped(session.stop(reason, &arm.init_pose))
    };
    // Settle at the rest pose.
    if let Err(reason) = run_cycles(&mut session, &hold_goals(&rest), (1.5 * rate) as usize) {
        return Err(stop(session, reason));
    }
    let samples = (options.seconds * rate).round() as usize;
    let mut joints = Vec::new();
    let mut failed = Vec::new();
    // Moves the arm from `from` to `to` in joint space over 3 s (minimum jerk), then holds 1.5 s.
    let travel = |session: &mut Session<'_, '_>, from: &[f64], to: &[f64]| {
        let n = (3.0 * rate) as usize;
        for k in 1..=n {
            let x = crate::plan::trajectory::min_jerk(k as f64 / n as f64);
            let q: Vec<f64> = from.iter().zip(to).map(|(a, b)| a + (b - a) * x).collect();
            session.step_goals(&hold_goals(&q))?;
        }
        run_cycles(session, &hold_goals(to), (1.5 * rate) as usize)
    };
    for &i in &chosen {
        // The joint is excited away from its limits (the rest pose folds the arm against some
        // of them): at least the safe band and a margin inside each.
        let limits = &arm.joints[i];
        let margin = options.safe_band_rad + 0.05;
        let mut pose = rest.clone();
        if limits.upper - limits.lower > 2.0 * margin {
            pose[i] = rest[i].clamp(limits.lower + margin, limits.upper - margin);
        }
        if let Err(reason) = travel(&mut session, &rest, &pose) {
            return Err(stop(session, reason));
        }
        // The torque that holds the joint still, averaged over a quarter second.
        let mut holding = 0.0;
        let average = (0.25 * rate).max(1.0) as usize;
        for _ in 0..average {
            if let Err(reason) = session.step_goals(&hold_goals(&pose)) {
                return Err(stop(session, reason));
            }
            holding += session.states()[i].effort / average as f64;
        }
        let start = session.measured().map_or(pose[i], |q| q[i]);
        let amplitude = options.amplitude_fraction * arm.joints[i].effort;
        let torques = excitation(amplitude, samples, dt, 1000 + i as u64);
        let mut goals = hold_goals(&pose);
        let mut input = Vec::with_capacity(samples);
        let mut output = Vec::with_capacity(samples);
        // Open loop first, where the hardware takes torque goals: torque steps about the
        // holding torque, the input known exactly.
        let mut left_band = None;
        if options.open_loop && info.supports_effort {
            for (k, &u) in torques.iter().enumerate() {
                goals[i] = JointGoal {
                    position: pose[i],
                    effort: holding + u,
                    mode: GOAL_EFFORT,
                    ..JointGoal::default()
                };
                if let Err(reason) = session.step_goals(&goals) {
                    return Err(stop(session, reason));
                }
                let angle = session.measured().map_or(start, |q| q[i]);
                input.push(u);
                output.push(angle - start);
                if (angle - start).abs() > options.safe_band_rad {
                    left_band = Some((k, angle - start));
                    break;
                }
            }
        }
        // Closed loop otherwise, or when the joint ran away open-loop (no restoring force:
        // gravity, no spring): position steps, the servo's own torque (its measured effort)
        // the input, fitted in short windows.
        let mut excited = "open loop: torque steps ±amplitude held 0.2–0.5 s + multisine 0.3/0.9/2.1 Hz, about the holding torque";
        let mut windows = None;
        if left_band.is_some() || !(options.open_loop && info.supports_effort) {
            let back = session.measured().map_or(pose.clone(), <[f64]>::to_vec);
            if let Err(reason) = travel(&mut session, &back, &pose) {
                return Err(stop(session, reason));
            }
            let start_closed = session.measured().map_or(pose[i], |q| q[i]);
            let steps = random_steps(options.safe_band_rad / 2.0, samples, dt, 2000 + i as u64);
            input.clear();
            output.clear();
            goals = hold_goals(&pose);
            for &offset in &steps {
                goals[i].position = pose[i] + offset;
                if let Err(reason) = session.step_goals(&goals) {
                    return Err(stop(session, reason));
                }
                input.push(session.states()[i].effort);
                output.push(session.measured().map_or(start_closed, |q| q[i]) - start_closed);
            }
            let quantum = info.joints.get(i).map_or(0.0, |j| j.effort_resolution);
            excited = if quantum > 0.0 {
                "closed loop: position steps ±safe_band/2 held 0.2–0.5 s, the servo's measured torque as input (a cubic between samples), one window per step, ended 0.1 s after the torque reading settles within one step of its resolution"
            } else {
                "closed loop: position steps ±safe_band/2 held 0.2–0.5 s, the servo's measured torque as input (a cubic between samples), one window per step"
            };
            windows = Some(settled_windows(
                &input,
                &windows_between_steps(&steps),
                quantum,
                dt,
            ));
        }
        // Back to position control where it started, then to the rest pose.
        if let Err(reason) = run_cycles(&mut session, &hold_goals(&pose), (1.5 * rate) as usize)
            .and_then(|()| {
                let now = session.measured().map_or(pose.clone(), <[f64]>::to_vec);
                travel(&mut session, &now, &rest)
            })
        {
            return Err(stop(session, reason));
        }
        let name = names[i].to_string();
        if let Some((k, moved)) = left_band {
            log::info!(
                "{name}: open-loop torque excitation left the safe band ({moved:+.3} rad after {:.2} s); identified in closed loop",
                k as f64 * dt
            );
        }
        let (windows, hold) = match windows {
            Some(windows) => (windows, InputHold::Cubic),
            None => (vec![(0, output.len())], InputHold::Zoh),
        };
        let fitted = fit_windows(&input, &output, dt, &windows, hold);
        match fitted {
            Ok(fit) => {
                joints.push(IdentifiedJoint {
                    joint: name,
                    pose: pose.clone(),
                    fit,
                    excitation: excited.to_string(),
                    input,
                    output,
                    windows,
                    hold,
                    dt,
                    amplitude_nm: amplitude,
                });
                progress(Ok(joints.last().expect("just pushed")));
            }
            Err(e) => {
                let why = e.to_string();
                progress(Err((&name, &why)));
                failed.push((name, why));
            }
        }
    }
    session.finish();
    if joints.is_empty() {
        return Err(IdentifyError::NoneIdentified(failed));
    }
    // The motors the model file records: the servos' datasheets from the robot data, or the
    // study's identified motors where the hardware simulates those (`preset = "paper"`, the
    // simulator's setting; real servos are what their datasheet says).
    let hardware_config: toml::Table = rig
        .hardware
        .as_ref()
        .and_then(|h| toml::from_str(&h.config_toml).ok())
        .unwrap_or_default();
    let study_motors = hardware_config.get("preset").and_then(|p| p.as_str()) == Some("paper");
    let simulated = info.simulated;
    let motor_of = |i: usize| {
        let servo = crate::robot::servo::spec(&arm.joints[i].servo_model)?;
        let motor = if study_motors {
            servo.study_motor()?
        } else {
            servo.datasheet_motor()
        };
        Some((
            servoscore_plugin_sdk::MotorParams {
                kt: motor.kt,
                kv: motor.kv,
                resistance: motor.resistance,
                inductance: motor.inductance,
                gear_ratio: Some(motor.gear_ratio),
            },
            servo.datasheet_motor().kt,
        ))
    };
    let model = ModelFile {
        rig: rig.name.clone(),
        date: crate::files::utc_now(),
        joints: joints
            .iter()
            .map(|j| {
                let i = names
                    .iter()
                    .position(|n| *n == j.joint)
                    .expect("a chosen joint");
                let motor = motor_of(i);
                JointModel {
                    joint: j.joint.clone(),
                    a: j.fit.a,
                    b: j.fit.b,
                    c: j.fit.c,
                    motor: motor.map(|(motor, _)| motor),
                    limits: motor.map(|(_, datasheet_kt)| ActuatorLimits {
                        supply_voltage: crate::robot::servo::SUPPLY_V,
                        pwm_limit: crate::robot::servo::PWM_LIMIT,
                        current_limit: arm.joints[i].effort / datasheet_kt,
                    }),
                    servo_model: Some(arm.joints[i].servo_model.clone()),
                    counts_per_rad: info
                        .joints
                        .get(i)
                        .filter(|j| j.resolution_rad > 0.0)
                        .map(|j| 1.0 / j.resolution_rad),
                    // The sim, like the Dynamixel X firmware it models, runs its PID every 1 ms.
                    controller_period_s: simulated.then_some(0.001),
                }
            })
            .collect(),
        fit: joints
            .iter()
            .map(|j| FitRecord {
                joint: j.joint.clone(),
                a_se: j.fit.a_se,
                b_se: j.fit.b_se,
                c_se: j.fit.c_se,
                fit_percent: j.fit.fit_percent,
                samples: j.output.len(),
                dt_s: j.dt,
                amplitude_nm: j.amplitude_nm,
                excitation: j.excitation.clone(),
            })
            .collect(),
        not_identified: failed
            .iter()
            .map(|(j, why)| format!("{j}: {why}"))
            .collect(),
    };
    Ok(IdentifyRun {
        joints,
        failed,
        model,
    })
}
#[cfg(test)]
mod tests {
    use super::*;

    /// Angle records of a known model with encoder quantisation (4096 counts per turn) and one
    /// count of Gaussian-ish noise.
    fn record(a: f64, b: f64, c: f64, amplitude: f64, seconds: f64) -> (Vec<f64>, Vec<f64>, f64) {
        let dt = 0.01;
        let n = (seconds / dt) as usize;
        let input = excitation(amplitude, n, dt, 7);
        let mut clean = Vec::new();
        simulate(a, b, c, &input, dt, &mut clean);
        let count = std::f64::consts::TAU / 4096.0;
        let mut state = 12345u64;
        let noisy = clean
            .iter()
            .map(|y| {
                // Sum of uniforms: roughly Gaussian, one count standard deviation.
                let mut s = 0.0;
                for _ in 0..12 {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    s += (state >> 11) as f64 / (1u64 << 53) as f64;
                }
                ((y / count + (s - 6.0)).round()) * count
            })
            .collect();
        (input, noisy, dt)
    }

    #[test]
    fn the_study_s_joint_models_are_recovered_within_a_percent_through_encoder_noise() {
        for (a, b, c, amplitude) in [
            (0.112, 1.985, 1.308, 2.0),
            (0.264, 1.532, 0.897, 1.0),
            (0.137, 1.352, 0.805, 2.0),
        ] {
            let (input, output, dt) = record(a, b, c, amplitude, 20.0);
            let fit = fit_second_order(&input, &output, dt, None).unwrap();
            for (name, got, want, se) in [
                ("A", fit.a, a, fit.a_se),
                ("B", fit.b, b, fit.b_se),
                ("C", fit.c, c, fit.c_se),
            ] {
                let error = (got - want).abs() / want;
                assert!(
                    error < 0.01,
                    "{name}: {got} for {want} ({:.2} %)",
                    100.0 * error
                );
                // The standard error is honest: the truth lies within a few of them.
                assert!(
                    (got - want).abs() < 5.0 * se + 1e-12,
                    "{name}: {got} ± {se} vs {want}"
                );
            }
            assert!(fit.fit_percent > 95.0, "{}", fit.fit_percent);
        }
    }

    #[test]
    fn a_wrong_model_fits_worse_and_bad_records_are_refused() {
        let (input, output, dt) = record(0.112, 1.985, 1.308, 2.0, 20.0);
        let good = fit_second_order(&input, &output, dt, None).unwrap();
        // The same output against a different input does not fit.
        let other = excitation(2.0, input.len(), dt, 99);
        let bad = fit_second_order(&other, &output, dt, None).unwrap();
        assert!(
            bad.fit_percent < good.fit_percent - 30.0,
            "{} vs {}",
            bad.fit_percent,
            good.fit_percent
        );
        assert!(matches!(
            fit_second_order(&input[..10], &output[..10], dt, None),
            Err(FitError::TooShort { .. })
        ));
        assert!(matches!(
            fit_second_order(&input, &vec![0.0; input.len()], dt, None),
            Err(FitError::NoMotion { .. })
        ));
        let mut nan = output.clone();
        nan[5] = f64::NAN;
        assert!(matches!(
            fit_second_order(&input, &nan, dt, None),
            Err(FitError::NotFinite { index: 5 })
        ));
    }

    #[test]
    fn a_quantised_window_ends_a_tenth_of_a_second_after_its_reading_settles() {
        let q = 0.005;
        // A step's torque read in steps of q: a transient over 20 samples, then a hold that
        // flickers between 0 and one step; the next window's reading never settles.
        let mut input: Vec<f64> = (0..20).map(|k| ((40 - 2 * k) as f64) * q).collect();
        input.extend((0..80).map(|k| if k % 7 == 3 { q } else { 0.0 }));
        input.extend((0..30).map(|k| (k as f64) * q));
        let windows = [(0, 100), (100, 130)];
        let dt = 0.005;
        // The reading is within one step of its last value (0) from sample 20 on (sample 19
        // reads 2q): 0.1 s (20 samples) more. The second ends where it settles.
        assert_eq!(
            settled_windows(&input, &windows, q, dt),
            [(0, 40), (100, 130)]
        );
        // Exact readings leave the windows as they are; a window never shrinks below 10.
        assert_eq!(settled_windows(&input, &windows, 0.0, dt), windows);
        assert_eq!(settled_windows(&[0.0; 50], &[(0, 50)], q, dt), [(0, 20)]);
        assert_eq!(settled_windows(&[0.0; 50], &[(0, 50)], q, 0.05), [(0, 10)]);
    }

    #[test]
    fn the_discretisation_is_exact_for_a_step() {
        // a/(s² + b s + c), step of 1: y(∞) = a/c; with b² < 4c an underdamped closed form.
        let (a, b, c) = (2.0, 1.0, 4.0);
        let dt = 0.01;
        let mut y = Vec::new();
        simulate(a, b, c, &vec![1.0; 300], dt, &mut y);
        let wd = (c - b * b / 4.0).sqrt();
        for (k, y) in y.iter().enumerate() {
            let t = (k + 1) as f64 * dt;
            let exact = a / c
                * (1.0 - (-b / 2.0 * t).exp() * ((wd * t).cos() + b / (2.0 * wd) * (wd * t).sin()));
            assert!((y - exact).abs() < 1e-12, "t = {t}: {y} vs {exact}");
        }
    }
}

#[cfg(test)]
mod rig_tests {
    use super::*;
    use crate::rig::BUILTIN_RIG_TOML;
    use std::path::Path;

    fn rig(preset: &str) -> Rig {
        let text =
            BUILTIN_RIG_TOML.replace("preset = \"datasheet\"", &format!("preset = \"{preset}\""));
        Rig::parse(&SourceFile::new("rig.toml", text), Path::new(".")).unwrap()
    }

    #[test]
    fn the_paper_preset_s_joints_are_recovered_within_two_percent() {
        let options = IdentifyOptions {
            joints: vec!["l_arm_joint2".into(), "l_arm_joint4".into()],
            seconds: 12.0,
            open_loop: true,
            ..IdentifyOptions::default()
        };
        let mut heard = Vec::new();
        let run = identify(&rig("paper"), &options, &mut |r| heard.push(r.is_ok())).unwrap();
        assert_eq!(heard, [true, true]);
        for j in &run.joints {
            let i = if j.joint == "l_arm_joint2" { 1 } else { 3 };
            let servoscore_sim::Mechanics::Identified { a, b, c } =
                servoscore_sim::joint_params(servoscore_sim::Preset::Paper, i).mechanics
            else {
                unreachable!()
            };
            for (name, got, want) in [("A", j.fit.a, a), ("B", j.fit.b, b), ("C", j.fit.c, c)] {
                let error = (got - want).abs() / want;
                assert!(error < 0.02, "{} {name}: {got} for {want}", j.joint);
            }
            assert!(j.excitation.starts_with("open loop"), "{}", j.excitation);
        }
        // The data, as CSV a user can refit elsewhere: a header, one row per joint and sample,
        // the fit's window, and the numbers as recorded.
        let csv = data_csv(&run.joints);
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(
            rows[0],
            "joint,time_s,input_nm,output_rad,model_rad,window,input_between_samples"
        );
        let samples: usize = run.joints.iter().map(|j| j.input.len()).sum();
        assert_eq!(rows.len(), 1 + samples);
        let first: Vec<&str> = rows[1].split(',').collect();
        assert_eq!(first[0], "l_arm_joint2");
        assert_eq!(first[2].parse::<f64>().unwrap(), run.joints[0].input[0]);
        assert_eq!(first[3].parse::<f64>().unwrap(), run.joints[0].output[0]);
        assert_eq!((first[5], first[6]), ("0", "zoh"));
        // The model file: the motor and limits of the rig, and it reads back.
        let text = run.model.to_toml_string();
        let back = ModelFile::parse(&SourceFile::new("m.toml", text.clone())).unwrap();
        assert_eq!(back, run.model);
        let motor = back.joints[0].motor.unwrap();
        assert_eq!(motor.kv, 0.678);
        assert_eq!(back.joints[0].limits.unwrap().pwm_limit, 885.0);
        assert!(
            (back.joints[0].counts_per_rad.unwrap() - 4096.0 / std::f64::consts::TAU).abs() < 1e-9
        );
    }

    #[test]
    fn a_joint_with_no_restoring_force_is_identified_in_closed_loop_with_a_good_fit() {
        // Under the datasheet preset the wrist is a free inertia: open-loop torque steps run
        // away, so the closed-loop excitation takes over.
        let options = IdentifyOptions {
            joints: vec!["l_arm_joint7".into()],
            seconds: 10.0,
            ..IdentifyOptions::default()
        };
        let run = identify(&rig("datasheet"), &options, &mut |_| {}).unwrap();
        let j = &run.joints[0];
        assert!(j.excitation.starts_with("closed loop"), "{}", j.excitation);
        assert!(j.fit.fit_percent >= 90.0, "{}", j.fit.fit_percent);
        assert!(j.fit.a > 0.0);
    }

    /// The datasheet world (the arm as it is: link inertias and gravity from the robot model,
    /// the rotor's reflected inertia, viscous friction) identified at the rig's 200 Hz: every
    /// joint's A, B and C within 5 % of the simulator's own mechanics linearised about the pose
    /// it was excited at, and the printed standard errors cover the truth.
    #[test]
    fn the_datasheet_world_is_identified_within_five_percent_at_200_hz() {
        let run = identify(&rig("datasheet"), &IdentifyOptions::default(), &mut |_| {}).unwrap();
        assert_eq!(run.joints.len(), 7, "{:?}", run.failed);
        let sim = servoscore_sim::Sim::new(&servoscore_sim::SimConfig::default()).unwrap();
        let mut report = String::new();
        let mut worst: f64 = 0.0;
        let mut covered = 0;
        for (i, j) in run.joints.iter().enumerate() {
            let truth = sim.linearised_mechanics(i, &j.pose).unwrap();
            let fitted = [j.fit.a, j.fit.b, j.fit.c];
            let se = [j.fit.a_se, j.fit.b_se, j.fit.c_se];
            // A stiffness matters to the response only against the damping's own scale B²/4
            // (critical damping): a wrist's C of almost 0 is judged on that scale.
            let scale = [
                truth[0].abs(),
                truth[1].abs(),
                truth[2].abs().max(truth[1].powi(2) / 4.0),
            ];
            for k in 0..3 {
                let error = (fitted[k] - truth[k]).abs() / scale[k];
                // Within 5 %, or within 2.5 standard errors where the record's noise does not
                // resolve 5 % (a wrist's A and B: about ±3 % at 30 s).
                let resolved = (fitted[k] - truth[k]).abs() / (2.5 * se[k]).max(1e-300);
                worst = worst.max(error.min(0.05 * resolved));
                if (fitted[k] - truth[k]).abs() <= 3.0 * se[k] || error < 0.01 {
                    covered += 1;
                }
                report += &format!(
                    "{} {}: {:.4} ± {:.4} for {:.4} ({:+.2} %, {:.1} se)\n",
                    j.joint,
                    ["A", "B", "C"][k],
                    fitted[k],
                    se[k],
                    truth[k],
                    100.0 * (fitted[k] - truth[k]) / scale[k],
                    (fitted[k] - truth[k]).abs() / se[k]
                );
            }
        }
        eprintln!("{report}");
        assert!(worst < 0.05, "{report}");
        assert!(
            covered >= 15,
            "the standard errors cover the truth (within 3 se) on {covered} of 21\n{report}"
        );
        // What the model is for: PMM gains tuned on it play Mary within 10 % of the y error
        // norm of gains tuned on the true linearised mechanics (the same file, A, B, C
        // replaced by the simulator's own).
        let mut truth = run.model.clone();
        for (i, (joint, m)) in run.joints.iter().zip(truth.joints.iter_mut()).enumerate() {
            [m.a, m.b, m.c] = sim.linearised_mechanics(i, &joint.pose).unwrap();
        }
        let rig = rig("datasheet");
        let mary = SourceFile::new(
            "mary.score",
            include_str!("../../../scores/mary.score").to_string(),
        );
        let plain = crate::perform::PerformOptions {
            feedforward: Some(false),
            ..Default::default()
        };
        let moves = crate::studies::compare::largest_moves(&mary, &rig, &plain).unwrap();
        let y: Vec<f64> = [&run.model, &truth]
            .iter()
            .map(|model| {
                let gains = crate::studies::compare::gains_for(
                    crate::studies::compare::Control::Pmm,
                    &model.model(),
                    &moves,
                )
                .unwrap();
                let options = crate::perform::PerformOptions {
                    gains: Some(gains),
                    ..plain.clone()
                };
                crate::perform::perform(&mary, &rig, &options)
                    .unwrap()
                    .report
                    .error_norm_mm
                    .y
            })
            .collect();
        eprintln!(
            "Mary, PMM: y {:.3} (identified) against {:.3} (truth)",
            y[0], y[1]
        );
        assert!((y[0] - y[1]).abs() <= 0.1 * y[1], "{y:?}");
    }

    #[test]
    fn an_unknown_joint_is_named() {
        let options = IdentifyOptions {
            joints: vec!["l_arm_joint9".into()],
            ..IdentifyOptions::default()
        };
        let err = identify(&Rig::builtin(), &options, &mut |_| {}).unwrap_err();
        assert!(
            err.to_string().contains("no joint named 'l_arm_joint9'"),
            "{err}"
        );
        assert!(err.to_string().contains("l_arm_joint1"), "{err}");
    }

    #[test]
    fn model_files_with_missing_or_nonsense_values_are_clear_errors() {
        let good = "rig = \"sim\"\ndate = \"x\"\n\n[[joints]]\njoint = \"l_arm_joint1\"\na = 0.112\nb = 1.985\nc = 1.308\n";
        assert!(ModelFile::parse(&SourceFile::new("m.toml", good)).is_ok());
        for (text, expected) in [
            (good.replace("c = 1.308\n", ""), "missing field `c`"),
            (
                good.replace("a = 0.112", "a = -0.112"),
                "joint 'l_arm_joint1': a = -0.112 is not positive",
            ),
            (
                good.replace("b = 1.985", "b = nan"),
                "b = NaN is not a number",
            ),
            (good.replace("a = 0.112", "a = \"big\""), "invalid type"),
            (
                good.replace("[[joints]]", "[[joint]]"),
                "unknown field `joint`",
            ),
            (
                "rig = \"sim\"\ndate = \"x\"\njoints = []\n".to_string(),
                "no [[joints]]",
            ),
            (
                format!(
                    "{good}\n[[joints]]\njoint = \"l_arm_joint1\"\na = 1.0\nb = 1.0\nc = 1.0\n"
                ),
                "listed twice",
            ),
        ] {
            let source = SourceFile::new("m.toml", text.clone());
            let d = ModelFile::parse(&source).unwrap_err();
            let rendered = source.render(&d);
            assert!(rendered.contains(expected), "{text}\n→ {rendered}");
            assert!(rendered.contains("--> m.toml:"), "{rendered}");
        }
        // Each error points at its own field, not at the joint; a motor needs no gear ratio.
        let motor = format!(
            "{good}counts_per_rad = 651.9\ncontroller_period_s = 0.001\n[joints.motor]\nkt = 1.5\nkv = 1.4\nresistance = 9.3\ninductance = 0.0007\n"
        );
        assert!(ModelFile::parse(&SourceFile::new("m.toml", motor.clone())).is_ok());
        for (text, expected, line) in [
            (good.replace("a = 0.112", "a = -0.112"), "a = -0.112", 6),
            (good.replace("b = 1.985", "b = -2"), "b = -2", 7),
            (
                motor.replace("kt = 1.5", "kt = 0"),
                "kt = 0 must be a positive",
                12,
            ),
            (
                motor.replace("counts_per_rad = 651.9", "counts_per_rad = -1"),
                "counts_per_rad = -1 must be a positive",
                9,
            ),
            (
                motor.replace("controller_period_s = 0.001", "controller_period_s = 0"),
                "controller_period_s = 0 must be a positive",
                10,
            ),
        ] {
            let source = SourceFile::new("m.toml", text.clone());
            let rendered = source.render(&ModelFile::parse(&source).unwrap_err());
            assert!(rendered.contains(expected), "{text}\n→ {rendered}");
            assert!(
                rendered.contains(&format!("--> m.toml:{line}:1")),
                "{rendered}"
            );
        }
    }
}
