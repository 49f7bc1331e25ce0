//! The control channel of `clf-rig sim`: JSON lines over a loopback TCP connection.
//!
//! Requests (one JSON object per line, at most [`MAX_LINE`] bytes):
//! - `{"cmd":"hello","token":"<token>"}`: must come first. `clf-rig sim` prints the token in its
//!   endpoints line (`token`); a connection that does not present it gets nothing but errors,
//!   and a wrong token closes it. This keeps other local programs off the rig;
//! - `{"cmd":"hold"}`: this connection alone may move the obstacle until it closes (what
//!   `clf-rig record` sends, so no other client can move the obstacle mid-recording);
//! - `{"cmd":"set_test","test":"cv3","repetition":1}`: move the obstacle to the jig position of
//!   the test id and start repetition `repetition` (1 or more; fresh run-to-run spread, re-tare,
//!   relaxed rod), as the operator does between tests;
//! - `{"cmd":"remove_obstacle"}`;
//! - `{"cmd":"ping"}`.
//!
//! Each request gets one reply line, `{"ok":"<cmd>"}` or `{"error":"<why>"}`. A line longer
//! than [`MAX_LINE`] gets an error and closes the connection. Independently the server streams,
//! to every client that has said hello, `{"truth":{...}}` for every ground-truth sample of the
//! mechanics (about 1 kHz while the gauge is polled) and `{"markers":{...}}` at 100 Hz.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use rig_sim::TestId;
use rig_sim::virtual_rig::{SharedRig, TruthSample};
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncBufRead, AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{broadcast, mpsc};

/// A request line.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Request {
    Hello { token: String },
    Hold,
    SetTest { test: String, repetition: u32 },
    RemoveObstacle,
    Ping,
}

/// Longest request line, bytes (a request is well under 200).
pub const MAX_LINE: usize = 4096;

/// A fresh control token: 128 random bits from the operating system, in hex.
pub fn new_token() -> std::io::Result<String> {
    use std::io::Read as _;
    let mut b = [0u8; 16];
    std::fs::File::open("/dev/urandom")?.read_exact(&mut b)?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// What one line read brought.
#[derive(Debug, PartialEq, Eq)]
pub enum LineRead {
    /// A line is in the buffer (without its newline; possibly not UTF-8).
    Line,
    /// More than `max` bytes without a newline: what was read of the line is dropped (the rest
    /// follows on the next calls).
    TooLong,
    /// End of stream.
    Eof,
}

/// Reads one line of at most `max` bytes into `line` (cleared by the caller between lines),
/// never buffering more: a peer that sends no newline cannot grow memory. Cancel-safe (what
/// was read stays in `line`), so it can sit in a `select!`. A last line without a newline
/// before the end counts as a line.
pub async fn read_line_bounded<R: AsyncBufRead + Unpin>(
    r: &mut R,
    line: &mut Vec<u8>,
    max: usize,
) -> std::io::Result<LineRead> {
    loop {
        let buf = r.fill_buf().await?;
        if buf.is_empty() {
            return Ok(if line.is_empty() {
                LineRead::Eof
            } else {
                LineRead::Line
            });
        }
        let (take, done) = match memchr_newline(buf) {
            Some(i) => (i, true),
            None => (buf.len(), false),
        };
        if line.len() + take > max {
            // Drop what was read so that the next call makes progress.
            r.consume(take);
            line.clear();
            return Ok(LineRead::TooLong);
        }
        line.extend_from_slice(buf.get(..take).unwrap_or_default());
        r.consume(if done { take + 1 } else { take });
        if done {
            if line.last() == Some(&b'\r') {
                line.pop();
            }
            return Ok(LineRead::Line);
        }
    }
}

fn memchr_newline(b: &[u8]) -> Option<usize> {
    b.iter().position(|&c| c == b'\n')
}

/// Markers at one host time.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MarkerLine {
    pub host_time_ns: u64,
    pub frame: u64,
    pub markers: Vec<MarkerPoint>,
}

