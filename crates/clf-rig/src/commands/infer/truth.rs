//! The virtual rig's ground truth beside each frame (`--sim-control`): the recent samples from
//! the control channel, the one at or before a frame, and how clf-infer scores it.

use std::time::Duration;

use clf_infer::{EstimateLine, Truth};
use serde::Serialize;

use crate::sim_control::{self, TruthLine};

/// The rig's recent truth samples, oldest first, from the control-channel client.
pub(super) struct TruthFeed {
    pub(super) client: sim_control::Client,
    pub(super) lines: std::collections::VecDeque<TruthLine>,
}

/// Truth samples kept: about 4 s of the rig's ~1 kHz stream.
pub(super) const TRUTH_KEEP: usize = 4096;

pub(super) async fn open_truth(
    addr: &str,
    token: &str,
    timeout: Duration,
) -> anyhow::Result<TruthFeed> {
    let client = sim_control::Client::open(addr, token, timeout).await?;
    tracing::info!("virtual rig control channel {addr}: reading its ground truth");
    Ok(TruthFeed {
        client,
        lines: std::collections::VecDeque::with_capacity(TRUTH_KEEP),
    })
}

/// The truth that goes with one frame, as it appears in the JSON line.
#[derive(Debug, Clone, Serialize)]
pub(super) struct FrameTruth {
    pub(super) contact: bool,
    pub(super) location_mm: Option<f64>,
    pub(super) force_n: Option<f64>,
    /// Frame host time minus the truth sample's host time, ms.
    pub(super) age_ms: f64,
    #[serde(skip)]
    pub(super) travel_mm: Option<f64>,
    #[serde(skip)]
    pub(super) age_ns: u64,
    #[serde(skip)]
    pub(super) tip_mm: Option<(f64, f64)>,
}

impl TruthFeed {
    /// Take what the client received, keeping the ring sorted by time (the rig's samples come
    /// in order) and at most [`TRUTH_KEEP`] long.
    pub(super) fn drain(&mut self) {
        while let Ok(t) = self.client.truth.try_recv() {
            if self
                .lines
                .back()
                .is_some_and(|b| b.host_time_ns > t.host_time_ns)
            {
                continue;
            }
            if self.lines.len() >= TRUTH_KEEP {
                self.lines.pop_front();
            }
            self.lines.push_back(t);
        }
        // infer does not use the markers.
        while self.client.markers.try_recv().is_ok() {}
    }

    pub(super) fn at(&mut self, frame_ns: u64) -> Option<FrameTruth> {
        self.drain();
        let lines = self.lines.make_contiguous();
        let i = recording::latest_at_or_before(lines, frame_ns, |l| l.host_time_ns)?;
        let t = lines.get(i)?;
        let age_ns = frame_ns.saturating_sub(t.host_time_ns);
        #[allow(clippy::cast_precision_loss)]
        Some(FrameTruth {
            contact: t.in_contact,
            location_mm: t.s_c_mm.filter(|_| t.in_contact),
            force_n: t.axial_force_n,
            age_ms: age_ns as f64 / 1e6,
            travel_mm: t.travel_mm,
            age_ns,
            tip_mm: t.tip_x_mm.zip(t.tip_y_mm),
        })
    }

    pub(super) fn counts(&self) -> (u64, u64, Option<String>) {
        let c = &self.client.counts;
        (
            c.truth.load(std::sync::atomic::Ordering::Relaxed),
            c.unparsed.load(std::sync::atomic::Ordering::Relaxed),
            c.ended(),
        )
    }

    pub(super) fn close(self) {
        drop(self.client);
    }
}

/// A JSON line with the rig's truth beside the estimate.
#[derive(Serialize)]
pub(super) struct LineWithTruth<'a> {
    #[serde(flatten)]
    pub(super) line: &'a EstimateLine,
    pub(super) truth: Option<&'a FrameTruth>,
}

/// The truth of one frame as clf-infer scores it (location NaN without contact, force 0 when
/// the rig has none).
pub(super) fn score_truth(t: &FrameTruth) -> Truth {
    Truth {
        contact: t.contact,
        force_n: t.force_n.unwrap_or(0.0),
        location_mm: t.location_mm.unwrap_or(f64::NAN),
    }
}
