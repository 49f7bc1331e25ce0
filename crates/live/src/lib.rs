//! Live view: a Foxglove WebSocket server (`foxglove.websocket.v1`) carrying the recording's
//! topics with their `ros2msg` schemas and CDR payloads, so that one Foxglove or Lichtblick
//! layout serves a live rig and a recording.
//!
//! * **Input**: [`LiveServer::offer`] takes a typed message ([`recording::AnyMessage`]) and
//!   never blocks: it puts the message on a bounded queue to the server's own thread and, when
//!   that queue is full, drops it and counts it (`ingress_dropped`). The caller (the estimator
//!   loop) pays for a clone and a `try_send`, nothing else.
//! * **Encoding**: the server thread encodes each message once with the recording's encoder
//!   ([`recording::AnyMessage::encode_into`]) and advertises [`recording::Topic::schema`]: the
//!   bytes a client receives are the bytes an MCAP file stores.
//! * **Clients**: each has a bounded queue of frames (default [`DEFAULT_CLIENT_QUEUE`]). A slow
//!   or stalled client loses its oldest frames, counted per client; the others, and the
//!   estimator, do not notice. Clients connect and leave at any time; the per-client counts of
//!   the ones that left stay in [`LiveStats`].
//! * **Protocol**: the messages are `foxglove::ws_protocol`'s (serverInfo, advertise, subscribe,
//!   unsubscribe, message data). The connections are this crate's own rather than the
//!   `foxglove` crate's `WebSocketServer`: that server (0.30) negotiates only the
//!   `foxglove.sdk.v1` subprotocol, so `@foxglove/ws-protocol`'s `FoxgloveClient` and
//!   Lichtblick, which ask for `foxglove.websocket.v1`, are refused with a 400, and its
//!   per-client queues drop without a count. This server accepts both names (the wire format
//!   is the same).
//! * **Shutdown**: [`LiveServer::shutdown`] (and dropping the server) first hands out what was
//!   offered before it, then gives every connected client up to [`LiveConfig::linger`] to
//!   receive its queue before the connection is closed, so a viewer of a replay or a recording
//!   that ends sees its last messages; a stalled client only delays the shutdown that long.
//! * **Threads**: one thread, `clf-live`, runs a single-threaded tokio runtime with the accept
//!   loop, the fan-out and every connection; [`LiveStats::server_cpu_ns`] is that thread's CPU
//!   time (Linux), the figure a bench compares with the estimator's.

use std::collections::{HashMap, VecDeque};
use std::net::{SocketAddr, TcpListener as StdListener};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use foxglove::ws_protocol::client::ClientMessage;
use foxglove::ws_protocol::server::{Advertise, Channel, ServerInfo};
use foxglove::ws_protocol::{BinaryMessage, JsonMessage};
use futures_util::{SinkExt, StreamExt};
use recording::cdr::CdrWriter;
use recording::{AnyMessage, Topic};
use tokio::sync::{Notify, mpsc, oneshot};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{Request, Response};
use tokio_tungstenite::tungstenite::http::{HeaderValue, StatusCode};

