//! The publisher: one ROS 2 node (`/clf_rig` by default) on its own thread, one DDS writer per
//! published topic, fed through a [`SinkQueue`].
//!
//! Messages arrive as [`recording::AnyMessage`] (the recording's own types) and go on the wire
//! as the recording crate encodes them for MCAP: [`RosMessage::to_cdr`] gives the
//! encapsulation header and the payload; the payload is handed to RustDDS unchanged, and RustDDS
//! writes the same `CDR_LE` encapsulation in front of it. No second encoder exists.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use recording::{AnyMessage, RosMessage, Topic};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::{Context, Node, Publisher};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};
use serde::ser::{Serialize, SerializeTuple, Serializer};

use crate::env::{DiscoveryRange, RosEnv};
use crate::error::Ros2Error;
use crate::names::{dds_topic_name, dds_type_name, ros_type};
use crate::qos::{TopicQos, topic_qos};
use crate::queue::{Offer, QueueCounts, SinkQueue};

/// Messages queued per topic before the oldest is dropped.
pub const DEFAULT_QUEUE_DEPTH: usize = 32;

/// What to publish, and where.
#[derive(Debug, Clone)]
pub struct Ros2Options {
    pub env: RosEnv,
    /// ROS node name (`clf_rig`).
    pub node_name: String,
    /// ROS namespace of the node (`/`). Topic names are absolute and do not change with it.
    pub namespace: String,
    /// The topics to publish.
    pub topics: Vec<Topic>,
    /// Queue depth per topic.
    pub queue_depth: usize,
}

impl Ros2Options {
    /// The estimates only (and, with `streams`, the device streams), node `/clf_rig`.
    pub fn new(env: RosEnv, streams: bool) -> Self {
        let mut topics = vec![Topic::ContactEstimate];
        if streams {
            topics.extend(STREAM_TOPICS);
        }
        Self {
            env,
            node_name: "clf_rig".to_string(),
            namespace: "/".to_string(),
            topics,
            queue_depth: DEFAULT_QUEUE_DEPTH,
        }
    }
}

/// The device streams `--ros2-streams` adds.
pub const STREAM_TOPICS: [Topic; 3] = [Topic::Strain, Topic::ActuatorState, Topic::Force];

/// One published topic as the graph sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    pub topic: Topic,
    pub dds_topic: String,
    pub dds_type: String,
    pub qos: TopicQos,
}

/// The counts and timings of one topic over a run.
#[derive(Debug, Clone)]
pub struct TopicReport {
    pub info: TopicInfo,
    pub queue: QueueCounts,
    /// Samples handed to DDS.
    pub published: u64,
    /// Writes DDS refused (a reliable subscriber's window full, or an error); the first error
    /// is kept.
    pub write_failed: u64,
    pub first_error: Option<String>,
    /// For each published sample: the time `write` returned minus the message's host time
    /// (for an estimate, the time it was made), ns.
    pub latency_ns: Vec<u64>,
    /// For each published sample: the time spent in the DDS write itself (serialising the
    /// payload and handing it to RustDDS's send buffer), ns. `latency_ns` minus this is the
    /// time the sample waited for the publisher thread.
    pub write_ns: Vec<u64>,
    /// Most subscriptions matched at once (as seen by this node's discovery).
    pub max_subscribers: usize,
}

/// What the publisher did.
#[derive(Debug, Clone)]
pub struct Ros2Report {
    pub domain_id: u16,
    pub range: DiscoveryRange,
    pub node: String,
    pub topics: Vec<TopicReport>,
}

/// A handle that queues messages for publishing; cheap to clone, never blocks.
#[derive(Clone)]
pub struct Ros2Sink {
    queue: Arc<SinkQueue>,
}

impl Ros2Sink {
    /// Queue a message (ignored when its topic is not published).
    pub fn offer(&self, msg: AnyMessage) -> Offer {
        self.queue.offer(msg)
    }

    /// Whether messages of `topic` are published (to skip building messages no one takes).
    pub fn publishes(&self, topic: Topic) -> bool {
        self.queue.publishes(topic)
    }
}

/// The running publisher. [`Ros2Publisher::finish`] publishes what is queued and reports.
pub struct Ros2Publisher {
    queue: Arc<SinkQueue>,
    topics: Vec<TopicInfo>,
    node: String,
    env: RosEnv,
    thread: Option<JoinHandle<Vec<TopicReport>>>,
}

/// A CDR payload already encoded by the recording crate, written as it is.
///
/// RustDDS serialises a sample with a serde CDR serializer after writing the encapsulation
/// header; a tuple of bytes is written byte for byte (a fixed-size array of `octet` has no
/// length and no padding), so the payload reaches the wire unchanged. Alignment in the payload
/// was counted from just after the header on both sides.
struct Payload(Vec<u8>);

impl std::fmt::Debug for Payload {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Payload({} bytes)", self.0.len())
    }
}

