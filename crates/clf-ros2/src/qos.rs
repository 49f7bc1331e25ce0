//! The QoS of each topic, as the matching `rclcpp`/`rclpy` profile sets it.
//!
//! - Estimates, protocol events, commands and the rest: the ROS 2 default profile
//!   (`rmw_qos_profile_default`): reliable, keep last 10, volatile. A node that subscribes with
//!   the default QoS (`create_subscription(ContactEstimate, "/clf/estimate", cb, 10)`) matches.
//! - Device streams (strain, actuator state, force, markers): the sensor-data profile
//!   (`rmw_qos_profile_sensor_data`): best effort, keep last 5, volatile. Subscribe with
//!   `qos_profile_sensor_data` (a reliable subscription does not match a best-effort
//!   publication; that is DDS's rule, and `ros2 topic echo` adapts to it by itself).
//!
//! Deadline, lifespan and the liveliness lease are infinite, liveliness automatic, as in both
//! ROS profiles. A reliable write never waits for acknowledgements: when a reliable subscriber
//! stops acknowledging and the send window is full, the sample is dropped and counted
//! (`WhenFull::Fail`) rather than stalling the other topics behind it.

use recording::Topic;
use ros2_client::QosProfile;
use ros2_client::qos::{Durability, History, Liveliness, Reliability, WhenFull};

/// Reliability as ROS names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    Reliable,
    BestEffort,
}

/// The QoS class of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicQos {
    pub delivery: Delivery,
    /// Keep-last depth.
    pub depth: usize,
}

/// `rmw_qos_profile_default`.
pub const DEFAULT: TopicQos = TopicQos {
    delivery: Delivery::Reliable,
    depth: 10,
};

/// `rmw_qos_profile_sensor_data`.
pub const SENSOR_DATA: TopicQos = TopicQos {
    delivery: Delivery::BestEffort,
    depth: 5,
};

/// The QoS of a topic's publisher.
pub const fn topic_qos(topic: Topic) -> TopicQos {
    match topic {
        Topic::Strain
        | Topic::ActuatorState
        | Topic::Force
        | Topic::Markers
        | Topic::Shape
        | Topic::Scene => SENSOR_DATA,
        Topic::ContactEstimate
        | Topic::OdisiMetadata
        | Topic::ActuatorCommand
        | Topic::ProtocolEvent
        | Topic::ContactTruth => DEFAULT,
    }
}

impl TopicQos {
    /// The ros2-client profile.
    pub fn profile(self) -> QosProfile {
        QosProfile {
            reliability: match self.delivery {
                Delivery::Reliable => Reliability::Reliable {
                    when_full: WhenFull::Fail,
                },
                Delivery::BestEffort => Reliability::BestEffort,
            },
            durability: Durability::Volatile,
            history: History::KeepLast { depth: self.depth },
            deadline: None,
            lifespan: None,
            liveliness: Liveliness::Automatic,
            liveliness_lease: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimates_are_reliable_keep_last_10_and_strain_is_sensor_data() {
        let e = topic_qos(Topic::ContactEstimate).profile();
        assert!(matches!(e.reliability, Reliability::Reliable { .. }));
        assert_eq!(e.history, History::KeepLast { depth: 10 });
        assert_eq!(e.durability, Durability::Volatile);
        let s = topic_qos(Topic::Strain).profile();
        assert_eq!(s.reliability, Reliability::BestEffort);
        assert_eq!(s.history, History::KeepLast { depth: 5 });
        assert_eq!(s.durability, Durability::Volatile);
    }
}
