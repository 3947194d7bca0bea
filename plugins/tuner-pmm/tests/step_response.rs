//! Step responses of the tuned loops, simulated (RK4) as plant + controller, against the
//! reference model's.

mod common;

use common::*;
use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_plugin_sdk::{IdentifiedModel, JointModel};
use servoscore_tuner_pmm::{Config, Pmm, Reference, Structure};

/// The matched design (the integral-time floor off: these tests compare the matching itself).
fn design(config: &str, m: &JointModel) -> servoscore_tuner_pmm::Design {
    let config = format!("max_integral_time_s = 0\n{config}");
    let tuner = Pmm::new(parse_config::<Config>(&config).unwrap()).unwrap();
    tuner
        .designs(&IdentifiedModel {
            joints: vec![m.clone()],
        })
        .unwrap()
        .remove(0)
}

fn alpha(form: &str) -> (f64, f64) {
    let r = Reference::named(form).unwrap();
    (r.alpha1, r.alpha2)
}

/// Largest |y − y_m| over the run, for a unit step, and the final error.
fn compare(
    m: &JointModel,
    s: Structure,
    d: &servoscore_tuner_pmm::Design,
    form: &str,
) -> (f64, f64) {
    let dt = 1e-3 / d.wm.max(1.0);
    let end = 40.0 / d.wm;
    let run = simulate(m, s, &d.continuous, &|_| 1.0, &|_| 0.0, 1.0, dt, end);
    let y_m = reference_step(alpha(form), d.wm, 1.0, dt, end);
    let worst = run
        .theta
        .iter()
        .zip(&y_m)
        .fold(0.0f64, |w, (y, r)| w.max((y - r).abs()));
    (worst, (run.theta.last().unwrap() - 1.0).abs())
}

/// On the 2nd-order M, I-PD is exact model matching: the loop's step response is G_m3's.
#[test]
fn i_pd_on_a_second_order_plant_is_the_reference_model() {
    for group in 0..3 {
        for form in FORMS {
            for wm in ["1.5", "3", "\"auto\""] {
                let m = paper_model(group, false, false, false);
                let config = format!(
                    "structure = \"i-pd\"\nallow_structure_mismatch = true\nform = \"{form}\"\nwm = {wm}\nwm_max = 20"
                );
                let d = design(&config, &m);
                let dt = 1e-3 / d.wm.max(1.0);
                let end = 30.0 / d.wm;
                let run = simulate(
                    &m,
                    Structure::IPd,
                    &d.continuous,
                    &|_| 1.0,
                    &|_| 0.0,
                    0.0,
                    dt,
                    end,
                );
                let y_m = reference_step(alpha(form), d.wm, 1.0, dt, end);
                let worst = run
                    .theta
                    .iter()
                    .zip(&y_m)
                    .fold(0.0f64, |w, (y, r)| w.max((y - r).abs()));
                assert!(
                    worst < 1e-6,
                    "group {group} {form} wm {}: max |y − y_m| = {worst:e}",
                    d.wm
                );
            }
        }
    }
    // And the comparison can fail: I-PD on the plant with the motor's L/R pole is not exact.
    let m = paper_model(0, true, false, false);
    let d = design(
        "structure = \"i-pd\"\nallow_structure_mismatch = true\nwm = 3",
        &m,
    );
    let (worst, _) = compare(&m, Structure::IPd, &d, "itae");
    assert!(worst > 1e-4, "{worst}");
}

/// PID and PI-D match only the low-frequency moments; their step responses stay near the
/// reference model's (PI-D within 11 % of the step, 1-DOF PID within 20 %: not the 10 % one
/// might hope for, see the report) and reach the step (integral action).
#[test]
fn pid_and_pi_d_step_responses_are_close_to_the_reference() {
    let mut report = Vec::new();
    for group in 0..3 {
        for (motor, limits) in [(false, false), (true, false), (true, true)] {
            for (structure, s) in [("pid", Structure::Pid), ("pi-d", Structure::PiD)] {
                for form in ["itae", "itae-gl", "bessel", "cdm", "binomial"] {
                    for wm in ["2", "\"auto\""] {
                        let m = paper_model(group, motor, limits, false);
                        if !limits && wm.contains("auto") {
                            continue; // auto lands on wm_max without limits
                        }
                        let config = format!(
                            "structure = \"{structure}\"\nallow_structure_mismatch = true\nform = \"{form}\"\nwm = {wm}"
                        );
                        let d = design(&config, &m);
                        let (worst, last) = compare(&m, s, &d, form);
                        report.push(format!(
                            "group {group} motor {motor} limits {limits} {structure} {form} wm {:.3}: {worst:.4}",
                            d.wm
                        ));
                        // Measured: PI-D ≤ 0.101, PID ≤ 0.182 (the PID's zeros, Kd s² + Kp s + Ki,
                        // add overshoot; the faster ωm of `auto` adds more).
                        let bound = if s == Structure::PiD { 0.11 } else { 0.20 };
                        assert!(worst < bound, "{}", report.last().unwrap());
                        assert!(
                            last < 1e-3,
                            "final error {last}: {}",
                            report.last().unwrap()
                        );
                    }
                }
            }
        }
    }
    println!("{}", report.join("\n"));
}

