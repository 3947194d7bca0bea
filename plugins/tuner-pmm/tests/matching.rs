//! The matching property, the study's test vector, and the unit conversion.

mod common;

use common::*;
use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_plugin_sdk::{IdentifiedModel, Tuner};
use servoscore_tuner_pmm::{Config, Plant, Pmm, Reference, Structure, pmm};

fn structure(name: &str) -> Structure {
    match name {
        "pid" => Structure::Pid,
        "pi-d" => Structure::PiD,
        _ => Structure::IPd,
    }
}

/// 1/G_yr's Maclaurin coefficients of s¹, s², s³ equal δ1, δ2, δ3 (relative 1e-9), for every
/// structure, form, several ωm and every plant kind, whatever the gains' signs.
#[test]
fn the_tuned_loop_matches_the_reference_through_s3() {
    let mut checked = 0;
    for group in 0..3 {
        for (motor, limits, sim) in [
            (false, false, false),
            (false, false, true),
            (true, false, false),
            (true, true, false),
            (true, true, true),
        ] {
            let m = paper_model(group, motor, limits, sim);
            let (num, den) = plant_polynomials(&m);
            let plant = Plant::from_model(&m).unwrap();
            for s in STRUCTURES.map(structure) {
                for form in FORMS {
                    let reference = Reference::named(form).unwrap();
                    for wm in [0.7, 1.0, 1.5, 3.0, 10.0, 50.0] {
                        // At ωm = 50 the s³ coefficient is the difference of terms ~10⁷ times
                        // larger (PI-D: h2/Ki − (Kp/Ki)(h1 + Kd)/Ki + (Kp/Ki)² h0/Ki), so the
                        // gains' own f64 rounding shows at ~1e-9 there.
                        let tolerance = if wm > 10.0 { 1e-7 } else { 1e-9 };
                        let g = pmm::gains(s, plant.h(), reference.deltas(wm));
                        // 1/G_yr = cd/cn, exact enough that only the gains' own rounding
                        // shows (double-double: at ωm = 50 the terms of s³ cancel to 1e-4).
                        let c = inverse_closed_loop_series(&num, &den, s, &g);
                        let d = reference.deltas(wm);
                        assert!((c[0] - 1.0).abs() < 1e-9, "{c:?}");
                        for k in 0..3 {
                            let rel = (c[k + 1] - d[k]).abs() / d[k].abs();
                            assert!(
                                rel < tolerance,
                                "group {group} motor {motor} limits {limits} sim {sim} {s:?} {form} wm {wm}: \
                                 coefficient of s^{} is {} not {} (gains {g:?})",
                                k + 1,
                                c[k + 1],
                                d[k]
                            );
                        }
                        checked += 1;
                    }
                }
            }
        }
    }
    assert_eq!(checked, 3 * 5 * 3 * 6 * 6);
}

/// For PI-D, the note's formula (Kd = Ki δ2 + Kp δ1 − h1) and the equations written out.
#[test]
fn pi_d_formula_solves_its_three_equations() {
    let m = paper_model(0, true, false, false);
    let plant = Plant::from_model(&m).unwrap();
    let [h0, h1, h2] = plant.h();
    let d = Reference::named("itae").unwrap().deltas(2.0);
    let g = pmm::gains(Structure::PiD, [h0, h1, h2], d);
    // s⁰: h0 = δ1 Ki; s¹: h1 + Kd = δ1 Kp + δ2 Ki; s²: h2 = δ2 Kp + δ3 Ki.
    assert!((h0 - d[0] * g.ki).abs() < 1e-12 * h0);
    assert!((h1 + g.kd - d[0] * g.kp - d[1] * g.ki).abs() < 1e-12 * h1);
    assert!((h2 - d[1] * g.kp - d[2] * g.ki).abs() < 1e-12 * h2);
}

