//! `servoscore identify` and `servoscore tune`, run as a user would.

use std::path::Path;

use servoscore_tests::{assert_exit, run_in, text, workspace_root};

/// The built-in rig with the study's identified joint models (the `paper` preset).
fn paper_rig(dir: &Path) -> String {
    let rig = std::fs::read_to_string(workspace_root().join("rigs/sim.toml")).unwrap();
    // That world's arm (the study's Table III taken as printed: J ≈ 9 kg·m²) falls 0.3 rad
    // behind its lead-in with tuned gains: the watchdog's following-error check would stop it.
    let paper = rig
        .replace("preset = \"datasheet\"", "preset = \"paper\"")
        .replace(
            "max_following_error_rad = 0.3",
            "max_following_error_rad = 0",
        );
    assert_ne!(paper, rig);
    assert!(paper.contains("max_following_error_rad = 0\n"));
    let path = dir.join("paper.toml");
    std::fs::write(&path, paper).unwrap();
    path.display().to_string()
}

#[test]
fn identify_then_tune_writes_a_model_a_plot_and_gains() {
    let dir = tempfile::tempdir().unwrap();
    let rig = paper_rig(dir.path());
    let o = run_in(
        dir.path(),
        &[
            "identify",
            "--rig",
            &rig,
            "--joints",
            "l_arm_joint4",
            "--seconds",
            "10",
            "--open-loop",
            "-o",
            "model.toml",
            "--plots",
            "plots",
        ],
    );
    assert_exit(&o, 0);
    let table = text(&o.stdout);
    assert!(table.contains("l_arm_joint4"), "{table}");
    // A, B, C of the paper preset's joint 4: 0.137, 1.352, 0.805.
    let row = table
        .lines()
        .find(|l| l.starts_with("l_arm_joint4"))
        .unwrap();
    let numbers: Vec<f64> = row
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    for (got, want) in [
        (numbers[0], 0.137),
        (numbers[2], 1.352),
        (numbers[4], 0.805),
    ] {
        assert!((got - want).abs() / want < 0.02, "{row}");
    }
    let model = std::fs::read_to_string(dir.path().join("model.toml")).unwrap();
    assert!(
        model.contains("[[joints]]") && model.contains("[joints.motor]"),
        "{model}"
    );
    assert!(
        model.contains("[[fit]]") && model.contains("fit_percent"),
        "{model}"
    );
    let svg = std::fs::read_to_string(dir.path().join("plots/identify-l_arm_joint4.svg")).unwrap();
    assert!(svg.starts_with("<svg"));

    let o = run_in(
        dir.path(),
        &["tune", "--model", "model.toml", "-o", "gains.toml"],
    );
    assert_exit(&o, 0);
    let gains = std::fs::read_to_string(dir.path().join("gains.toml")).unwrap();
    assert!(gains.contains("joint = \"l_arm_joint4\""), "{gains}");
    for key in ["kp = ", "ki = ", "kd = "] {
        let value: f64 = gains
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{key} missing: {gains}"));
        assert!(value > 0.0, "{key}{value}");
    }
    assert!(
        text(&o.stderr).contains("partial model matching"),
        "{}",
        text(&o.stderr)
    );

    // The gains play.
    let o = run_in(
        dir.path(),
        &[
            "play",
            workspace_root().join("scores/mary.score").to_str().unwrap(),
            "--rig",
            &rig,
            "--gains",
            "gains.toml",
            "--out",
            "mary",
        ],
    );
    assert_exit(&o, 0);
    assert!(dir.path().join("mary/report.json").is_file());
}

#[test]
fn tune_refuses_the_study_s_negative_gain_and_names_what_works() {
    let dir = tempfile::tempdir().unwrap();
    // The test vector: M alone for joints 1–2, PID, ITAE optimum, ωm = 1 → Kd = −1.442.
    std::fs::write(
        dir.path().join("m.toml"),
        "rig = \"paper\"\ndate = \"x\"\n\n[[joints]]\njoint = \"l_arm_joint1\"\na = 0.112\nb = 1.985\nc = 1.308\n",
    )
    .unwrap();
    let o = run_in(
        dir.path(),
        &[
            "tune",
            "--model",
            "m.toml",
            "--wm",
            "1",
            "--gain-limits",
            "none",
        ],
    );
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(
        err.contains("l_arm_joint1") && err.contains("Kd = -1.44"),
        "{err}"
    );
    assert!(err.contains("1.435"), "{err}");
    // With the fastest working ωm it tunes.
    let o = run_in(
        dir.path(),
        &[
            "tune",
            "--model",
            "m.toml",
            "--wm",
            "2",
            "--gain-limits",
            "none",
        ],
    );
    assert_exit(&o, 0);
    assert!(
        text(&o.stdout).contains("[[joints]]"),
        "{}",
        text(&o.stdout)
    );
}

