//! A joint trajectory as ros2_control's `JointTrajectoryController` follows it: validated
//! against the controller's joints, started at its header stamp (zero: when it arrives) from
//! the state the controller was commanding then, interpolated between points (linear with
//! positions only, cubic with velocities, quintic with accelerations: the controller's
//! default `splines` method), held at its last point. A new trajectory replaces the running one
//! from its own start.

use crate::msgs::JointTrajectory;

/// The result codes of `control_msgs/action/FollowJointTrajectory` (also the reasons a topic
/// trajectory is refused).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i32)]
pub enum ErrorCode {
    Successful = 0,
    InvalidGoal = -1,
    InvalidJoints = -2,
    OldHeaderTimestamp = -3,
    PathToleranceViolated = -4,
    GoalToleranceViolated = -5,
}

/// Why a trajectory was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refused {
    pub code: ErrorCode,
    pub reason: String,
}

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({:?})", self.reason, self.code)
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Knot {
    /// Seconds after the trajectory's start.
    t: f64,
    positions: Vec<f64>,
    velocities: Option<Vec<f64>>,
    accelerations: Option<Vec<f64>>,
}

/// A trajectory being followed, in the controller's joint order.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// When it starts, ns of ROS time.
    start_ns: i64,
    /// The start state (the commanded state when it was accepted) and then its points.
    knots: Vec<Knot>,
}

impl Trajectory {
    /// A trajectory that holds `positions` from `now_ns` on (the controller's state before any
    /// trajectory arrives, and after a cancel).
    pub fn hold(positions: &[f64], now_ns: i64) -> Trajectory {
        Trajectory {
            start_ns: now_ns,
            knots: vec![Knot {
                t: 0.0,
                positions: positions.to_vec(),
                velocities: None,
                accelerations: None,
            }],
        }
    }

    /// Validates `msg` for a controller over `joints` and makes it the trajectory to follow,
    /// starting at its stamp (or `now_ns` when the stamp is zero) from `current` (positions,
    /// velocities). Like the controller, it refuses joints it does not have, a joint named
    /// twice, points whose sizes do not match, times that do not increase, non-finite values
    /// and a trajectory that ended before `now_ns`.
    pub fn accept(
        msg: &JointTrajectory,
        joints: &[String],
        now_ns: i64,
        current: (&[f64], &[f64]),
    ) -> Result<Trajectory, Refused> {
        let refuse = |code, reason: String| Err(Refused { code, reason });
        if msg.points.is_empty() {
            return refuse(
                ErrorCode::InvalidGoal,
                "the trajectory has no points".into(),
            );
        }
        // Where each of the message's joints is in the controller's order.
        let mut order = Vec::with_capacity(msg.joint_names.len());
        for name in &msg.joint_names {
            let Some(j) = joints.iter().position(|n| n == name) else {
                return refuse(
                    ErrorCode::InvalidJoints,
                    format!(
                        "joint {name:?} is not one of the controller's ({})",
                        joints.join(", ")
                    ),
                );
            };
            if order.contains(&j) {
                return refuse(
                    ErrorCode::InvalidJoints,
                    format!("joint {name:?} is named twice"),
                );
            }
            order.push(j);
        }
        if order.len() != joints.len() {
            let missing: Vec<&str> = (0..joints.len())
                .filter(|j| !order.contains(j))
                .map(|j| joints[j].as_str())
                .collect();
            return refuse(
                ErrorCode::InvalidJoints,
                format!(
                    "the trajectory leaves out {} (partial goals are not allowed)",
                    missing.join(", ")
                ),
            );
        }
        let n = joints.len();
        let reorder = |values: &[f64]| {
            let mut out = vec![0.0; n];
            for (k, &j) in order.iter().enumerate() {
                out[j] = values[k];
            }
            out
        };
        let mut knots = vec![Knot {
            t: 0.0,
            positions: current.0.to_vec(),
            velocities: Some(current.1.to_vec()),
            accelerations: None,
        }];
        let mut last_t = 0.0;
        for (i, p) in msg.points.iter().enumerate() {
            let t = p.time_from_start.secs_f64();
            if p.positions.len() != n {
                return refuse(
                    ErrorCode::InvalidGoal,
                    format!(
                        "point {i} has {} positions for {n} joints",
                        p.positions.len()
                    ),
                );
            }
            for (what, values) in [
                ("velocities", &p.velocities),
                ("accelerations", &p.accelerations),
            ] {
                if !values.is_empty() && values.len() != n {
                    return refuse(
                        ErrorCode::InvalidGoal,
                        format!("point {i} has {} {what} for {n} joints", values.len()),
                    );
                }
            }
            let finite = [&p.positions, &p.velocities, &p.accelerations]
                .iter()
                .all(|v| v.iter().all(|x| x.is_finite()));
            if !finite || !t.is_finite() {
                return refuse(ErrorCode::InvalidGoal, format!("point {i} is not finite"));
            }
            if t <= last_t && !(i == 0 && t == 0.0) {
                return refuse(
                    ErrorCode::InvalidGoal,
                    format!(
                        "point {i}'s time_from_start ({t} s) does not come after the one before"
                    ),
                );
            }
            last_t = t;
            knots.push(Knot {
                t,
                positions: reorder(&p.positions),
                velocities: (!p.velocities.is_empty()).then(|| reorder(&p.velocities)),
                accelerations: (!p.accelerations.is_empty()).then(|| reorder(&p.accelerations)),
            });
        }
        // A first point at time 0 is where the trajectory starts: no segment to it.
        if knots[1].t == 0.0 {
            knots.remove(0);
        }
        let start_ns = if msg.header.stamp.is_zero() {
            now_ns
        } else {
            msg.header.stamp.nanos()
        };
        let end_ns = start_ns + (last_t * 1e9) as i64;
        if end_ns < now_ns {
            return refuse(
                ErrorCode::OldHeaderTimestamp,
                format!(
                    "the trajectory ended {:.3} s ago (its header stamp is in the past)",
                    (now_ns - end_ns) as f64 * 1e-9
                ),
            );
        }
        Ok(Trajectory { start_ns, knots })
    }

