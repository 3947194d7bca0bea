//! The standard forms' coefficients, checked against their definitions and the note's table.

mod common;

use common::rk4;
use servoscore_tuner_pmm::Reference;

/// Step response of 1/(s³ + α2 s² + α1 s + 1): (ITAE = ∫ t|1 − y| dt, overshoot %).
fn itae_and_overshoot(a1: f64, a2: f64) -> (f64, f64) {
    let f = |_t: f64, x: &[f64], dx: &mut [f64]| {
        dx[0] = x[1];
        dx[1] = x[2];
        dx[2] = 1.0 - x[0] - a1 * x[1] - a2 * x[2];
    };
    let (dt, end) = (2e-3, 40.0);
    let mut x = vec![0.0f64; 3];
    let (mut itae, mut peak, mut t) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..(end / dt) as usize {
        let before = t * (1.0 - x[0]).abs();
        rk4(&mut x, t, dt, &f);
        t += dt;
        itae += 0.5 * dt * (before + t * (1.0 - x[0]).abs());
        peak = peak.max(x[0]);
    }
    (itae, 100.0 * (peak - 1.0).max(0.0))
}

fn alpha(name: &str) -> (f64, f64) {
    let r = Reference::named(name).unwrap();
    (r.alpha1, r.alpha2)
}

#[test]
fn bessel_is_the_normalised_bessel_polynomial() {
    // θ3(s) = Σ a_k s^k, a_k = (2n − k)! / (2^{n−k} k! (n − k)!), n = 3: 15, 15, 6, 1.
    let fact = |n: u32| (1..=n).product::<u32>() as f64;
    let a: Vec<f64> = (0..=3u32)
        .map(|k| fact(6 - k) / (2f64.powi(3 - k as i32) * fact(k) * fact(3 - k)))
        .collect();
    assert_eq!(a, vec![15.0, 15.0, 6.0, 1.0]);
    // s = c p with c³ a3 / a0 = 1.
    let c = (a[0] / a[3]).cbrt();
    let (a1, a2) = alpha("bessel");
    assert!((a1 - c * a[1] / a[0]).abs() < 1e-12);
    assert!((a2 - c * c * a[2] / a[0]).abs() < 1e-12);
    // The note's 2.466, 2.433.
    assert!(
        (a1 - 2.466).abs() < 5e-4 && (a2 - 2.433).abs() < 5e-4,
        "{a1} {a2}"
    );
}

#[test]
fn cdm_has_the_stability_indices_2_5_and_2() {
    let (a1, a2) = alpha("cdm");
    // Polynomial 1 + α1 s + α2 s² + s³: γ1 = α1²/(1·α2), γ2 = α2²/(α1·1).
    assert!((a1 * a1 / a2 - 2.5).abs() < 1e-12);
    assert!((a2 * a2 / a1 - 2.0).abs() < 1e-12);
    // The note's 2.321, 2.154.
    assert!(
        (a1 - 2.321).abs() < 5e-4 && (a2 - 2.154).abs() < 5e-4,
        "{a1} {a2}"
    );
}

#[test]
fn the_fixed_forms() {
    assert_eq!(alpha("itae"), (2.171, 1.782));
    assert_eq!(alpha("itae-gl"), (2.15, 1.75));
    assert_eq!(alpha("binomial"), (3.0, 3.0));
    assert_eq!(alpha("butterworth"), (2.0, 2.0));
    // Butterworth: (s + 1)(s² + s + 1); binomial: (s + 1)³.
    assert!(Reference::named("chebyshev").is_none());
}

/// The note's §2: the study's α is the ITAE optimum (a local minimum, ITAE ≈ 3.138), Graham &
/// Lathrop's is slightly worse (3.143), and the overshoots 1.57 / 1.98 / 0 / 8.15 / 0.75 /
/// 0.96 %.
#[test]
fn itae_optimum_and_overshoots() {
    let (best, overshoot) = itae_and_overshoot(2.1715, 1.7827);
    assert!((best - 3.1383).abs() < 2e-3, "{best}");
    assert!((overshoot - 1.57).abs() < 0.02, "{overshoot}");
    for (d1, d2) in [(0.03, 0.0), (-0.03, 0.0), (0.0, 0.03), (0.0, -0.03)] {
        let (j, _) = itae_and_overshoot(2.1715 + d1, 1.7827 + d2);
        assert!(j > best, "ITAE {j} at +({d1}, {d2}) is not above {best}");
    }
    let (paper, _) = itae_and_overshoot(2.171, 1.782);
    assert!((paper - best).abs() < 1e-4, "{paper} {best}");
    let (gl, gl_overshoot) = itae_and_overshoot(2.15, 1.75);
    assert!(gl > best && (gl - 3.1432).abs() < 2e-3, "{gl}");
    assert!((gl_overshoot - 1.98).abs() < 0.02, "{gl_overshoot}");
    for (name, expected) in [
        ("binomial", 0.0),
        ("butterworth", 8.15),
        ("bessel", 0.75),
        ("cdm", 0.96),
    ] {
        let (a1, a2) = alpha(name);
        let (_, o) = itae_and_overshoot(a1, a2);
        assert!((o - expected).abs() < 0.02, "{name}: {o} %");
    }
}
