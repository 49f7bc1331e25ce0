//! `--live [ADDR]`: the Foxglove WebSocket server of a command (crate `live`), its start-up
//! line and its summary. Off unless asked for; `--live` alone listens on loopback
//! ([`live::DEFAULT_ADDR`]); another interface only when named.

use std::net::SocketAddr;

use anyhow::Context;
use clf_infer::{Shape, ShapeParams};
use live::{LiveConfig, LiveServer, LiveStats};
use recording::Topic;

/// The `--live` argument, shared by the commands that have it.
#[derive(Debug, Clone, clap::Args)]
pub struct LiveArgs {
    /// Serve the topics live to Foxglove or Lichtblick (Foxglove WebSocket protocol) on ADDR
    /// (default 127.0.0.1:8765, loopback only; give 0.0.0.0:PORT to serve other machines).
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = live::DEFAULT_ADDR,
    )]
    pub live: Option<SocketAddr>,
}

/// Start the server when `--live` was given, and say where it listens (stderr).
pub fn start(
    addr: Option<SocketAddr>,
    command: &str,
    topics: &[Topic],
) -> anyhow::Result<Option<LiveServer>> {
    let Some(addr) = addr else { return Ok(None) };
    let server = LiveServer::start(LiveConfig::new(addr, command, topics))
        .with_context(|| format!("starting the live view of {command}"))?;
    let url = server.url();
    tracing::info!(
        "live view: {url} (open it in Foxglove or Lichtblick: Open connection, Foxglove WebSocket, {url}; layout docs/foxglove/clf-rig.json)"
    );
    if !addr.ip().is_loopback() {
        tracing::warn!(
            "live view listens on {addr}: any machine that reaches this interface can watch"
        );
    }
    Ok(Some(server))
}

/// The summary lines of a finished server.
pub fn summary(server: LiveServer) -> (String, LiveStats) {
    let url = server.url();
    let stats = server.shutdown();
    (stats.text(&url), stats)
}

/// The shape message of one strain frame (`/clf/shape`), with the contact estimate on it.
pub fn shape_message(
    shape: &Shape,
    host_time_ns: u64,
    frame_host_time_ns: u64,
    sequence: u32,
    contact: Option<(f64, f64)>,
) -> recording::Shape {
    #[allow(clippy::cast_possible_truncation)]
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    let (tip_x_mm, tip_y_mm) = shape.tip();
    let (contact_s_mm, force_n) = contact.unwrap_or((f64::NAN, f64::NAN));
    let (contact_x_mm, contact_y_mm) = if contact_s_mm.is_finite() {
        shape.point_at(contact_s_mm)
    } else {
        (f64::NAN, f64::NAN)
    };
    recording::Shape {
        host_time_ns,
        frame_host_time_ns,
        sequence,
        s_mm: f32s(&shape.s_mm),
        x_mm: f32s(&shape.x_mm),
        y_mm: f32s(&shape.y_mm),
        curvature_per_m: f32s(&shape.curvature_per_m),
        tip_x_mm,
        tip_y_mm,
        tip_angle_deg: shape.tip_angle_deg(),
        contact_s_mm,
        contact_x_mm,
        contact_y_mm,
        force_n,
    }
}

/// The shape parameters for a stream whose gauge 0 sits at `first_gauge_mm` with `pitch_mm`.
pub fn shape_params(first_gauge_mm: Option<f64>, pitch_mm: Option<f64>) -> ShapeParams {
    let d = ShapeParams::default();
    ShapeParams {
        first_gauge_mm: first_gauge_mm.unwrap_or(d.first_gauge_mm),
        pitch_mm: pitch_mm.filter(|p| *p > 0.0).unwrap_or(d.pitch_mm),
        ..d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct T {
        #[command(flatten)]
        live: LiveArgs,
    }

    #[test]
    fn live_alone_is_loopback_8765_and_off_by_default() {
        assert_eq!(T::try_parse_from(["t"]).unwrap().live.live, None);
        let a = T::try_parse_from(["t", "--live"])
            .unwrap()
            .live
            .live
            .unwrap();
        assert_eq!(a, "127.0.0.1:8765".parse().unwrap());
        let b = T::try_parse_from(["t", "--live", "0.0.0.0:9000"])
            .unwrap()
            .live
            .live
            .unwrap();
        assert_eq!(b.port(), 9000);
        assert!(T::try_parse_from(["t", "--live", "nowhere"]).is_err());
    }
}