/// Where `--live` without an address listens: loopback only.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Frames queued per client before its oldest are dropped (about 2.5 s of the three 100 Hz
/// topics).
pub const DEFAULT_CLIENT_QUEUE: usize = 768;
/// Messages queued between the caller and the server thread.
pub const DEFAULT_INGRESS_QUEUE: usize = 1024;
/// How long a shutdown waits for the connected clients to receive what is queued for them.
pub const DEFAULT_LINGER: Duration = Duration::from_secs(1);
/// The subprotocol names accepted, newest first: the WebSocket protocol's, and the Foxglove
/// SDK's name for the same protocol.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.websocket.v1", "foxglove.sdk.v1"];
/// Latency samples kept (the most recent ones).
const LATENCY_KEEP: usize = 200_000;

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("live view: cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("live view: cannot start its thread: {0}")]
    Thread(#[source] std::io::Error),
    #[error("live view: no topics to advertise")]
    NoTopics,
}

/// What to serve and where.
#[derive(Debug, Clone)]
pub struct LiveConfig {
    pub addr: SocketAddr,
    /// Server name in serverInfo (e.g. `clf-rig infer`).
    pub name: String,
    /// The topics advertised to every client, in this order (channel ids 1..).
    pub topics: Vec<Topic>,
    pub client_queue: usize,
    pub ingress_queue: usize,
    /// At shutdown, how long the connected clients get to receive their queues.
    pub linger: Duration,
}

impl LiveConfig {
    pub fn new(addr: SocketAddr, name: impl Into<String>, topics: &[Topic]) -> Self {
        Self {
            addr,
            name: name.into(),
            topics: topics.to_vec(),
            client_queue: DEFAULT_CLIENT_QUEUE,
            ingress_queue: DEFAULT_INGRESS_QUEUE,
            linger: DEFAULT_LINGER,
        }
    }
}

/// One client's counts.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientStats {
    pub addr: SocketAddr,
    /// Frames written to its socket.
    pub sent: u64,
    /// Frames dropped because its queue was full (a slow or stalled client).
    pub dropped: u64,
    /// Still connected when the counts were taken.
    pub connected: bool,
    pub connected_for: Duration,
}

/// The server's counts.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LiveStats {
    /// Messages offered by the caller.
    pub offered: u64,
    /// Messages dropped before the server thread (its input queue full).
    pub ingress_dropped: u64,
    /// Messages offered on a topic that is not advertised (ignored).
    pub unadvertised: u64,
    pub clients: Vec<ClientStats>,
    /// Handshakes refused (no accepted subprotocol, not a WebSocket).
    pub refused: u64,
    /// CPU time of the server thread, ns (Linux; `None` elsewhere).
    pub server_cpu_ns: Option<u64>,
    /// Time from `offer` to the frame written to a client's socket, ns, for the most recent
    /// frames (all clients).
    pub latency_ns: Vec<u64>,
    /// Time from a strain frame's host receive time (its log time) to its bytes written to a
    /// client's socket, ns: frame in to WebSocket out, estimator included.
    pub frame_latency_ns: Vec<u64>,
}

impl LiveStats {
    pub fn sent(&self) -> u64 {
        self.clients.iter().map(|c| c.sent).sum()
    }

    pub fn client_dropped(&self) -> u64 {
        self.clients.iter().map(|c| c.dropped).sum()
    }

    /// Percentile `q` (0..100) of the offer-to-socket latency, µs.
    pub fn latency_us(&self, q: f64) -> Option<f64> {
        percentile_us(&self.latency_ns, q)
    }

    /// Percentile `q` (0..100) of the strain frame-in to socket latency, µs.
    pub fn frame_latency_us(&self, q: f64) -> Option<f64> {
        percentile_us(&self.frame_latency_ns, q)
    }

    /// The summary lines (each starts with two spaces, ends with a newline).
    pub fn text(&self, url: &str) -> String {
        let mut s = format!(
            "  live view {url}: {} clients; {} messages offered, {} frames sent, {} dropped for slow clients, {} dropped at the server's input\n",
            self.clients.len(),
            self.offered,
            self.sent(),
            self.client_dropped(),
            self.ingress_dropped,
        );
        for c in &self.clients {
            s.push_str(&format!(
                "    client {}: sent {}, dropped {}, {} for {:.1} s\n",
                c.addr,
                c.sent,
                c.dropped,
                if c.connected { "connected" } else { "left" },
                c.connected_for.as_secs_f64()
            ));
        }
        if let (Some(p50), Some(p99)) = (self.latency_us(50.0), self.latency_us(99.0)) {
            s.push_str(&format!(
                "    offer to socket µs: p50 {p50:.1}, p99 {p99:.1}, max {:.1}\n",
                self.latency_us(100.0).unwrap_or(f64::NAN)
            ));
        }
        if let (Some(p50), Some(p99)) = (self.frame_latency_us(50.0), self.frame_latency_us(99.0)) {
            s.push_str(&format!(
                "    strain frame in to socket µs: p50 {p50:.1}, p99 {p99:.1}, max {:.1}\n",
                self.frame_latency_us(100.0).unwrap_or(f64::NAN)
            ));
        }
        if let Some(cpu) = self.server_cpu_ns {
            #[allow(clippy::cast_precision_loss)]
            s.push_str(&format!(
                "    server thread CPU {:.3} s\n",
                cpu as f64 / 1e9
            ));
        }
        s
    }
}