#[test]
fn bad_model_files_and_joints_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("bad.toml"),
        "rig = \"sim\"\ndate = \"x\"\n\n[[joints]]\njoint = \"l_arm_joint1\"\na = -0.5\nb = 1.0\nc = 1.0\n",
    )
    .unwrap();
    let o = run_in(dir.path(), &["tune", "--model", "bad.toml"]);
    assert_exit(&o, 1);
    let err = text(&o.stderr);
    assert!(
        err.contains("a = -0.5 is not positive") && err.contains("bad.toml:6:1"),
        "{err}"
    );

    std::fs::write(
        dir.path().join("typo.toml"),
        "rig = \"sim\"\ndate = \"x\"\n\n[[joints]]\njoint = \"j\"\na = 1\nb = 1\n",
    )
    .unwrap();
    let o = run_in(dir.path(), &["tune", "--model", "typo.toml"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("missing field `c`"),
        "{}",
        text(&o.stderr)
    );

    let o = run_in(dir.path(), &["identify", "--joints", "l_arm_joint9"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("no joint named 'l_arm_joint9'"),
        "{}",
        text(&o.stderr)
    );
    let o = run_in(dir.path(), &["identify", "--seconds", "0.5"]);
    assert_exit(&o, 1);
    assert!(
        text(&o.stderr).contains("--seconds 0.5"),
        "{}",
        text(&o.stderr)
    );
}

/// The numbers of a `compare` table row: y, z, onset mean, onset worst, run together.
fn row(table: &str, name: &str) -> Vec<f64> {
    let line = table
        .lines()
        .find(|l| l.starts_with(&format!("| {name} |")))
        .unwrap_or_else(|| panic!("no row {name}: {table}"));
    line.split('|')
        .skip(2)
        .filter_map(|cell| cell.split_whitespace().next()?.parse().ok())
        .collect()
}

#[test]
fn identify_then_compare_meets_the_targets_on_mary() {
    // The whole workflow on the built-in rig (the `datasheet` preset): identify every joint
    // (6 s each, closed loop), then play Mary with factory gains, PMM and PMM + feedforward.
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(
        dir.path(),
        &["identify", "--seconds", "6", "-o", "model.toml"],
    );
    assert_exit(&o, 0);
    let o = run_in(
        dir.path(),
        &[
            "compare",
            workspace_root().join("scores/mary.score").to_str().unwrap(),
            "--model",
            "model.toml",
            "--out",
            "cmp",
        ],
    );
    assert_exit(&o, 0);
    let out = text(&o.stdout);
    let factory = row(&out, "factory gains");
    let pmm = row(&out, "PMM");
    let ff = row(&out, "PMM + feedforward");
    // PMM better than factory on both axes; no notes run together.
    assert!(pmm[0] < factory[0] && pmm[1] < factory[1], "{out}");
    assert_eq!(pmm[4], 0.0, "{out}");
    // PMM + feedforward: at most a quarter of the factory y, onsets within 20 ms (mean) and
    // 50 ms (worst), nothing run together.
    assert!(ff[0] <= factory[0] / 4.0, "{out}");
    assert!(ff[2] <= 20.0 && ff[3] <= 50.0, "{out}");
    assert_eq!(ff[4], 0.0, "{out}");
    assert!(!out.contains("NO:"), "{out}");
    // What it wrote: the table with its verdicts, each run's gains and outputs.
    let md = std::fs::read_to_string(dir.path().join("cmp/comparison.md")).unwrap();
    assert!(
        md.contains("| PMM + feedforward |") && md.contains("- [x]"),
        "{md}"
    );
    let gains = std::fs::read_to_string(dir.path().join("cmp/pmm-ff-gains.toml")).unwrap();
    let value = |key: &str| -> f64 {
        gains
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("{key} missing: {gains}"))
    };
    assert!(
        value("feedforward_velocity = ") > 0.0 && value("lag_s = ") > 0.0,
        "{gains}"
    );
    let plain = std::fs::read_to_string(dir.path().join("cmp/pmm-gains.toml")).unwrap();
    assert!(plain.contains("feedforward_velocity = 0.0"), "{plain}");
    for run in ["factory", "pmm", "pmm-ff"] {
        assert!(dir.path().join(format!("cmp/{run}/report.json")).is_file());
    }
    // The tuned gains hold a press where a short one lands: a scale search with them checks
    // within ±3 cents over the whole stem (with the matched, minutes-slow integrals of the
    // joints without a spring it checked 18 of 36 points beyond, down to −9.2 cents).
    let search_checks_within_3_cents = |gains: &str, out: &str| {
        let o = run_in(dir.path(), &["calibrate", "--gains", gains, "-o", out]);
        assert_exit(&o, 0);
        let err = text(&o.stderr) + &text(&o.stdout);
        assert!(err.contains("check within ±3 cents"), "{gains}: {err}");
    };
    search_checks_within_3_cents("cmp/pmm-ff-gains.toml", "cal.toml");
    // The PMM gains are exact model matching on every joint: where the integral was raised
    // for load rejection (joints without a spring) or the plant is unstable (the elbow), a
    // prefilter keeps c1..c3 = δ1..δ3; the gains file says so per joint. A scale search with
    // them still checks within ±3 cents.
    let pmm = servoscore::files::read_gains(&dir.path().join("cmp/pmm-gains.toml")).unwrap();
    assert_eq!(pmm.joints.len(), 7);
    let (mut raised, mut exact) = (0, 0);
    for g in &pmm.joints {
        let d = g
            .design
            .as_ref()
            .unwrap_or_else(|| panic!("{}: no design", g.joint));
        let bound = d
            .wm_bound
            .as_deref()
            .unwrap_or_else(|| panic!("{}: auto says what bound ωm", g.joint));
        let matched = (0..3).all(|k| {
            let (c, delta) = (d.loop_moments[k], d.reference_moments[k]);
            (c - delta).abs() <= 5e-7 * delta.abs()
        });
        if matched {
            exact += 1;
        } else {
            // Only where the actuator could not follow the reference model, and said so.
            assert!(
                bound.contains("without the model-following prefilter"),
                "{}: {d:?}",
                g.joint
            );
        }
        if let Some(s) = d.integral_floor_s {
            assert_eq!(s, 3.0);
            assert!(
                !matched || g.prefilter.is_some(),
                "{}: exact without a prefilter",
                g.joint
            );
            raised += 1;
        }
    }
    assert!(
        raised >= 3,
        "the joints without a spring are raised: {pmm:?}"
    );
    assert!(exact >= 5, "{exact} of 7 joints exact: {pmm:?}");
    search_checks_within_3_cents("cmp/pmm-gains.toml", "cal-pmm.toml");
}

