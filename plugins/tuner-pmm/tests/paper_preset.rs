//! The gains for the study's joints (the `sim` plugin's `paper` preset) in each unit system,
//! pinned (run with `--nocapture` to see the table).

mod common;

use common::*;
use servoscore_plugin_sdk::IdentifiedModel;
use servoscore_plugin_sdk::guest::{TunerPlugin, parse_config};
use servoscore_tuner_pmm::{Config, Pmm};

/// (config, motor, limits, sim units, per group: (ωm, kp, ki, kd) as returned).
type Row = (&'static str, bool, bool, bool, [(f64, f64, f64, f64); 3]);

const TABLE: [Row; 5] = [
    // M alone, PID, ωm = 1.5 (ωm = 1 is refused for joints 1–2 and 3, 5, 6, 7).
    (
        "wm = 1.5",
        false,
        false,
        false,
        [
            (1.5, 7.8299, 8.0690, 0.2324),
            (1.5, 2.7248, 2.3476, 0.6455),
            (1.5, 4.5969, 4.0598, 1.6967),
        ],
    ),
    // Voltage in (back-EMF, L/R pole), rad: no actuator limit, so auto goes to wm_max.
    (
        "",
        true,
        false,
        false,
        [
            (1000.0, 8891.3659, 5582.5562, 4430.1485),
            (1000.0, 8147.9947, 4564.3684, 5156.7492),
            (1000.0, 7788.2435, 4404.8677, 5602.4904),
        ],
    ),
    // PWM in (12 V, 885), rad: auto is limited by the PWM peak for a 0.2 rad step.
    (
        "",
        true,
        true,
        false,
        [
            (3.7914, 2149.47, 1560.95, 725.388),
            (3.5819, 1877.12, 1205.76, 890.575),
            (3.4913, 1739.65, 1134.19, 992.358),
        ],
    ),
    // The sim's units: counts, PWM, ki per 1 ms, kd per (count per 1 ms).
    (
        "",
        true,
        true,
        true,
        [
            (3.7914, 3.29725, 0.0023945, 1112.73),
            (3.5819, 2.87947, 0.0018496, 1366.13),
            (3.4913, 2.66858, 0.0017398, 1522.26),
        ],
    ),
    // … and inside the Dynamixel registers (≤ 16383 raw).
    (
        "gain_limits = \"dynamixel-x\"",
        true,
        true,
        true,
        [
            (3.6109, 3.11568, 0.0022805, 1023.94),
            (2.9856, 2.32956, 0.0015417, 1023.94),
            (2.6918, 1.96376, 0.0013414, 1023.94),
        ],
    ),
];

#[test]
fn paper_preset_gains() {
    for (config, motor, limits, sim, expected) in TABLE {
        // The table's PWM-limited rows are for a 0.2 rad reference step.
        let config = &format!("step_rad = 0.2\n{config}");
        let tuner = Pmm::new(parse_config::<Config>(config).unwrap()).unwrap();
        println!("config {config:?}, motor {motor}, limits {limits}, sim units {sim}");
        for (group, (wm, kp, ki, kd)) in expected.into_iter().enumerate() {
            let m = paper_model(group, motor, limits, sim);
            let d = tuner
                .designs(&IdentifiedModel {
                    joints: vec![m.clone()],
                })
                .unwrap()
                .remove(0);
            let g = &d.gains;
            println!(
                "  {}: wm {:.4}  kp {:.6}  ki {:.7}  kd {:.4}  (continuous Kp {:.4} Ki {:.4} Kd {:.4}; PWM peak {})",
                ["j1-2", "j3,5,6,7", "j4"][group],
                d.wm,
                g.kp,
                g.ki,
                g.kd,
                d.continuous.kp,
                d.continuous.ki,
                d.continuous.kd,
                d.actuator_peak.map_or("-".into(), |p| format!("{p:.1}"))
            );
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-3 * b.abs();
            assert!(
                close(d.wm, wm) && close(g.kp, kp) && close(g.ki, ki) && close(g.kd, kd),
                "group {group} {config:?}: {d:?}"
            );
        }
    }
}
