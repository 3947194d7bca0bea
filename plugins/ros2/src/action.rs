//! `control_msgs/action/FollowJointTrajectory` on both sides: the QoS and names ROS 2 gives an
//! action, and [`GoalServer`], the goal bookkeeping of the simulated robot's
//! `JointTrajectoryController` (accept or reject a goal, one goal at a time, a new one preempts
//! the running one, cancel, the result when it ends, the status list).
//!
//! The semantics are ros2_controllers' (Humble): a goal is refused while the controller is not
//! active and when its trajectory is invalid; an accepted goal replaces whatever was followed;
//! a preempted goal ends canceled ("a new goal came"); a canceled one makes the controller
//! hold where it is; a goal succeeds once its last point is due.

use std::collections::BTreeMap;

use ros2_client::action::{ActionClientQosPolicies, GetResultResponse, SendGoalResponse};
use ros2_client::action::{
    ActionServer, ActionServerQosPolicies, CancelGoalResponse, GoalId, GoalInfo, GoalStatusEnum,
};
use ros2_client::action_msgs::{CancelGoalResponseEnum, GoalStatus, GoalStatusArray};
use ros2_client::builtin_interfaces;
use ros2_client::{Node, ServiceMapping};
use serde::Deserialize;

use crate::jtc::{ErrorCode, Refused, Trajectory};
use crate::msgs::{
    FollowJointTrajectoryFeedback, FollowJointTrajectoryGoal, FollowJointTrajectoryResult,
};
use crate::{Ros2Error, dds};

/// The server and client of one controller's action.
pub type FollowServer = ActionServer<
    FollowJointTrajectoryGoal,
    FollowJointTrajectoryResult,
    FollowJointTrajectoryFeedback,
>;
pub type FollowClient = ros2_client::action::ActionClient<
    FollowJointTrajectoryGoal,
    FollowJointTrajectoryResult,
    FollowJointTrajectoryFeedback,
>;

/// The action's name under a controller: `<controller>/follow_joint_trajectory`.
pub fn action_name(namespace: &str, controller: &str) -> String {
    dds::resolve(namespace, &format!("{controller}/follow_joint_trajectory"))
}

/// The DDS topic a server reads its goal requests from (for discovery: whether a controller
/// serves the action), as the Fast DDS / Connext ("enhanced") request-reply mapping names it.
pub fn goal_request_topic(namespace: &str, controller: &str) -> String {
    format!(
        "rq{}/_action/send_goalRequest",
        action_name(namespace, controller)
    )
}

/// The DDS topic a server answers goal requests on.
pub fn goal_reply_topic(namespace: &str, controller: &str) -> String {
    format!(
        "rr{}/_action/send_goalReply",
        action_name(namespace, controller)
    )
}

/// rcl_action's defaults: the services and feedback reliable and volatile (the last 10 kept),
/// the status list transient-local (a client that joins late hears it).
fn services_qos() -> ros2_client::QosProfile {
    dds::reliable(10)
}

pub fn server_qos() -> ActionServerQosPolicies {
    ActionServerQosPolicies {
        goal_service: services_qos(),
        result_service: services_qos(),
        cancel_service: services_qos(),
        feedback_publisher: services_qos(),
        status_publisher: dds::latched(),
    }
}

pub fn client_qos() -> ActionClientQosPolicies {
    ActionClientQosPolicies {
        goal_service: services_qos(),
        result_service: services_qos(),
        cancel_service: services_qos(),
        feedback_subscription: services_qos(),
        status_subscription: dds::latched(),
    }
}

/// The request-reply mapping both sides use: the "enhanced" one of Fast DDS, Humble's default
/// middleware (rmw_fastrtps_cpp).
pub const SERVICE_MAPPING: ServiceMapping = ServiceMapping::Enhanced;