impl Serialize for Payload {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(self.0.len())?;
        for b in &self.0 {
            t.serialize_element(b)?;
        }
        t.end()
    }
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// The CDR payload of a message, without the 4-byte encapsulation header.
fn payload(msg: &AnyMessage) -> Vec<u8> {
    let mut bytes = match msg {
        AnyMessage::Strain(m) => m.to_cdr(),
        AnyMessage::OdisiMetadata(m) => m.to_cdr(),
        AnyMessage::ActuatorState(m) => m.to_cdr(),
        AnyMessage::ActuatorCommand(m) => m.to_cdr(),
        AnyMessage::Force(m) => m.to_cdr(),
        AnyMessage::Markers(m) => m.to_cdr(),
        AnyMessage::ProtocolEvent(m) => m.to_cdr(),
        AnyMessage::ContactEstimate(m) => m.to_cdr(),
        AnyMessage::ContactTruth(m) => m.to_cdr(),
        AnyMessage::Shape(m) => m.to_cdr(),
        AnyMessage::Scene(m) => m.to_cdr(),
    };
    bytes.drain(..recording::cdr::CDR_LE_HEADER.len().min(bytes.len()));
    bytes
}

fn log_time_ns(msg: &AnyMessage) -> u64 {
    match msg {
        AnyMessage::Strain(m) => m.log_time_ns(),
        AnyMessage::OdisiMetadata(m) => m.log_time_ns(),
        AnyMessage::ActuatorState(m) => m.log_time_ns(),
        AnyMessage::ActuatorCommand(m) => m.log_time_ns(),
        AnyMessage::Force(m) => m.log_time_ns(),
        AnyMessage::Markers(m) => m.log_time_ns(),
        AnyMessage::ProtocolEvent(m) => m.log_time_ns(),
        AnyMessage::ContactEstimate(m) => m.log_time_ns(),
        AnyMessage::ContactTruth(m) => m.log_time_ns(),
        AnyMessage::Shape(m) => m.log_time_ns(),
        AnyMessage::Scene(m) => m.log_time_ns(),
    }
}

/// A topic's writer and its running counts.
struct Writer {
    info: TopicInfo,
    publisher: Publisher<Payload>,
    published: u64,
    write_failed: u64,
    first_error: Option<String>,
    latency_ns: Vec<u64>,
    write_ns: Vec<u64>,
    max_subscribers: usize,
}

fn participant(env: RosEnv) -> Result<Context, Ros2Error> {
    let builder = DomainParticipantBuilder::new(env.domain_id);
    let builder = match env.range {
        DiscoveryRange::Subnet => builder,
        DiscoveryRange::Localhost => builder
            .with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)])
            .same_host_loopback(true),
    };
    let dp = builder.build().map_err(|e| Ros2Error::Participant {
        domain_id: env.domain_id,
        reason: e.to_string(),
    })?;
    Context::from_domain_participant(dp).map_err(|e| Ros2Error::Participant {
        domain_id: env.domain_id,
        reason: e.to_string(),
    })
}

fn make_node(ctx: &Context, options: &Ros2Options) -> Result<Node, Ros2Error> {
    let name =
        NodeName::new(&options.namespace, &options.node_name).map_err(|e| Ros2Error::NodeName {
            name: format!("{}/{}", options.namespace, options.node_name),
            reason: format!("{e:?}"),
        })?;
    ctx.new_node(
        name,
        NodeOptions::new()
            .enable_rosout(false)
            .start_parameter_services(false),
    )
    .map_err(|e| Ros2Error::Node {
        reason: format!("{e:?}"),
    })
}

fn make_writer(node: &mut Node, topic: Topic) -> Result<Writer, Ros2Error> {
    let qos = topic_qos(topic);
    let info = TopicInfo {
        topic,
        dds_topic: dds_topic_name(topic),
        dds_type: dds_type_name(topic),
        qos,
    };
    let err = |reason: String| Ros2Error::Writer {
        topic: topic.name(),
        dds_type: info.dds_type.clone(),
        reason,
    };
    let name = Name::parse(topic.name()).map_err(|e| err(format!("{e:?}")))?;
    let ty = ros_type(topic);
    let profile = qos.profile();
    let dds_topic = node
        .create_topic(&name, MessageTypeName::new(ty.package, ty.name), &profile)
        .map_err(|e| err(e.to_string()))?;
    let publisher = node
        .create_publisher::<Payload>(&dds_topic, Some(profile))
        .map_err(|e| err(e.to_string()))?;
    Ok(Writer {
        info,
        publisher,
        published: 0,
        write_failed: 0,
        first_error: None,
        latency_ns: Vec::new(),
        write_ns: Vec::new(),
        max_subscribers: 0,
    })
}

/// How long the publisher thread waits for a message before it looks at the subscriber counts.
const IDLE_WAIT: Duration = Duration::from_millis(200);
/// How often the subscriber counts are read.
const COUNT_PERIOD: Duration = Duration::from_secs(1);

