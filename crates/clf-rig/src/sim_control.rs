//! The control channel of `clf-rig sim`: JSON lines over a loopback TCP connection.
//!
//! Requests (one JSON object per line):
//! - `{"cmd":"set_test","test":"cv3","repetition":1}`: move the obstacle to the jig position of
//!   the test id and start repetition `repetition` (fresh run-to-run spread, re-tare, relaxed
//!   rod), as the operator does between tests;
//! - `{"cmd":"remove_obstacle"}`;
//! - `{"cmd":"ping"}`.
//!
//! Each request gets one reply line, `{"ok":"<cmd>"}` or `{"error":"<why>"}`. Independently the
//! server streams, to every connected client, `{"truth":{...}}` for every ground-truth sample of
//! the mechanics (about 1 kHz while the gauge is polled) and `{"markers":{...}}` at 100 Hz.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use rig_sim::TestId;
use rig_sim::virtual_rig::{SharedRig, TruthSample};
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{broadcast, mpsc};

/// A request line.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Request {
    SetTest { test: String, repetition: u32 },
    RemoveObstacle,
    Ping,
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

fn apply(rig: &SharedRig, req: &Request) -> ServerLine {
    match req {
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

/// Serve the control channel on `listener` until the task is dropped.
pub async fn serve(listener: TcpListener, rig: SharedRig) {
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
    loop {
        let Ok((sock, peer)) = listener.accept().await else {
            continue;
        };
        tracing::info!("control client {peer} connected");
        let _ = sock.set_nodelay(true);
        let rig = rig.clone();
        let mut stream = tx.subscribe();
        tokio::spawn(async move {
            let (r, mut w) = sock.into_split();
            let mut lines = BufReader::new(r).lines();
            loop {
                let out: std::sync::Arc<str> = tokio::select! {
                    line = lines.next_line() => match line {
                        Ok(Some(line)) => {
                            let reply = match serde_json::from_str::<Request>(&line) {
                                Ok(req) => apply(&rig, &req),
                                Err(e) => ServerLine::Error(format!("bad request {line:?}: {e}")),
                            };
                            match serde_json::to_string(&reply) {
                                Ok(s) => s.into(),
                                Err(_) => continue,
                            }
                        }
                        _ => break,
                    },
                    s = stream.recv() => match s {
                        Ok(s) => s,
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
    /// Connect and check the server answers (a `ping`).
    pub async fn connect(addr: &str) -> anyhow::Result<Self> {
        let mut c = Self::open(addr, Duration::from_secs(5)).await?;
        c.request(&Request::Ping).await?;
        Ok(c)
    }

    /// Connect (within `timeout`) and start reading the streams; no request is sent.
    pub async fn open(addr: &str, timeout: Duration) -> anyhow::Result<Self> {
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
        Ok(Self {
            write,
            replies,
            truth,
            markers,
            counts,
            task,
        })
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
