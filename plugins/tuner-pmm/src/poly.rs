//! Real polynomials in `s`, coefficients in ascending order (`p[k]` multiplies `sᵏ`).

use nalgebra::{Complex, DMatrix};

/// `a · b`.
pub fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// `a + b`.
pub fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len().max(b.len())];
    for (i, x) in a.iter().enumerate() {
        out[i] += x;
    }
    for (i, y) in b.iter().enumerate() {
        out[i] += y;
    }
    out
}

/// `k · a`.
pub fn scale(a: &[f64], k: f64) -> Vec<f64> {
    a.iter().map(|x| x * k).collect()
}

/// `s · a`.
pub fn shift(a: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(a.len() + 1);
    out.push(0.0);
    out.extend_from_slice(a);
    out
}

/// `a` without its zero leading (highest-power) coefficients.
pub fn trim(a: &[f64]) -> Vec<f64> {
    let n = a.iter().rposition(|&x| x != 0.0).map_or(0, |i| i + 1);
    a[..n].to_vec()
}

/// The degree of `a` (of its highest non-zero coefficient); 0 for a constant or zero.
pub fn degree(a: &[f64]) -> usize {
    a.iter().rposition(|&x| x != 0.0).unwrap_or(0)
}

/// `num / den` with the factors `s` they share divided out (exact zeros only).
pub fn cancel_s(num: &[f64], den: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let k = num
        .iter()
        .take_while(|&&x| x == 0.0)
        .count()
        .min(den.iter().take_while(|&&x| x == 0.0).count());
    (
        trim(&num[k.min(num.len())..]),
        trim(&den[k.min(den.len())..]),
    )
}

/// `num = q · den + rem` with deg rem < deg den: (q, rem). `den` must not be zero.
pub fn div_rem(num: &[f64], den: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let den = trim(den);
    let mut rem = trim(num);
    let n = degree(&den);
    if den.is_empty() || rem.len() <= n {
        return (Vec::new(), rem);
    }
    let lead = den[n];
    let mut q = vec![0.0; rem.len() - n];
    for k in (0..q.len()).rev() {
        let c = rem[k + n] / lead;
        q[k] = c;
        for (j, d) in den.iter().enumerate() {
            rem[k + j] -= c * d;
        }
    }
    rem.truncate(n);
    (q, trim(&rem))
}

/// The first `n` Maclaurin coefficients of `num(s) / den(s)`; needs `den[0] ≠ 0`.
pub fn series_div(num: &[f64], den: &[f64], n: usize) -> Vec<f64> {
    assert!(den[0] != 0.0, "series of a fraction with a pole at s = 0");
    let mut c = vec![0.0; n];
    for k in 0..n {
        let mut v = num.get(k).copied().unwrap_or(0.0);
        for j in 1..=k.min(den.len() - 1) {
            v -= den[j] * c[k - j];
        }
        c[k] = v / den[0];
    }
    c
}

/// Whether every root of `p` has a negative real part (Routh–Hurwitz). A zero in the first
/// column (a root on the imaginary axis, or a degenerate array) counts as not stable.
pub fn hurwitz_stable(p: &[f64]) -> bool {
    let p = trim(p);
    if p.is_empty() || p.iter().any(|x| !x.is_finite()) {
        return false;
    }
    let n = p.len() - 1;
    if n == 0 {
        return true;
    }
    // Descending, leading coefficient positive.
    let sign = p[n].signum();
    let a: Vec<f64> = p.iter().rev().map(|x| x * sign).collect();
    if a.iter().any(|&x| x <= 0.0) {
        return false;
    }
    let mut upper: Vec<f64> = a.iter().step_by(2).copied().collect();
    let mut lower: Vec<f64> = a.iter().skip(1).step_by(2).copied().collect();
    for _ in 0..n {
        let size = upper
            .iter()
            .chain(&lower)
            .fold(0.0f64, |m, x| m.max(x.abs()));
        let Some(&pivot) = lower.first() else {
            break;
        };
        if pivot <= 1e-13 * size {
            return false;
        }
        let next: Vec<f64> = (0..upper.len().saturating_sub(1))
            .map(|i| {
                let u = upper.get(i + 1).copied().unwrap_or(0.0);
                let l = lower.get(i + 1).copied().unwrap_or(0.0);
                (pivot * u - upper[0] * l) / pivot
            })
            .collect();
        upper = std::mem::replace(&mut lower, next);
        if lower.is_empty() {
            break;
        }
    }
    true
}