pub fn server(node: &mut Node, namespace: &str, controller: &str) -> Result<FollowServer, String> {
    let name = action_name(namespace, controller);
    node.create_action_server(
        SERVICE_MAPPING,
        &dds::name(&name).map_err(|e| e.to_string())?,
        &crate::msgs::follow_joint_trajectory_type(),
        server_qos(),
    )
    .map_err(|e| format!("the action {name}: {e:?}"))
}

pub fn client(node: &mut Node, namespace: &str, controller: &str) -> Result<FollowClient, String> {
    let name = action_name(namespace, controller);
    node.create_action_client(
        SERVICE_MAPPING,
        &dds::name(&name).map_err(|e| e.to_string())?,
        &crate::msgs::follow_joint_trajectory_type(),
        client_qos(),
    )
    .map_err(|e| format!("the action {name}: {e:?}"))
}

/// A `builtin_interfaces/Time` of ROS time in ns.
pub fn stamp(ns: i64) -> builtin_interfaces::Time {
    builtin_interfaces::Time::from_nanos(ns)
}

fn nanos(t: builtin_interfaces::Time) -> i64 {
    t.to_nanos()
}

/// A cancel request's content. ros2-client keeps `CancelGoalRequest`'s field to itself; its
/// serde form is the wire layout, so it is read back through that.
#[derive(Deserialize)]
struct CancelRequest {
    goal_info: CancelInfo,
}

#[derive(Deserialize)]
struct CancelInfo {
    goal_id: GoalId,
    stamp: builtin_interfaces::Time,
}

/// How a goal ended.
#[derive(Debug, Clone)]
struct Ended {
    status: GoalStatusEnum,
    result: FollowJointTrajectoryResult,
}

/// The goal being followed.
#[derive(Debug, Clone)]
struct Active {
    id: GoalId,
    accepted_ns: i64,
    /// When its last point is due.
    end_ns: i64,
}

/// What a step of the server did, for the robot's log.
#[derive(Debug, Clone, PartialEq)]
pub enum GoalEvent {
    Accepted { points: usize, seconds: f64 },
    Rejected(String),
    Canceled,
    Succeeded,
    Aborted(String),
}

/// The goal side of a simulated `JointTrajectoryController`.
pub struct GoalServer {
    server: FollowServer,
    joints: Vec<String>,
    active: Option<Active>,
    /// Goals that ended (kept for a result asked for late; the newest 32).
    ended: BTreeMap<GoalId, (i64, Ended)>,
    /// Result requests waiting for the active goal to end.
    waiting: Vec<(ros2_client::RmwRequestId, GoalId)>,
    /// Whether the controller takes goals (a loaded but inactive controller refuses them).
    pub active_controller: bool,
}

impl GoalServer {
    pub fn new(server: FollowServer, joints: Vec<String>) -> GoalServer {
        GoalServer {
            server,
            joints,
            active: None,
            ended: BTreeMap::new(),
            waiting: Vec::new(),
            active_controller: true,
        }
    }

    /// Whether a goal is being followed.
    pub fn following(&self) -> bool {
        self.active.is_some()
    }

