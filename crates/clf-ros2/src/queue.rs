//! A bounded queue per topic between the estimator (producer) and the publisher thread.
//!
//! [`SinkQueue::offer`] never blocks: it takes a mutex that the consumer holds only long enough
//! to move the queued messages out (no I/O, no allocation under the lock), and when a topic's
//! queue is full it drops that topic's oldest message and counts it. The newest estimate is the
//! one a controller wants; a slow or stalled publisher costs old messages, never the
//! estimator's time.

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Duration;

use recording::{AnyMessage, Topic};

/// Position of a topic in [`Topic::ALL`].
pub fn topic_index(topic: Topic) -> usize {
    Topic::ALL.iter().position(|&t| t == topic).unwrap_or(0)
}

const TOPICS: usize = Topic::ALL.len();

/// What [`SinkQueue::offer`] did with a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Queued.
    Queued,
    /// Queued; the topic's oldest queued message was dropped to make room.
    ReplacedOldest,
    /// The topic is not published: ignored.
    NotPublished,
    /// The publisher has stopped: ignored.
    Closed,
}

/// Per-topic counts kept by the queue.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct QueueCounts {
    /// Messages offered for a published topic.
    pub offered: u64,
    /// Messages dropped because the topic's queue was full.
    pub dropped: u64,
    /// Most messages waiting at once.
    pub high_water: usize,
}

struct Inner {
    slots: [VecDeque<AnyMessage>; TOPICS],
    counts: [QueueCounts; TOPICS],
    closed: bool,
}

/// Bounded, drop-oldest queues, one per published topic.
pub struct SinkQueue {
    enabled: [bool; TOPICS],
    depth: usize,
    inner: Mutex<Inner>,
    ready: Condvar,
}

impl SinkQueue {
    /// Queues of `depth` messages (at least 1) for `topics`; other topics are ignored.
    pub fn new(topics: &[Topic], depth: usize) -> Self {
        let mut enabled = [false; TOPICS];
        for &t in topics {
            enabled[topic_index(t)] = true;
        }
        let depth = depth.max(1);
        Self {
            enabled,
            depth,
            inner: Mutex::new(Inner {
                slots: std::array::from_fn(|_| VecDeque::with_capacity(depth)),
                counts: [QueueCounts::default(); TOPICS],
                closed: false,
            }),
            ready: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic in the other thread must not take the estimator with it: the data is counts
        // and queued messages, still consistent after any single push or drain.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Whether messages of `topic` are published.
    pub fn publishes(&self, topic: Topic) -> bool {
        self.enabled[topic_index(topic)]
    }

    /// Queue a message without waiting.
    pub fn offer(&self, msg: AnyMessage) -> Offer {
        let i = topic_index(msg.topic());
        if !self.enabled[i] {
            return Offer::NotPublished;
        }
        let mut g = self.lock();
        if g.closed {
            return Offer::Closed;
        }
        let depth = self.depth;
        let inner = &mut *g;
        let slot = &mut inner.slots[i];
        let counts = &mut inner.counts[i];
        counts.offered += 1;
        let outcome = if slot.len() >= depth {
            slot.pop_front();
            counts.dropped += 1;
            Offer::ReplacedOldest
        } else {
            Offer::Queued
        };
        slot.push_back(msg);
        counts.high_water = counts.high_water.max(slot.len());
        drop(g);
        self.ready.notify_one();
        outcome
    }

    /// Move every queued message into `out` (estimates first, then the topics in
    /// [`Topic::ALL`] order; each topic's messages in the order offered), waiting up to `wait`
    /// for one. Returns `false` once the queue is closed and empty.
    pub fn take(&self, out: &mut Vec<AnyMessage>, wait: Duration) -> bool {
        let mut g = self.lock();
        if g.slots.iter().all(VecDeque::is_empty) && !g.closed {
            g = self
                .ready
                .wait_timeout_while(g, wait, |g| {
                    g.slots.iter().all(VecDeque::is_empty) && !g.closed
                })
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        let first = topic_index(Topic::ContactEstimate);
        out.extend(g.slots[first].drain(..));
        for (i, slot) in g.slots.iter_mut().enumerate() {
            if i != first {
                out.extend(slot.drain(..));
            }
        }
        !(g.closed && out.is_empty())
    }

    /// Refuse further messages; [`SinkQueue::take`] still hands out what is queued.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// The counts of `topic`.
    pub fn counts(&self, topic: Topic) -> QueueCounts {
        self.lock().counts[topic_index(topic)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use recording::{ContactEstimate, StrainFrame};

    fn estimate(t: u64) -> AnyMessage {
        AnyMessage::ContactEstimate(ContactEstimate {
            host_time_ns: t,
            ..Default::default()
        })
    }

    fn strain(seq: u32) -> AnyMessage {
        AnyMessage::Strain(StrainFrame {
            sequence: seq,
            ..Default::default()
        })
    }

    #[test]
    fn full_queue_drops_the_oldest_and_counts_it() {
        let q = SinkQueue::new(&[Topic::ContactEstimate, Topic::Strain], 2);
        assert_eq!(q.offer(estimate(1)), Offer::Queued);
        assert_eq!(q.offer(strain(1)), Offer::Queued);
        assert_eq!(q.offer(estimate(2)), Offer::Queued);
        assert_eq!(q.offer(estimate(3)), Offer::ReplacedOldest);
        assert_eq!(
            q.offer(AnyMessage::ContactTruth(Default::default())),
            Offer::NotPublished
        );
        let c = q.counts(Topic::ContactEstimate);
        assert_eq!((c.offered, c.dropped, c.high_water), (3, 1, 2));
        let mut out = Vec::new();
        assert!(q.take(&mut out, Duration::ZERO));
        let times: Vec<u64> = out
            .iter()
            .map(|m| match m {
                AnyMessage::ContactEstimate(e) => e.host_time_ns,
                AnyMessage::Strain(s) => 100 + u64::from(s.sequence),
                _ => 0,
            })
            .collect();
        // Estimates first, the newest two kept, then the strain frame.
        assert_eq!(times, vec![2, 3, 101]);
    }

    #[test]
    fn close_hands_out_the_rest_then_ends() {
        let q = SinkQueue::new(&[Topic::ContactEstimate], 4);
        q.offer(estimate(1));
        q.close();
        assert_eq!(q.offer(estimate(2)), Offer::Closed);
        let mut out = Vec::new();
        assert!(q.take(&mut out, Duration::from_secs(5)));
        assert_eq!(out.len(), 1);
        out.clear();
        assert!(!q.take(&mut out, Duration::from_secs(5)));
    }

    #[test]
    fn a_waiting_consumer_wakes_on_offer() {
        let q = std::sync::Arc::new(SinkQueue::new(&[Topic::ContactEstimate], 4));
        let q2 = q.clone();
        let consumer = std::thread::spawn(move || {
            let mut out = Vec::new();
            let t0 = std::time::Instant::now();
            q2.take(&mut out, Duration::from_secs(10));
            (out.len(), t0.elapsed())
        });
        std::thread::sleep(Duration::from_millis(50));
        q.offer(estimate(1));
        let (n, waited) = consumer.join().unwrap();
        assert_eq!(n, 1);
        assert!(waited < Duration::from_secs(5), "{waited:?}");
    }
}