/// The companion matrix of `p` (degree ≥ 1): its eigenvalues are the roots of `p`.
pub fn companion(p: &[f64]) -> DMatrix<f64> {
    let p = trim(p);
    let n = p.len() - 1;
    let lead = p[n];
    DMatrix::from_fn(n, n, |i, j| {
        if i == 0 {
            -p[n - 1 - j] / lead
        } else if i == j + 1 {
            1.0
        } else {
            0.0
        }
    })
}

/// The roots of `p` (eigenvalues of its companion matrix).
pub fn roots(p: &[f64]) -> Vec<Complex<f64>> {
    let p = trim(p);
    if p.len() < 2 {
        return Vec::new();
    }
    companion(&p)
        .complex_eigenvalues()
        .iter()
        .copied()
        .collect()
}

/// `p(s)` at a complex `s`.
pub fn eval(p: &[f64], s: Complex<f64>) -> Complex<f64> {
    p.iter()
        .rev()
        .fold(Complex::new(0.0, 0.0), |acc, &c| acc * s + c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_with_remainder() {
        // (s³ + 2s² + 3s + 4) = (s + 1)(s² + s + 2) + 2.
        let (q, r) = div_rem(&[4.0, 3.0, 2.0, 1.0], &[2.0, 1.0, 1.0]);
        assert_eq!(q, vec![1.0, 1.0]);
        assert_eq!(r, vec![2.0]);
        let (q, r) = div_rem(&[1.0, 1.0], &[1.0, 0.0, 1.0]);
        assert!(q.is_empty());
        assert_eq!(r, vec![1.0, 1.0]);
    }

    #[test]
    fn routh_agrees_with_roots() {
        // (s + 1)(s + 2)(s + 3): stable; (s − 1)(s + 2): not; s² + 1: not; s³ + s² + 2s + 8
        // has roots with positive real part though every coefficient is positive.
        assert!(hurwitz_stable(&[6.0, 11.0, 6.0, 1.0]));
        assert!(!hurwitz_stable(&[-2.0, 1.0, 1.0]));
        assert!(!hurwitz_stable(&[1.0, 0.0, 1.0]));
        assert!(!hurwitz_stable(&[8.0, 2.0, 1.0, 1.0]));
        assert!(roots(&[8.0, 2.0, 1.0, 1.0]).iter().any(|r| r.re > 0.0));
        assert!(hurwitz_stable(&[1.0, 4.0, 6.0, 4.0, 1.0]));
        assert!(hurwitz_stable(&[2.0, 3.0]));
        assert!(!hurwitz_stable(&[2.0, -3.0]));
    }

    #[test]
    fn series_of_a_fraction() {
        // 1 / (1 − s) = 1 + s + s² + …
        assert_eq!(series_div(&[1.0], &[1.0, -1.0], 4), vec![1.0; 4]);
        // (1 + s) / (1 + 2s) = 1 − s + 2s² − 4s³
        assert_eq!(
            series_div(&[1.0, 1.0], &[1.0, 2.0], 4),
            vec![1.0, -1.0, 2.0, -4.0]
        );
    }

    #[test]
    fn cancel_common_s() {
        let (n, d) = cancel_s(&[0.0, 2.0, 1.0], &[0.0, 0.0, 1.0]);
        assert_eq!(n, vec![2.0, 1.0]);
        assert_eq!(d, vec![0.0, 1.0]);
    }
}