/// Percentile `q` (0..100) of `ns`, in µs (nearest rank).
fn percentile_us(ns: &[u64], q: f64) -> Option<f64> {
    let mut v = ns.to_vec();
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    #[allow(
        clippy::cast_precision_loss,
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss
    )]
    let i = ((q / 100.0) * (v.len() - 1) as f64).round() as usize;
    #[allow(clippy::cast_precision_loss)]
    v.get(i.min(v.len() - 1)).map(|&ns| ns as f64 / 1e3)
}

/// A running server. Dropping it stops the server too; [`LiveServer::shutdown`] also returns
/// the counts.
pub struct LiveServer {
    tx: mpsc::Sender<(AnyMessage, Instant)>,
    shared: Arc<Shared>,
    local_addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<Option<u64>>>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("local_addr", &self.local_addr)
            .finish_non_exhaustive()
    }
}

struct Shared {
    channels: Vec<Channel<'static>>,
    /// Channel id of each topic (index in `Topic::ALL`).
    channel_of: HashMap<Topic, u64>,
    server_name: String,
    client_queue: usize,
    clients: Mutex<Vec<Arc<Client>>>,
    offered: AtomicU64,
    ingress_dropped: AtomicU64,
    unadvertised: AtomicU64,
    refused: AtomicU64,
    latency: Mutex<VecDeque<u64>>,
    frame_latency: Mutex<VecDeque<u64>>,
}

struct Client {
    addr: SocketAddr,
    since: Instant,
    /// channel id → subscription id.
    subscriptions: Mutex<HashMap<u64, u32>>,
    queue: Mutex<VecDeque<Frame>>,
    ready: Notify,
    sent: AtomicU64,
    dropped: AtomicU64,
    connected: AtomicBool,
    left_after: Mutex<Option<Duration>>,
}

/// A framed message waiting for a client's socket.
struct Frame {
    bytes: Vec<u8>,
    offered: Instant,
    /// Host receive time of a strain frame (its log time), for the frame-in to socket figure.
    received_ns: Option<u64>,
}

/// Lock a mutex whose data stays valid even if a holder panicked (counters and queues).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl Client {
    fn stats(&self) -> ClientStats {
        let connected = self.connected.load(Ordering::Relaxed);
        ClientStats {
            addr: self.addr,
            sent: self.sent.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            connected,
            connected_for: lock(&self.left_after).unwrap_or_else(|| self.since.elapsed()),
        }
    }

    /// Queue a frame, dropping the oldest one when the queue is full.
    fn push(&self, frame: Frame, cap: usize) {
        {
            let mut q = lock(&self.queue);
            while q.len() >= cap.max(1) {
                q.pop_front();
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
            q.push_back(frame);
        }
        self.ready.notify_one();
    }
}

impl LiveServer {
    /// Bind `config.addr` (the error names it when that fails) and start the server thread.
    pub fn start(config: LiveConfig) -> Result<Self, LiveError> {
        if config.topics.is_empty() {
            return Err(LiveError::NoTopics);
        }
        let listener = StdListener::bind(config.addr).map_err(|source| LiveError::Bind {
            addr: config.addr,
            source,
        })?;
        let local_addr = listener
            .local_addr()
            .and_then(|a| listener.set_nonblocking(true).map(|()| a))
            .map_err(|source| LiveError::Bind {
                addr: config.addr,
                source,
            })?;
        let mut channels = Vec::new();
        let mut channel_of = HashMap::new();
        for (i, topic) in config.topics.iter().enumerate() {
            if channel_of.contains_key(topic) {
                continue;
            }
            let id = u64::try_from(i).unwrap_or(u64::MAX - 1) + 1;
            channel_of.insert(*topic, id);
            channels.push(Channel {
                id,
                topic: topic.name().into(),
                encoding: "cdr".into(),
                schema_name: topic.type_name().into(),
                schema_encoding: Some("ros2msg".into()),
                schema: topic.schema().into(),
                metadata: Default::default(),
            });
        }
        let shared = Arc::new(Shared {
            channels,
            channel_of,
            server_name: config.name,
            client_queue: config.client_queue,
            clients: Mutex::new(Vec::new()),
            offered: AtomicU64::new(0),
            ingress_dropped: AtomicU64::new(0),
            unadvertised: AtomicU64::new(0),
            refused: AtomicU64::new(0),
            latency: Mutex::new(VecDeque::new()),
            frame_latency: Mutex::new(VecDeque::new()),
        });
        let (tx, rx) = mpsc::channel(config.ingress_queue.max(1));
        let (stop_tx, stop_rx) = oneshot::channel();
        let sh = shared.clone();
        let linger = config.linger;
        let thread = std::thread::Builder::new()
            .name("clf-live".into())
            .spawn(move || serve(listener, sh, rx, stop_rx, linger))
            .map_err(LiveError::Thread)?;
        Ok(Self {
            tx,
            shared,
            local_addr,
            stop: Some(stop_tx),
            thread: Some(thread),
        })
    }