fn run(
    queue: &SinkQueue,
    node: &Node,
    writers: &mut [Writer],
    index: &[Option<usize>; Topic::ALL.len()],
) {
    let mut batch: Vec<AnyMessage> = Vec::new();
    let mut counted = Instant::now();
    loop {
        batch.clear();
        if !queue.take(&mut batch, IDLE_WAIT) {
            break;
        }
        for msg in batch.drain(..) {
            let Some(w) =
                index[crate::queue::topic_index(msg.topic())].and_then(|i| writers.get_mut(i))
            else {
                continue;
            };
            let made_ns = log_time_ns(&msg);
            let t0 = Instant::now();
            match w.publisher.publish(Payload(payload(&msg))) {
                Ok(()) => {
                    w.published += 1;
                    w.latency_ns.push(now_ns().saturating_sub(made_ns));
                    w.write_ns
                        .push(u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX));
                }
                Err(e) => {
                    w.write_failed += 1;
                    if w.first_error.is_none() {
                        w.first_error = Some(format!("{e:?}"));
                    }
                }
            }
        }
        if counted.elapsed() >= COUNT_PERIOD {
            counted = Instant::now();
            count_subscribers(node, writers);
        }
    }
    count_subscribers(node, writers);
}

fn count_subscribers(node: &Node, writers: &mut [Writer]) {
    for w in writers.iter_mut() {
        w.max_subscribers = w
            .max_subscribers
            .max(w.publisher.get_subscription_count(node));
    }
}

impl Ros2Publisher {
    /// Join the ROS 2 graph and create the writers (on the publisher's own thread; errors are
    /// returned here, before any message is offered).
    pub fn start(options: Ros2Options) -> Result<Self, Ros2Error> {
        let mut topics: Vec<Topic> = Vec::new();
        for &t in &options.topics {
            if !topics.contains(&t) {
                topics.push(t);
            }
        }
        let queue = Arc::new(SinkQueue::new(&topics, options.queue_depth));
        let (ready_tx, ready_rx) =
            std::sync::mpsc::sync_channel::<Result<Vec<TopicInfo>, Ros2Error>>(1);
        let q = queue.clone();
        let opts = options.clone();
        let thread = std::thread::Builder::new()
            .name("ros2-publisher".into())
            .spawn(move || {
                let setup = (|| {
                    let ctx = participant(opts.env)?;
                    let mut node = make_node(&ctx, &opts)?;
                    let mut writers = Vec::new();
                    for &t in &topics {
                        writers.push(make_writer(&mut node, t)?);
                    }
                    let spinner = node.spinner().map_err(|e| Ros2Error::Node {
                        reason: e.to_string(),
                    })?;
                    Ok((ctx, node, writers, spinner))
                })();
                let (ctx, node, mut writers, spinner) = match setup {
                    Ok(s) => s,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return Vec::new();
                    }
                };
                // The spinner follows discovery (subscriber counts); it ends when the node is
                // dropped.
                let spin = std::thread::Builder::new()
                    .name("ros2-spinner".into())
                    .spawn(move || {
                        let _ = futures::executor::block_on(spinner.spin());
                    });
                let _ = ready_tx.send(Ok(writers.iter().map(|w| w.info.clone()).collect()));
                let mut index = [None; Topic::ALL.len()];
                for (i, w) in writers.iter().enumerate() {
                    index[crate::queue::topic_index(w.info.topic)] = Some(i);
                }
                run(&q, &node, &mut writers, &index);
                let reports = writers
                    .into_iter()
                    .map(|w| TopicReport {
                        queue: q.counts(w.info.topic),
                        info: w.info,
                        published: w.published,
                        write_failed: w.write_failed,
                        first_error: w.first_error,
                        latency_ns: w.latency_ns,
                        write_ns: w.write_ns,
                        max_subscribers: w.max_subscribers,
                    })
                    .collect();
                drop(node);
                drop(ctx);
                if let Ok(h) = spin {
                    let _ = h.join();
                }
                reports
            })
            .map_err(Ros2Error::Thread)?;
        let infos = match ready_rx.recv() {
            Ok(Ok(infos)) => infos,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let _ = thread.join();
                return Err(Ros2Error::ThreadEnded);
            }
        };
        Ok(Self {
            queue,
            topics: infos,
            node: format!(
                "{}{}{}",
                options.namespace,
                if options.namespace.ends_with('/') {
                    ""
                } else {
                    "/"
                },
                options.node_name
            ),
            env: options.env,
            thread: Some(thread),
        })
    }

    /// A handle for the estimator (or any producer) to queue messages with.
    pub fn sink(&self) -> Ros2Sink {
        Ros2Sink {
            queue: self.queue.clone(),
        }
    }

    /// The published topics.
    pub fn topics(&self) -> &[TopicInfo] {
        &self.topics
    }

    /// The node's fully qualified name.
    pub fn node(&self) -> &str {
        &self.node
    }

    /// Stop taking messages, publish what is queued, leave the graph and report.
    pub fn finish(mut self) -> Ros2Report {
        self.queue.close();
        let topics = self
            .thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        Ros2Report {
            domain_id: self.env.domain_id,
            range: self.env.range,
            node: self.node.clone(),
            topics,
        }
    }
}

impl Drop for Ros2Publisher {
    fn drop(&mut self) {
        self.queue.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
