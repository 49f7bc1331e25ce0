//! The summary `infer` prints on stderr at the end of a run.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use clf_infer::ReplayMetrics;
use clf_infer::metrics::LatencySummary;

use super::End;

/// What the run did, printed on stderr at the end.
#[derive(Debug)]
pub(super) struct Summary {
    pub(super) end: End,
    pub(super) elapsed: Duration,
    pub(super) frames_seen: u64,
    pub(super) estimates: u64,
    pub(super) refused: u64,
    pub(super) dropped: u64,
    pub(super) rate_skipped: u64,
    pub(super) awaiting_check: u64,
    pub(super) contact: u64,
    pub(super) motor: BTreeMap<&'static str, u64>,
    pub(super) latencies_ns: Vec<u64>,
    pub(super) motor_read_errors: u64,
    pub(super) mcap: Option<(PathBuf, u64)>,
    pub(super) client: odisi::ClientStats,
    /// The channel read (frames on others are shown as a defect).
    pub(super) channel: u8,
    pub(super) truth: Option<TruthStats>,
    /// The ROS 2 publisher's lines (`--ros2`).
    pub(super) ros2: Option<String>,
    /// Shape from strain: frames reconstructed, refusals, and the tip error against the
    /// virtual rig's true tip, mm.
    pub(super) shapes: u64,
    pub(super) shape_errors: u64,
    pub(super) tip_errors_mm: Vec<f64>,
    pub(super) live: Option<String>,
}

/// Truth-based scores of a run with `--sim-control`.
#[derive(Debug)]
pub(super) struct TruthStats {
    pub(super) metrics: ReplayMetrics,
    /// Estimates with no truth sample at or before their frame.
    pub(super) without_truth: u64,
    /// Truth lines received, and lines that did not parse.
    pub(super) received: u64,
    pub(super) unparsed: u64,
    /// Ages of the truth samples used (frame time minus truth time), ns.
    pub(super) ages_ns: Vec<u64>,
}

pub(super) fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.3}{unit}"))
}

impl TruthStats {
    pub(super) fn text(&self) -> String {
        let m = &self.metrics;
        let c = &m.confusion;
        let mut ages = self.ages_ns.clone();
        ages.sort_unstable();
        #[allow(clippy::cast_precision_loss)]
        let age_ms = |q: f64| {
            clf_infer::metrics::percentile_sorted(
                &ages.iter().map(|&a| a as f64 / 1e6).collect::<Vec<_>>(),
                q,
            )
        };
        format!(
            "  truth (virtual rig): {} lines received ({} unparsed); {} estimates scored, {} without a truth sample at or before the frame; truth age ms p50 {}, max {}\n  detection: precision {}, recall {} (tp {}, fp {}, tn {}, fn {}; {} contact frames)\n  on true-contact frames with a regression: force MAE {} ({} samples), location MAE {}, refined {} ({} samples); where the cascade also said contact: force MAE {}, location MAE {}\n",
            self.received,
            self.unparsed,
            m.estimated,
            self.without_truth,
            opt(age_ms(50.0), ""),
            opt(age_ms(100.0), ""),
            opt(m.precision, ""),
            opt(m.recall, ""),
            c.tp,
            c.fp,
            c.tn,
            c.fn_,
            m.contact_frames,
            opt(m.force_mae_n, " N"),
            m.force_samples,
            opt(m.loc_mae_mm, " mm"),
            opt(m.refined_loc_mae_mm, " mm"),
            m.loc_samples,
            opt(m.cascade_force_mae_n, " N"),
            opt(m.cascade_loc_mae_mm, " mm"),
        )
    }
}

impl Summary {
    pub(super) fn text(&self) -> String {
        let mut s = format!(
            "clf-rig infer: ended by {} after {:.1} s\n",
            match self.end {
                End::Duration => "--duration",
                End::Operator => "the operator",
                End::StdoutClosed => "stdout closing",
                End::StreamEnded => "the client ending",
            },
            self.elapsed.as_secs_f64()
        );
        s.push_str(&format!(
            "  frames seen {}, estimates {} ({} contact), refused {}, dropped (newest-only, sequence gaps) {}, skipped by --rate {}, skipped before the stream check {}\n",
            self.frames_seen,
            self.estimates,
            self.contact,
            self.refused,
            self.dropped,
            self.rate_skipped,
            self.awaiting_check
        ));
        let motor: Vec<String> = self.motor.iter().map(|(k, v)| format!("{k} {v}")).collect();
        s.push_str(&format!(
            "  motor: {}{}\n",
            if motor.is_empty() {
                "-".into()
            } else {
                motor.join(", ")
            },
            if self.motor_read_errors > 0 {
                format!(" ({} failed reads)", self.motor_read_errors)
            } else {
                String::new()
            }
        ));
        match LatencySummary::from_ns(&self.latencies_ns) {
            Some(l) => s.push_str(&format!(
                "  cascade latency µs: p50 {:.1}, p90 {:.1}, p99 {:.1}, p99.9 {:.1}, max {:.1} (mean {:.1}, n {})\n",
                l.p50_us, l.p90_us, l.p99_us, l.p999_us, l.max_us, l.mean_us, l.count
            )),
            None => s.push_str("  cascade latency: no estimate\n"),
        }
        let d = &self.client;
        let k = &d.decoder;
        // Every non-zero defect counter of the decoder (the list lives with the counters).
        let mut defects: Vec<String> = k
            .nonzero_defects()
            .iter()
            .map(|(what, n)| format!("{what} {n}"))
            .collect();
        for (c, n) in d.other_channels(self.channel) {
            defects.push(format!("frames on channel {c} (not read) {n}"));
        }
        s.push_str(&format!(
            "  client: connections {}, failed connects {}, stalls {}, measurements {}, defects: {}\n",
            d.connections,
            d.connect_failures,
            d.stalls,
            k.measurements,
            if defects.is_empty() { "none".into() } else { defects.join(", ") }
        ));
        if let Some(t) = &self.truth {
            s.push_str(&t.text());
        }
        if self.shapes > 0 || self.shape_errors > 0 {
            s.push_str(&crate::live_view::shape_text(
                self.shapes,
                self.shape_errors,
                &self.tip_errors_mm,
            ));
        }
        if let Some(l) = &self.live {
            s.push_str(l);
        }
        if let Some((p, n)) = &self.mcap {
            s.push_str(&format!("  recorded {n} messages to {}\n", p.display()));
        }
        if let Some(r) = &self.ros2 {
            s.push_str(r);
        }
        s
    }
}

/// A summary with nothing counted yet: `elapsed` so far and the interrogator client's `client` stats.
pub(super) fn empty_summary(
    end: End,
    elapsed: Duration,
    client: odisi::ClientStats,
    channel: u8,
) -> Summary {
    Summary {
        end,
        elapsed,
        frames_seen: 0,
        estimates: 0,
        refused: 0,
        dropped: 0,
        rate_skipped: 0,
        awaiting_check: 0,
        contact: 0,
        motor: BTreeMap::new(),
        latencies_ns: Vec::new(),
        motor_read_errors: 0,
        mcap: None,
        client,
        channel,
        truth: None,
        ros2: None,
        shapes: 0,
        shape_errors: 0,
        tip_errors_mm: Vec::new(),
        live: None,
    }
}
