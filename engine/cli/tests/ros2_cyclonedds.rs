//! servoscore's ROS 2 against software nobody here wrote: Eclipse Cyclone DDS through its Python
//! binding (`cyclonedds` on PyPI), with the ROS 2 message types declared in IDL as a ROS 2 rmw
//! names them (`tests/interop/ros2/ros2_types.py`, written from the .msg files).
//!
//! - A Cyclone "robot" (`robot.py`) publishes `rt/joint_states` and follows what servoscore's
//!   `ros2` plugin sends on `rt/left_arm_controller/joint_trajectory`: `play` runs to the end.
//! - A Cyclone "controller client" (`client.py`) drives `servoscore ros2-sim`: one trajectory,
//!   and the simulated arm's joint states follow it.
//!
//! Both run inside a network namespace of their own (root). The Python with cyclonedds is
//! `$SERVOSCORE_CYCLONEDDS_PYTHON` (`.ci/run` makes the venv), else `python3`.
#![cfg(feature = "ros2")]

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> String {
    let python = std::env::var("SERVOSCORE_CYCLONEDDS_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import cyclonedds.domain"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{python} has no cyclonedds: python3 -m venv /tmp/dds && /tmp/dds/bin/pip install cyclonedds, then SERVOSCORE_CYCLONEDDS_PYTHON=/tmp/dds/bin/python"
    );
    python
}

/// Runs `script` (sh) in a network namespace of its own, its loopback up with multicast;
/// its output.
fn in_own_network(script: &str) -> String {
    let script = format!(
        "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && {script}"
    );
    let o = Command::new("unshare")
        .args(["--net", "--", "sh", "-c", &script])
        .current_dir(workspace())
        .output()
        .expect("unshare runs (util-linux)");
    let out = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.status.success(), "{out}");
    out
}

fn json(path: &Path) -> Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

const SHORT: &str =
    "+++\ntitle = \"short\"\ntempo = \"4=120\"\nmeter = \"4/4\"\n+++\no4 e4 d c d | e e e2 |]\n";

/// servoscore plays a Cyclone DDS robot: every cycle's trajectory arrives whole (the seven
/// joints, one point, inside the joints' limits), and the robot's joint states are what
/// servoscore measures (the run ends normally).
#[test]
fn servoscore_plays_a_cyclone_dds_robot() {
    let python = python();
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("short.score"), SHORT).unwrap();
    // The shipped wall-clock rig, without sound (the Cyclone robot has none), on loopback, and
    // streaming on the topic: the Python robot has no action server (Cyclone's Python binding
    // cannot answer Fast DDS's request-reply mapping, which the plugin speaks).
    let rig: String = std::fs::read_to_string(workspace().join("rigs/sim-ros2.toml"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("audio_topic"))
        .map(|l| {
            if l.starts_with("interfaces =") {
                "interfaces = [\"127.0.0.1\"]".to_string()
            } else if l.starts_with("interface =") {
                "interface = \"topic\"".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(dir.path().join("rig.toml"), rig).unwrap();
    let summary = dir.path().join("robot.json");
    let out = in_own_network(&format!(
        "cd tests/interop/ros2 && {python} robot.py --summary {summary} --idle 2 & \
         sleep 1; {servoscore} play {score} --rig {rig} --out {out}; status=$?; wait; exit $status",
        summary = summary.display(),
        servoscore = env!("CARGO_BIN_EXE_servoscore"),
        score = dir.path().join("short.score").display(),
        rig = dir.path().join("rig.toml").display(),
        out = dir.path().join("out").display(),
    ));
    assert!(summary.exists(), "the robot wrote no summary:\n{out}");
    let robot = json(&summary);
    let report = json(&dir.path().join("out/report.json"));
    let cycles = report["timing"]["cycles"].as_u64().unwrap();
    println!("{out}\nthe Cyclone robot: {robot}");
    assert_eq!(robot["trajectories"].as_u64(), Some(cycles), "{robot}");
    assert_eq!(robot["bad"], serde_json::json!([]), "{robot}");
    // The arm moved (the fingertip went to the notes), inside the left arm's limits.
    let (low, high) = (&robot["lowest"], &robot["highest"]);
    assert!(
        high[3].as_f64().unwrap() - low[3].as_f64().unwrap() > 0.1,
        "{robot}"
    );
    for j in 0..7 {
        assert!(low[j].as_f64().unwrap() >= -3.2 && high[j].as_f64().unwrap() <= 3.2);
    }
    assert!(report.get("stop").is_none(), "{report}");
}

/// A Cyclone DDS client drives `servoscore ros2-sim`: it hears the joint states (the seven
/// joints by name); a trajectory naming a joint the controller does not have is refused
/// (InvalidJoints); one moving joint 1 by 0.3 rad over 1 s is followed (under way at half
/// time, there at the end).
#[test]
fn a_cyclone_dds_client_drives_servoscore_ros2_sim() {
    let python = python();
    let dir = tempfile::tempdir().unwrap();
    let summary = dir.path().join("client.json");
    let out = in_own_network(&format!(
        "{servoscore} ros2-sim --loopback & sim=$!; \
         cd tests/interop/ros2 && {python} client.py --summary {summary}; status=$?; \
         kill -INT $sim; wait $sim; exit $status",
        servoscore = env!("CARGO_BIN_EXE_servoscore"),
        summary = summary.display(),
    ));
    let client = json(&summary);
    println!("{out}\nthe Cyclone client: {client}");
    let names: Vec<&str> = client["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        (1..=7)
            .map(|i| format!("l_arm_joint{i}"))
            .collect::<Vec<_>>()
    );
    let (start, goal) = (
        client["start"].as_f64().unwrap(),
        client["goal"].as_f64().unwrap(),
    );
    let midway = client["midway"][0].as_f64().expect("a state at half time");
    let end = client["end"].as_f64().unwrap();
    assert!(midway > start + 0.03 && midway < goal - 0.03, "{client}");
    assert!((end - goal).abs() < 0.01, "{client}");
    // The bad one was refused with the controller's code, and did not move the arm.
    assert!(
        out.contains("left_arm_controller: refused a trajectory: joint \"r_arm_joint7\" is not one of the controller's")
            && out.contains("(InvalidJoints)")
            && out.contains("1 trajectories followed, 1 refused"),
        "{out}"
    );
}
