//! Errors of the ROS 2 publisher. Each says which setting or topic it concerns.

/// Why the ROS 2 publisher could not start (or a setting was refused).
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("ROS_DOMAIN_ID={value:?} is not a domain id (ROS 2 takes 0..=232)")]
    DomainId { value: String },
    #[error("{name}={value:?} is not understood (expected {expected})")]
    EnvValue {
        name: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error("{name:?} is not a ROS 2 message type name of the form pkg/msg/Type")]
    TypeName { name: String },
    #[error("ROS 2 node name {name:?}: {reason}")]
    NodeName { name: String, reason: String },
    #[error("starting the DDS participant on domain {domain_id}: {reason}")]
    Participant { domain_id: u16, reason: String },
    #[error("creating the ROS 2 node: {reason}")]
    Node { reason: String },
    #[error("creating the DDS writer of {topic} ({dds_type}): {reason}")]
    Writer {
        topic: &'static str,
        dds_type: String,
        reason: String,
    },
    #[error("the publisher thread could not be started: {0}")]
    Thread(#[source] std::io::Error),
    #[error("the publisher thread ended before it was ready")]
    ThreadEnded,
}
