//! The publisher: one ROS 2 node (`/clf_rig` by default) and one DDS writer per published
//! topic. The node lives on a thread of its own (discovery, subscriber counts); a sample is
//! written on the thread that offers it.
//!
//! Writing on the producer's thread is what keeps the estimate-to-wire time at the cost of the
//! write itself (serialising a few hundred bytes and handing them to RustDDS's send buffer,
//! microseconds): a hand-over to another thread costs a wake-up, which on a loaded machine is
//! where the milliseconds went. The write never waits: a best-effort writer always takes a
//! sample, and a reliable writer whose send window is full (a subscriber that stopped
//! acknowledging) refuses it at once (`WhenFull::Fail`, see [`crate::qos`]); the refusal is
//! counted and the producer goes on. RustDDS's own event-loop thread puts the sample on the
//! wire.
//!
//! Messages arrive as [`recording::AnyMessage`] (the recording's own types) and go on the wire
//! as the recording crate encodes them for MCAP: [`RosMessage::to_cdr`] gives the
//! encapsulation header and the payload; the payload is handed to RustDDS unchanged, and RustDDS
//! writes the same `CDR_LE` encapsulation in front of it. No second encoder exists.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use recording::{AnyMessage, Topic};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::{Context, Node, Publisher};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};
use serde::ser::{Serialize, SerializeTuple, Serializer};

use crate::env::{DiscoveryRange, RosEnv};
use crate::error::Ros2Error;
use crate::names::{dds_topic_name, dds_type_name, ros_type};
use crate::qos::{TopicQos, topic_qos};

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
        }
    }
}

/// The device streams `--ros2-streams` adds (each published when the command has it).
pub const STREAM_TOPICS: [Topic; 4] = [
    Topic::Strain,
    Topic::ActuatorState,
    Topic::Force,
    Topic::Shape,
];

/// What [`Ros2Sink::offer`] did with a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Handed to DDS.
    Written,
    /// DDS refused it (a reliable subscriber's send window full, or an error); counted.
    Refused,
    /// The topic is not published: ignored.
    NotPublished,
    /// The publisher has finished: ignored.
    Closed,
}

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
    /// Messages offered for this topic.
    pub offered: u64,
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
    /// payload and handing it to RustDDS's send buffer), ns.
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

/// Position of a topic in [`Topic::ALL`].
fn topic_index(topic: Topic) -> usize {
    Topic::ALL.iter().position(|&t| t == topic).unwrap_or(0)
}

const TOPICS: usize = Topic::ALL.len();

/// A topic's writer and its running counts. The writer is taken out (and dropped on the node's
/// thread) when the publisher finishes.
struct Writer {
    info: TopicInfo,
    publisher: Option<Publisher<Payload>>,
    offered: u64,
    published: u64,
    write_failed: u64,
    first_error: Option<String>,
    latency_ns: Vec<u64>,
    write_ns: Vec<u64>,
    max_subscribers: usize,
}

impl Writer {
    fn report(&mut self) -> TopicReport {
        TopicReport {
            info: self.info.clone(),
            offered: self.offered,
            published: self.published,
            write_failed: self.write_failed,
            first_error: self.first_error.take(),
            latency_ns: std::mem::take(&mut self.latency_ns),
            write_ns: std::mem::take(&mut self.write_ns),
            max_subscribers: self.max_subscribers,
        }
    }
}

/// The writers, one slot per topic of [`Topic::ALL`] (`None`: not published).
struct Writers {
    slots: [Option<Mutex<Writer>>; TOPICS],
    closed: AtomicBool,
}

fn lock(m: &Mutex<Writer>) -> MutexGuard<'_, Writer> {
    // A panic on another producer's thread must not take this one with it: the slot holds
    // counts and a writer, consistent after any single write.
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A handle that publishes messages; cheap to clone, never waits on the network or on a
/// subscriber.
#[derive(Clone)]
pub struct Ros2Sink {
    writers: Arc<Writers>,
}