/// One marker; an occluded marker's NaN coordinates travel as `null`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MarkerPoint {
    pub name: String,
    pub position_mm: [Option<f64>; 3],
    pub occluded: bool,
}

impl MarkerPoint {
    /// Position with NaN for what was not seen.
    pub fn position_or_nan(&self) -> [f64; 3] {
        self.position_mm.map(|v| v.unwrap_or(f64::NAN))
    }
}

impl MarkerLine {
    pub fn new(host_time_ns: u64, frame: u64, markers: Vec<rig_sim::MarkerSample>) -> Self {
        Self {
            host_time_ns,
            frame,
            markers: markers
                .into_iter()
                .map(|m| MarkerPoint {
                    name: m.name,
                    position_mm: m.position_mm.map(finite),
                    occluded: m.occluded,
                })
                .collect(),
        }
    }
}

/// Ground truth at one host time. NaN (no contact, no obstacle) travels as `null`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TruthLine {
    pub host_time_ns: u64,
    pub test_id: Option<String>,
    pub in_contact: bool,
    /// True contact point, mm from the base.
    pub s_c_mm: Option<f64>,
    /// Force along the gauge axis, N (compression positive).
    pub axial_force_n: Option<f64>,
    pub normal_force_n: Option<f64>,
    pub tension_n: Option<f64>,
    pub travel_mm: Option<f64>,
    /// True tip position in the base frame, mm.
    #[serde(default)]
    pub tip_x_mm: Option<f64>,
    #[serde(default)]
    pub tip_y_mm: Option<f64>,
    /// True tip angle, degrees.
    #[serde(default)]
    pub tip_angle_deg: Option<f64>,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl From<&TruthSample> for TruthLine {
    fn from(t: &TruthSample) -> Self {
        Self {
            host_time_ns: t.host_time_ns,
            test_id: t.test_id.map(|x| x.to_string()),
            in_contact: t.truth.in_contact,
            s_c_mm: finite(t.truth.s_c_mm),
            axial_force_n: finite(t.truth.axial_force_n),
            normal_force_n: finite(t.truth.normal_force_n),
            tension_n: finite(t.truth.tension_n),
            travel_mm: finite(t.truth.travel_mm),
            tip_x_mm: finite(t.truth.tip_x_mm),
            tip_y_mm: finite(t.truth.tip_y_mm),
            tip_angle_deg: finite(t.truth.tip_angle_deg),
        }
    }
}

/// A line from the server.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(rename_all = "snake_case")]
pub enum ServerLine {
    Ok(String),
    Error(String),
    Truth(TruthLine),
    Markers(MarkerLine),
}

/// Who may move the obstacle: the connection that sent `hold`, if any.
type Holder = Arc<Mutex<Option<u64>>>;

fn apply(rig: &SharedRig, req: &Request, me: u64, holder: &Holder) -> ServerLine {
    let mut held = holder.lock().unwrap_or_else(PoisonError::into_inner);
    let moves = matches!(req, Request::SetTest { .. } | Request::RemoveObstacle);
    if moves && held.is_some_and(|h| h != me) {
        return ServerLine::Error(
            "refused: another control client (a recording session) holds the rig".into(),
        );
    }
    match req {
        Request::Hello { .. } => ServerLine::Error("hello was already said".into()),
        Request::Hold => match *held {
            Some(h) if h != me => {
                ServerLine::Error("the rig is already held by another client".into())
            }
            _ => {
                *held = Some(me);
                ServerLine::Ok("hold".into())
            }
        },
        Request::SetTest { repetition: 0, .. } => {
            ServerLine::Error("repetition must be 1 or more".into())
        }
        Request::SetTest { test, repetition } => match test.parse::<TestId>() {
            Ok(t) => match rig.set_test(Some(t), *repetition) {
                Ok(()) => ServerLine::Ok("set_test".into()),
                Err(e) => ServerLine::Error(e.to_string()),
            },
            Err(e) => ServerLine::Error(format!("{test:?}: {e}")),
        },
        Request::RemoveObstacle => match rig.set_test(None, 1) {
            Ok(()) => ServerLine::Ok("remove_obstacle".into()),
            Err(e) => ServerLine::Error(e.to_string()),
        },
        Request::Ping => ServerLine::Ok("ping".into()),
    }
}

