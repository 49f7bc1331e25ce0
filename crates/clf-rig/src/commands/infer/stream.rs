//! The loop of `infer`: connect, check the stream against the bundle, then for each newest
//! frame the motor input, the cascade, the JSON line and the other sinks.

use std::collections::BTreeMap;
use std::io::Write;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow, bail};
use clf_infer::{Cascade, EstimateLine, MotorInput, ReplayAccumulator};
use odisi::{Client, Metadata, Received};
use recording::{RecordingInfo, RecordingWriter, WriterOptions};
use tokio::sync::watch;

use super::motor::{open_motor, status_name};
use super::sinks::Sinks;
use super::summary::{Summary, TruthStats, empty_summary};
use super::truth::{LineWithTruth, open_truth, score_truth};
use super::{End, Timing};
use crate::cli::InferArgs;
use crate::config::Config;
use crate::signals::OperatorSignals;
use crate::{exit, messages, rig, writer};

/// Check the channel's metadata against the bundle; `Ok(true)` when the pitch was checked.
fn check_metadata(
    cascade: &Cascade,
    md: &Metadata,
    channel: u8,
    gauges: usize,
) -> anyhow::Result<bool> {
    let Some(sensor) = md.sensor(channel) else {
        return Ok(false);
    };
    let Some(pitch) = sensor.gauge_pitch_mm else {
        return Ok(false);
    };
    cascade.check_stream(gauges, Some(pitch)).map_err(|e| {
        exit::usage(anyhow!(
            "the model bundle does not fit channel {channel}: {e}"
        ))
    })?;
    Ok(true)
}

async fn first_frame(
    newest: &mut watch::Receiver<Option<Arc<Received>>>,
    timeout: Duration,
    addr: &str,
    channel: u8,
) -> anyhow::Result<Arc<Received>> {
    let wait = async {
        loop {
            if let Some(r) = newest.borrow_and_update().clone() {
                return Ok(r);
            }
            if newest.changed().await.is_err() {
                bail!("the OMSP client ended before a frame arrived");
            }
        }
    };
    match tokio::time::timeout(timeout, wait).await {
        Ok(r) => r,
        Err(_) => bail!(
            "no measurement on channel {channel} from {addr} within {:.1} s (is the interrogator streaming, and is it the right channel?)",
            timeout.as_secs_f64()
        ),
    }
}

/// The first operator stop (Ctrl-C or SIGTERM) ends the run.
async fn stop_signal(mut signals: OperatorSignals) -> End {
    signals.next().await;
    End::Operator
}