    /// Takes goal, cancel and result requests that arrived, at ROS time `now_ns`, with the
    /// controller commanding `current` (positions, velocities). A newly accepted goal's
    /// trajectory is returned (to follow from now on); `hold` is set when a cancel asks the
    /// controller to hold where it is.
    pub fn poll(
        &mut self,
        now_ns: i64,
        current: (&[f64], &[f64]),
        hold: &mut bool,
        events: &mut Vec<GoalEvent>,
    ) -> Result<Option<Trajectory>, Ros2Error> {
        let mut follow = None;
        while let Ok(Some((request, goal))) = self.server.receive_goal() {
            let verdict = if !self.active_controller {
                Err(Refused {
                    code: ErrorCode::InvalidGoal,
                    reason: "the controller is not active: it takes no goals".into(),
                })
            } else if !goal.goal.multi_dof_trajectory.joint_names.is_empty()
                || !goal.goal.multi_dof_trajectory.points.is_empty()
            {
                Err(Refused {
                    code: ErrorCode::InvalidJoints,
                    reason: "multi-DOF trajectories are not supported by this controller".into(),
                })
            } else {
                Trajectory::accept(&goal.goal.trajectory, &self.joints, now_ns, current)
            };
            let accepted = verdict.is_ok();
            self.server
                .send_goal_response(
                    request,
                    SendGoalResponse {
                        accepted,
                        stamp: stamp(now_ns),
                    },
                )
                .map_err(|e| Ros2Error::Robot(format!("answering a goal: {e:?}")))?;
            match verdict {
                Ok(trajectory) => {
                    // One goal at a time: the running one is preempted, as the controller does.
                    if let Some(old) = self.active.take() {
                        self.end(
                            old.id,
                            now_ns,
                            GoalStatusEnum::Canceled,
                            ErrorCode::InvalidGoal,
                            "Current goal cancelled due to new incoming action.",
                        )?;
                        events.push(GoalEvent::Canceled);
                    }
                    events.push(GoalEvent::Accepted {
                        points: goal.goal.trajectory.points.len(),
                        seconds: (trajectory.end_ns() - now_ns) as f64 * 1e-9,
                    });
                    self.active = Some(Active {
                        id: goal.goal_id,
                        accepted_ns: now_ns,
                        end_ns: trajectory.end_ns(),
                    });
                    follow = Some(trajectory);
                }
                Err(refused) => events.push(GoalEvent::Rejected(refused.to_string())),
            }
            self.publish_statuses()?;
        }
        while let Ok(Some((request, cancel))) = self.server.receive_cancel_request() {
            let CancelRequest { goal_info } = serde_json::to_value(&cancel)
                .ok()
                .and_then(|v| serde_json::from_value(v).ok())
                .ok_or_else(|| Ros2Error::Robot("an unreadable cancel request".into()))?;
            // ROS 2's rule: a zero id and a zero stamp cancel every goal; a stamp cancels
            // those accepted at or before it; an id cancels that goal.
            let hit = self.active.as_ref().filter(|a| {
                let all = goal_info.goal_id == GoalId::ZERO && nanos(goal_info.stamp) == 0;
                let by_id = goal_info.goal_id == a.id;
                let by_time =
                    nanos(goal_info.stamp) != 0 && a.accepted_ns <= nanos(goal_info.stamp);
                all || by_id || by_time
            });
            let response = match hit {
                Some(a) => CancelGoalResponse {
                    return_code: CancelGoalResponseEnum::None,
                    goals_canceling: vec![GoalInfo {
                        goal_id: a.id,
                        stamp: stamp(a.accepted_ns),
                    }],
                },
                None => CancelGoalResponse {
                    return_code: if self.ended.contains_key(&goal_info.goal_id) {
                        CancelGoalResponseEnum::GoalTerminated
                    } else {
                        CancelGoalResponseEnum::UnknownGoal
                    },
                    goals_canceling: Vec::new(),
                },
            };
            let canceled = hit.map(|a| a.id);
            self.server
                .send_cancel_response(request, response)
                .map_err(|e| Ros2Error::Robot(format!("answering a cancel: {e:?}")))?;
            if let Some(id) = canceled {
                self.active = None;
                *hold = true;
                self.end(
                    id,
                    now_ns,
                    GoalStatusEnum::Canceled,
                    ErrorCode::Successful,
                    "canceled",
                )?;
                events.push(GoalEvent::Canceled);
            }
        }
        while let Ok(Some((request, asked))) = self.server.receive_result_request() {
            if let Some((_, ended)) = self.ended.get(&asked.goal_id) {
                let ended = ended.clone();
                self.send_result(request, ended)?;
            } else if self.active.as_ref().is_some_and(|a| a.id == asked.goal_id) {
                self.waiting.push((request, asked.goal_id));
            } else {
                self.send_result(
                    request,
                    Ended {
                        status: GoalStatusEnum::Unknown,
                        result: FollowJointTrajectoryResult {
                            error_code: ErrorCode::InvalidGoal as i32,
                            error_string: "no such goal".into(),
                        },
                    },
                )?;
            }
        }
        Ok(follow)
    }