/// The note's §5: joints 1–2 on M at ωm = 1.5, ITAE optimum: PID 7.83, 8.07, 0.23 and a largest
/// deviation from G_m3 of 0.086; PI-D 8.25, 8.07, 0.62 (0.082); I-PD 31.9, 30.1, 6.15 (exact).
#[test]
fn the_notes_step_response_table() {
    let m = paper_model(0, false, false, false);
    for (structure, s, gains, deviation) in [
        ("pid", Structure::Pid, (7.83, 8.07, 0.23), 0.086),
        ("pi-d", Structure::PiD, (8.25, 8.07, 0.62), 0.082),
        // The note prints Kd 6.15, which is (1.7827·1.5 − 1.985)/0.112, with the unrounded
        // ITAE optimum; with the study's α2 = 1.782 it is 6.143.
        ("i-pd", Structure::IPd, (31.935, 30.134, 6.143), 0.0),
    ] {
        let d = design(
            &format!("structure = \"{structure}\"\nallow_structure_mismatch = true\nwm = 1.5"),
            &m,
        );
        let g = d.continuous;
        assert!(
            (g.kp - gains.0).abs() < 0.01
                && (g.ki - gains.1).abs() < 0.01
                && (g.kd - gains.2).abs() < 0.01,
            "{structure}: {g:?}"
        );
        let (worst, _) = compare(&m, s, &d, "itae");
        assert!((worst - deviation).abs() < 0.002, "{structure}: {worst}");
        assert!(worst < 0.10);
    }
}

/// Matching 1/G_yr through s³ means G_yr − G_m3 = O(s⁴), so the step-response error
/// e = y − y_m has vanishing moments ∫e dt = ∫t e dt = ∫t² e dt = 0: checked in the time
/// domain, for every structure, on the plants with and without the motor.
#[test]
fn the_step_errors_first_three_moments_vanish() {
    for group in 0..3 {
        for motor in [false, true] {
            for (structure, s) in [
                ("pid", Structure::Pid),
                ("pi-d", Structure::PiD),
                ("i-pd", Structure::IPd),
            ] {
                for form in ["itae", "bessel", "butterworth"] {
                    let m = paper_model(group, motor, false, false);
                    let d = design(
                        &format!(
                            "structure = \"{structure}\"\nallow_structure_mismatch = true\nform = \"{form}\"\nwm = 2.5"
                        ),
                        &m,
                    );
                    // Long enough for the slowest closed-loop pole (PMM leaves one next to the
                    // controller's zero, much slower than ωm) to die out under the t² weight.
                    let (num, den) = plant_polynomials(&m);
                    let (_, cd) = closed_loop(&num, &den, s, &d.continuous);
                    let slowest = roots(&cd).iter().fold(f64::INFINITY, |a, r| a.min(-r.re));
                    let dt = 1e-3;
                    let end = (40.0 / slowest).max(40.0 / d.wm);
                    let run = simulate(&m, s, &d.continuous, &|_| 1.0, &|_| 0.0, 1.0, dt, end);
                    let y_m = reference_step(alpha(form), d.wm, 1.0, dt, end);
                    let mut moments = [0.0f64; 3];
                    let mut scale = [0.0f64; 3];
                    for (k, (y, r)) in run.theta.iter().zip(&y_m).enumerate() {
                        let t = run.t[k];
                        let w = if k == 0 || k + 1 == y_m.len() {
                            0.5
                        } else {
                            1.0
                        } * dt;
                        for (p, (mo, sc)) in moments.iter_mut().zip(&mut scale).enumerate() {
                            *mo += w * t.powi(p as i32) * (y - r);
                            *sc += w * t.powi(p as i32) * (y - r).abs();
                        }
                    }
                    for p in 0..3 {
                        assert!(
                            moments[p].abs() < 1e-4 * scale[p] + 1e-9,
                            "group {group} motor {motor} {structure} {form}: moment {p} = {:e} (∫t^p|e| = {:e})",
                            moments[p],
                            scale[p]
                        );
                    }
                    // The 4th moment is not matched (I-PD on M excepted: there e = 0).
                    if s != Structure::IPd || motor {
                        let (m3, s3) = run.theta.iter().zip(&y_m).zip(&run.t).fold(
                            (0.0, 0.0),
                            |(m, a), ((y, r), t)| {
                                (
                                    m + dt * t.powi(3) * (y - r),
                                    a + dt * t.powi(3) * (y - r).abs(),
                                )
                            },
                        );
                        assert!(m3.abs() > 1e-2 * s3, "{structure} {form}: {m3} of {s3}");
                    }
                }
            }
        }
    }
}
