//! Async OMSP client (tokio): a thin shell around [`Decoder`].
//!
//! It connects to the interrogator, never writes to the socket, reconnects with capped
//! exponential backoff, and publishes what it decodes two ways:
//! - **newest-only**: one `tokio::sync::watch` per channel holding the latest measurement,
//!   for live inference (a slow consumer never builds a backlog);
//! - **lossless**: an optional bounded queue of every [`ClientEvent`] for recording. When it is
//!   full the reader does not wait: the event is dropped, counted in
//!   [`ClientStats::lossless_dropped`], and a [`ClientEvent::Overflow`] tells the consumer how
//!   many it missed as soon as there is room again.

use std::future::Future;
use std::io;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt};
use tokio::net::TcpStream;
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use crate::decoder::{Decoder, DecoderConfig, DecoderStats, Event};
use crate::error::Defect;
use crate::message::{Measurement, Message, Metadata, Tare};

/// The interrogator's default OMSP port.
pub const DEFAULT_PORT: u16 = 50000;

/// A measurement as received.
#[derive(Debug, Clone, PartialEq)]
pub struct Received {
    /// Host time (ns since the Unix epoch) of the read that completed the frame.
    pub host_time_ns: u64,
    /// Whether the checksum matched (`None` with the check off).
    pub checksum_ok: Option<bool>,
    /// The measurement.
    pub measurement: Measurement,
}

impl Received {
    /// Positions (mm along the sensor) of each value, from `metadata`, if the metadata has a
    /// gauge layout for this channel with the same number of gauges.
    pub fn gauge_positions_mm(&self, metadata: &Metadata) -> Option<Vec<f64>> {
        let positions = metadata
            .gauge_positions_mm(self.measurement.channel)
            .ok()
            .flatten()?;
        (positions.len() == self.measurement.data.len()).then_some(positions)
    }
}

/// Everything the client reports, in order, on the lossless queue.
#[derive(Debug, Clone, PartialEq)]
pub enum ClientEvent {
    /// A TCP connection was made.
    Connected {
        /// Host time, ns.
        host_time_ns: u64,
        /// Failed attempts before this one.
        failed_attempts: u32,
        /// How long there was no connection, ns (`None` for the first connection).
        down_for_ns: Option<u64>,
    },
    /// The connect acknowledgement arrived.
    Acknowledged {
        /// Host time, ns.
        host_time_ns: u64,
    },
    /// A connection attempt failed; the next one follows after `retry_in`.
    ConnectFailed {
        /// Attempts failed in a row.
        attempt: u32,
        /// The error text.
        error: String,
        /// Backoff before the next attempt.
        retry_in: Duration,
    },
    /// The connection ended.
    Disconnected {
        /// Host time, ns.
        host_time_ns: u64,
        /// Why (end of stream, I/O error, stall).
        reason: String,
    },
    /// A measurement.
    Measurement(Arc<Received>),
    /// Metadata whose checksum differs from the previous one (a configuration or status
    /// change). Repeats of unchanged metadata are counted, not queued.
    Metadata {
        /// Host time, ns.
        host_time_ns: u64,
        /// The metadata (also in [`Client::metadata`]).
        metadata: Arc<Metadata>,
    },
    /// A tare message.
    Tare {
        /// Host time, ns.
        host_time_ns: u64,
        /// The tare values.
        tare: Tare,
    },
    /// A defect found by the decoder.
    Defect {
        /// Host time, ns.
        host_time_ns: u64,
        /// What was wrong.
        defect: Defect,
    },
    /// `dropped` events were lost because the lossless queue was full.
    Overflow {
        /// Events dropped since the last report.
        dropped: u64,
    },
}

/// Client counters.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClientStats {
    /// The decoder's counters (all connections).
    pub decoder: DecoderStats,
    /// Connections made.
    pub connections: u64,
    /// Connection attempts that failed.
    pub connect_failures: u64,
    /// Connections closed because nothing arrived within the stall timeout.
    pub stalls: u64,
    /// Events dropped because the lossless queue was full.
    pub lossless_dropped: u64,
    /// Metadata messages identical to the cached one (not queued).
    pub metadata_repeats: u64,
    /// Measurements received per channel (index 0 is channel 1).
    pub measurements_by_channel: [u64; 8],
}