/// The reply to a line from a connection that has (`authed`) or has not said hello; `Err`
/// closes the connection with that reply.
// Both sides are one reply line, sent at once; boxing the error would only add an allocation.
#[allow(clippy::result_large_err)]
fn handle_line(
    line: &[u8],
    authed: &mut bool,
    token: &str,
    rig: &SharedRig,
    me: u64,
    holder: &Holder,
) -> Result<ServerLine, ServerLine> {
    let Ok(text) = std::str::from_utf8(line) else {
        return Ok(ServerLine::Error("bad request: not UTF-8".into()));
    };
    let req = match serde_json::from_str::<Request>(text) {
        Ok(r) => r,
        Err(e) => {
            let shown: String = text.chars().take(80).collect();
            return Ok(ServerLine::Error(format!("bad request {shown:?}: {e}")));
        }
    };
    match (*authed, &req) {
        (false, Request::Hello { token: t }) if t == token => {
            *authed = true;
            Ok(ServerLine::Ok("hello".into()))
        }
        (false, Request::Hello { .. }) => Err(ServerLine::Error("wrong token".into())),
        (false, _) => Ok(ServerLine::Error(
            "say {\"cmd\":\"hello\",\"token\":\"...\"} first (the token is in clf-rig sim's endpoints line)"
                .into(),
        )),
        (true, _) => Ok(apply(rig, &req, me, holder)),
    }
}

/// Serve the control channel on `listener` until the task is dropped. Clients must say hello
/// with `token` first.
pub async fn serve(listener: TcpListener, rig: SharedRig, token: String) {
    let (tx, _) = broadcast::channel::<std::sync::Arc<str>>(65_536);
    // One drain of the truth ring, fanned out to every client.
    let stream_tx = tx.clone();
    let stream_rig = rig.clone();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        let mut frame = 0u64;
        loop {
            tick.tick().await;
            let now = odisi::system_now_ns();
            if stream_tx.receiver_count() == 0 {
                let _ = stream_rig.drain_truth();
                continue;
            }
            for t in stream_rig.drain_truth() {
                if let Ok(s) = serde_json::to_string(&ServerLine::Truth(TruthLine::from(&t))) {
                    let _ = stream_tx.send(s.into());
                }
            }
            frame += 1;
            let m = ServerLine::Markers(MarkerLine::new(now, frame, stream_rig.markers(now)));
            if let Ok(s) = serde_json::to_string(&m) {
                let _ = stream_tx.send(s.into());
            }
        }
    });
    let token: Arc<str> = token.into();
    let holder: Holder = Arc::new(Mutex::new(None));
    let mut next_id = 0u64;
    loop {
        let Ok((sock, peer)) = listener.accept().await else {
            continue;
        };
        next_id += 1;
        let me = next_id;
        tracing::info!("control client {peer} connected");
        let _ = sock.set_nodelay(true);
        let rig = rig.clone();
        let tx = tx.clone();
        let token = token.clone();
        let holder = holder.clone();
        tokio::spawn(async move {
            let (r, mut w) = sock.into_split();
            let mut reader = BufReader::new(r);
            let mut line = Vec::new();
            let mut authed = false;
            let mut stream: Option<broadcast::Receiver<Arc<str>>> = None;
            loop {
                let (out, close): (Arc<str>, bool) = tokio::select! {
                    got = read_line_bounded(&mut reader, &mut line, MAX_LINE) => {
                        let (reply, close) = match got {
                            Ok(LineRead::Line) => {
                                let l = std::mem::take(&mut line);
                                if l.iter().all(u8::is_ascii_whitespace) {
                                    continue;
                                }
                                match handle_line(&l, &mut authed, &token, &rig, me, &holder) {
                                    Ok(r) => (r, false),
                                    Err(r) => (r, true),
                                }
                            }
                            Ok(LineRead::TooLong) => (
                                ServerLine::Error(format!("request line longer than {MAX_LINE} bytes")),
                                true,
                            ),
                            Ok(LineRead::Eof) | Err(_) => break,
                        };
                        if authed && stream.is_none() {
                            stream = Some(tx.subscribe());
                        }
                        match serde_json::to_string(&reply) {
                            Ok(s) => (s.into(), close),
                            Err(_) => continue,
                        }
                    }
                    s = async {
                        match stream.as_mut() {
                            Some(rx) => rx.recv().await,
                            None => std::future::pending().await,
                        }
                    } => match s {
                        Ok(s) => (s, false),
                        Err(broadcast::error::RecvError::Lagged(n)) => {
                            tracing::warn!("control client {peer} lagged: {n} lines dropped");
                            continue;
                        }
                        Err(broadcast::error::RecvError::Closed) => break,
                    },
                };
                if w.write_all(out.as_bytes()).await.is_err() || w.write_all(b"\n").await.is_err() {
                    break;
                }
                if close {
                    tracing::warn!(
                        "control client {peer}: connection closed after a refused request"
                    );
                    break;
                }
            }
            {
                let mut held = holder.lock().unwrap_or_else(PoisonError::into_inner);
                if *held == Some(me) {
                    *held = None;
                }
            }
            tracing::info!("control client {peer} left");
        });
    }
}

