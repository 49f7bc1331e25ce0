//! The one writer path of `record` and `infer --mcap`: a thread that owns the
//! [`RecordingWriter`], so that CDR encoding, zstd compression and file I/O never run on a
//! device loop or the estimate path.
//!
//! Producers hold a [`WriterHandle`] (cheap to clone, one per task) and hand it messages of any
//! topic ([`recording::AnyMessage`]); the queue between them and the thread is bounded and a
//! full queue drops the message and counts it ([`WriterHandle::dropped`]): a slow disk never
//! blocks the motor's stop path. [`WriterThread::finish`] writes the outcome metadata record,
//! closes the file and returns its summary.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};

use anyhow::anyhow;
use recording::{AnyMessage, RecordingWriter, WriteSummary};

/// Messages the queue holds: more than half a minute of every stream at full rate.
pub const QUEUE: usize = 200_000;

enum Item {
    Message(Box<AnyMessage>),
    OdisiMetadata {
        host_time_ns: u64,
        json: String,
    },
    Poll(u64),
    Finish {
        record: &'static str,
        map: BTreeMap<String, String>,
    },
}

/// The producer side: hands messages to the writer thread without waiting.
#[derive(Clone)]
pub struct WriterHandle {
    tx: SyncSender<Item>,
    dropped: Arc<AtomicU64>,
}

impl WriterHandle {
    fn push(&self, item: Item) -> bool {
        match self.tx.try_send(item) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Queue one message; `false` (and counted) when the queue is full or the thread ended.
    pub fn send(&self, m: impl Into<AnyMessage>) -> bool {
        self.push(Item::Message(Box::new(m.into())))
    }

    /// Queue the interrogator's metadata JSON; the thread writes it on `/odisi/metadata` only
    /// when it differs from the last one written.
    pub fn odisi_metadata(&self, host_time_ns: u64, json: &str) -> bool {
        self.push(Item::OdisiMetadata {
            host_time_ns,
            json: json.to_string(),
        })
    }

    /// Let the writer close a chunk whose flush interval has passed (at most once a second).
    pub fn poll(&self, now_ns: u64) -> bool {
        self.push(Item::Poll(now_ns))
    }

    /// Messages dropped so far because the queue was full (or the thread had ended).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// The writer thread.
pub struct WriterThread {
    handle: WriterHandle,
    join: std::thread::JoinHandle<anyhow::Result<WriteSummary>>,
}

/// Start the writer thread for `writer`.
pub fn spawn(writer: RecordingWriter) -> (WriterHandle, WriterThread) {
    let (tx, rx) = sync_channel::<Item>(QUEUE);
    let handle = WriterHandle {
        tx,
        dropped: Arc::new(AtomicU64::new(0)),
    };
    let join = std::thread::Builder::new()
        .name("clf-rig-writer".into())
        .spawn(move || serve(writer, &rx));
    let join = match join {
        Ok(j) => j,
        // No thread: every send is counted as dropped and finish reports the failure.
        Err(e) => std::thread::spawn(move || Err(anyhow!("starting the writer thread: {e}"))),
    };
    (handle.clone(), WriterThread { handle, join })
}

fn serve(mut w: RecordingWriter, rx: &Receiver<Item>) -> anyhow::Result<WriteSummary> {
    let mut outcome = None;
    while let Ok(item) = rx.recv() {
        match item {
            Item::Message(m) => w.write_any(&m)?,
            Item::OdisiMetadata { host_time_ns, json } => {
                w.write_odisi_metadata_if_changed(host_time_ns, &json)?;
            }
            Item::Poll(now) => w.poll(now)?,
            Item::Finish { record, map } => {
                outcome = Some((record, map));
                break;
            }
        }
    }
    if let Some((record, map)) = outcome {
        w.write_metadata(record, map)?;
    }
    Ok(w.finish()?)
}

impl WriterThread {
    /// Write the metadata record `record` (e.g. `clf_rig_outcome`) after everything queued so
    /// far, close the file and return its summary. Blocks until the queue is written out.
    pub fn finish(
        self,
        record: &'static str,
        map: BTreeMap<String, String>,
    ) -> anyhow::Result<WriteSummary> {
        // Blocking send: the outcome must not be dropped for a full queue.
        self.handle
            .tx
            .send(Item::Finish { record, map })
            .map_err(|_| anyhow!("the recording writer stopped early"))?;
        drop(self.handle);
        self.join
            .join()
            .map_err(|_| anyhow!("the recording writer panicked"))?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_from_many_handles_land_in_one_file_with_the_outcome() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.mcap");
        let w = RecordingWriter::create(
            &path,
            &recording::RecordingInfo::default(),
            recording::WriterOptions::default(),
        )
        .unwrap();
        let (h, thread) = spawn(w);
        let h2 = h.clone();
        for i in 0..10u64 {
            assert!(h.send(recording::Force {
                host_time_ns: i,
                force_n: 0.1,
                unit: "N".into(),
                raw: String::new(),
            }));
        }
        assert!(h2.odisi_metadata(5, "{}"));
        assert!(h2.odisi_metadata(6, "{}"));
        let summary = thread
            .finish(
                "clf_rig_outcome",
                BTreeMap::from([("outcome".into(), "x".into())]),
            )
            .unwrap();
        // 10 forces and one metadata message (the repeat is not written).
        assert_eq!(summary.messages, 11);
        assert_eq!(h.dropped(), 0);
        // The thread has ended: further sends are counted, not lost silently.
        assert!(!h.send(recording::Force::default()));
        assert_eq!(h2.dropped(), 1);
    }
}