impl ClientStats {
    /// Measurements received on channels other than `channel`, as `(channel, count)` pairs
    /// of the channels that sent any.
    pub fn other_channels(&self, channel: u8) -> Vec<(u8, u64)> {
        (1..=8u8)
            .zip(self.measurements_by_channel)
            .filter(|&(c, n)| c != channel && n > 0)
            .collect()
    }
}

/// How the client obtains a byte stream; [`TcpConnector`] for real use, anything else (e.g.
/// `tokio::io::duplex`) in tests.
pub trait Connector: Send + 'static {
    /// The stream type.
    type Stream: AsyncRead + Unpin + Send + 'static;
    /// Opens a new connection.
    fn connect(&mut self) -> impl Future<Output = io::Result<Self::Stream>> + Send;
}

/// Connects over TCP to `host:port` (port 50000 if none is given).
#[derive(Debug, Clone)]
pub struct TcpConnector {
    addr: String,
}

impl TcpConnector {
    /// `addr` is `host:port` or just `host` (port [`DEFAULT_PORT`]).
    pub fn new(addr: &str) -> Self {
        let colons = addr.bytes().filter(|&b| b == b':').count();
        let addr = if addr.starts_with('[') {
            if addr.contains("]:") {
                addr.to_owned()
            } else {
                format!("{addr}:{DEFAULT_PORT}")
            }
        } else if colons >= 2 {
            // A bare IPv6 address.
            format!("[{addr}]:{DEFAULT_PORT}")
        } else if colons == 1 {
            addr.to_owned()
        } else {
            format!("{addr}:{DEFAULT_PORT}")
        };
        TcpConnector { addr }
    }

    /// The address with its port.
    pub fn addr(&self) -> &str {
        &self.addr
    }
}

impl Connector for TcpConnector {
    type Stream = TcpStream;
    fn connect(&mut self) -> impl Future<Output = io::Result<TcpStream>> + Send {
        let addr = self.addr.clone();
        async move {
            let s = TcpStream::connect(addr).await?;
            s.set_nodelay(true)?;
            Ok(s)
        }
    }
}

/// Client settings.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// Decoder settings (CRC mode and policy, maximum size, sequence scope).
    pub decoder: DecoderConfig,
    /// First reconnect delay (default 100 ms); doubles per failed attempt.
    pub backoff_initial: Duration,
    /// Largest reconnect delay (default 5 s).
    pub backoff_max: Duration,
    /// A connection that delivers no byte for this long is closed and reopened (default
    /// 15 s: metadata arrives every few seconds even while stopped).
    pub stall_timeout: Duration,
    /// Capacity of the lossless queue; `None` (default) for none.
    pub lossless_capacity: Option<usize>,
    /// Socket read size (default 256 KiB).
    pub read_buffer: usize,
    /// Host clock, ns since the Unix epoch.
    pub clock: fn() -> u64,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig {
            decoder: DecoderConfig::default(),
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            stall_timeout: Duration::from_secs(15),
            lossless_capacity: None,
            read_buffer: 256 * 1024,
            clock: crate::system_now_ns,
        }
    }
}

type Newest = watch::Receiver<Option<Arc<Received>>>;

/// A running client. Dropping it stops the connection task.
#[derive(Debug)]
pub struct Client {
    newest: Vec<Newest>,
    metadata: watch::Receiver<Option<Arc<Metadata>>>,
    lossless: Option<mpsc::Receiver<ClientEvent>>,
    stats: Arc<Mutex<ClientStats>>,
    task: JoinHandle<()>,
}

impl Drop for Client {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Client {
    /// Connects to `addr` (`host:port`, or `host` for port 50000) over TCP. Returns at once;
    /// the connection is made (and remade) in a background task, so this must be called
    /// inside a tokio runtime (it panics otherwise, like `tokio::spawn`).
    pub fn connect(addr: &str, config: ClientConfig) -> Self {
        Self::with_connector(TcpConnector::new(addr), config)
    }

    /// As [`Client::connect`] with any [`Connector`].
    pub fn with_connector<C: Connector>(connector: C, config: ClientConfig) -> Self {
        let mut senders = Vec::new();
        let mut newest = Vec::new();
        for _ in 1..=8 {
            let (tx, rx) = watch::channel(None);
            senders.push(tx);
            newest.push(rx);
        }
        let (md_tx, metadata) = watch::channel(None);
        let (lossless_tx, lossless) = match config.lossless_capacity {
            Some(cap) => {
                let (tx, rx) = mpsc::channel(cap.max(1));
                (Some(tx), Some(rx))
            }
            None => (None, None),
        };
        let stats = Arc::new(Mutex::new(ClientStats::default()));
        let worker = Worker {
            decoder: Decoder::new(config.decoder.clone()),
            config,
            newest: senders,
            metadata: md_tx,
            lossless: lossless_tx,
            pending_dropped: 0,
            stats: stats.clone(),
            local: ClientStats::default(),
        };
        let task = tokio::spawn(worker.run(connector));
        Client {
            newest,
            metadata,
            lossless,
            stats,
            task,
        }
    }

