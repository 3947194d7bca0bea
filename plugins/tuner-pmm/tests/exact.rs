//! Exact model matching on PID hardware: I-PD (and PI-D) realised as PID on the error with a
//! reference prefilter keep c1..c3 = δ1..δ3 of 1/G_yr, and what the gains say of their design
//! (ωm, what bound it, the moments, the floor) is what the loop has.

mod common;

use common::*;
use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_plugin_sdk::{IdentifiedModel, JointModel};
use servoscore_tuner_pmm::{Config, Pmm, Structure};

fn tuner(config: &str) -> Pmm {
    Pmm::new(parse_config::<Config>(config).unwrap()).unwrap()
}

/// The study's three joint groups with motor and PWM limits, in the simulator's units, and a
/// wrist-like joint with no spring (the case the integral floor was made for; without PWM
/// limits: its restored loop asks for more than ±885 PWM at every ωm on a 0.2 rad move).
fn models() -> Vec<JointModel> {
    let mut joints: Vec<JointModel> = (0..3).map(|g| paper_model(g, true, true, true)).collect();
    joints.push(JointModel {
        joint: "springless".into(),
        c: 0.0,
        ..paper_model(2, true, false, true)
    });
    joints
}

/// PID on the error r_f − y with r_f = F r, from the plant and the gains alone (an
/// independent composition of the polynomials): y/r = F · num·Ry / (s·den + num·Ry).
fn prefiltered_pid(
    num: &[f64],
    den: &[f64],
    g: &servoscore_tuner_pmm::Pid,
    f: &servoscore_plugin_sdk::Prefilter,
) -> (Vec<f64>, Vec<f64>) {
    let (pn, pd) = closed_loop(num, den, Structure::Pid, g);
    (mul(&f.numerator, &pn), mul(&f.denominator, &pd))
}

#[test]
fn i_pd_with_its_prefilter_matches_all_three_moments_on_pid_hardware() {
    for form in FORMS {
        for m in models() {
            let t = tuner(&format!("structure = \"i-pd\"\nform = \"{form}\""));
            let d = &t
                .designs(&IdentifiedModel {
                    joints: vec![m.clone()],
                })
                .unwrap()[0];
            let design = d.gains.design.as_ref().unwrap();
            let filter = d
                .gains
                .prefilter
                .as_ref()
                .expect("i-pd carries a prefilter");
            assert_eq!(filter.problem(), None);
            let (num, den) = plant_polynomials(&m);
            let (yn, yd) = prefiltered_pid(&num, &den, &d.continuous, filter);
            // 1/G_yr = yd/yn through s³.
            let c = series(&yd, &yn, 4);
            let delta = t.settings().reference.deltas(d.wm);
            for k in 0..3 {
                let moment = c[k + 1] / c[0];
                assert!(
                    (moment - delta[k]).abs() <= 1e-9 * delta[k].abs(),
                    "{form} {}: c{} = {moment} against δ = {}",
                    m.joint,
                    k + 1,
                    delta[k]
                );
                assert!((design.loop_moments[k] - delta[k]).abs() <= 1e-9 * delta[k].abs());
                assert_eq!(design.reference_moments[k], delta[k]);
            }
            assert_eq!(design.integral_floor_s, None);
            assert!(design.structure.starts_with("i-pd"), "{}", design.structure);
            // The integral takes up a static load within about δ1: seconds, not minutes.
            let ti = d.continuous.kp / d.continuous.ki;
            assert!(ti > 0.0 && ti < 1.0, "{form} {}: Kp/Ki = {ti} s", m.joint);
            // auto says what bound ωm: the next faster ωm fails that check.
            let bound = design.wm_bound.as_deref().unwrap();
            assert!(
                bound.contains("PWM")
                    || bound.contains("beyond")
                    || bound.contains("sampled")
                    || bound.contains("< 0")
                    || bound.contains("unstable")
                    || bound.contains("range"),
                "{bound}"
            );
        }
    }
}