    /// When its last point is due, ns of ROS time.
    pub fn end_ns(&self) -> i64 {
        self.start_ns + (self.knots.last().map_or(0.0, |k| k.t) * 1e9) as i64
    }

    /// The commanded positions and velocities at `now_ns`, into `positions`/`velocities`.
    pub fn sample(&self, now_ns: i64, positions: &mut [f64], velocities: &mut [f64]) {
        let t = (now_ns - self.start_ns) as f64 * 1e-9;
        let at_knot = |knot: &Knot, positions: &mut [f64], velocities: &mut [f64]| {
            positions.copy_from_slice(&knot.positions);
            match &knot.velocities {
                Some(v) => velocities.copy_from_slice(v),
                None => velocities.fill(0.0),
            }
        };
        let first = &self.knots[0];
        if t <= first.t {
            return at_knot(first, positions, velocities);
        }
        // The first segment that ends at or after t (a whole piece is thousands of knots).
        let k = self.knots[1..].partition_point(|knot| knot.t < t);
        let Some(k) = (k + 1 < self.knots.len()).then_some(k) else {
            // Past the end: held at the last point, at rest.
            let last = &self.knots[self.knots.len() - 1];
            positions.copy_from_slice(&last.positions);
            velocities.fill(0.0);
            return;
        };
        let (a, b) = (&self.knots[k], &self.knots[k + 1]);
        let h = b.t - a.t;
        let s = t - a.t;
        for j in 0..positions.len() {
            let (p0, p1) = (a.positions[j], b.positions[j]);
            match (&b.velocities, &b.accelerations) {
                // Positions only: linear, as the controller does.
                (None, _) => {
                    positions[j] = p0 + (p1 - p0) * s / h;
                    velocities[j] = (p1 - p0) / h;
                }
                (Some(v1), acc) => {
                    let v0 = a.velocities.as_ref().map_or(0.0, |v| v[j]);
                    let v1 = v1[j];
                    match acc {
                        None => {
                            let (p, v) = cubic(p0, v0, p1, v1, h, s);
                            positions[j] = p;
                            velocities[j] = v;
                        }
                        Some(a1) => {
                            let a0 = a.accelerations.as_ref().map_or(0.0, |a| a[j]);
                            let (p, v) = quintic([p0, v0, a0], [p1, v1, a1[j]], h, s);
                            positions[j] = p;
                            velocities[j] = v;
                        }
                    }
                }
            }
        }
    }
}

