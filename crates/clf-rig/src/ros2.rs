//! `--ros2` and `--ros2-streams`: the estimates (and the device streams) on the ROS 2 graph.
//!
//! The publisher is a sink beside stdout and the MCAP file: the command offers each message and
//! it is written to its DDS writer on the offering thread, without waiting (a reliable writer
//! whose subscriber stopped acknowledging refuses the sample and counts it), through
//! [`clf_ros2`]; the node itself (discovery) runs on threads of its own. The DDS domain and the
//! interfaces come from the ROS 2 environment (`ROS_DOMAIN_ID`, `ROS_AUTOMATIC_DISCOVERY_RANGE`,
//! `ROS_LOCALHOST_ONLY`). Built only with the cargo feature `ros2` (which `make test` and
//! `make demo` enable); without it `--ros2` is refused with a message that says so.

pub use crate::cli::Ros2Args;

#[cfg(feature = "ros2")]
mod imp {
    use anyhow::anyhow;
    use clf_infer::metrics::LatencySummary;
    use clf_ros2::{Offer, Ros2Options, Ros2Publisher, Ros2Sink, RosEnv};
    use recording::{AnyMessage, Topic};

    use super::Ros2Args;
    use crate::exit;

    /// The running publisher.
    pub struct Ros2Output {
        publisher: Ros2Publisher,
        sink: Ros2Handle,
    }

    /// A handle that publishes from any thread (cheap to clone).
    #[derive(Clone)]
    pub struct Ros2Handle(Ros2Sink);

    impl Ros2Handle {
        /// Whether messages of `topic` are published.
        pub fn publishes(&self, topic: Topic) -> bool {
            self.0.publishes(topic)
        }

        /// Publish a message; never waits (refusals are counted).
        pub fn offer(&self, msg: impl Into<AnyMessage>) {
            let _: Offer = self.0.offer(msg.into());
        }
    }

    /// Start the publisher when `--ros2` was given: `/clf/estimate` when the command
    /// `estimates`, and with `--ros2-streams` the `streams` it has.
    pub fn start(
        args: &Ros2Args,
        estimates: bool,
        streams: &[Topic],
    ) -> anyhow::Result<Option<Ros2Output>> {
        if !args.ros2 {
            return Ok(None);
        }
        let env = RosEnv::from_env().map_err(|e| exit::usage(anyhow!(e)))?;
        let mut options = Ros2Options::new(env, false);
        if !estimates {
            options.topics.clear();
        }
        if args.ros2_streams {
            options.topics.extend(streams.iter().copied());
        }
        let publisher = Ros2Publisher::start(options)?;
        for t in publisher.topics() {
            tracing::info!(
                "ROS 2: node {} publishes {} as DDS topic {} ({}), {:?} keep last {}",
                publisher.node(),
                t.topic.name(),
                t.dds_topic,
                t.dds_type,
                t.qos.delivery,
                t.qos.depth
            );
        }
        tracing::info!(
            "ROS 2: domain {} ({})",
            env.domain_id,
            match env.range {
                clf_ros2::DiscoveryRange::Subnet => "every interface",
                clf_ros2::DiscoveryRange::Localhost => "loopback only",
            }
        );
        let sink = Ros2Handle(publisher.sink());
        Ok(Some(Ros2Output { publisher, sink }))
    }

    impl Ros2Output {
        /// Whether messages of `topic` are published.
        pub fn publishes(&self, topic: Topic) -> bool {
            self.sink.publishes(topic)
        }

        /// Publish a message; never waits (refusals are counted).
        pub fn offer(&self, msg: impl Into<AnyMessage>) {
            self.sink.offer(msg);
        }

        /// A handle for another thread.
        pub fn handle(&self) -> Ros2Handle {
            self.sink.clone()
        }

        /// Leave the graph; the summary lines.
        pub fn finish(self) -> String {
            let r = self.publisher.finish();
            let mut s = format!(
                "  ros2: node {} on domain {}{}\n",
                r.node,
                r.domain_id,
                match r.range {
                    clf_ros2::DiscoveryRange::Subnet => "",
                    clf_ros2::DiscoveryRange::Localhost => " (loopback only)",
                }
            );
            for t in &r.topics {
                let lat = LatencySummary::from_ns(&t.latency_ns).map_or_else(
                    || "-".to_string(),
                    |l| {
                        format!(
                            "p50 {:.1}, p99 {:.1}, max {:.1}",
                            l.p50_us, l.p99_us, l.max_us
                        )
                    },
                );
                let write = LatencySummary::from_ns(&t.write_ns).map_or_else(
                    || "-".to_string(),
                    |l| {
                        format!(
                            "p50 {:.1}, p99 {:.1}, max {:.1}",
                            l.p50_us, l.p99_us, l.max_us
                        )
                    },
                );
                s.push_str(&format!(
                    "    {} ({}): published {}, refused by DDS {}, subscribers up to {}; message to publish µs: {lat}; in the DDS write µs: {write}\n",
                    t.info.topic.name(),
                    t.info.dds_type,
                    t.published,
                    t.write_failed,
                    t.max_subscribers,
                ));
                if let Some(e) = &t.first_error {
                    s.push_str(&format!("      first refusal: {e}\n"));
                }
            }
            s
        }
    }
}

#[cfg(not(feature = "ros2"))]
mod imp {
    use anyhow::anyhow;
    use recording::{AnyMessage, Topic};

    use super::Ros2Args;
    use crate::exit;

    /// Never constructed in a build without ROS 2.
    pub enum Ros2Output {}

    /// Never constructed in a build without ROS 2.
    #[derive(Clone)]
    pub enum Ros2Handle {}

    impl Ros2Handle {
        pub fn publishes(&self, _topic: Topic) -> bool {
            match *self {}
        }

        pub fn offer(&self, _msg: impl Into<AnyMessage>) {
            match *self {}
        }
    }

    pub fn start(
        args: &Ros2Args,
        _estimates: bool,
        _streams: &[Topic],
    ) -> anyhow::Result<Option<Ros2Output>> {
        if args.ros2 {
            return Err(exit::usage(anyhow!(
                "--ros2: this clf-rig was built without ROS 2 support; build it with `cargo build --release -p clf-rig --features ros2`"
            )));
        }
        Ok(None)
    }

    impl Ros2Output {
        pub fn publishes(&self, _topic: Topic) -> bool {
            match *self {}
        }

        pub fn offer(&self, _msg: impl Into<AnyMessage>) {
            match *self {}
        }

        pub fn handle(&self) -> Ros2Handle {
            match *self {}
        }

        pub fn finish(self) -> String {
            match self {}
        }
    }
}

pub use imp::{Ros2Handle, Ros2Output, start};