#[test]
fn pid_needs_no_prefilter_and_pi_d_has_the_zero_its_law_puts_on_r() {
    let m = paper_model(1, true, true, true);
    let one = IdentifiedModel {
        joints: vec![m.clone()],
    };
    let pid = &tuner("wm = 2").designs(&one).unwrap()[0];
    assert_eq!(pid.gains.prefilter, None);
    assert_eq!(
        pid.gains.design.as_ref().unwrap().wm_bound,
        None,
        "ωm was given"
    );
    let pi_d = &tuner("structure = \"pi-d\"\nwm = 2").designs(&one).unwrap()[0];
    let f = pi_d.gains.prefilter.as_ref().unwrap();
    let g = pi_d.continuous;
    assert!((f.numerator[1] - g.kp / g.ki).abs() < 1e-12 * f.numerator[1]);
    assert!((f.denominator[2] - g.kd / g.ki).abs() < 1e-12 * f.denominator[2]);
    // Realised as PID + prefilter, PI-D is its own law exactly: the same y/r.
    let (num, den) = plant_polynomials(&m);
    let (yn, yd) = prefiltered_pid(&num, &den, &g, f);
    let (ln, ld) = closed_loop(&num, &den, Structure::PiD, &g);
    // yn/yd = ln/ld ⇔ yn·ld = ln·yd.
    let (left, right) = (mul(&yn, &ld), mul(&ln, &yd));
    let scale = left.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (a, b) in left.iter().zip(&right) {
        assert!((a - b).abs() <= 1e-9 * scale, "{left:?} vs {right:?}");
    }
}

#[test]
fn the_lag_counts_the_prefilter() {
    // Without feedforward the I-PD loop's ramp lag is h0/Ki + Kp/Ki = δ1 (the matching).
    let m = paper_model(0, true, true, true);
    let d = &tuner("structure = \"i-pd\"\nwm = 3")
        .designs(&IdentifiedModel { joints: vec![m] })
        .unwrap()[0];
    let delta = 2.171 / 3.0;
    assert!(
        (d.gains.lag_s - delta).abs() < 1e-9,
        "{} vs {delta}",
        d.gains.lag_s
    );
}

#[test]
fn a_raised_integral_with_its_restoring_prefilter_keeps_the_matching_on_pid_hardware() {
    // PID on the error, Ki raised to Kp/3 s for load rejection, the goal through the
    // prefilter the gains carry: c1..c3 = δ1..δ3, checked on the polynomials composed here.
    for form in FORMS {
        for m in models() {
            let t = tuner(&format!("form = \"{form}\"\nmax_integral_time_s = 3"));
            let d = &t
                .designs(&IdentifiedModel {
                    joints: vec![m.clone()],
                })
                .unwrap()[0];
            let (num, den) = plant_polynomials(&m);
            let delta = t.settings().reference.deltas(d.wm);
            // In double-double: at ωm = 300 rad/s, δ3 = 3.7e-8 is lost in f64 products.
            let g = d.continuous;
            let moments = |f: Option<&servoscore_plugin_sdk::Prefilter>| {
                let ry = dd(&[g.ki, g.kp, g.kd]);
                let mut sden = vec![Dd(0.0, 0.0)];
                sden.extend(dd(&den));
                let (mut yn, mut yd) = (
                    mul_dd(&dd(&num), &ry),
                    add_dd(&sden, &mul_dd(&dd(&num), &ry)),
                );
                if let Some(f) = f {
                    yn = mul_dd(&dd(&f.numerator), &yn);
                    yd = mul_dd(&dd(&f.denominator), &yd);
                }
                let c = series_dd(&yd, &yn, 4);
                [c[1] / c[0], c[2] / c[0], c[3] / c[0]]
            };
            let with = moments(d.gains.prefilter.as_ref());
            // The prefilter's numerator is the loop's own denominator, rounded to f64: at
            // ωm = 300 rad/s (δ3 = 3.7e-8) that leaves c3 within a few 1e-7 of δ3, relatively.
            for k in 0..3 {
                let tolerance = if k == 2 && d.wm > 100.0 { 5e-7 } else { 1e-9 };
                assert!(
                    (with[k] - delta[k]).abs() <= tolerance * delta[k].abs(),
                    "{form} {}: c{} = {} against δ = {}",
                    m.joint,
                    k + 1,
                    with[k],
                    delta[k]
                );
            }
            if d.integral_raised {
                let without = moments(None);
                assert!(
                    (without[0] - delta[0]).abs() > 1e-6 * delta[0],
                    "{form} {}: the raise moved c1",
                    m.joint
                );
                assert!(d.gains.prefilter.is_some());
                let ti = d.continuous.kp / d.continuous.ki;
                assert!((ti - 3.0).abs() < 1e-9, "{ti}");
            }
        }
    }
}