    /// The newest measurement of `channel` (1..=8); `None` for other channels.
    pub fn newest(&self, channel: u8) -> Option<Newest> {
        self.newest
            .get(usize::from(channel).checked_sub(1)?)
            .cloned()
    }

    /// The latest metadata (changes when its checksum changes).
    pub fn metadata(&self) -> watch::Receiver<Option<Arc<Metadata>>> {
        self.metadata.clone()
    }

    /// Takes the lossless queue (once; `None` if not configured or already taken).
    pub fn take_lossless(&mut self) -> Option<mpsc::Receiver<ClientEvent>> {
        self.lossless.take()
    }

    /// Counters so far.
    pub fn stats(&self) -> ClientStats {
        self.stats
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// Stops the client.
    pub fn shutdown(self) {
        self.task.abort();
    }
}

/// Nanoseconds as seconds, for logs.
#[allow(clippy::cast_precision_loss)] // log text
fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

struct Worker {
    config: ClientConfig,
    decoder: Decoder,
    newest: Vec<watch::Sender<Option<Arc<Received>>>>,
    metadata: watch::Sender<Option<Arc<Metadata>>>,
    lossless: Option<mpsc::Sender<ClientEvent>>,
    pending_dropped: u64,
    stats: Arc<Mutex<ClientStats>>,
    local: ClientStats,
}

enum End {
    Eof,
    Io(io::Error),
    Stalled,
}

impl Worker {
    async fn run<C: Connector>(mut self, mut connector: C) {
        let mut backoff = self.config.backoff_initial;
        let mut failed: u32 = 0;
        let mut down_since: Option<u64> = None;
        let mut buf = vec![0u8; self.config.read_buffer.max(1024)];
        loop {
            match connector.connect().await {
                Err(e) => {
                    failed = failed.saturating_add(1);
                    self.local.connect_failures += 1;
                    let retry_in = backoff;
                    self.emit(ClientEvent::ConnectFailed {
                        attempt: failed,
                        error: e.to_string(),
                        retry_in,
                    });
                    self.publish_stats();
                    tokio::time::sleep(retry_in).await;
                    backoff = (backoff * 2).min(self.config.backoff_max);
                }
                Ok(mut stream) => {
                    let now = (self.config.clock)();
                    self.local.connections += 1;
                    if let Some(since) = down_since {
                        tracing::warn!(
                            "OMSP stream reconnected after {:.1} s without a connection ({failed} failed attempts)",
                            secs(now.saturating_sub(since))
                        );
                    }
                    self.emit(ClientEvent::Connected {
                        host_time_ns: now,
                        failed_attempts: failed,
                        down_for_ns: down_since.map(|d| now.saturating_sub(d)),
                    });
                    failed = 0;
                    let messages_before = self.decoder.stats().frames;
                    let end = self.read_until_end(&mut stream, &mut buf).await;
                    drop(stream);
                    self.decoder.reset();
                    let now = (self.config.clock)();
                    self.dispatch(now);
                    let reason = match end {
                        End::Eof => {
                            tracing::warn!("OMSP stream ended by the interrogator; reconnecting");
                            "end of stream".to_owned()
                        }
                        End::Io(e) => {
                            tracing::warn!("OMSP stream read error: {e}; reconnecting");
                            format!("read error: {e}")
                        }
                        End::Stalled => {
                            self.local.stalls += 1;
                            tracing::warn!(
                                "OMSP stream stalled: no data for {:.1} s (stall timeout); reconnecting",
                                self.config.stall_timeout.as_secs_f64()
                            );
                            format!(
                                "no data for {} ms (stall timeout)",
                                self.config.stall_timeout.as_millis()
                            )
                        }
                    };
                    self.emit(ClientEvent::Disconnected {
                        host_time_ns: now,
                        reason,
                    });
                    self.publish_stats();
                    down_since = Some(now);
                    // A connection that carried frames resets the backoff.
                    if self.decoder.stats().frames > messages_before {
                        backoff = self.config.backoff_initial;
                    }
                    tokio::time::sleep(backoff).await;
                    backoff = (backoff * 2).min(self.config.backoff_max);
                }
            }
        }
    }