/// The study's joints 1–2, M alone, PID, ITAE optimum, ωm = 1: Kp 3.748, Ki 5.379, Kd −1.442.
#[test]
fn the_test_vector_and_its_refusal() {
    let m = paper_model(0, false, false, false);
    let plant = Plant::from_model(&m).unwrap();
    let g = pmm::gains(
        Structure::Pid,
        plant.h(),
        Reference::named("itae").unwrap().deltas(1.0),
    );
    assert!((g.kp - 3.748).abs() < 1e-3, "{g:?}");
    assert!((g.ki - 5.379).abs() < 1e-3, "{g:?}");
    assert!((g.kd - -1.442).abs() < 1e-3, "{g:?}");

    let model = IdentifiedModel {
        joints: vec![servoscore_plugin_sdk::JointModel {
            joint: "l_arm_joint1".into(),
            ..m.clone()
        }],
    };
    let tuner = Pmm::new(parse_config::<Config>("wm = 1").unwrap()).unwrap();
    let err = tuner.compute_gains(&model).unwrap_err().0;
    assert!(err.contains("l_arm_joint1"), "{err}");
    assert!(err.contains("Kd = -1.44"), "{err}");
    // The smallest ωm with Kd ≥ 0: Kd(ωm) = 0 at 1.4351 (the note's 1.435).
    assert!(err.contains("smallest wm that works is 1.435"), "{err}");

    let tuner = Pmm::new(parse_config::<Config>("wm = \"auto\"").unwrap()).unwrap();
    let gains = tuner.compute_gains(&model).unwrap();
    let j = &gains.joints[0];
    assert!(j.kp >= 0.0 && j.ki >= 0.0 && j.kd >= 0.0, "{j:?}");
    let (num, den) = plant_polynomials(&m);
    let (_, cd) = closed_loop(
        &num,
        &den,
        Structure::Pid,
        &continuous(&m, j.kp, j.ki, j.kd),
    );
    assert!(roots(&cd).iter().all(|r| r.re < 0.0), "{:?}", roots(&cd));
}

/// Gains returned in the `sim`'s units (counts, PWM, 1 ms), read back with ki/T and kd·T, make
/// the loop on the physical plant (rad, V) match the reference; read back without the period
/// they do not.
#[test]
fn hardware_units_round_trip() {
    for group in 0..3 {
        let m = paper_model(group, true, true, true);
        let (num, den) = plant_polynomials(&m);
        let tuner = Pmm::new(parse_config::<Config>("").unwrap()).unwrap();
        let design = &tuner
            .designs(&IdentifiedModel {
                joints: vec![m.clone()],
            })
            .unwrap()[0];
        let j = &design.gains;
        // The register-level values: ki is per 1 ms, kd per (count per 1 ms).
        assert!((j.ki - design.continuous.ki * 1e-3).abs() < 1e-15);
        assert!((j.kd - design.continuous.kd * 1e3).abs() < 1e-9 * j.kd);
        let d = tuner.settings().reference.deltas(design.wm);
        let check = |g: &servoscore_tuner_pmm::Pid| {
            let c = inverse_closed_loop_series(&num, &den, Structure::Pid, g);
            (0..3).all(|k| ((c[k + 1] - d[k]) / d[k]).abs() < 1e-9)
        };
        assert!(check(&continuous(&m, j.kp, j.ki, j.kd)));
        let unconverted = servoscore_tuner_pmm::Pid {
            kp: j.kp,
            ki: j.ki,
            kd: j.kd,
        };
        assert!(!check(&unconverted));
    }
}

/// The scale from the physical plant to the controller's: counts_per_rad · supply/pwm_limit.
#[test]
fn controller_units_scale_the_inverse_plant() {
    let base = Plant::from_model(&paper_model(0, true, false, false)).unwrap();
    let sim = Plant::from_model(&paper_model(0, true, true, true)).unwrap();
    let factor = 885.0 / (12.0 * PULSES_PER_RAD);
    for (a, b) in base.inverse_series(4).iter().zip(sim.inverse_series(4)) {
        assert!((a * factor - b).abs() < 1e-12 * a.abs().max(1.0), "{a} {b}");
    }
    // 1/P with the motor: [(L s + R)(s² + B s + C)/A + Kt Kv s]/Kt, coefficient by coefficient.
    let (a, b, c, kt, r, l, kv) = (0.112, 1.985, 1.308, 2.409, 2.5, 0.05, 0.678);
    let h = base.inverse_series(5);
    let expected = [
        r * c / a / kt,
        ((r * b + l * c) / a + kt * kv) / kt,
        (r + l * b) / a / kt,
        l / a / kt,
        0.0,
    ];
    for (x, y) in h.iter().zip(expected) {
        assert!(
            (x - y).abs() < 1e-12 * y.abs().max(1.0),
            "{h:?} vs {expected:?}"
        );
    }
}
