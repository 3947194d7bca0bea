//! Setting up a DDS participant and a node the way both sides need it: a domain id, an
//! optional list of network interfaces (loopback only, for one machine), topic names resolved
//! in the node's namespace as ROS 2 resolves them, and the QoS of each kind of stream.

use std::net::IpAddr;

use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{Context, Name, Node, NodeName, NodeOptions, QosProfile};

use crate::Ros2Error;

/// A node on `domain` in `namespace`, its DDS traffic on `interfaces` only when given (for
/// example `["127.0.0.1"]`: nothing leaves the machine; discovery then goes to the same
/// host's peers over loopback).
pub fn node(
    domain: u16,
    interfaces: &[IpAddr],
    namespace: &str,
    name: &str,
) -> Result<(Context, Node), Ros2Error> {
    let dds = |reason: String| Ros2Error::Dds { domain, reason };
    let mut builder = DomainParticipantBuilder::new(domain);
    if !interfaces.is_empty() {
        builder = builder.with_only_networks(interfaces.iter().copied());
    }
    let participant = builder
        .build()
        .map_err(|e| dds(format!("cannot start a DDS participant: {e}")))?;
    let context = Context::from_domain_participant(participant)
        .map_err(|e| dds(format!("cannot start ROS 2: {e}")))?;
    let node_name = NodeName::new(namespace, name).map_err(|e| {
        Ros2Error::Config(format!(
            "namespace {namespace:?}: {e:?}; write an absolute ROS name such as \"/\" or \"/sciurus17\""
        ))
    })?;
    let node = context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| dds(format!("cannot make the node {name}: {e:?}")))?;
    Ok((context, node))
}

/// How many readers DDS discovery has seen on a topic (its DDS name, `rt/…`), from any
/// participant: whether a controller listens. (ros2-client's own count needs its spinner.)
pub fn readers_on(context: &Context, dds_topic: &str) -> usize {
    context
        .domain_participant()
        .discovered_readers()
        .iter()
        .filter(|r| r.subscription_topic_data.topic_name() == dds_topic)
        .count()
}

/// How many writers DDS discovery has seen on a topic (its DDS name), from any participant.
pub fn writers_on(context: &Context, dds_topic: &str) -> usize {
    context
        .domain_participant()
        .discovered_writers()
        .iter()
        .filter(|w| w.publication_topic_data.topic_name == dds_topic)
        .count()
}

/// The topics DDS discovery has seen readers on (for messages: what is there instead).
pub fn reader_topics(context: &Context) -> Vec<String> {
    let mut topics: Vec<String> = context
        .domain_participant()
        .discovered_readers()
        .iter()
        .map(|r| r.subscription_topic_data.topic_name().clone())
        .filter(|t| t.starts_with("rt/"))
        .collect();
    topics.sort();
    topics.dedup();
    topics
}

/// A topic name resolved as ROS 2 resolves it for a node in `namespace`: absolute names as
/// they are, relative ones under the namespace (`/` + `joint_states` is `/joint_states`; done
/// here because ros2-client makes `//joint_states` of a relative name in the root namespace).
pub fn resolve(namespace: &str, topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{}/{topic}", namespace.trim_end_matches('/'))
    }
}

/// The DDS name of a topic as a node in `namespace` resolves it.
pub fn dds_topic(namespace: &str, topic: &str) -> String {
    format!("rt{}", resolve(namespace, topic))
}

/// A topic name as ROS 2 writes it (`/joint_states`, or `left_arm_controller/joint_trajectory`
/// relative to the node's namespace).
pub fn name(topic: &str) -> Result<Name, Ros2Error> {
    Name::parse(topic).map_err(|e| {
        Ros2Error::Config(format!(
            "topic {topic:?} is not a ROS 2 name ({e:?}): letters, digits and _ between slashes"
        ))
    })
}

/// Reliable, the last `depth` kept, volatile: the ROS 2 default for topics.
pub fn reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(std::time::Duration::from_millis(100)),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth })
}

/// Reliable, transient-local, the last one kept: a "latched" topic such as `audio_info`, which
/// a capture node publishes once for readers that join later.
pub fn latched() -> QosProfile {
    reliable(1).durability(Durability::TransientLocal)
}