    async fn read_until_end<S: AsyncRead + Unpin>(
        &mut self,
        stream: &mut S,
        buf: &mut [u8],
    ) -> End {
        loop {
            let read = tokio::time::timeout(self.config.stall_timeout, stream.read(buf)).await;
            match read {
                Err(_) => return End::Stalled,
                Ok(Err(e)) => return End::Io(e),
                Ok(Ok(0)) => return End::Eof,
                Ok(Ok(n)) => {
                    let now = (self.config.clock)();
                    self.decoder.push(buf.get(..n).unwrap_or_default(), now);
                    self.dispatch(now);
                    self.publish_stats();
                }
            }
        }
    }

    fn dispatch(&mut self, now: u64) {
        while let Some(ev) = self.decoder.poll_event() {
            match ev {
                Event::Defect(defect) => self.emit(ClientEvent::Defect {
                    host_time_ns: now,
                    defect,
                }),
                Event::Message(frame) => match frame.message {
                    Message::Measurement(measurement) => {
                        let channel = measurement.channel;
                        if let Some(n) = usize::from(channel)
                            .checked_sub(1)
                            .and_then(|i| self.local.measurements_by_channel.get_mut(i))
                        {
                            *n += 1;
                        }
                        let r = Arc::new(Received {
                            host_time_ns: frame.host_time_ns,
                            checksum_ok: frame.checksum_ok,
                            measurement,
                        });
                        if let Some(tx) = usize::from(channel)
                            .checked_sub(1)
                            .and_then(|i| self.newest.get(i))
                        {
                            tx.send_replace(Some(r.clone()));
                        }
                        self.emit(ClientEvent::Measurement(r));
                    }
                    Message::Metadata(md) => {
                        let changed = self.metadata.borrow().as_ref().is_none_or(|old| {
                            old.checksum != md.checksum || old.raw_json != md.raw_json
                        });
                        if changed {
                            let md = Arc::new(md);
                            self.metadata.send_replace(Some(md.clone()));
                            self.emit(ClientEvent::Metadata {
                                host_time_ns: frame.host_time_ns,
                                metadata: md,
                            });
                        } else {
                            self.local.metadata_repeats += 1;
                        }
                    }
                    Message::Ack(_) => self.emit(ClientEvent::Acknowledged {
                        host_time_ns: frame.host_time_ns,
                    }),
                    Message::Tare(tare) => self.emit(ClientEvent::Tare {
                        host_time_ns: frame.host_time_ns,
                        tare,
                    }),
                },
            }
        }
    }

    /// Queues `ev` without ever waiting; counts what does not fit.
    fn emit(&mut self, ev: ClientEvent) {
        let Some(tx) = &self.lossless else { return };
        if self.pending_dropped > 0 {
            match tx.try_send(ClientEvent::Overflow {
                dropped: self.pending_dropped,
            }) {
                Ok(()) => self.pending_dropped = 0,
                Err(_) => {
                    self.pending_dropped += 1;
                    self.local.lossless_dropped += 1;
                    return;
                }
            }
        }
        match tx.try_send(ev) {
            Ok(()) => {}
            Err(mpsc::error::TrySendError::Full(_)) => {
                self.pending_dropped += 1;
                self.local.lossless_dropped += 1;
            }
            Err(mpsc::error::TrySendError::Closed(_)) => {
                // The consumer went away: stop queueing (newest-only continues).
                self.lossless = None;
            }
        }
    }

    fn publish_stats(&mut self) {
        self.local.decoder = self.decoder.stats().clone();
        let mut s = self
            .stats
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        s.clone_from(&self.local);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_port_is_added() {
        assert_eq!(TcpConnector::new("10.0.0.5").addr(), "10.0.0.5:50000");
        assert_eq!(TcpConnector::new("10.0.0.5:6000").addr(), "10.0.0.5:6000");
        assert_eq!(TcpConnector::new("odisi.lab").addr(), "odisi.lab:50000");
        assert_eq!(TcpConnector::new("[::1]:7").addr(), "[::1]:7");
        assert_eq!(TcpConnector::new("::1").addr(), "[::1]:50000");
        assert_eq!(TcpConnector::new("[::1]").addr(), "[::1]:50000");
    }
}