/// Cubic Hermite from (p0, v0) to (p1, v1) over `h` s, at `s`: position and velocity.
fn cubic(p0: f64, v0: f64, p1: f64, v1: f64, h: f64, s: f64) -> (f64, f64) {
    let c2 = (3.0 * (p1 - p0) - (2.0 * v0 + v1) * h) / (h * h);
    let c3 = (2.0 * (p0 - p1) + (v0 + v1) * h) / (h * h * h);
    (
        p0 + v0 * s + c2 * s * s + c3 * s * s * s,
        v0 + 2.0 * c2 * s + 3.0 * c3 * s * s,
    )
}

/// Quintic from (p, v, a) at 0 to (p, v, a) at `h`, at `s`: position and velocity.
fn quintic(start: [f64; 3], end: [f64; 3], h: f64, s: f64) -> (f64, f64) {
    let [p0, v0, a0] = start;
    let [p1, v1, a1] = end;
    let (h2, h3) = (h * h, h * h * h);
    let c3 = (20.0 * (p1 - p0) - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h2) / (2.0 * h3);
    let c4 = (30.0 * (p0 - p1) + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h2)
        / (2.0 * h3 * h);
    let c5 = (12.0 * (p1 - p0) - 6.0 * (v1 + v0) * h - (a0 - a1) * h2) / (2.0 * h3 * h2);
    let c2 = a0 / 2.0;
    (
        p0 + v0 * s + c2 * s * s + c3 * s.powi(3) + c4 * s.powi(4) + c5 * s.powi(5),
        v0 + 2.0 * c2 * s + 3.0 * c3 * s * s + 4.0 * c4 * s.powi(3) + 5.0 * c5 * s.powi(4),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Duration, Header, JointTrajectoryPoint, Time};

    fn joints() -> Vec<String> {
        vec!["a".into(), "b".into()]
    }

    fn point(t: f64, positions: Vec<f64>, velocities: Vec<f64>) -> JointTrajectoryPoint {
        JointTrajectoryPoint {
            positions,
            velocities,
            time_from_start: Duration::from_secs_f64(t),
            ..Default::default()
        }
    }

    fn msg(names: &[&str], points: Vec<JointTrajectoryPoint>) -> JointTrajectory {
        JointTrajectory {
            header: Header::default(),
            joint_names: names.iter().map(|s| s.to_string()).collect(),
            points,
        }
    }

    fn at(t: &Trajectory, ns: i64) -> (Vec<f64>, Vec<f64>) {
        let (mut p, mut v) = (vec![0.0; 2], vec![0.0; 2]);
        t.sample(ns, &mut p, &mut v);
        (p, v)
    }

    #[test]
    fn positions_only_are_followed_linearly_from_the_current_state_and_held_at_the_end() {
        // Joint order in the message differs from the controller's.
        let m = msg(&["b", "a"], vec![point(1.0, vec![2.0, 1.0], vec![])]);
        let t = Trajectory::accept(&m, &joints(), 1_000, (&[0.0, 0.0], &[0.0, 0.0])).unwrap();
        assert_eq!(at(&t, 1_000).0, [0.0, 0.0]);
        let (p, v) = at(&t, 1_000 + 500_000_000);
        assert!(
            (p[0] - 0.5).abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12,
            "{p:?}"
        );
        assert!((v[0] - 1.0).abs() < 1e-12 && (v[1] - 2.0).abs() < 1e-12);
        assert_eq!(at(&t, 5_000_000_000), (vec![1.0, 2.0], vec![0.0, 0.0]));
        assert_eq!(t.end_ns(), 1_000_001_000);
    }

    #[test]
    fn with_velocities_the_segments_are_cubic_and_meet_both_ends() {
        let m = msg(
            &["a", "b"],
            vec![
                point(1.0, vec![1.0, 0.0], vec![1.0, 0.0]),
                point(2.0, vec![3.0, 0.0], vec![0.0, 0.0]),
            ],
        );
        let t = Trajectory::accept(&m, &joints(), 0, (&[0.0, 0.0], &[0.0, 0.0])).unwrap();
        let (p, v) = at(&t, 1_000_000_000);
        assert!((p[0] - 1.0).abs() < 1e-9 && (v[0] - 1.0).abs() < 1e-9);
        let (p, v) = at(&t, 2_000_000_000);
        assert!((p[0] - 3.0).abs() < 1e-9 && v[0].abs() < 1e-9);
        let (p, _) = at(&t, 1_500_000_000);
        assert!(p[0] > 1.5 && p[0] < 3.0, "{p:?}");
    }

    #[test]
    fn quintic_segments_meet_positions_velocities_and_accelerations() {
        let (p, v) = quintic([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 2.0, 2.0);
        assert!((p - 1.0).abs() < 1e-12 && v.abs() < 1e-12);
        let (p, _) = quintic([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 2.0, 1.0);
        assert!((p - 0.5).abs() < 1e-12);
    }

    #[test]
    fn bad_trajectories_are_refused_with_the_controller_s_codes() {
        let current = ([0.0, 0.0], [0.0, 0.0]);
        let c = (&current.0[..], &current.1[..]);
        let code =
            |m: &JointTrajectory, now| Trajectory::accept(m, &joints(), now, c).unwrap_err().code;
        assert_eq!(
            code(
                &msg(&["a", "x"], vec![point(1.0, vec![0.0, 0.0], vec![])]),
                0
            ),
            ErrorCode::InvalidJoints
        );
        assert_eq!(
            code(&msg(&["a"], vec![point(1.0, vec![0.0], vec![])]), 0),
            ErrorCode::InvalidJoints
        );
        assert_eq!(
            code(
                &msg(&["a", "a"], vec![point(1.0, vec![0.0, 0.0], vec![])]),
                0
            ),
            ErrorCode::InvalidJoints
        );
        assert_eq!(
            code(&msg(&["a", "b"], vec![point(1.0, vec![0.0], vec![])]), 0),
            ErrorCode::InvalidGoal
        );
        assert_eq!(code(&msg(&["a", "b"], vec![]), 0), ErrorCode::InvalidGoal);
        assert_eq!(
            code(
                &msg(
                    &["a", "b"],
                    vec![
                        point(1.0, vec![0.0, 0.0], vec![]),
                        point(1.0, vec![0.0, 0.0], vec![])
                    ]
                ),
                0
            ),
            ErrorCode::InvalidGoal
        );
        assert_eq!(
            code(
                &msg(&["a", "b"], vec![point(1.0, vec![f64::NAN, 0.0], vec![])]),
                0
            ),
            ErrorCode::InvalidGoal
        );
        let mut old = msg(&["a", "b"], vec![point(1.0, vec![0.0, 0.0], vec![])]);
        old.header.stamp = Time::from_nanos(1_000_000_000);
        assert_eq!(code(&old, 3_000_000_000), ErrorCode::OldHeaderTimestamp);
    }

    #[test]
    fn a_first_point_at_time_zero_is_commanded_at_once() {
        let m = msg(
            &["a", "b"],
            vec![point(0.0, vec![1.0, 2.0], vec![0.5, 0.0])],
        );
        let t = Trajectory::accept(&m, &joints(), 7, (&[0.0, 0.0], &[0.0, 0.0])).unwrap();
        assert_eq!(at(&t, 7), (vec![1.0, 2.0], vec![0.5, 0.0]));
        assert_eq!(at(&t, 1_000_000_000).0, [1.0, 2.0]);
    }

    #[test]
    fn a_stamped_trajectory_starts_at_its_stamp_not_on_arrival() {
        let mut m = msg(&["a", "b"], vec![point(1.0, vec![1.0, 1.0], vec![])]);
        m.header.stamp = Time::from_nanos(2_000_000_000);
        let t = Trajectory::accept(&m, &joints(), 0, (&[0.0, 0.0], &[0.0, 0.0])).unwrap();
        assert_eq!(at(&t, 1_000_000_000).0, [0.0, 0.0]);
        assert!((at(&t, 2_500_000_000).0[0] - 0.5).abs() < 1e-12);
    }
}