    /// The address actually bound (the port when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// `ws://` URL of the server.
    pub fn url(&self) -> String {
        format!("ws://{}", self.local_addr)
    }

    /// Hand a message to the server. Never blocks: when the server's input queue is full the
    /// message is dropped and counted.
    pub fn offer(&self, msg: AnyMessage) {
        offer(&self.tx, &self.shared, msg);
    }

    /// A handle that offers messages from another task or thread (cheap to clone); the
    /// server's owner keeps [`LiveServer::shutdown`].
    pub fn sender(&self) -> LiveSender {
        LiveSender {
            tx: self.tx.clone(),
            shared: self.shared.clone(),
        }
    }

    /// The counts so far.
    pub fn stats(&self) -> LiveStats {
        self.shared.stats(None)
    }

    /// Stop accepting, close every connection and return the counts.
    pub fn shutdown(mut self) -> LiveStats {
        let cpu = self.stop_thread();
        self.shared.stats(cpu)
    }

    fn stop_thread(&mut self) -> Option<u64> {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        self.thread.take().and_then(|t| t.join().ok().flatten())
    }
}

fn offer(tx: &mpsc::Sender<(AnyMessage, Instant)>, shared: &Shared, msg: AnyMessage) {
    shared.offered.fetch_add(1, Ordering::Relaxed);
    if tx.try_send((msg, Instant::now())).is_err() {
        shared.ingress_dropped.fetch_add(1, Ordering::Relaxed);
    }
}

/// Offers messages to a [`LiveServer`] from anywhere ([`LiveServer::sender`]); like
/// [`LiveServer::offer`] it never blocks. Messages offered after the server shut down are
/// counted as dropped at its input.
#[derive(Clone)]
pub struct LiveSender {
    tx: mpsc::Sender<(AnyMessage, Instant)>,
    shared: Arc<Shared>,
}

impl std::fmt::Debug for LiveSender {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveSender").finish_non_exhaustive()
    }
}

impl LiveSender {
    pub fn offer(&self, msg: AnyMessage) {
        offer(&self.tx, &self.shared, msg);
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.stop_thread();
    }
}

impl Shared {
    fn stats(&self, server_cpu_ns: Option<u64>) -> LiveStats {
        LiveStats {
            offered: self.offered.load(Ordering::Relaxed),
            ingress_dropped: self.ingress_dropped.load(Ordering::Relaxed),
            unadvertised: self.unadvertised.load(Ordering::Relaxed),
            clients: lock(&self.clients).iter().map(|c| c.stats()).collect(),
            refused: self.refused.load(Ordering::Relaxed),
            server_cpu_ns,
            latency_ns: lock(&self.latency).iter().copied().collect(),
            frame_latency_ns: lock(&self.frame_latency).iter().copied().collect(),
        }
    }

    fn record_latency(&self, offered_ns: u64, received_ns: Option<u64>) {
        let mut l = lock(&self.latency);
        if l.len() >= LATENCY_KEEP {
            l.pop_front();
        }
        l.push_back(offered_ns);
        drop(l);
        if let Some(r) = received_ns {
            let mut f = lock(&self.frame_latency);
            if f.len() >= LATENCY_KEEP {
                f.pop_front();
            }
            f.push_back(r);
        }
    }

