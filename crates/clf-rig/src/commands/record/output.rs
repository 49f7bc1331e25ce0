//! What `record` writes beside the streams: each file's metadata at its start and its outcome
//! at its end, the virtual rig's truth and markers, the summary line and the progress line.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use recording::RecordingInfo;
use rig_sim::TestId;

use super::actions::Run;
use super::bringup::{Devices, SimLink};
use super::{RecordOptions, TestReport};
use crate::writer::WriterThread;
use crate::{estimate, sim_control};
use experiment::Outcome;

pub(super) fn print_summary(r: &TestReport, quiet: bool) -> anyhow::Result<()> {
    use std::io::Write;
    // An interlock is said on stderr even with --quiet, which silences progress only.
    if !r.completed {
        tracing::warn!(
            "{}: {} ({}) -> {}",
            r.test_id,
            r.detail,
            r.outcome,
            r.path.display()
        );
    } else if !quiet {
        tracing::info!(
            "{}: {} ({} repetitions, peaks {:?} N) -> {}",
            r.test_id,
            r.outcome,
            r.repetitions,
            r.peak_force_n,
            r.path.display()
        );
    }
    writeln!(std::io::stdout(), "{}", serde_json::to_string(r)?)?;
    Ok(())
}

pub(super) fn recording_info(opts: &RecordOptions, test: TestId, dev: &Devices) -> RecordingInfo {
    let mut extra = BTreeMap::new();
    if let Some(p) = &opts.config_path {
        extra.insert("config_path".into(), p.display().to_string());
    }
    extra.insert("rig_name".into(), opts.config.rig.name.clone());
    if let Some(text) = &dev.startup_overridden {
        extra.insert("startup_checks_overridden".into(), text.clone());
    }
    let (sim_params_json, sim_seed) = match &dev.sim {
        SimLink::InProcess(v) => (
            serde_json::to_string(v.params()).unwrap_or_default(),
            Some(v.seed()),
        ),
        SimLink::Remote(_) => {
            extra.insert(
                "sim_control".into(),
                opts.sim_control.clone().unwrap_or_default(),
            );
            (String::new(), None)
        }
        SimLink::None => (String::new(), None),
    };
    RecordingInfo {
        virtual_rig: dev.sim.is_virtual(),
        test_id: test.to_string(),
        software_version: env!("CARGO_PKG_VERSION").to_string(),
        rig_config_json: serde_json::to_string(&opts.config).unwrap_or_default(),
        sim_params_json,
        sim_seed,
        extra,
    }
}

/// The outcome of one test id: its report, and the file finished with it as metadata.
pub(super) fn finish(
    run: Run<'_>,
    writer_thread: WriterThread,
    path: PathBuf,
    live: Option<&estimate::LiveEstimates>,
) -> anyhow::Result<TestReport> {
    let test = run.test;
    let outcome = run
        .outcome
        .clone()
        .unwrap_or(Outcome::Completed { repetitions: 0 });
    let summaries = run.runner.summaries().to_vec();
    let interrogator_defects: BTreeMap<String, u64> = run
        .dev
        .odisi
        .stats()
        .decoder
        .nonzero_defects()
        .into_iter()
        .map(|(what, n)| (what.to_string(), n))
        .collect();
    if !interrogator_defects.is_empty() {
        let list: Vec<String> = interrogator_defects
            .iter()
            .map(|(what, n)| format!("{what} {n}"))
            .collect();
        tracing::warn!("{test}: interrogator stream defects: {}", list.join(", "));
    }
    let (completed, kind, detail) = match &outcome {
        Outcome::Completed { .. } => (true, "completed".to_string(), outcome.to_string()),
        Outcome::Aborted { reason, .. } => (false, reason.kind().to_string(), outcome.to_string()),
    };
    let mut report = TestReport {
        test_id: test.to_string(),
        path: path.clone(),
        completed,
        outcome: kind,
        detail,
        repetitions: summaries.len(),
        peak_force_n: summaries.iter().map(|s| s.peak_force_n).collect(),
        returned_position_mm: summaries.iter().map(|s| s.returned_position_mm).collect(),
        final_position_mm: run.last_position_mm,
        stop_latency: run.stop_latency.clone(),
        strain_frames: run.strain_frames,
        strain_sequence_gaps: run.strain_gaps,
        gauge_readings: run.gauge_readings,
        actuator_states: run.actuator_states,
        truth_samples: run.truth_samples,
        dropped: run.dropped,
        estimates: live.map(estimate::LiveEstimates::detach),
        interrogator_defects,
        stopped_by: match &outcome {
            Outcome::Completed { .. } => None,
            Outcome::Aborted { reason, .. } => Some(reason.clone()),
        },
    };
    let mut map = BTreeMap::new();
    map.insert("outcome".into(), report.outcome.clone());
    map.insert("detail".into(), report.detail.clone());
    map.insert("repetitions".into(), report.repetitions.to_string());
    map.insert(
        "peak_force_n".into(),
        serde_json::to_string(&report.peak_force_n).unwrap_or_default(),
    );
    map.insert(
        "stop_latency".into(),
        serde_json::to_string(&report.stop_latency).unwrap_or_default(),
    );
    map.insert("dropped".into(), report.dropped.to_string());
    map.insert(
        "interrogator_defects".into(),
        serde_json::to_string(&report.interrogator_defects).unwrap_or_default(),
    );
    if let Some(n) = report.estimates {
        map.insert("estimates".into(), n.to_string());
    }
    drop(run);
    let summary = writer_thread
        .finish("clf_rig_outcome", map)
        .with_context(|| format!("writing {}", path.display()))?;
    tracing::debug!("{}: {} messages", path.display(), summary.messages);
    report.path = path;
    Ok(report)
}

pub(super) fn log_sim_streams(run: &mut Run<'_>, now: u64, marker_frame: &mut u64) {
    let mut truth: Vec<sim_control::TruthLine> = Vec::new();
    let mut markers = Vec::new();
    match &mut run.dev.sim {
        SimLink::None => {}
        SimLink::InProcess(v) => {
            truth = v
                .drain_truth()
                .iter()
                .map(sim_control::TruthLine::from)
                .collect();
            *marker_frame += 1;
            markers.push(sim_control::MarkerLine::new(
                now,
                *marker_frame,
                v.rig().markers(now),
            ));
        }
        SimLink::Remote(c) => {
            while let Ok(t) = c.truth.try_recv() {
                truth.push(t);
            }
            while let Ok(m) = c.markers.try_recv() {
                markers.push(m);
            }
        }
    }
    for t in truth {
        run.truth_samples += 1;
        if let (Some(tips), Some(x), Some(y)) = (&run.truth_tips, t.tip_x_mm, t.tip_y_mm) {
            tips.push(t.host_time_ns, x, y);
        }
        run.send(crate::messages::contact_truth(&t));
    }
    for m in markers {
        run.send(crate::messages::markers(m));
    }
}

pub(super) fn progress_bar(quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new_spinner();
    if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} {elapsed_precise} {msg}")
    {
        pb.set_style(style);
    }
    pb.enable_steady_tick(Duration::from_millis(200));
    pb
}
