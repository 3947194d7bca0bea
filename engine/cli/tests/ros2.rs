//! Playing through ROS 2: `servoscore ros2-sim` serves the simulated arm as a ROS 2 robot and
//! `servoscore play --rig rigs/sim-ros2*.toml` plays through the `ros2` hardware plugin, two
//! processes talking DDS (docs/ros2.md). Built with `--features ros2`.
//!
//! Every test runs its processes inside a network namespace of its own (`unshare --net`, its
//! loopback brought up with a multicast route), so no DDS packet can leave the machine and two
//! tests never see each other's robots. That needs root (CI runs as root).
#![cfg(feature = "ros2")]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn servoscore() -> &'static str {
    env!("CARGO_BIN_EXE_servoscore")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A robot (`servoscore ros2-sim ARGS`) in a network namespace of its own; dropped: killed.
struct Robot {
    child: Child,
}

impl Robot {
    fn start(args: &[&str]) -> Robot {
        let script = format!(
            "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec {} ros2-sim {}",
            servoscore(),
            args.join(" ")
        );
        let child = Command::new("unshare")
            .args(["--net", "--", "sh", "-c", &script])
            .current_dir(workspace())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("unshare runs (util-linux)");
        let mut robot = Robot { child };
        // Ready once its network namespace is not this process's any more and it has printed
        // its line (it serves from then on).
        let started = Instant::now();
        loop {
            if let Ok(Some(status)) = robot.child.try_wait() {
                let o = robot.child.wait_with_output_ref();
                panic!(
                    "`servoscore ros2-sim` ended at once ({status}); it needs root for `unshare --net`:\n{o}"
                );
            }
            if robot.in_own_namespace() {
                break;
            }
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "ros2-sim did not start"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        robot
    }

    fn in_own_namespace(&self) -> bool {
        let ns = |pid: String| std::fs::read_link(format!("/proc/{pid}/ns/net")).ok();
        let exe = std::fs::read_link(format!("/proc/{}/exe", self.child.id())).ok();
        exe.is_some_and(|e| e.ends_with("servoscore"))
            && ns(self.child.id().to_string()) != ns("self".into())
    }

    /// `servoscore ARGS` in the robot's network namespace.
    fn servoscore(&self) -> Command {
        let mut c = Command::new("nsenter");
        c.arg(format!("--net=/proc/{}/ns/net", self.child.id()))
            .arg("--")
            .arg(servoscore())
            .current_dir(workspace());
        c
    }

    fn signal(&self, signal: &str) {
        let sent = Command::new("kill")
            .args([&format!("-{signal}"), &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(sent.success());
    }

    /// Stops it with Ctrl-C's signal; what it printed.
    fn stop(mut self) -> String {
        self.signal("INT");
        self.child.wait_with_output_ref()
    }
}

trait OutputText {
    fn wait_with_output_ref(&mut self) -> String;
}

impl OutputText for Child {
    fn wait_with_output_ref(&mut self) -> String {
        use std::io::Read;
        let _ = self.wait();
        let mut out = String::new();
        if let Some(s) = self.stdout.as_mut() {
            let _ = s.read_to_string(&mut out);
        }
        if let Some(s) = self.stderr.as_mut() {
            let _ = s.read_to_string(&mut out);
        }
        out
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The wall-clock tests run one at a time: each is about a robot keeping its rate, and two at
/// once on two cores starve each other's DDS threads.
static WALL_CLOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn wall_clock_alone() -> std::sync::MutexGuard<'static, ()> {
    WALL_CLOCK
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn report(out: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

fn play(command: &mut Command, rig: &Path, out: &Path) -> Output {
    command
        .args(["play", "scores/mary.score", "--rig"])
        .arg(rig)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// A copy of a shipped ROS 2 rig with some lines changed (`key = value` replaced).
fn rig_with(dir: &Path, rig: &str, changes: &[(&str, &str)]) -> PathBuf {
    let mut text = std::fs::read_to_string(workspace().join("rigs").join(rig)).unwrap();
    for (key, value) in changes {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("{key} =")))
            .unwrap_or_else(|| panic!("{rig} has no {key}"))
            .to_string();
        text = text.replace(&line, &format!("{key} = {value}"));
    }
    let path = dir.join(rig);
    std::fs::write(&path, text).unwrap();
    path
}

/// The done-when of docs/ros2.md: Mary through ROS 2 on the simulated clock plays 26 of 26
/// and judges every note as the in-process simulator does (cents within 1, onsets within one
/// controller period; measured: identical).
#[test]
fn mary_through_ros2_in_lock_step_matches_the_in_process_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::start(&["--lock-step", "--loopback"]);
    let o = play(
        &mut robot.servoscore(),
        &workspace().join("rigs/sim-ros2-lockstep.toml"),
        &dir.path().join("ros2"),
    );
    let said = robot.stop();
    assert!(
        o.status.success(),
        "{}{}\nros2-sim: {said}",
        text(&o.stdout),
        text(&o.stderr)
    );
    assert!(
        text(&o.stdout).contains("26 notes: 26 heard"),
        "{}",
        text(&o.stdout)
    );
    assert!(
        said.contains("5149 trajectories followed, 0 refused"),
        "{said}"
    );
    let sim = in_process_report(&dir.path().join("sim"));
    let ros2 = report(&dir.path().join("ros2"));
    let (cents, onset) = largest_differences(&ros2, &sim);
    println!(
        "ROS 2 (lock-step) against in-process: cents within {cents:.4}, onsets within {onset:.3} ms"
    );
    assert!(
        cents < 1.0 && onset < 5.0,
        "cents {cents}, onsets {onset} ms"
    );
}

/// No robot on the graph: `play` says what it waited for and what to check.
#[test]
fn without_a_robot_play_says_it_heard_no_joint_states() {
    let dir = tempfile::tempdir().unwrap();
    let rig = rig_with(
        dir.path(),
        "sim-ros2-lockstep.toml",
        &[("timeout_ms", "1500")],
    );
    // A network namespace with nobody else in it.
    let script = format!(
        "ip link set lo up && exec {} play scores/mary.score --rig {} --out {}",
        servoscore(),
        rig.display(),
        dir.path().join("out").display()
    );
    let o = Command::new("unshare")
        .args(["--net", "--", "sh", "-c", &script])
        .current_dir(workspace())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("no joint states on /joint_states within 1.5 s")
            && stderr.contains("is the robot's bringup running"),
        "{stderr}"
    );
}

/// A robot in another namespace is another robot: its topics are not this rig's.
#[test]
fn a_robot_in_another_namespace_is_not_heard() {
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::start(&["--lock-step", "--loopback", "--namespace", "/other"]);
    let rig = rig_with(
        dir.path(),
        "sim-ros2-lockstep.toml",
        &[("timeout_ms", "1500")],
    );
    let o = play(&mut robot.servoscore(), &rig, &dir.path().join("out"));
    assert_eq!(o.status.code(), Some(1));
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("no joint states on /joint_states within 1.5 s"),
        "{stderr}"
    );
    // In its own namespace it is heard.
    let rig = rig_with(
        dir.path(),
        "sim-ros2-lockstep.toml",
        &[("namespace", "\"/other\"")],
    );
    let o = play(&mut robot.servoscore(), &rig, &dir.path().join("other"));
    assert!(o.status.success(), "{}", text(&o.stderr));
}

/// The robot is there but not the controller the rig names: the error says which topics do
/// have readers.
#[test]
fn a_missing_controller_is_named_with_the_topics_that_are_there() {
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::start(&[
        "--lock-step",
        "--loopback",
        "--controller",
        "right_arm_controller",
    ]);
    let rig = rig_with(
        dir.path(),
        "sim-ros2-lockstep.toml",
        &[("timeout_ms", "1500")],
    );
    let o = play(&mut robot.servoscore(), &rig, &dir.path().join("out"));
    assert_eq!(o.status.code(), Some(1));
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains("no controller listens on /left_arm_controller/joint_trajectory")
            && stderr.contains("rt/right_arm_controller/joint_trajectory"),
        "{stderr}"
    );
}

/// A robot whose joints are not the rig's arm (here the right arm served, the rig's the left):
/// refused at the start, naming the joint and what the robot has.
#[test]
fn a_robot_with_other_joints_is_refused_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::start(&[
        "--lock-step",
        "--loopback",
        "--rig",
        "rigs/sciurus17-right-arm.toml",
    ]);
    let o = play(
        &mut robot.servoscore(),
        &workspace().join("rigs/sim-ros2-lockstep.toml"),
        &dir.path().join("out"),
    );
    assert_eq!(o.status.code(), Some(1));
    let stderr = text(&o.stderr);
    assert!(
        stderr.contains(
            "the robot's joint states have no joint l_arm_joint1 (they name r_arm_joint1,"
        ) && stderr.contains("the rig's [robot] must be the robot's arm"),
        "{stderr}"
    );
}