    /// Encode once, frame per subscribed client, queue.
    fn fan_out(&self, msg: &AnyMessage, offered: Instant, cdr: &mut CdrWriter) {
        let Some(&channel) = self.channel_of.get(&msg.topic()) else {
            self.unadvertised.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let clients: Vec<Arc<Client>> = lock(&self.clients)
            .iter()
            .filter(|c| c.connected.load(Ordering::Relaxed))
            .cloned()
            .collect();
        let mut encoded = false;
        for c in clients {
            let Some(sub) = lock(&c.subscriptions).get(&channel).copied() else {
                continue;
            };
            if !encoded {
                msg.encode_into(cdr);
                encoded = true;
            }
            let data = foxglove::ws_protocol::server::MessageData::new(
                sub,
                msg.log_time_ns(),
                cdr.as_bytes(),
            );
            c.push(
                Frame {
                    bytes: data.to_bytes(),
                    offered,
                    received_ns: matches!(msg, AnyMessage::Strain(_)).then(|| msg.log_time_ns()),
                },
                self.client_queue,
            );
        }
    }
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// CPU time of the calling thread, ns (Linux: `/proc/thread-self/schedstat`).
fn thread_cpu_ns() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    s.split_whitespace().next()?.parse().ok()
}

fn serve(
    listener: StdListener,
    shared: Arc<Shared>,
    mut rx: mpsc::Receiver<(AnyMessage, Instant)>,
    stop: oneshot::Receiver<()>,
    linger: Duration,
) -> Option<u64> {
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            tracing::error!("live view: cannot start its runtime: {e}");
            return thread_cpu_ns();
        }
    };
    rt.block_on(async move {
        let listener = match tokio::net::TcpListener::from_std(listener) {
            Ok(l) => l,
            Err(e) => {
                tracing::error!("live view: cannot use its socket: {e}");
                return;
            }
        };
        let local = tokio::task::LocalSet::new();
        local
            .run_until(async move {
                let mut cdr = CdrWriter::with_capacity(4096);
                let mut connections: Vec<tokio::task::JoinHandle<()>> = Vec::new();
                let fan_out = async {
                    while let Some((msg, offered)) = rx.recv().await {
                        shared.fan_out(&msg, offered, &mut cdr);
                    }
                };
                let accept = async {
                    loop {
                        match listener.accept().await {
                            Ok((sock, addr)) => {
                                let _ = sock.set_nodelay(true);
                                connections.retain(|c| !c.is_finished());
                                connections.push(tokio::task::spawn_local(connection(
                                    sock,
                                    addr,
                                    shared.clone(),
                                )));
                            }
                            Err(e) => {
                                tracing::warn!("live view: accept failed: {e}");
                                tokio::time::sleep(Duration::from_millis(50)).await;
                            }
                        }
                    }
                };
                tokio::select! {
                    () = fan_out => {}
                    () = accept => {}
                    _ = stop => {}
                }
                // What was offered before the stop still goes out.
                rx.close();
                while let Ok((msg, offered)) = rx.try_recv() {
                    shared.fan_out(&msg, offered, &mut cdr);
                }
                // Each writer sends its queue, then the close frame.
                for c in lock(&shared.clients).iter() {
                    c.connected.store(false, Ordering::Relaxed);
                    c.ready.notify_one();
                }
                let open = connections.into_iter().filter(|c| !c.is_finished());
                if tokio::time::timeout(linger, futures_util::future::join_all(open))
                    .await
                    .is_err()
                {
                    tracing::info!(
                        "live view: a client had not received its queue after {linger:?}; closed"
                    );
                }
            })
            .await;
    });
    let cpu = thread_cpu_ns();
    drop(rt);
    cpu
}

