//! clf-rig on the ROS 2 graph: the recording's topics published over DDS/RTPS as a stock ROS 2
//! installation sees them, with no ROS installation needed to build or run (RustDDS through
//! `ros2-client`).
//!
//! - [`names`]: DDS topic and type names from [`recording::Topic`] (`rt/clf/estimate`,
//!   `clf_msgs::msg::dds_::ContactEstimate_`).
//! - [`qos`]: the ROS 2 default profile for estimates, the sensor-data profile for device
//!   streams.
//! - [`env`]: `ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE`, `ROS_LOCALHOST_ONLY`.
//! - [`publisher`]: the node on its own thread, each sample written on the thread that offers
//!   it without waiting; payloads are the recording crate's CDR, byte for byte the MCAP
//!   payloads.

pub mod env;
pub mod error;
pub mod names;
pub mod publisher;
pub mod qos;

pub use env::{DiscoveryRange, RosEnv};
pub use error::Ros2Error;
pub use publisher::{
    Offer, Ros2Options, Ros2Publisher, Ros2Report, Ros2Sink, STREAM_TOPICS, TopicInfo, TopicReport,
};