#[test]
fn tune_with_feedforward_and_a_score_then_play_with_and_without_it() {
    let dir = tempfile::tempdir().unwrap();
    // Joint 1 of the built-in rig as `identify` finds it (closed loop, rigid link).
    std::fs::write(
        dir.path().join("m.toml"),
        "rig = \"sim\"\ndate = \"x\"\n\n[[joints]]\njoint = \"l_arm_joint1\"\na = 33.1\nb = 0.0\nc = 50.0\n\
         servo_model = \"XM540-W270\"\ncounts_per_rad = 651.8986469044033\ncontroller_period_s = 0.001\n\
         [joints.motor]\nkt = 2.409\nkv = 3.8197\nresistance = 2.727\ninductance = 0.001\ngear_ratio = 272.5\n\
         [joints.limits]\nsupply_voltage = 12.0\npwm_limit = 885.0\ncurrent_limit = 1.66\n",
    )
    .unwrap();
    let mary = workspace_root().join("scores/mary.score");
    let o = run_in(
        dir.path(),
        &[
            "tune",
            "--model",
            "m.toml",
            "--feedforward",
            "--score",
            mary.to_str().unwrap(),
            "-o",
            "g.toml",
        ],
    );
    assert_exit(&o, 0);
    let err = text(&o.stderr);
    assert!(
        err.contains("joint's own move") && err.contains("feedforward"),
        "{err}"
    );
    assert!(err.contains("ff vel") && err.contains("lag ms"), "{err}");
    let gains = std::fs::read_to_string(dir.path().join("g.toml")).unwrap();
    assert!(gains.contains("feedforward_acceleration = "), "{gains}");
    for ff in ["on", "off"] {
        let o = run_in(
            dir.path(),
            &[
                "play",
                mary.to_str().unwrap(),
                "--gains",
                "g.toml",
                "--feedforward",
                ff,
                "--out",
                ff,
            ],
        );
        assert_exit(&o, 0);
    }
    let o = run_in(
        dir.path(),
        &["play", mary.to_str().unwrap(), "--feedforward", "maybe"],
    );
    assert_exit(&o, 2);
    assert!(
        text(&o.stderr).contains("give on or off"),
        "{}",
        text(&o.stderr)
    );
}