/// Pick the subprotocol: the first of [`SUBPROTOCOLS`] the client offers.
fn choose_subprotocol(req: &Request) -> Option<&'static str> {
    let offered: Vec<String> = req
        .headers()
        .get_all("sec-websocket-protocol")
        .iter()
        .filter_map(|h| h.to_str().ok())
        .flat_map(|h| h.split(',').map(|p| p.trim().to_string()))
        .collect();
    SUBPROTOCOLS
        .into_iter()
        .find(|p| offered.iter().any(|o| o == p))
}

async fn connection(sock: tokio::net::TcpStream, addr: SocketAddr, shared: Arc<Shared>) {
    let mut chosen = None;
    let handshake =
        tokio_tungstenite::accept_hdr_async(sock, |req: &Request, mut res: Response| {
            match choose_subprotocol(req) {
                Some(p) => {
                    res.headers_mut()
                        .insert("sec-websocket-protocol", HeaderValue::from_static(p));
                    chosen = Some(p);
                    Ok(res)
                }
                None => {
                    let mut refuse = tokio_tungstenite::tungstenite::http::Response::new(Some(
                        format!("expected the sec-websocket-protocol {}", SUBPROTOCOLS[0]),
                    ));
                    *refuse.status_mut() = StatusCode::BAD_REQUEST;
                    Err(refuse)
                }
            }
        });
    let ws = match tokio::time::timeout(Duration::from_secs(10), handshake).await {
        Ok(Ok(ws)) => ws,
        Ok(Err(e)) => {
            shared.refused.fetch_add(1, Ordering::Relaxed);
            tracing::info!("live view: refused {addr}: {e}");
            return;
        }
        Err(_) => {
            shared.refused.fetch_add(1, Ordering::Relaxed);
            tracing::info!("live view: {addr} did not finish its handshake");
            return;
        }
    };
    tracing::info!(
        "live view: client {addr} connected ({})",
        chosen.unwrap_or("?")
    );
    let (mut tx, mut rx) = ws.split();
    let info = ServerInfo::new(shared.server_name.clone()).with_session_id(format!(
        "{}",
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis())
    ));
    let advertise = Advertise::new(shared.channels.iter().cloned());
    if tx.send(Message::text(info.to_string())).await.is_err()
        || tx.send(Message::text(advertise.to_string())).await.is_err()
    {
        tracing::info!("live view: client {addr} left during set-up");
        return;
    }
    let client = Arc::new(Client {
        addr,
        since: Instant::now(),
        subscriptions: Mutex::new(HashMap::new()),
        queue: Mutex::new(VecDeque::new()),
        ready: Notify::new(),
        sent: AtomicU64::new(0),
        dropped: AtomicU64::new(0),
        connected: AtomicBool::new(true),
        left_after: Mutex::new(None),
    });
    lock(&shared.clients).push(client.clone());

    let reader = async {
        while let Some(msg) = rx.next().await {
            let msg = match msg {
                Ok(Message::Close(_)) | Err(_) => break,
                Ok(m) => m,
            };
            match ClientMessage::try_from(&msg) {
                Ok(ClientMessage::Subscribe(s)) => {
                    let mut subs = lock(&client.subscriptions);
                    for sub in s.subscriptions {
                        if shared.channels.iter().any(|c| c.id == sub.channel_id) {
                            subs.insert(sub.channel_id, sub.id);
                        }
                    }
                }
                Ok(ClientMessage::Unsubscribe(u)) => {
                    lock(&client.subscriptions).retain(|_, id| !u.subscription_ids.contains(id));
                }
                Ok(_) => {}
                Err(e) => tracing::debug!("live view: {addr} sent what is not understood: {e}"),
            }
        }
    };
    let writer = async {
        loop {
            client.ready.notified().await;
            // Read before the queue is drained: a shutdown queues nothing after it.
            let closing = !client.connected.load(Ordering::Relaxed);
            loop {
                let next = lock(&client.queue).pop_front();
                let Some(frame) = next else { break };
                if tx.send(Message::binary(frame.bytes)).await.is_err() {
                    return;
                }
                client.sent.fetch_add(1, Ordering::Relaxed);
                shared.record_latency(
                    u64::try_from(frame.offered.elapsed().as_nanos()).unwrap_or(u64::MAX),
                    frame.received_ns.map(|t| now_ns().saturating_sub(t)),
                );
            }
            if closing {
                let _ = tx.send(Message::Close(None)).await;
                return;
            }
        }
    };
    tokio::select! {
        () = reader => {}
        () = writer => {}
    }
    client.connected.store(false, Ordering::Relaxed);
    *lock(&client.left_after) = Some(client.since.elapsed());
    lock(&client.queue).clear();
    tracing::info!("live view: client {addr} left");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_address_is_loopback() {
        let a: SocketAddr = DEFAULT_ADDR.parse().unwrap();
        assert!(a.ip().is_loopback());
        assert_eq!(a.port(), 8765);
    }

    #[test]
    fn full_queue_drops_the_oldest_and_counts() {
        let c = Client {
            addr: "127.0.0.1:1".parse().unwrap(),
            since: Instant::now(),
            subscriptions: Mutex::new(HashMap::new()),
            queue: Mutex::new(VecDeque::new()),
            ready: Notify::new(),
            sent: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            connected: AtomicBool::new(true),
            left_after: Mutex::new(None),
        };
        for i in 0..10u8 {
            c.push(
                Frame {
                    bytes: vec![i],
                    offered: Instant::now(),
                    received_ns: None,
                },
                4,
            );
        }
        assert_eq!(c.dropped.load(Ordering::Relaxed), 6);
        let q: Vec<u8> = lock(&c.queue).iter().map(|f| f.bytes[0]).collect();
        assert_eq!(q, [6, 7, 8, 9]);
    }

    fn force(i: u64) -> AnyMessage {
        AnyMessage::Force(recording::Force {
            host_time_ns: i,
            force_n: 0.0,
            unit: "N".into(),
            raw: String::new(),
        })
    }

    /// A recording that ends (replay, record) shuts its server down right after its last
    /// messages: a connected client still receives every one of them, then a close frame.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn shutdown_delivers_what_was_offered_before_it_then_closes() {
        use tokio_tungstenite::tungstenite::client::IntoClientRequest;
        const BURST: u64 = 600;
        let cfg = LiveConfig::new("127.0.0.1:0".parse().unwrap(), "test", &[Topic::Force]);
        let server = LiveServer::start(cfg).unwrap();
        let mut req = server.url().into_client_request().unwrap();
        req.headers_mut().insert(
            "sec-websocket-protocol",
            HeaderValue::from_static(SUBPROTOCOLS[0]),
        );
        let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
        // serverInfo, advertise; then subscribe to the one channel.
        for _ in 0..2 {
            assert!(matches!(ws.next().await, Some(Ok(Message::Text(_)))));
        }
        let subscribe = r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":1}]}"#;
        ws.send(Message::text(subscribe)).await.unwrap();
        // Offer until the subscription is in place (the first message arrives).
        let probe = loop {
            server.offer(force(u64::MAX));
            let next = tokio::time::timeout(Duration::from_millis(50), ws.next()).await;
            if let Ok(Some(Ok(Message::Binary(b)))) = next {
                break b;
            }
        };
        assert_eq!(probe[0], 1, "message data opcode");
        assert_eq!(u32::from_le_bytes(probe[1..5].try_into().unwrap()), 7);
        for i in 0..BURST {
            server.offer(force(i));
        }
        let stats = tokio::task::spawn_blocking(move || server.shutdown())
            .await
            .unwrap();
        assert_eq!(stats.ingress_dropped, 0);
        // Probes offered before the first one arrived are in the stream too.
        let mut times = Vec::new();
        let mut closed = false;
        while let Some(m) = ws.next().await {
            match m {
                Ok(Message::Binary(b)) => {
                    times.push(u64::from_le_bytes(b[5..13].try_into().unwrap()));
                }
                Ok(Message::Close(_)) => {
                    closed = true;
                    break;
                }
                Ok(_) => {}
                Err(e) => panic!("{e}"),
            }
        }
        assert!(closed, "the server closes the connection");
        let burst: Vec<u64> = times.into_iter().filter(|&t| t != u64::MAX).collect();
        assert_eq!(burst, (0..BURST).collect::<Vec<_>>());
        assert_eq!(stats.client_dropped(), 0);
    }
}