impl Ros2Sink {
    /// Write a message to its topic's DDS writer on this thread (ignored when its topic is not
    /// published).
    pub fn offer(&self, msg: AnyMessage) -> Offer {
        let Some(slot) = &self.writers.slots[topic_index(msg.topic())] else {
            return Offer::NotPublished;
        };
        if self.writers.closed.load(Ordering::Acquire) {
            return Offer::Closed;
        }
        let made_ns = msg.log_time_ns();
        let bytes = payload(&msg);
        let mut w = lock(slot);
        let Some(publisher) = &w.publisher else {
            return Offer::Closed;
        };
        let t0 = Instant::now();
        let result = publisher.publish(Payload(bytes));
        let write_ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let done_ns = now_ns();
        w.offered += 1;
        match result {
            Ok(()) => {
                w.published += 1;
                w.latency_ns.push(done_ns.saturating_sub(made_ns));
                w.write_ns.push(write_ns);
                Offer::Written
            }
            Err(e) => {
                w.write_failed += 1;
                if w.first_error.is_none() {
                    w.first_error = Some(format!("{e:?}"));
                }
                Offer::Refused
            }
        }
    }

    /// Whether messages of `topic` are published (to skip building messages no one takes).
    pub fn publishes(&self, topic: Topic) -> bool {
        self.writers.slots[topic_index(topic)].is_some()
    }
}

/// The running publisher. [`Ros2Publisher::finish`] leaves the graph and reports.
pub struct Ros2Publisher {
    writers: Arc<Writers>,
    topics: Vec<TopicInfo>,
    node: String,
    env: RosEnv,
    stop: std::sync::mpsc::Sender<()>,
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
    let mut bytes = msg.to_cdr();
    bytes.drain(..recording::cdr::CDR_LE_HEADER.len().min(bytes.len()));
    bytes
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
        publisher: Some(publisher),
        offered: 0,
        published: 0,
        write_failed: 0,
        first_error: None,
        latency_ns: Vec::new(),
        write_ns: Vec::new(),
        max_subscribers: 0,
    })
}

/// How often the node's thread reads the subscriber counts.
const COUNT_PERIOD: Duration = Duration::from_secs(1);

fn count_subscribers(node: &Node, writers: &Writers) {
    for slot in writers.slots.iter().flatten() {
        let mut w = lock(slot);
        let n = w
            .publisher
            .as_ref()
            .map_or(0, |p| p.get_subscription_count(node));
        w.max_subscribers = w.max_subscribers.max(n);
    }
}

