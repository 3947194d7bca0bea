//! What the ROS 2 path adds: `servoscore ros2-sim` on the wall clock, measured from a DDS node
//! in this process, against the in-process simulator.
//!
//! - **Joint-state period**: the intervals between `/joint_states` messages as they arrive here
//!   (the robot publishes every 5 ms at 200 Hz): p50, p99, max.
//! - **Step latency**: a trajectory moving joint 1 by 0.05 rad is sent; the time until a joint
//!   state shows it 0.005 rad on its way. The in-process simulator's figure is the same step
//!   written with `write_goals`, counted in its periods.
//!
//! `cargo bench -p servoscore-cli --features ros2 --bench ros2` (about 20 s). It re-runs itself
//! in a network namespace of its own (`unshare --net`, root), so no DDS packet leaves the
//! machine. A measurement, not a test: nothing passes or fails on a figure.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use servoscore_plugin_sdk::abi::GOAL_POSITION;
use servoscore_plugin_sdk::{Hardware, JointGoal, JointState};
use servoscore_ros2::dds;
use servoscore_ros2::msgs::{self, JointTrajectory, JointTrajectoryPoint};

const BIN: &str = env!("CARGO_BIN_EXE_servoscore");
const STEPS: usize = 40;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Robot(Child);

impl Drop for Robot {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-INT", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn summary(name: &str, mut values: Vec<f64>) -> String {
    values.sort_by(f64::total_cmp);
    format!(
        "| {name} | {} | {:.2} | {:.2} | {:.2} |",
        values.len(),
        percentile(&values, 0.5),
        percentile(&values, 0.99),
        values[values.len() - 1]
    )
}

fn main() {
    if std::env::var_os("SERVOSCORE_BENCH_NETNS").is_none() {
        let me = std::env::current_exe().unwrap();
        let status = Command::new("unshare")
            .args(["--net", "--", "sh", "-c"])
            .arg(format!(
                "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && SERVOSCORE_BENCH_NETNS=1 exec {} \"$@\"",
                me.display()
            ))
            .arg("sh")
            .args(std::env::args().skip(1))
            .status()
            .expect("unshare runs (util-linux; root)");
        std::process::exit(status.code().unwrap_or(1));
    }
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let robot = Robot(
        Command::new(BIN)
            .args(["ros2-sim", "--loopback"])
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("servoscore ros2-sim runs"),
    );
    let (_context, mut node) = dds::node(0, &["127.0.0.1".parse().unwrap()], "/", "bench").unwrap();
    let qos = dds::reliable(64);
    let s = node
        .create_topic(
            &dds::name("/joint_states").unwrap(),
            msgs::joint_state_type(),
            &qos,
        )
        .unwrap();
    let states = node
        .create_subscription::<msgs::JointState>(&s, None)
        .unwrap();
    let t = node
        .create_topic(
            &dds::name("/left_arm_controller/joint_trajectory").unwrap(),
            msgs::joint_trajectory_type(),
            &qos,
        )
        .unwrap();
    let trajectories = node.create_publisher::<JointTrajectory>(&t, None).unwrap();
    // The first joint state, then 10 s of arrivals.
    let newest = |timeout: Duration| -> Option<(msgs::JointState, Instant)> {
        let began = Instant::now();
        let mut got = None;
        while began.elapsed() < timeout {
            while let Ok(Some((m, _))) = states.take() {
                got = Some((m, Instant::now()));
            }
            if got.is_some() {
                return got;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        None
    };
    let (first, _) = newest(Duration::from_secs(30)).expect("ros2-sim's joint states");
    let mut intervals = Vec::new();
    let mut last = Instant::now();
    let began = Instant::now();
    while began.elapsed() < Duration::from_secs(10) {
        while let Ok(Some(_)) = states.take() {
            let now = Instant::now();
            intervals.push((now - last).as_secs_f64() * 1000.0);
            last = now;
        }
        std::thread::sleep(Duration::from_micros(100));
    }
    intervals.remove(0);
    // Step latency through ROS 2.
    let mut hold = first.position.clone();
    let mut ros2 = Vec::new();
    for k in 0..STEPS {
        let (before, _) = newest(Duration::from_secs(5)).unwrap();
        let start = before.position[0];
        hold[0] = if k % 2 == 0 {
            start + 0.05
        } else {
            start - 0.05
        };
        let sent = Instant::now();
        trajectories
            .publish(JointTrajectory {
                joint_names: first.name.clone(),
                points: vec![JointTrajectoryPoint {
                    positions: hold.clone(),
                    ..Default::default()
                }],
                ..Default::default()
            })
            .unwrap();
        loop {
            let (m, at) = newest(Duration::from_secs(5)).expect("joint states go on");
            if (m.position[0] - start).abs() > 0.005 {
                ros2.push((at - sent).as_secs_f64() * 1000.0);
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    drop(robot);
    // The same step in-process: periods of the simulator until it shows.
    let mut sim = servoscore_sim::Sim::new(&servoscore_sim::SimConfig::default()).unwrap();
    sim.open().unwrap();
    let period_ms = 1000.0 / servoscore_sim::SimConfig::default().rate_hz;
    let mut measured = vec![JointState::default(); 7];
    let angles = sim.angles();
    let mut goals: Vec<JointGoal> = angles
        .iter()
        .map(|&position| JointGoal {
            position,
            mode: GOAL_POSITION,
            ..Default::default()
        })
        .collect();
    for _ in 0..100 {
        sim.write_goals(&goals).unwrap();
        sim.read_states(&mut measured).unwrap();
    }
    let mut in_process = Vec::new();
    for k in 0..STEPS {
        let start = measured[0].position;
        goals[0].position = if k % 2 == 0 {
            start + 0.05
        } else {
            start - 0.05
        };
        let mut periods = 0;
        loop {
            sim.write_goals(&goals).unwrap();
            sim.read_states(&mut measured).unwrap();
            periods += 1;
            if (measured[0].position - start).abs() > 0.005 {
                break;
            }
        }
        in_process.push(f64::from(periods) * period_ms);
        for _ in 0..60 {
            sim.write_goals(&goals).unwrap();
            sim.read_states(&mut measured).unwrap();
        }
    }
    println!("| measured | samples | p50 ms | p99 ms | max ms |");
    println!("|---|---|---|---|---|");
    println!(
        "{}",
        summary("joint-state period through ROS 2 (200 Hz: 5 ms)", intervals)
    );
    println!(
        "{}",
        summary("step latency through ROS 2 (sent → 0.005 rad seen)", ros2)
    );
    println!(
        "{}",
        summary("step latency in-process (simulated periods)", in_process)
    );
}
