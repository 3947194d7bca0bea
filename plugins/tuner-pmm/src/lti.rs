//! Responses of rational transfer functions through the matrix exponential: step responses of
//! proper ones (sampled exactly: a zero-order hold of a constant input is exact for a step),
//! and the peak response to a smooth move (minimum jerk), improper ones included.

use crate::poly;
use nalgebra::{DMatrix, DVector};

/// A sampled step response.
#[derive(Debug, Clone)]
pub struct StepResponse {
    /// Sample times, s (the first is 0⁺: just after the step).
    pub t: Vec<f64>,
    /// Output samples.
    pub y: Vec<f64>,
}

impl StepResponse {
    /// The largest |y|.
    pub fn peak(&self) -> f64 {
        self.y.iter().fold(0.0f64, |m, v| m.max(v.abs()))
    }
}

/// The response of `num(s)/den(s)` (proper: deg num ≤ deg den; ascending coefficients) to a
/// step of size `size` at t = 0, from rest. The sampling adapts to the poles: a fine grid
/// (1/20 of the fastest pole's time scale) over the first 20 of those, then a grid of 2000
/// samples to 12 time constants of the slowest pole (at least to `horizon_min` s). Returns
/// `None` for an improper or unstable function.
pub fn step_response(
    num: &[f64],
    den: &[f64],
    size: f64,
    horizon_min: f64,
) -> Option<StepResponse> {
    let (num, den) = poly::cancel_s(num, den);
    let n = poly::degree(&den);
    if den.is_empty() || poly::degree(&num) > n || (num.len() > den.len()) {
        return None;
    }
    let lead = den[n];
    let direct = num.get(n).copied().unwrap_or(0.0) / lead;
    if n == 0 {
        return Some(StepResponse {
            t: vec![0.0],
            y: vec![direct * size],
        });
    }
    if !poly::hurwitz_stable(&den) {
        return None;
    }
    // Strictly proper part r = num − direct·den, monic den: controllable canonical form
    // x' = A x + B u, y = C x + direct·u.
    let mut a = DMatrix::zeros(n, n);
    for i in 0..n - 1 {
        a[(i, i + 1)] = 1.0;
    }
    for j in 0..n {
        a[(n - 1, j)] = -den[j] / lead;
    }
    let c = DVector::from_fn(n, |j, _| {
        (num.get(j).copied().unwrap_or(0.0) - direct * den[j]) / lead
    });
    let roots = poly::roots(&den);
    let fastest = roots.iter().fold(0.0f64, |m, r| m.max(r.norm()));
    let slowest = roots.iter().fold(f64::INFINITY, |m, r| m.min(-r.re));
    if !(fastest.is_finite() && slowest > 0.0) {
        return None;
    }
    let fine_dt = 0.05 / fastest;
    let fine_steps = 400;
    let end = (12.0 / slowest).max(horizon_min).min(1e6);
    let coarse_steps = 2000;
    let coarse_dt = ((end - fine_dt * fine_steps as f64) / coarse_steps as f64).max(fine_dt);
    let mut out = StepResponse {
        t: vec![0.0],
        y: vec![direct * size],
    };
    let c: Vec<f64> = c.iter().copied().collect();
    let mut x = vec![0.0; n];
    let mut next = vec![0.0; n];
    let mut t = 0.0;
    for (dt, steps) in [(fine_dt, fine_steps), (coarse_dt, coarse_steps)] {
        let (phi, gamma) = discretise(&a, n, dt);
        // Row-major copies: the loop below runs thousands of times per check.
        let phi: Vec<f64> = (0..n * n).map(|k| phi[(k / n, k % n)]).collect();
        let gamma: Vec<f64> = gamma.iter().map(|g| g * size).collect();
        for _ in 0..steps {
            for (i, v) in next.iter_mut().enumerate() {
                let row = &phi[i * n..(i + 1) * n];
                *v = gamma[i] + row.iter().zip(&x).map(|(p, x)| p * x).sum::<f64>();
            }
            std::mem::swap(&mut x, &mut next);
            t += dt;
            out.t.push(t);
            out.y
                .push(c.iter().zip(&x).map(|(c, x)| c * x).sum::<f64>() + direct * size);
        }
    }
    Some(out)
}