impl Ros2Publisher {
    /// Join the ROS 2 graph and create the writers (on the node's own thread; errors are
    /// returned here, before any message is offered).
    pub fn start(options: Ros2Options) -> Result<Self, Ros2Error> {
        let mut topics: Vec<Topic> = Vec::new();
        for &t in &options.topics {
            if !topics.contains(&t) {
                topics.push(t);
            }
        }
        type Ready = Result<Arc<Writers>, Ros2Error>;
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Ready>(1);
        let (stop_tx, stop_rx) = std::sync::mpsc::channel::<()>();
        let opts = options.clone();
        let thread = std::thread::Builder::new()
            .name("ros2-node".into())
            .spawn(move || {
                let setup = (|| {
                    let ctx = participant(opts.env)?;
                    let mut node = make_node(&ctx, &opts)?;
                    let mut slots: [Option<Mutex<Writer>>; TOPICS] = std::array::from_fn(|_| None);
                    for &t in &topics {
                        slots[topic_index(t)] = Some(Mutex::new(make_writer(&mut node, t)?));
                    }
                    let spinner = node.spinner().map_err(|e| Ros2Error::Node {
                        reason: e.to_string(),
                    })?;
                    let writers = Arc::new(Writers {
                        slots,
                        closed: AtomicBool::new(false),
                    });
                    Ok((ctx, node, writers, spinner))
                })();
                let (ctx, node, writers, spinner) = match setup {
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
                let _ = ready_tx.send(Ok(writers.clone()));
                // Until finish (or the publisher is dropped): the subscriber counts.
                while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) =
                    stop_rx.recv_timeout(COUNT_PERIOD)
                {
                    count_subscribers(&node, &writers);
                }
                count_subscribers(&node, &writers);
                writers.closed.store(true, Ordering::Release);
                // The writers leave the graph before the node and the participant.
                let mut reports = Vec::new();
                for &t in &topics {
                    if let Some(slot) = &writers.slots[topic_index(t)] {
                        let mut w = lock(slot);
                        drop(w.publisher.take());
                        reports.push(w.report());
                    }
                }
                drop(node);
                drop(ctx);
                if let Ok(h) = spin {
                    let _ = h.join();
                }
                reports
            })
            .map_err(Ros2Error::Thread)?;
        let writers = match ready_rx.recv() {
            Ok(Ok(w)) => w,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let _ = thread.join();
                return Err(Ros2Error::ThreadEnded);
            }
        };
        let topics = writers
            .slots
            .iter()
            .flatten()
            .map(|slot| lock(slot).info.clone())
            .collect();
        Ok(Self {
            writers,
            topics,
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
            stop: stop_tx,
            thread: Some(thread),
        })
    }

    /// A handle for the estimator (or any producer) to publish with.
    pub fn sink(&self) -> Ros2Sink {
        Ros2Sink {
            writers: self.writers.clone(),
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

    /// Stop publishing, leave the graph and report.
    pub fn finish(mut self) -> Ros2Report {
        self.writers.closed.store(true, Ordering::Release);
        let _ = self.stop.send(());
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
        self.writers.closed.store(true, Ordering::Release);
        let _ = self.stop.send(());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use recording::{ContactEstimate, Markers};

    fn estimate(t: u64) -> AnyMessage {
        AnyMessage::ContactEstimate(ContactEstimate {
            host_time_ns: t,
            frame_host_time_ns: t,
            ..Default::default()
        })
    }

    #[test]
    fn samples_are_written_on_the_offering_thread_and_counted() {
        // Loopback only, on a domain of its own (no subscriber anywhere).
        let env = RosEnv {
            domain_id: 200 + u16::try_from(std::process::id() % 30).unwrap_or(0),
            range: DiscoveryRange::Localhost,
        };
        let publisher = Ros2Publisher::start(Ros2Options::new(env, false)).unwrap();
        let sink = publisher.sink();
        assert!(sink.publishes(Topic::ContactEstimate));
        assert!(!sink.publishes(Topic::Strain));
        let t0 = now_ns();
        // From another thread, as the estimator does.
        let s2 = sink.clone();
        let offers = std::thread::spawn(move || {
            (0..20)
                .map(|i| s2.offer(estimate(t0 + i)))
                .collect::<Vec<_>>()
        })
        .join()
        .unwrap();
        assert!(offers.iter().all(|&o| o == Offer::Written), "{offers:?}");
        assert_eq!(
            sink.offer(AnyMessage::Markers(Markers::default())),
            Offer::NotPublished
        );
        let report = publisher.finish();
        assert_eq!(report.topics.len(), 1);
        let t = &report.topics[0];
        assert_eq!(t.info.dds_topic, "rt/clf/estimate");
        assert_eq!((t.offered, t.published, t.write_failed), (20, 20, 0));
        assert_eq!((t.latency_ns.len(), t.write_ns.len()), (20, 20));
        // The latency counts from the message's own time, so it covers the write.
        assert!(t.latency_ns.iter().zip(&t.write_ns).all(|(l, w)| l >= w));
        assert_eq!(t.max_subscribers, 0);
        // A handle kept past the end publishes nothing.
        assert_eq!(sink.offer(estimate(t0)), Offer::Closed);
    }
}
