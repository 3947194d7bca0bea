//! Step responses of proper rational transfer functions, sampled exactly (zero-order hold of a
//! constant input is exact for a step) through the matrix exponential.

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
}
