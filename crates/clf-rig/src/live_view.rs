//! `--live [ADDR]`: the Foxglove WebSocket server of a command (crate `live`), its start-up
//! line and its summary. Off unless asked for; `--live` alone listens on loopback
//! ([`live::DEFAULT_ADDR`]); another interface only when named.

use std::net::SocketAddr;

use anyhow::Context;
use clf_infer::{Shape, ShapeError, ShapeParams, ShapeTracker, TendonKinematics};
use live::{LiveConfig, LiveServer, LiveStats};
use recording::Topic;

/// The `--live` argument, shared by the commands that have it.
#[derive(Debug, Clone, Default, clap::Args)]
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

/// The shape from each strain frame of one stream, its `/clf/shape` message and its 3D scene
/// (`/clf/scene`), the same in `infer`, `record --infer` and `replay`. The strain scale is
/// measured against the tendon's travel ([`ShapeTracker`]) when the frames come with the motor
/// position; a change of the gauge layout starts a new tracker.
#[derive(Debug, Default)]
pub struct ShapeStream {
    tracker: Option<(ShapeTracker, GaugeLayout)>,
}

/// Gauge 0's arc length and the pitch, mm, as the metadata gave them.
type GaugeLayout = (Option<f64>, Option<f64>);

/// One frame of a [`ShapeStream`].
#[derive(Debug, Clone)]
pub struct ShapeFrame<'a> {
    pub strain_ue: &'a [f32],
    /// Gauge 0's arc length and the pitch, mm, from the metadata when it has them.
    pub first_gauge_mm: Option<f64>,
    pub pitch_mm: Option<f64>,
    /// Tendon travel from home at the frame, mm.
    pub motor_mm: Option<f64>,
    /// Estimated contact location, mm, and force, N.
    pub contact: Option<(f64, f64)>,
    /// The virtual rig's true contact location, mm (drawn in the scene).
    pub truth_contact_mm: Option<f64>,
    pub host_time_ns: u64,
    pub frame_host_time_ns: u64,
    pub sequence: u32,
}

/// What a [`ShapeStream`] makes of one frame.
#[derive(Debug, Clone)]
pub struct ShapeOut {
    pub shape: Shape,
    pub message: recording::Shape,
    pub scene: recording::Scene,
}

impl ShapeStream {
    pub fn new() -> Self {
        Self::default()
    }

    /// The strain scale in use (1 until the tendon's travel has measured it).
    pub fn scale(&self) -> f64 {
        self.tracker.as_ref().map_or(1.0, |(t, _)| t.scale())
    }

    pub fn frame(&mut self, f: &ShapeFrame<'_>) -> Result<ShapeOut, ShapeError> {
        let layout = (
            f.first_gauge_mm.filter(|_| f.pitch_mm.is_some()),
            f.pitch_mm,
        );
        let tracker = match &mut self.tracker {
            Some((t, l)) if *l == layout => t,
            _ => {
                let t = ShapeTracker::new(
                    shape_params(layout.0, layout.1),
                    Some(TendonKinematics::default()),
                )?;
                &mut self.tracker.insert((t, layout)).0
            }
        };
        let shape = tracker.update(f.strain_ue, f.motor_mm, f.contact.map(|c| c.0))?;
        let message = shape_message(
            &shape,
            f.host_time_ns,
            f.frame_host_time_ns,
            f.sequence,
            f.contact,
        );
        let scene = recording::Scene::from_shape(
            &message,
            f.truth_contact_mm,
            recording::SceneGeometry::default(),
        );
        Ok(ShapeOut {
            shape,
            message,
            scene,
        })
    }
}

/// The shape-from-strain line of a summary, with the tip error against the virtual rig's true
/// tip when there was one.
pub fn shape_text(shapes: u64, errors: u64, tip_errors_mm: &[f64]) -> String {
    let mut e = tip_errors_mm.to_vec();
    e.sort_unstable_by(f64::total_cmp);
    let q = |p: f64| clf_infer::metrics::percentile_sorted(&e, p);
    #[allow(clippy::cast_precision_loss)]
    let mean = (!e.is_empty()).then(|| e.iter().sum::<f64>() / e.len() as f64);
    let opt = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{x:.3}"));
    let mut s = format!("  shape from strain: {shapes} shapes ({errors} refused)");
    if e.is_empty() {
        s.push_str("; tip error: no true tip to compare with\n");
    } else {
        s.push_str(&format!(
            "; tip error against the rig's true tip mm: mean {}, p50 {}, p95 {}, max {} ({} frames)\n",
            opt(mean),
            opt(q(50.0)),
            opt(q(95.0)),
            opt(q(100.0)),
            e.len()
        ));
    }
    s
}

/// The tendon travel of a motor input, when there is one.
pub fn motor_mm(m: clf_infer::MotorInput) -> Option<f64> {
    match m {
        clf_infer::MotorInput::Measured(p)
        | clf_infer::MotorInput::Assumed(p)
        | clf_infer::MotorInput::LastKnown { position_mm: p, .. } => Some(p),
        clf_infer::MotorInput::Missing => None,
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
