//! One test id: its file, the protocol loop (gauge readings first, operator signals, motor
//! polls, strain frames, a 10 ms tick for timeouts and health), then its outcome.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use recording::{RecordingWriter, WriterOptions};
use rig_sim::TestId;

use super::actions::Run;
use super::bringup::{Devices, MotorPoll, SimLink};
use super::output::{finish, log_sim_streams, progress_bar, recording_info};
use super::{RecordOptions, TestReport};
use crate::signals::OperatorSignals;
use crate::{estimate, messages, writer};
use experiment::{Device, Input, Runner};
use odisi::system_now_ns as now_ns;

pub(super) async fn run_test(
    opts: &mut RecordOptions,
    dev: &mut Devices,
    test: TestId,
    signals: &mut OperatorSignals,
    (live, view): (Option<&estimate::LiveEstimates>, Option<&live::LiveSender>),
) -> anyhow::Result<TestReport> {
    let path = opts.out_dir.join(format!("{test}.mcap"));
    let info = recording_info(opts, test, dev);
    let writer = RecordingWriter::create(&path, &info, WriterOptions::default())
        .with_context(|| format!("creating {}", path.display()))?;
    let (out, writer_thread) = writer::spawn(writer);
    dev.sim.set_test(test, 1).await?;
    if opts.config.gauge.zero_on_start {
        dev.gauge.zero().await.context("zeroing the gauge")?;
    }
    // Frames queued between test ids belong to no file.
    while dev.strain.try_recv().is_ok() {}
    // Estimates go into this file from here on (of frames it records).
    if let Some(l) = live {
        l.attach(out.clone());
    }
    while dev.gauge.readings.try_recv().is_ok() {}
    if let SimLink::Remote(c) = &mut dev.sim {
        while c.truth.try_recv().is_ok() {}
        while c.markers.try_recv().is_ok() {}
    }
    if let Some(v) = dev.sim.local() {
        let _ = v.drain_truth();
        let _ = v.take_goal_writes();
    }

    let params = opts.config.protocol_params();
    let reps = params.procedure.repetitions;
    let progress = progress_bar(opts.quiet);
    let mut metadata: Option<Arc<odisi::Metadata>> = None;
    let mut metadata_rx = dev.odisi.metadata();
    let channel = opts.config.odisi.channel;
    let mut run = Run {
        test,
        runner: Runner::new(params, test.to_string()),
        dev,
        out,
        dropped: 0,
        last_ticks: None,
        last_position_mm: None,
        pending: VecDeque::new(),
        stop_latency: Vec::new(),
        outcome: None,
        on_event: opts.on_event.as_mut(),
        operator_stop_requested: false,
        strain_channel: channel,
        last_strain_seq: None,
        strain_frames: 0,
        strain_gaps: 0,
        gauge_readings: 0,
        actuator_states: 0,
        truth_samples: 0,
        strain_times: VecDeque::new(),
        stale_goal_writes: 0,
        view: view.cloned(),
        truth_tips: live.map(|l| l.truth_tips().clone()),
    };
    // The interrogator's metadata (sensor layout, status) heads every file; changes follow.
    if let Some(md) = metadata_rx.borrow_and_update().clone() {
        run.odisi_metadata(now_ns(), &md.raw_json);
        metadata = Some(md);
    }
    let start = run.runner.start(now_ns());
    run.execute(start, None).await;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut marker_frame = 0u64;
    let mut last_draw = 0u64;
    while run.outcome.is_none() {
        tokio::select! {
            biased;
            r = run.dev.gauge.readings.recv() => {
                let Some(r) = r else {
                    run.feed(Input::DeviceError { now_ns: now_ns(), device: Device::Gauge, message: "the gauge driver stopped".into() }).await;
                    continue;
                };
                run.feed(Input::Force { now_ns: r.host_time_ns, force_n: r.force_n }).await;
                run.gauge_readings += 1;
                run.send(messages::force(&r));
            }
            () = signals.next() => {
                tracing::warn!("operator stop");
                run.feed(Input::OperatorStop { now_ns: now_ns() }).await;
            }
            m = run.dev.motor_rx.recv() => {
                let input = match m {
                    Some(MotorPoll::State(s)) => {
                        run.last_ticks = Some(s.ticks);
                        run.last_position_mm = s.position_mm;
                        run.actuator_states += 1;
                        run.send(messages::actuator_state(&s));
                        run.dev
                            .motor_position
                            .send_replace(s.position_mm.map(|mm| (s.host_time_ns, mm)));
                        Input::Actuator {
                            now_ns: s.host_time_ns,
                            position_mm: s.position_mm.unwrap_or(f64::NAN),
                            moving: s.moving,
                            hardware_error: s.hardware_error,
                            alert: s.hardware_error != 0,
                        }
                    }
                    Some(MotorPoll::Alert { bits }) => Input::Actuator {
                        now_ns: now_ns(),
                        position_mm: run.last_position_mm.unwrap_or(f64::NAN),
                        moving: false,
                        hardware_error: bits,
                        alert: true,
                    },
                    Some(MotorPoll::Error(message)) => Input::DeviceError { now_ns: now_ns(), device: Device::Motor, message },
                    None => Input::DeviceError { now_ns: now_ns(), device: Device::Motor, message: "motor poll ended".into() },
                };
                run.feed(input).await;
            }
            ev = run.dev.strain.recv() => {
                match ev {
                    Some(odisi::ClientEvent::Measurement(r)) => {
                        if metadata_rx.has_changed().unwrap_or(false) {
                            metadata = metadata_rx.borrow_and_update().clone();
                        }
                        if run.on_strain(&r, metadata.as_deref()) {
                            run.feed(Input::Strain { now_ns: r.host_time_ns, sequence: r.measurement.sequence }).await;
                        }
                    }
                    Some(odisi::ClientEvent::Metadata { host_time_ns, metadata: md }) => {
                        run.odisi_metadata(host_time_ns, &md.raw_json);
                        metadata = Some(md);
                    }
                    Some(odisi::ClientEvent::Overflow { dropped }) => {
                        tracing::error!("interrogator queue overflowed: {dropped} events lost");
                        run.dropped += dropped;
                    }
                    Some(odisi::ClientEvent::Disconnected { reason, .. }) => tracing::warn!("interrogator disconnected: {reason}"),
                    Some(other) => tracing::debug!("interrogator: {other:?}"),
                    None => run.feed(Input::DeviceError { now_ns: now_ns(), device: Device::Interrogator, message: "the interrogator client stopped".into() }).await,
                }
            }
            _ = tick.tick() => {
                let now = now_ns();
                if run.operator_stop_requested {
                    run.operator_stop_requested = false;
                    run.feed(Input::OperatorStop { now_ns: now }).await;
                }
                let health = run.dev.gauge.health.borrow().clone();
                if matches!(health.state, gauge::HealthState::Stuck | gauge::HealthState::Stopped) {
                    run.feed(Input::DeviceError {
                        now_ns: now,
                        device: Device::Gauge,
                        message: format!("gauge health {:?}{}", health.state, health.stop_reason.map(|r| format!(": {r}")).unwrap_or_default()),
                    }).await;
                }
                run.feed(Input::Tick { now_ns: now }).await;
                log_sim_streams(&mut run, now, &mut marker_frame);
                run.out.poll(now);
                if now.saturating_sub(last_draw) >= 100_000_000 {
                    last_draw = now;
                    progress.set_message(format!(
                        "{test} rep {}/{reps} {:<15} force {:>7.4} N  motor {:>7.3} mm  strain {:>4} Hz  gaps {}  drops {}",
                        run.runner.repetition(),
                        run.runner.phase().to_string(),
                        run.runner.last_force_n().unwrap_or(f64::NAN),
                        run.last_position_mm.unwrap_or(f64::NAN),
                        run.strain_times.len(),
                        run.strain_gaps,
                        run.dropped + health.dropped,
                    ));
                }
            }
        }
    }
    progress.finish_and_clear();
    // Log what arrived up to the end (the last states show the motor where it stopped).
    let now = now_ns();
    log_sim_streams(&mut run, now, &mut marker_frame);
    finish(run, writer_thread, path, live)
}