/// The largest |output| of `num(s)/den(s)` (ascending coefficients; at most two degrees
/// improper) driven from rest by a smooth input r(t) that moves during [0, `move_s`] and stays
/// constant after: `input(t)` gives r, ṙ and r̈ (continuous). The improper part
/// q(s) = q0 + q1 s + q2 s² acts on r, ṙ, r̈ directly; the strictly proper rest is integrated
/// through its exact zero-order-hold discretisation at the input's midpoints, finely over the
/// move and 20 of the fastest pole's time scales after it, then coarsely to 12 time constants
/// of the slowest pole (at least to `horizon_min` s). `None` when unstable or more than two
/// degrees improper.
pub fn smooth_input_peak(
    num: &[f64],
    den: &[f64],
    input: &dyn Fn(f64) -> [f64; 3],
    move_s: f64,
    horizon_min: f64,
) -> Option<f64> {
    let (num, den) = poly::cancel_s(num, den);
    let n = poly::degree(&den);
    if den.is_empty() || poly::degree(&num) > n + 2 || move_s.is_nan() || move_s <= 0.0 {
        return None;
    }
    let (q, rem) = poly::div_rem(&num, &den);
    let direct = |t: f64| {
        let r = input(t.min(move_s));
        let r = if t >= move_s { [r[0], 0.0, 0.0] } else { r };
        q.iter().zip(r).map(|(q, r)| q * r).sum::<f64>()
    };
    if n == 0 {
        // No dynamics: the peak of q(s) r over the move.
        let steps = 1000;
        return Some(
            (0..=steps)
                .map(|k| direct(move_s * k as f64 / steps as f64).abs())
                .fold(0.0, f64::max),
        );
    }
    if !poly::hurwitz_stable(&den) {
        return None;
    }
    let lead = den[n];
    let mut a = DMatrix::zeros(n, n);
    for i in 0..n - 1 {
        a[(i, i + 1)] = 1.0;
    }
    for j in 0..n {
        a[(n - 1, j)] = -den[j] / lead;
    }
    let c: Vec<f64> = (0..n)
        .map(|j| rem.get(j).copied().unwrap_or(0.0) / lead)
        .collect();
    let roots = poly::roots(&den);
    let fastest = roots.iter().fold(0.0f64, |m, r| m.max(r.norm()));
    let slowest = roots.iter().fold(f64::INFINITY, |m, r| m.min(-r.re));
    if !(fastest.is_finite() && slowest > 0.0) {
        return None;
    }
    let fine_dt = (move_s / 400.0).min(0.05 / fastest);
    let fine_end = move_s + 20.0 / fastest.max(1e-9) + 20.0 * fine_dt;
    let fine_steps = ((fine_end / fine_dt).ceil() as usize).min(200_000);
    let end = (12.0 / slowest).max(horizon_min).min(1e6);
    let coarse_steps = 2000;
    let coarse_dt = ((end - fine_dt * fine_steps as f64) / coarse_steps as f64).max(fine_dt);
    let mut x = vec![0.0; n];
    let mut next = vec![0.0; n];
    let mut t = 0.0;
    let mut peak = direct(0.0).abs();
    for (dt, steps) in [(fine_dt, fine_steps), (coarse_dt, coarse_steps)] {
        let (phi, gamma) = discretise(&a, n, dt);
        let phi: Vec<f64> = (0..n * n).map(|k| phi[(k / n, k % n)]).collect();
        for _ in 0..steps {
            let mid = t + dt / 2.0;
            let u = if mid >= move_s {
                input(move_s)[0]
            } else {
                input(mid)[0]
            };
            for (i, v) in next.iter_mut().enumerate() {
                let row = &phi[i * n..(i + 1) * n];
                *v = gamma[i] * u + row.iter().zip(&x).map(|(p, x)| p * x).sum::<f64>();
            }
            std::mem::swap(&mut x, &mut next);
            t += dt;
            let y = c.iter().zip(&x).map(|(c, x)| c * x).sum::<f64>() + direct(t);
            peak = peak.max(y.abs());
        }
    }
    Some(peak)
}