/// A person's Ctrl-C (a real SIGINT) while `compare` identifies the joints: one handler for
/// the whole process (no "Ctrl-C will not stop the run safely"), the run stops safely, and
/// nothing half-measured is written as a model.
#[test]
fn a_real_sigint_during_compare_stops_it_safely() {
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let dir = tempfile::tempdir().unwrap();
    let mary = workspace_root().join("scores/mary.score");
    let mut child = Command::new(servoscore_tests::servoscore_bin())
        .arg("compare")
        .arg(&mary)
        .arg("--out")
        .arg(dir.path().join("out"))
        .current_dir(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    // The first joint is identified: the run is in the middle of moving the arm.
    loop {
        let mut line = String::new();
        let n = stderr.read_line(&mut line).unwrap();
        assert!(n > 0, "compare ended before identifying a joint:\n{seen}");
        seen.push_str(&line);
        if line.contains("l_arm_joint1: fit") {
            break;
        }
    }
    let sent = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    seen.push_str(&rest);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(1), "{seen}");
    assert!(!seen.contains("Ctrl-C will not stop"), "{seen}");
    assert!(
        seen.contains("interrupted") && seen.contains("safe stop"),
        "{seen}"
    );
    assert!(!seen.contains("panicked"), "{seen}");
    assert!(
        !dir.path().join("out/model.toml").exists(),
        "no model from a stopped run"
    );
}

/// The study's own world (the `paper` preset: the arm as heavy as Table III reads): `compare`
/// gives its table with what it could not play and why, and says what to do about it, instead
/// of stopping at the first run that cannot follow.
#[test]
fn the_paper_world_is_compared_with_what_stopped_and_why() {
    let dir = tempfile::tempdir().unwrap();
    let rig = std::fs::read_to_string(workspace_root().join("rigs/sim.toml"))
        .unwrap()
        .replace("preset = \"datasheet\"", "preset = \"paper\"");
    std::fs::write(dir.path().join("paper.toml"), rig).unwrap();
    let o = run_in(
        dir.path(),
        &[
            "identify",
            "--rig",
            "paper.toml",
            "--seconds",
            "6",
            "-o",
            "model.toml",
        ],
    );
    assert_exit(&o, 0);
    let mary = workspace_root().join("scores/mary.score");
    let o = run_in(
        dir.path(),
        &[
            "compare",
            mary.to_str().unwrap(),
            "--rig",
            "paper.toml",
            "--model",
            "model.toml",
            "--out",
            "cmp",
        ],
    );
    assert_exit(&o, 0);
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    assert!(out.contains("| factory gains |"), "{out}");
    assert!(
        out.contains("yes: factory gains played to the end"),
        "{out}"
    );
    // The PMM loop on that arm lags its goals by most of a second: stopped by the watchdog,
    // with the lag and the three ways out.
    assert!(out.contains("| PMM (stopped) |"), "{out}\n{err}");
    assert!(
        err.contains("lags a moving goal by") && err.contains("max_following_error_rad = 0"),
        "{err}"
    );
    // No ωm gives feedforward gains inside the PWM limit on Mary's moves: said, not hidden.
    assert!(out.contains("PMM + feedforward (not tuned)"), "{out}");
    assert!(err.contains("could not be tuned"), "{err}");
    let md = std::fs::read_to_string(dir.path().join("cmp/comparison.md")).unwrap();
    assert!(md.contains("- [ ] PMM played to the end"), "{md}");
}