/// The one client of the control channel: `clf-rig record` against a `clf-rig sim` started
/// by hand (requests, truth and markers) and `clf-rig infer --sim-control` (truth only).
pub struct Client {
    write: tokio::net::tcp::OwnedWriteHalf,
    replies: mpsc::Receiver<ServerLine>,
    pub truth: mpsc::Receiver<TruthLine>,
    pub markers: mpsc::Receiver<MarkerLine>,
    /// What arrived so far.
    pub counts: Arc<ClientCounts>,
    task: tokio::task::JoinHandle<()>,
}

/// Lines a [`Client`] received, dropped (its queue full) or could not parse, and why its
/// stream ended.
#[derive(Debug, Default)]
pub struct ClientCounts {
    pub truth: AtomicU64,
    pub markers: AtomicU64,
    pub dropped: AtomicU64,
    pub unparsed: AtomicU64,
    pub ended: std::sync::Mutex<Option<String>>,
}

impl ClientCounts {
    /// Why the stream ended, if it did.
    pub fn ended(&self) -> Option<String> {
        self.ended.lock().ok().and_then(|e| e.clone())
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Client {
    /// Connect, say hello with `token` (printed by `clf-rig sim`), with `hold` take the rig
    /// (no other client moves the obstacle while this one runs), and check the server answers
    /// (a `ping`).
    pub async fn connect(addr: &str, token: &str, hold: bool) -> anyhow::Result<Self> {
        let mut c = Self::open(addr, token, Duration::from_secs(5)).await?;
        c.request(&Request::Ping).await?;
        if hold {
            c.request(&Request::Hold).await?;
        }
        Ok(c)
    }

    /// Connect (within `timeout`), say hello with `token` (the server streams only to a
    /// client that has) and start reading the streams.
    pub async fn open(addr: &str, token: &str, timeout: Duration) -> anyhow::Result<Self> {
        let sock = tokio::time::timeout(timeout, TcpStream::connect(addr))
            .await
            .map_err(|_| {
                anyhow::anyhow!("connecting to the virtual rig's control channel {addr}: timed out")
            })?
            .map_err(|e| {
                anyhow::anyhow!("connecting to the virtual rig's control channel {addr}: {e}")
            })?;
        sock.set_nodelay(true)?;
        let (r, write) = sock.into_split();
        let (rtx, replies) = mpsc::channel(16);
        let (ttx, truth) = mpsc::channel(65_536);
        let (mtx, markers) = mpsc::channel(4_096);
        let counts = Arc::new(ClientCounts::default());
        let n = counts.clone();
        let task = tokio::spawn(async move {
            let mut lines = BufReader::new(r).lines();
            let why = loop {
                let line = match lines.next_line().await {
                    Ok(Some(line)) => line,
                    Ok(None) => break "closed by the rig".to_string(),
                    Err(e) => break e.to_string(),
                };
                match serde_json::from_str::<ServerLine>(&line) {
                    Ok(ServerLine::Truth(t)) => {
                        n.truth.fetch_add(1, Ordering::Relaxed);
                        if ttx.try_send(t).is_err() {
                            n.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Ok(ServerLine::Markers(m)) => {
                        n.markers.fetch_add(1, Ordering::Relaxed);
                        if mtx.try_send(m).is_err() {
                            n.dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    Ok(reply) => {
                        if rtx.send(reply).await.is_err() {
                            break "the client was dropped".to_string();
                        }
                    }
                    Err(e) => {
                        let bad = n.unparsed.fetch_add(1, Ordering::Relaxed) + 1;
                        if bad == 1 || bad.is_multiple_of(1000) {
                            tracing::warn!("control line not understood ({bad} so far): {e}");
                        }
                    }
                }
            };
            if let Ok(mut e) = n.ended.lock() {
                *e = Some(why);
            }
        });
        let mut c = Self {
            write,
            replies,
            truth,
            markers,
            counts,
            task,
        };
        let mut hello = serde_json::to_string(&Request::Hello {
            token: token.to_string(),
        })?;
        hello.push('\n');
        c.write.write_all(hello.as_bytes()).await?;
        Ok(c)
    }

    /// Send a request and wait for its reply.
    pub async fn request(&mut self, req: &Request) -> anyhow::Result<()> {
        let mut line = serde_json::to_string(req)?;
        line.push('\n');
        self.write.write_all(line.as_bytes()).await?;
        match tokio::time::timeout(Duration::from_secs(5), self.replies.recv()).await {
            Ok(Some(ServerLine::Ok(_))) => Ok(()),
            Ok(Some(ServerLine::Error(e))) => anyhow::bail!("virtual rig refused {req:?}: {e}"),
            Ok(Some(other)) => anyhow::bail!("unexpected reply {other:?}"),
            Ok(None) => anyhow::bail!("the virtual rig closed the control channel"),
            Err(_) => anyhow::bail!("no reply from the virtual rig within 5 s to {req:?}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_lines_are_stable() {
        let r = Request::SetTest {
            test: "cv3".into(),
            repetition: 2,
        };
        assert_eq!(
            serde_json::to_string(&r).unwrap(),
            r#"{"cmd":"set_test","test":"cv3","repetition":2}"#
        );
        let line = ServerLine::Truth(TruthLine {
            host_time_ns: 5,
            test_id: None,
            in_contact: false,
            s_c_mm: None,
            axial_force_n: Some(0.0),
            normal_force_n: None,
            tension_n: Some(1.5),
            travel_mm: Some(0.25),
            tip_x_mm: Some(160.0),
            tip_y_mm: Some(-20.0),
            tip_angle_deg: None,
        });
        let text = serde_json::to_string(&line).unwrap();
        assert_eq!(serde_json::from_str::<ServerLine>(&text).unwrap(), line);
        let m = ServerLine::Markers(MarkerLine::new(
            1,
            2,
            vec![rig_sim::MarkerSample {
                name: "cm_9".into(),
                position_mm: [f64::NAN; 3],
                occluded: true,
            }],
        ));
        let text = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<ServerLine>(&text).unwrap(), m);
        let back: Request = serde_json::from_str(r#"{"cmd":"ping"}"#).unwrap();
        assert_eq!(back, Request::Ping);
        assert!(serde_json::from_str::<Request>(r#"{"cmd":"explode"}"#).is_err());
    }
}