/// r, ṙ, r̈ of a minimum-jerk move from 0 to `size` in `duration` s (10τ³ − 15τ⁴ + 6τ⁵).
pub fn min_jerk(size: f64, duration: f64, t: f64) -> [f64; 3] {
    let tau = (t / duration).clamp(0.0, 1.0);
    [
        size * tau.powi(3) * (10.0 - 15.0 * tau + 6.0 * tau * tau),
        size * 30.0 * tau * tau * (1.0 - tau).powi(2) / duration,
        size * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (duration * duration),
    ]
}

/// Φ = e^{A dt}, Γ = ∫₀^dt e^{Aτ} dτ · B for B = e_n (the last state), through the
/// exponential of the augmented matrix [[A, B], [0, 0]]·dt.
fn discretise(a: &DMatrix<f64>, n: usize, dt: f64) -> (DMatrix<f64>, DVector<f64>) {
    let mut m = DMatrix::zeros(n + 1, n + 1);
    m.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    m[(n - 1, n)] = dt;
    let e = m.exp();
    let phi = e.view((0, 0), (n, n)).into_owned();
    let gamma = e.view((0, n), (n, 1)).column(0).into_owned();
    (phi, gamma)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_and_second_order_steps() {
        // 2 / (s + 2): 1 − e^{−2t}.
        let r = step_response(&[2.0], &[2.0, 1.0], 1.0, 0.0).unwrap();
        for (t, y) in r.t.iter().zip(&r.y) {
            assert!((y - (1.0 - (-2.0 * t).exp())).abs() < 1e-12, "{t} {y}");
        }
        // (s + 1) / (s + 1): a unit step at once (the common factor is not cancelled).
        let r = step_response(&[1.0, 1.0], &[1.0, 1.0], 3.0, 0.0).unwrap();
        assert!(r.y.iter().all(|y| (y - 3.0).abs() < 1e-12));
        // ω² / (s² + 2ζω s + ω²), ζ = 0.2: overshoot e^{−πζ/√(1−ζ²)} = 52.66 %.
        let (w, z) = (3.0, 0.2);
        let r = step_response(&[w * w], &[w * w, 2.0 * z * w, 1.0], 1.0, 0.0).unwrap();
        let expected = 1.0 + (-std::f64::consts::PI * z / (1.0f64 - z * z).sqrt()).exp();
        assert!((r.peak() - expected).abs() < 1e-3, "{}", r.peak());
        assert!(step_response(&[1.0], &[-1.0, 1.0], 1.0, 0.0).is_none());
        assert!(step_response(&[1.0, 1.0, 1.0], &[1.0, 1.0], 1.0, 0.0).is_none());
    }

    #[test]
    fn smooth_input_peaks() {
        // A pure gain and a pure differentiator see the move itself: peaks Δ and 1.875 Δ/T.
        let input = |t: f64| min_jerk(2.0, 0.5, t);
        let p = smooth_input_peak(&[3.0], &[1.0], &input, 0.5, 0.0).unwrap();
        assert!((p - 6.0).abs() < 1e-9, "{p}");
        let p = smooth_input_peak(&[0.0, 1.0], &[1.0], &input, 0.5, 0.0).unwrap();
        assert!((p - 1.875 * 2.0 / 0.5).abs() < 1e-3, "{p}");
        // s² (improper by two over a first-order lag): r̈ peaks at 5.7735 Δ/T².
        let p = smooth_input_peak(&[0.0, 0.0, 1.0], &[1.0], &input, 0.5, 0.0).unwrap();
        assert!((p - 5.7735 * 2.0 / 0.25).abs() < 0.05, "{p}");
        // A slow first-order lag 1/(1 + 10 s) ends at Δ (never above it).
        let p = smooth_input_peak(&[1.0], &[1.0, 10.0], &input, 0.5, 0.0).unwrap();
        assert!(p <= 2.0 + 1e-9 && p > 1.99, "{p}");
        // (s + 1)/(s + 1) = 1: the rest is cancelled, the peak is Δ.
        let p = smooth_input_peak(&[1.0, 1.0], &[1.0, 1.0], &input, 0.5, 0.0).unwrap();
        assert!((p - 2.0).abs() < 1e-6, "{p}");
        assert!(smooth_input_peak(&[1.0], &[-1.0, 1.0], &input, 0.5, 0.0).is_none());
        assert!(smooth_input_peak(&[0.0, 0.0, 0.0, 1.0], &[1.0], &input, 0.5, 0.0).is_none());
    }
}