/// `play` of Mary on the shipped wall-clock rig (DDS on loopback) against `robot`, its output
/// piped, into `dir`/out.
fn play_on_the_wall_clock(robot: &Robot, dir: &Path) -> Child {
    let rig = rig_with(dir, "sim-ros2.toml", &[("interfaces", "[\"127.0.0.1\"]")]);
    robot
        .servoscore()
        .args(["play", "scores/mary.score", "--rig"])
        .arg(&rig)
        .arg("--out")
        .arg(dir.join("out"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The robot stops publishing mid-piece (its process stopped): the states go stale, and the
/// run stops safely saying the lift could not be confirmed, on the wall clock as a real robot.
#[test]
fn stale_joint_states_mid_piece_stop_the_run_safely() {
    let _alone = wall_clock_alone();
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::start(&["--loopback"]);
    let child = play_on_the_wall_clock(&robot, dir.path());
    // Well into the piece (the lead-in and a few notes), then the robot freezes.
    std::thread::sleep(Duration::from_secs(6));
    robot.signal("STOP");
    let o = child.wait_with_output().unwrap();
    robot.signal("CONT");
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("stopped safely")
            && stderr.contains("the joint states on /joint_states are")
            && stderr.contains("the finger was lifted but not confirmed"),
        "{stderr}"
    );
    let stop = &report(&dir.path().join("out"))["stop"];
    assert_eq!(stop["finger"]["state"], "lifted_not_confirmed", "{stop}");
}

/// Ctrl-C mid-piece through ROS 2: the lift goes over DDS and is confirmed from the robot's
/// joint states. On the wall clock: a machine loaded to twice its cores has starved the
/// robot's DDS threads for 300 ms, which stops the run first (stale states, also a safe
/// stop); such a run is tried again, at most three times.
#[test]
fn ctrl_c_mid_piece_lifts_the_finger_through_ros2_and_confirms_it() {
    let _alone = wall_clock_alone();
    let mut seen = Vec::new();
    for _ in 0..3 {
        let dir = tempfile::tempdir().unwrap();
        let robot = Robot::start(&["--loopback"]);
        let child = play_on_the_wall_clock(&robot, dir.path());
        std::thread::sleep(Duration::from_secs(6));
        // nsenter execs servoscore: the child is the player itself.
        let _ = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
        let o = child.wait_with_output().unwrap();
        let stderr = text(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{stderr}");
        assert!(stderr.contains("stopped safely"), "{stderr}");
        if stderr.contains("interrupted") {
            assert!(
                stderr.contains("the finger was lifted (confirmed:"),
                "{stderr}"
            );
            let stop = &report(&dir.path().join("out"))["stop"];
            assert_eq!(stop["finger"]["state"], "lifted_confirmed", "{stop}");
            return;
        }
        eprintln!("not the interrupt's stop: {stderr}");
        seen.push(stderr);
    }
    panic!("no run was stopped by the interrupt:\n{}", seen.join("\n"));
}

/// Mary played by the in-process simulator into `out`: its report.
fn in_process_report(out: &Path) -> Value {
    let o = Command::new(servoscore())
        .current_dir(workspace())
        .args(["play", "scores/mary.score", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    report(out)
}

/// Per note, the largest difference between two reports' cents and onset errors.
fn largest_differences(a: &Value, b: &Value) -> (f64, f64) {
    let (mut cents, mut onset) = (0.0f64, 0.0f64);
    for (a, b) in a["notes"]
        .as_array()
        .unwrap()
        .iter()
        .zip(b["notes"].as_array().unwrap())
    {
        cents = cents
            .max((a["cents_error"].as_f64().unwrap() - b["cents_error"].as_f64().unwrap()).abs());
        onset = onset.max(
            (a["onset_error_ms"].as_f64().unwrap() - b["onset_error_ms"].as_f64().unwrap()).abs(),
        );
    }
    (cents, onset)
}

/// The done-when on the wall clock: `servoscore ros2-sim` and `play --rig rigs/sim-ros2.toml`
/// (the piece as one FollowJointTrajectory goal) play 26 of 26 and judge every note as the
/// in-process simulator does (cents within 1, onsets within one controller period, 5 ms). A
/// machine loaded to twice its cores can starve the robot's DDS threads for a stale-state
/// stop: such a run is tried again, at most three times.
#[test]
fn mary_as_one_follow_joint_trajectory_goal_plays_like_the_in_process_simulator() {
    let _alone = wall_clock_alone();
    let dir = tempfile::tempdir().unwrap();
    let sim = in_process_report(&dir.path().join("sim"));
    let mut seen = Vec::new();
    for attempt in 0..3 {
        let run = dir.path().join(format!("run{attempt}"));
        std::fs::create_dir_all(&run).unwrap();
        let robot = Robot::start(&["--loopback"]);
        let o = play_on_the_wall_clock(&robot, &run)
            .wait_with_output()
            .unwrap();
        let said = robot.stop();
        let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
        if !o.status.success() || !stdout.contains("26 notes: 26 heard") {
            eprintln!("attempt {attempt} did not play through: {stdout}{stderr}\nros2-sim: {said}");
            seen.push(format!("{stdout}{stderr}"));
            continue;
        }
        // One goal for the piece, nothing refused.
        assert!(said.contains("accepted a goal of"), "{said}");
        assert!(said.contains("a goal succeeded"), "{said}");
        assert!(said.contains(", 0 refused"), "{said}");
        let (cents, onset) = largest_differences(&report(&run.join("out")), &sim);
        println!(
            "ROS 2 (one FollowJointTrajectory goal, wall clock) against in-process: cents within {cents:.4}, onsets within {onset:.3} ms"
        );
        assert!(
            cents < 1.0 && onset <= 5.0,
            "cents {cents}, onsets {onset} ms"
        );
        return;
    }
    panic!("no run played through:\n{}", seen.join("\n"));
}

/// Mary on the wall clock against `servoscore ros2-sim ARGS`, a run that must fail (exit 1):
/// its folder, the player's standard error and what the robot said.
fn a_failed_play_against(args: &[&str]) -> (tempfile::TempDir, String, String) {
    let _alone = wall_clock_alone();
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::start(args);
    let o = play_on_the_wall_clock(&robot, dir.path())
        .wait_with_output()
        .unwrap();
    let said = robot.stop();
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}\nros2-sim: {said}");
    (dir, stderr, said)
}

/// A controller loaded but not active rejects the piece's goal: `play` says so before
/// anything moved, and what to check.
#[test]
fn an_inactive_controller_rejects_the_goal_before_anything_moves() {
    let (_dir, stderr, said) = a_failed_play_against(&["--loopback", "--inactive"]);
    assert!(
        stderr.contains("left_arm_controller rejected the piece's goal")
            && stderr.contains("ros2 control list_controllers")
            && !stderr.contains("stopped safely"),
        "{stderr}"
    );
    assert!(
        said.contains("rejected a goal: the controller is not active"),
        "{said}"
    );
}

/// The controller is switched off mid-piece: its goal ends aborted, and the run stops safely
/// naming the controller's words. (What the stop says of the finger is what the joint states
/// show: the controller ignores the lift and holds where it stopped, on the stem or between
/// notes.)
#[test]
fn a_controller_deactivated_mid_piece_aborts_the_goal_and_the_run_stops_safely() {
    let (dir, stderr, said) = a_failed_play_against(&["--loopback", "--deactivate-after", "5"]);
    assert!(
        stderr.contains("stopped safely")
            && stderr.contains("left_arm_controller ended the piece's goal")
            && stderr.contains("aborted")
            && stderr.contains("the controller was deactivated"),
        "{stderr}\nros2-sim: {said}"
    );
    assert!(
        said.contains("aborted its goal: the controller was deactivated"),
        "{said}"
    );
    let stop = &report(&dir.path().join("out"))["stop"];
    assert!(stop["finger"]["state"].is_string(), "{stop}");
}

/// `calibrate` through ROS 2 (the scale search decides each goal from what it heard, so its
/// goals stream on the topic): on the simulated clock it finds every point where the
/// in-process simulator does.
#[test]
fn calibrate_through_ros2_in_lock_step_finds_the_in_process_points() {
    let dir = tempfile::tempdir().unwrap();
    let robot = Robot::start(&["--lock-step", "--loopback"]);
    let calibrate = |command: &mut Command, rig: &[&str], out: &Path| {
        let o = command
            .args(["calibrate", "--notes", "c4,e4,g4", "-o"])
            .arg(out)
            .args(rig)
            .output()
            .unwrap();
        let said = format!("{}{}", text(&o.stdout), text(&o.stderr));
        assert!(o.status.success(), "{said}");
        said
    };
    let through_ros2 = calibrate(
        &mut robot.servoscore(),
        &["--rig", "rigs/sim-ros2-lockstep.toml"],
        &dir.path().join("ros2.toml"),
    );
    drop(robot);
    let mut in_process = Command::new(servoscore());
    in_process.current_dir(workspace());
    let in_process = calibrate(&mut in_process, &[], &dir.path().join("sim.toml"));
    // The lines that say where each pitch was found and how the map checks.
    let found = |out: &str| -> Vec<String> {
        out.lines()
            .filter(|l| l.contains(" found at ") || l.contains(" at ") && l.contains("cents"))
            .map(str::to_string)
            .collect()
    };
    assert_eq!(found(&through_ros2).len(), 6, "{through_ros2}");
    assert_eq!(found(&through_ros2), found(&in_process));
    let points = |file: &str| -> String {
        std::fs::read_to_string(dir.path().join(file))
            .unwrap()
            .lines()
            .filter(|l| {
                ["hz =", "position_mm =", "measured_hz ="]
                    .iter()
                    .any(|key| l.starts_with(key))
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert!(!points("ros2.toml").is_empty());
    assert_eq!(points("ros2.toml"), points("sim.toml"));
}

/// Two computers, as in the study: two network namespaces joined by a veth pair (10.77.0.1 and
/// .2, multicast routed over it), nothing else in them. The robot and the player run on the
/// first; `servoscore ros2-listen` on the second hears the robot's sound over DDS and
/// publishes the pitch track. Its track, cut into the runs of steady voiced frames, has the
/// melody of the player's own report (its changes of pitch: a repeated note's short lift may
/// not reach the listener's frames), each within 3 cents of what the player measured.
#[test]
fn a_second_computer_listens_over_ros2_and_hears_the_notes_the_player_measured() {
    let _alone = wall_clock_alone();
    let dir = tempfile::tempdir().unwrap();
    // The two computers: a namespace each, held by a sleeping process.
    let hold = || {
        Command::new("unshare")
            .args(["--net", "--", "sleep", "600"])
            .spawn()
            .expect("unshare runs (util-linux)")
    };
    let (mut first, mut second) = (hold(), hold());
    let net = |c: &Child| format!("/proc/{}/ns/net", c.id());
    // Wait until both are in namespaces of their own.
    let own =
        |c: &Child| std::fs::read_link(net(c)).ok() != std::fs::read_link("/proc/self/ns/net").ok();
    let started = Instant::now();
    while !(own(&first) && own(&second)) {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "unshare did not start"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let (a, b) = (
        format!("ssa{}", std::process::id() % 10000),
        format!("ssb{}", std::process::id() % 10000),
    );
    let sh = |script: &str| {
        let o = Command::new("sh").args(["-c", script]).output().unwrap();
        assert!(o.status.success(), "{script}: {}", text(&o.stderr));
    };
    sh(&format!(
        "ip link add {a} type veth peer name {b} && ip link set {a} netns {} && ip link set {b} netns {}",
        first.id(),
        second.id()
    ));
    for (c, dev, ip) in [(&first, &a, "10.77.0.1"), (&second, &b, "10.77.0.2")] {
        sh(&format!(
            "nsenter --net={} sh -c 'ip link set lo up && ip addr add {ip}/24 dev {dev} && ip link set {dev} up && ip link set {dev} multicast on && ip route add 224.0.0.0/4 dev {dev}'",
            net(c)
        ));
    }
    let on = |c: &Child, args: &[&str]| {
        let mut command = Command::new("nsenter");
        command
            .arg(format!("--net={}", net(c)))
            .arg("--")
            .arg(servoscore())
            .args(args)
            .current_dir(workspace())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        command
    };
    let track = dir.path().join("track.csv");
    let listener = on(&second, &["ros2-listen", "--out", track.to_str().unwrap()])
        .spawn()
        .unwrap();
    let mut robot = on(&first, &["ros2-sim"]).spawn().unwrap();
    std::thread::sleep(Duration::from_secs(1));
    let rig = dir.path().join("sim-ros2.toml");
    std::fs::copy(workspace().join("rigs/sim-ros2.toml"), &rig).unwrap();
    let played = on(&first, &["play", "scores/mary.score", "--rig"])
        .arg(&rig)
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    // The last sound has crossed the network well within a second: then Ctrl-C (nsenter
    // execs servoscore, so the child is the listener itself).
    std::thread::sleep(Duration::from_secs(1));
    let _ = Command::new("kill")
        .args(["-INT", &listener.id().to_string()])
        .status();
    let heard = listener.wait_with_output().unwrap();
    let _ = Command::new("kill")
        .args(["-INT", &robot.id().to_string()])
        .status();
    let _ = robot.wait();
    for c in [&mut first, &mut second] {
        let _ = c.kill();
        let _ = c.wait();
    }
    assert!(
        played.status.success() && text(&played.stdout).contains("26 notes: 26 heard"),
        "{}{}",
        text(&played.stdout),
        text(&played.stderr)
    );
    assert!(
        heard.status.success(),
        "{}{}",
        text(&heard.stdout),
        text(&heard.stderr)
    );
    // The runs of steady voiced frames (each within 20 cents of the run's first, 8 or more).
    let cents = |a: f64, b: f64| 1200.0 * (a / b).log2();
    let frames: Vec<f64> = std::fs::read_to_string(&track)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    let mut runs: Vec<Vec<f64>> = Vec::new();
    let mut run: Vec<f64> = Vec::new();
    for hz in frames.iter().copied().chain([0.0]) {
        if hz > 0.0 && run.first().is_none_or(|&f| cents(hz, f).abs() < 20.0) {
            run.push(hz);
            continue;
        }
        if run.len() >= 8 {
            runs.push(std::mem::take(&mut run));
        }
        run.clear();
        if hz > 0.0 {
            run.push(hz);
        }
    }
    let median = |v: &[f64]| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let notes: Vec<f64> = report(&dir.path().join("out"))["notes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n["measured_hz"].as_f64().unwrap())
        .collect();
    let listened: Vec<f64> = runs.iter().map(|r| median(r)).collect();
    // A repeated note's lift can be shorter than the detector's voicing hold bridges (on a
    // loaded machine more of them are: 25 and 19 runs for 26 notes were seen): the listener
    // then hears the two as one run. So both sides are compared as their sequences of changes
    // of pitch (a note that repeats the one before, within 20 cents, joins it).
    let changes = |hz: &[f64]| -> Vec<f64> {
        let mut out: Vec<f64> = Vec::new();
        for &h in hz {
            if out.last().is_none_or(|&l| cents(h, l).abs() >= 20.0) {
                out.push(h);
            }
        }
        out
    };
    let (heard_changes, measured_changes) = (changes(&listened), changes(&notes));
    println!(
        "the second computer heard {} runs ({} changes of pitch; the player: {} notes, {} changes) in {} frames: {}",
        listened.len(),
        heard_changes.len(),
        notes.len(),
        measured_changes.len(),
        frames.len(),
        text(&heard.stdout).trim()
    );
    assert_eq!(
        heard_changes.len(),
        measured_changes.len(),
        "heard {listened:?}\nmeasured {notes:?}"
    );
    let worst = heard_changes
        .iter()
        .zip(&measured_changes)
        .map(|(&l, &n)| cents(l, n).abs())
        .fold(0.0f64, f64::max);
    println!("each within {worst:.3} cents of the player's measurement");
    assert!(worst < 3.0, "worst {worst} cents");
}
