//! ROS 2 names of the recording's topics on DDS, as `rmw` (the ROS 2 middleware layer) spells
//! them.
//!
//! Everything comes from [`recording::Topic`], whose names and `pkg/msg/Type` type names are the
//! MCAP channel topics and schema names; nothing here repeats them:
//! - the ROS topic `/clf/estimate` is the DDS topic `rt/clf/estimate` (`rt` for ROS topics);
//! - the ROS type `clf_msgs/msg/ContactEstimate` is the DDS type
//!   `clf_msgs::msg::dds_::ContactEstimate_` (the IDL module path that `rosidl` generates, with
//!   the trailing underscore).

use recording::Topic;

use crate::error::Ros2Error;

/// The prefix `rmw` puts before a ROS topic name for DDS.
pub const ROS_TOPIC_PREFIX: &str = "rt";

/// A ROS 2 message type name split into its parts: `pkg/msg/Type`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosTypeName<'a> {
    pub package: &'a str,
    pub name: &'a str,
}

impl<'a> RosTypeName<'a> {
    /// Parse `pkg/msg/Type`.
    pub fn parse(full: &'a str) -> Result<Self, Ros2Error> {
        let bad = || Ros2Error::TypeName {
            name: full.to_string(),
        };
        let mut parts = full.split('/');
        let (Some(package), Some("msg"), Some(name), None) =
            (parts.next(), parts.next(), parts.next(), parts.next())
        else {
            return Err(bad());
        };
        let ident = |s: &str| {
            !s.is_empty()
                && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                && s.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
        };
        if !ident(package) || !ident(name) {
            return Err(bad());
        }
        Ok(Self { package, name })
    }

    /// The DDS type name: `pkg::msg::dds_::Type_`.
    pub fn dds(&self) -> String {
        format!("{}::msg::dds_::{}_", self.package, self.name)
    }
}

/// The ROS type of a topic, split.
pub fn ros_type(topic: Topic) -> RosTypeName<'static> {
    // The recording crate's type names are constants of the form `pkg/msg/Type` (its own unit
    // test checks that); a name that did not parse would be caught by this crate's tests.
    RosTypeName::parse(topic.type_name()).unwrap_or(RosTypeName {
        package: "",
        name: topic.type_name(),
    })
}

/// The DDS topic name of a ROS topic: `/clf/estimate` → `rt/clf/estimate`.
pub fn dds_topic_name(topic: Topic) -> String {
    format!("{ROS_TOPIC_PREFIX}{}", topic.name())
}

/// The DDS type name of a topic's messages: `clf_msgs::msg::dds_::ContactEstimate_`.
pub fn dds_type_name(topic: Topic) -> String {
    ros_type(topic).dds()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_rmw_conventions() {
        assert_eq!(dds_topic_name(Topic::ContactEstimate), "rt/clf/estimate");
        assert_eq!(
            dds_type_name(Topic::ContactEstimate),
            "clf_msgs::msg::dds_::ContactEstimate_"
        );
        assert_eq!(dds_topic_name(Topic::Strain), "rt/odisi/strain");
        assert_eq!(
            dds_type_name(Topic::Strain),
            "clf_msgs::msg::dds_::StrainFrame_"
        );
        assert_eq!(
            dds_type_name(Topic::OdisiMetadata),
            "std_msgs::msg::dds_::String_"
        );
    }

    #[test]
    fn every_topic_has_a_valid_ros_type() {
        for t in Topic::ALL {
            let parsed = RosTypeName::parse(t.type_name()).unwrap();
            assert!(!parsed.package.is_empty(), "{t:?}");
            assert!(t.name().starts_with('/'), "{t:?}");
        }
    }

    #[test]
    fn malformed_type_names_are_refused() {
        for bad in [
            "ContactEstimate",
            "clf_msgs/ContactEstimate",
            "clf_msgs/srv/Foo",
            "clf_msgs/msg/",
            "/msg/Foo",
            "clf_msgs/msg/Foo/Bar",
            "clf msgs/msg/Foo",
        ] {
            assert!(
                matches!(RosTypeName::parse(bad), Err(Ros2Error::TypeName { .. })),
                "{bad}"
            );
        }
    }
}
