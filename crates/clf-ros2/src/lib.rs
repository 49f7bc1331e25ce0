//! clf-rig on the ROS 2 graph: the recording's topics published over DDS/RTPS as a stock ROS 2
//! installation sees them, with no ROS installation needed to build or run (RustDDS through
//! `ros2-client`).
//!
//! - [`names`]: DDS topic and type names from [`recording::Topic`] (`rt/clf/estimate`,
//!   `clf_msgs::msg::dds_::ContactEstimate_`).
//! - [`qos`]: the ROS 2 default profile for estimates, the sensor-data profile for device
//!   streams.
//! - [`env`]: `ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE`, `ROS_LOCALHOST_ONLY`.
//! - [`queue`]: bounded drop-oldest queues that never block the producer.
//! - [`publisher`]: the node and its writers on their own thread; payloads are the recording
//!   crate's CDR, byte for byte the MCAP payloads.

pub mod env;
pub mod error;
pub mod names;
pub mod publisher;
pub mod qos;
pub mod queue;

pub use env::{DiscoveryRange, RosEnv};
pub use error::Ros2Error;
pub use publisher::{
    DEFAULT_QUEUE_DEPTH, Ros2Options, Ros2Publisher, Ros2Report, Ros2Sink, STREAM_TOPICS,
    TopicInfo, TopicReport,
};
pub use queue::Offer;