pub(super) async fn live(
    args: InferArgs,
    cfg: Config,
    mut cascade: Cascade,
    timing: Timing,
) -> anyhow::Result<Summary> {
    // Installed before anything connects: a signal from here on ends the run.
    let signals = OperatorSignals::listen().context("installing the Ctrl-C handler")?;
    let addr = cfg.odisi.address.clone();
    let channel = cfg.odisi.channel;
    let started = Instant::now();
    let deadline = timing.duration.map(|d| tokio::time::Instant::now() + d);
    // First, so that a bad ROS 2 environment is refused before any device is opened.
    let ros2 = crate::ros2::start(
        &args.ros2,
        true,
        &[recording::Topic::Strain, recording::Topic::Shape],
    )?;
    let motor = match &args.motor {
        Some(path) => Some(open_motor(&args, &cfg, path).await?),
        None => None,
    };
    let fixed_motor = args.motor_mm.map(MotorInput::Assumed);
    let mut truth_feed = match &args.sim_control {
        Some(addr) => {
            let token = args.sim_token.as_deref().ok_or_else(|| {
                exit::usage(anyhow!(
                    "--sim-control needs --sim-token (the `token` of clf-rig sim's endpoints line)"
                ))
            })?;
            Some(open_truth(addr, token, timing.connect_timeout).await?)
        }
        None => None,
    };
    let mut acc = ReplayAccumulator::new();
    let mut without_truth = 0u64;
    let mut truth_ages: Vec<u64> = Vec::new();
    if motor.is_none() && fixed_motor.is_none() && truth_feed.is_some() {
        tracing::info!(
            "no --motor and no --motor-mm: the tendon position is the virtual rig's travel (flagged last_known, with the truth sample's age)"
        );
    } else if motor.is_none() && fixed_motor.is_none() {
        tracing::warn!(
            "no --motor and no --motor-mm: classifier only; contact estimates carry no force or location (flagged regressor_skipped)"
        );
    }

    let client = Client::connect(&addr, rig::odisi_client_config(&cfg, None));
    let mut newest = client
        .newest(channel)
        .ok_or_else(|| exit::usage(anyhow!("--channel must be 1..8")))?;
    let mut metadata = client.metadata();

    let stop = stop_signal(signals);
    tokio::pin!(stop);
    let sleep_until = async {
        match deadline {
            Some(d) => tokio::time::sleep_until(d).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(sleep_until);

    let first = tokio::select! {
        r = first_frame(&mut newest, timing.connect_timeout, &addr, channel) => Ok(r),
        end = &mut stop => Err(end),
        () = &mut sleep_until => Err(End::Duration),
    };
    let first = match first {
        Ok(Ok(f)) => f,
        // No frame (error, Ctrl-C or --duration before the first one): close the servo first.
        Ok(Err(e)) => {
            if let Some(mo) = motor {
                mo.close().await;
            }
            return Err(e);
        }
        Err(end) => {
            let mut s = empty_summary(end, started.elapsed(), client.stats(), channel);
            if let Some(mo) = motor {
                s.motor_read_errors = mo.close().await;
            }
            return Ok(s);
        }
    };
    let gauges = first.measurement.data.len();
    cascade.check_stream(gauges, None).map_err(|e| {
        exit::usage(anyhow!(
            "the model bundle {} does not fit channel {} of {}: {e}",
            args.model.display(),
            channel,
            addr
        ))
    })?;
    tracing::info!(
        "{}: channel {} streams {gauges} gauges; gauge count fits the bundle",
        addr,
        channel
    );
    let md_now = metadata.borrow_and_update().clone();
    let mut pitch_checked = match md_now.as_deref() {
        Some(md) => check_metadata(&cascade, md, channel, gauges)?,
        None => false,
    };
    if pitch_checked {
        tracing::info!("gauge pitch of channel {channel} fits the bundle");
    }
    let md_deadline = tokio::time::Instant::now() + timing.metadata_timeout;
    let mut md_timed_out = pitch_checked;
    let mut last_md = md_now;

    let writer = match &args.mcap {
        Some(path) => {
            let info = RecordingInfo {
                virtual_rig: false,
                test_id: String::new(),
                software_version: env!("CARGO_PKG_VERSION").to_string(),
                extra: BTreeMap::from([
                    ("source".to_string(), "clf-rig infer".to_string()),
                    ("odisi".to_string(), addr.clone()),
                    (
                        "rig_config_json".to_string(),
                        serde_json::to_string(&cfg).unwrap_or_default(),
                    ),
                    ("model".to_string(), args.model.display().to_string()),
                    ("model_name".to_string(), cascade.manifest().name.clone()),
                ]),
                ..RecordingInfo::default()
            };
            let w = RecordingWriter::create(path, &info, WriterOptions::default())
                .with_context(|| format!("creating {}", path.display()))?;
            let (handle, thread) = writer::spawn(w);
            Some((handle, thread, path.clone()))
        }
        None => None,
    };

    let mut s = empty_summary(
        End::Duration,
        Duration::ZERO,
        odisi::ClientStats::default(),
        channel,
    );
    let mut live_topics = vec![
        recording::Topic::Strain,
        recording::Topic::ContactEstimate,
        recording::Topic::Shape,
        recording::Topic::Scene,
    ];
    if truth_feed.is_some() {
        live_topics.push(recording::Topic::ContactTruth);
    }
    let live_server = crate::live_view::start(args.live.live, "clf-rig infer", &live_topics)?;
    let want_shape = live_server.is_some() || truth_feed.is_some() || writer.is_some();
    let mut stdout = std::io::stdout().lock();
    let mut last_seq: Option<u32> = None;
    let mut last_estimate_ns: Option<u64> = None;
    let mut refusals_logged = 0u32;
    let min_period_ns = timing
        .min_period
        .map(|p| u64::try_from(p.as_nanos()).unwrap_or(u64::MAX));
    let mut pending = Some(first);
    // The metadata last handed to the writer (it is logged when it changes).
    let mut sinks = Sinks::new(
        writer,
        live_server,
        ros2.as_ref().map(crate::ros2::Ros2Output::handle),
        want_shape,
    );

    let end = loop {
        let frame = match pending.take() {
            Some(f) => f,
            None => {
                tokio::select! {
                    biased;
                    end = &mut stop => break end,
                    () = &mut sleep_until => break End::Duration,
                    r = metadata.changed() => {
                        if r.is_ok() {
                            let md = metadata.borrow_and_update().clone();
                            if let Some(m) = md.as_deref() {
                                let checked = check_metadata(&cascade, m, channel, gauges)?;
                                if checked && !pitch_checked {
                                    tracing::info!("gauge pitch of channel {channel} fits the bundle");
                                }
                                pitch_checked |= checked;
                            }
                            last_md = md;
                        }
                        continue;
                    }
                    () = tokio::time::sleep_until(md_deadline), if !md_timed_out => {
                        md_timed_out = true;
                        if !pitch_checked {
                            tracing::warn!(
                                "no gauge pitch in the metadata of channel {} after {:.1} s: estimating with the gauge count checked, the pitch unchecked",
                                channel,
                                timing.metadata_timeout.as_secs_f64()
                            );
                        }
                        continue;
                    }
                    r = newest.changed() => {
                        if r.is_err() {
                            break End::StreamEnded;
                        }
                        match newest.borrow_and_update().clone() {
                            Some(f) => f,
                            None => continue,
                        }
                    }
                }
            }
        };
        let m = &frame.measurement;
        s.frames_seen += 1;
        if let Some(prev) = last_seq {
            let gap = m.sequence.wrapping_sub(prev).wrapping_sub(1);
            // A backward jump (interrogator restart) is not a drop.
            if gap < (1 << 31) {
                s.dropped += u64::from(gap);
            }
        }
        last_seq = Some(m.sequence);
        if !pitch_checked && !md_timed_out {
            s.awaiting_check += 1;
            continue;
        }
        if let (Some(p), Some(last)) = (min_period_ns, last_estimate_ns)
            && frame.host_time_ns.saturating_sub(last) < p
        {
            s.rate_skipped += 1;
            continue;
        }
        if m.data.len() != gauges {
            // The layout changed under us: the bundle was checked for `gauges` values per frame.
            s.refused += 1;
            if refusals_logged < 5 || s.refused.is_power_of_two() {
                tracing::warn!(
                    "frame {} has {} gauges, the stream was checked with {gauges}: refused ({} so far); restart infer after a layout change",
                    m.sequence,
                    m.data.len(),
                    s.refused
                );
                refusals_logged += 1;
            }
            continue;
        }
        let frame_truth = truth_feed.as_mut().and_then(|t| t.at(frame.host_time_ns));
        let motor_in = match (&motor, fixed_motor) {
            (Some(mo), _) => mo.input(odisi::system_now_ns()),
            (None, Some(f)) => f,
            (None, None) => match frame_truth
                .as_ref()
                .and_then(|t| Some((t.travel_mm?, t.age_ns)))
            {
                Some((position_mm, age_ns)) => MotorInput::LastKnown {
                    position_mm,
                    age_ns,
                },
                None => MotorInput::Missing,
            },
        };
        let t0 = Instant::now();
        let result = cascade.estimate(&m.data, motor_in);
        let latency_ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let made_ns = odisi::system_now_ns().max(frame.host_time_ns);
        let est = match result {
            Ok(e) => e,
            Err(e) => {
                if let Some(t) = &frame_truth {
                    acc.push_refused(&score_truth(t));
                }
                s.refused += 1;
                if refusals_logged < 5 || s.refused.is_power_of_two() {
                    tracing::warn!("frame {} refused ({} so far): {e}", m.sequence, s.refused);
                    refusals_logged += 1;
                }
                continue;
            }
        };
        last_estimate_ns = Some(frame.host_time_ns);
        s.estimates += 1;
        s.contact += u64::from(est.contact);
        *s.motor.entry(status_name(est.flags.motor)).or_default() += 1;
        s.latencies_ns.push(latency_ns);
        let line = EstimateLine::new(frame.host_time_ns, m.sequence, latency_ns, &est);
        // The ROS 2 sink first: a write that never waits, and a controller waits for it.
        if let Some(r) = &ros2 {
            r.offer(messages::estimate(frame.host_time_ns, made_ns, &est));
            if r.publishes(recording::Topic::Strain) {
                r.offer(messages::strain_frame(&frame, last_md.as_deref()));
            }
        }
        let json = if truth_feed.is_some() {
            match &frame_truth {
                Some(t) => {
                    acc.push(&score_truth(t), &est);
                    truth_ages.push(t.age_ns);
                }
                None => without_truth += 1,
            }
            serde_json::to_writer(
                &mut stdout,
                &LineWithTruth {
                    line: &line,
                    truth: frame_truth.as_ref(),
                },
            )
        } else {
            serde_json::to_writer(&mut stdout, &line)
        };
        let written = json
            .map_err(std::io::Error::from)
            .and_then(|()| writeln!(stdout))
            .and_then(|()| stdout.flush());
        if let Err(e) = written {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                break End::StdoutClosed;
            }
            return Err(anyhow!(e).context("writing to stdout"));
        }
        sinks.frame(
            &mut s,
            &frame,
            last_md.as_ref(),
            (&est, made_ns, crate::live_view::motor_mm(motor_in)),
            frame_truth.as_ref(),
        );
    };
    s.end = end;
    s.elapsed = started.elapsed();
    s.client = client.stats();
    client.shutdown();
    if let Some(feed) = truth_feed {
        let (received, unparsed, ended) = feed.counts();
        if let Some(why) = ended {
            tracing::warn!("the virtual rig's truth stream ended during the run: {why}");
        }
        feed.close();
        for &l in &s.latencies_ns {
            acc.push_latency_ns(l);
        }
        s.truth = Some(TruthStats {
            metrics: acc.finish(),
            without_truth,
            received,
            unparsed,
            ages_ns: truth_ages,
        });
    }
    if let Some(mo) = motor {
        s.motor_read_errors = mo.close().await;
    }
    s.ros2 = ros2.map(crate::ros2::Ros2Output::finish);
    if let Some(l) = sinks.live {
        s.live = Some(crate::live_view::summary(l).0);
    }
    if let Some((handle, thread, path)) = sinks.writer {
        let dropped = handle.dropped();
        drop(handle);
        let map = BTreeMap::from([
            ("end".to_string(), format!("{:?}", s.end)),
            ("estimates".to_string(), s.estimates.to_string()),
            ("dropped".to_string(), dropped.to_string()),
        ]);
        let summary = thread
            .finish("clf_rig_infer", map)
            .with_context(|| format!("finishing {}", path.display()))?;
        if dropped > 0 {
            tracing::warn!(
                "{}: {dropped} messages dropped (the writer's queue was full)",
                path.display()
            );
        }
        s.mcap = Some((path, summary.messages));
    }
    Ok(s)
}