    /// After a controller update at `now_ns`: feedback on the goal, and its success once its
    /// last point is due.
    pub fn after_update(
        &mut self,
        now_ns: i64,
        feedback: &FollowJointTrajectoryFeedback,
        publish_feedback: bool,
        events: &mut Vec<GoalEvent>,
    ) -> Result<(), Ros2Error> {
        let Some(active) = &self.active else {
            return Ok(());
        };
        let id = active.id;
        if publish_feedback {
            self.server
                .send_feedback(id, feedback.clone())
                .map_err(|e| Ros2Error::Robot(format!("feedback: {e:?}")))?;
        }
        if now_ns >= active.end_ns {
            self.active = None;
            self.end(
                id,
                now_ns,
                GoalStatusEnum::Succeeded,
                ErrorCode::Successful,
                "",
            )?;
            events.push(GoalEvent::Succeeded);
        }
        Ok(())
    }

    /// Ends the running goal as aborted (the controller deactivated, a tolerance violated).
    pub fn abort(
        &mut self,
        now_ns: i64,
        code: ErrorCode,
        why: &str,
        events: &mut Vec<GoalEvent>,
    ) -> Result<(), Ros2Error> {
        if let Some(active) = self.active.take() {
            self.end(active.id, now_ns, GoalStatusEnum::Aborted, code, why)?;
            events.push(GoalEvent::Aborted(why.to_string()));
        }
        Ok(())
    }

    fn end(
        &mut self,
        id: GoalId,
        now_ns: i64,
        status: GoalStatusEnum,
        code: ErrorCode,
        why: &str,
    ) -> Result<(), Ros2Error> {
        let ended = Ended {
            status,
            result: FollowJointTrajectoryResult {
                error_code: code as i32,
                error_string: why.to_string(),
            },
        };
        for (request, goal) in std::mem::take(&mut self.waiting) {
            if goal == id {
                self.send_result(request, ended.clone())?;
            } else {
                self.waiting.push((request, goal));
            }
        }
        self.ended.insert(id, (now_ns, ended));
        while self.ended.len() > 32 {
            let oldest = self
                .ended
                .iter()
                .min_by_key(|(_, (t, _))| *t)
                .map(|(id, _)| *id);
            if let Some(id) = oldest {
                self.ended.remove(&id);
            }
        }
        self.publish_statuses()
    }

    fn send_result(
        &self,
        request: ros2_client::RmwRequestId,
        ended: Ended,
    ) -> Result<(), Ros2Error> {
        self.server
            .send_result(
                request,
                GetResultResponse {
                    status: ended.status,
                    result: ended.result,
                },
            )
            .map_err(|e| Ros2Error::Robot(format!("sending a result: {e:?}")))
    }

    /// The status of every goal known, on the status topic.
    pub fn publish_statuses(&self) -> Result<(), Ros2Error> {
        let mut status_list: Vec<GoalStatus> = self
            .ended
            .iter()
            .map(|(id, (t, ended))| GoalStatus {
                goal_info: GoalInfo {
                    goal_id: *id,
                    stamp: stamp(*t),
                },
                status: ended.status,
            })
            .collect();
        if let Some(a) = &self.active {
            status_list.push(GoalStatus {
                goal_info: GoalInfo {
                    goal_id: a.id,
                    stamp: stamp(a.accepted_ns),
                },
                status: GoalStatusEnum::Executing,
            });
        }
        self.server
            .send_goal_statuses(GoalStatusArray { status_list })
            .map_err(|e| Ros2Error::Robot(format!("the goal status list: {e:?}")))
    }
}
