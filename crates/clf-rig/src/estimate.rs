//! Live estimates inside another command (`record --infer MODEL`): an estimator thread on the
//! newest strain frame and the newest motor position, and a fan-out of its estimates to sinks.
//!
//! * **Estimator** ([`spawn_estimator`]): its own thread (the cascade never runs on the
//!   recorder's runtime, whose workers carry the stop path). It waits for the newest frame of
//!   the channel (newest-only: frames that arrive while the cascade is busy are skipped, not
//!   queued; the recording keeps every frame through its own lossless queue) and pairs it with
//!   the newest motor reading: `measured` when it is at most two poll periods old, otherwise
//!   `last_known` with its age (clf-infer skips the regressor beyond its age limit).
//! * **Fan-out** ([`Fanout`]): every estimate goes, as one shared [`EstimateMsg`], to each sink's
//!   own bounded queue with `try_send`: a slow or stalled sink loses its own messages (counted
//!   per sink, [`Fanout::dropped`]) and never delays the estimator or another sink. The MCAP
//!   sink (`/clf/estimate` in the file being recorded) and the JSON-lines sink
//!   (`--estimates FILE`) are the first two; a WebSocket publisher subscribes the same way
//!   ([`Fanout::subscribe`]).
//! * **ROS 2** (`--ros2`): each estimate is written to its DDS writer on the estimator's thread,
//!   before the fan-out, as the time it was made is stamped: the write never waits (see
//!   [`crate::ros2`]) and costs microseconds, where a hand-over to another thread would cost a
//!   wake-up.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::anyhow;
use clf_infer::{Cascade, CascadeConfig, Estimate, MotorInput};
use tokio::sync::{mpsc, watch};

use crate::exit;

/// Load a bundle with the live settings; a bundle that is refused exits 2 (a configuration
/// problem, not a device failure).
pub fn load_cascade(dir: &Path) -> anyhow::Result<Cascade> {
    if !dir.is_dir() {
        return Err(exit::usage(anyhow!(
            "model bundle {}: no such folder",
            dir.display()
        )));
    }
    Cascade::load(dir, CascadeConfig::default())
        .map_err(|e| exit::usage(anyhow!("model bundle {} refused: {e}", dir.display())))
}

/// One estimate as every sink receives it.
#[derive(Debug, Clone)]
pub struct EstimateMsg {
    /// Host receive time of the strain frame, ns since the Unix epoch.
    pub frame_host_time_ns: u64,
    /// OMSP sequence number of the frame.
    pub sequence: u32,
    /// Host time the estimate was ready, ns since the Unix epoch.
    pub host_time_ns: u64,
    /// Cascade time for this frame, ns.
    pub latency_ns: u64,
    pub estimate: Estimate,
    /// The frame it was made from (the shape sink reconstructs from its strain).
    pub frame: Arc<odisi::Received>,
    /// The tendon travel the cascade was given, mm.
    pub motor_mm: Option<f64>,
}

struct Sink {
    name: &'static str,
    tx: mpsc::Sender<Arc<EstimateMsg>>,
    dropped: Arc<AtomicU64>,
}

/// Typed estimates to any number of sinks, each behind its own bounded queue.
#[derive(Default)]
pub struct Fanout {
    sinks: Vec<Sink>,
}

impl Fanout {
    /// A new sink called `name` with a queue of `capacity` estimates. The receiver works from
    /// async code (`recv`) and from a thread (`blocking_recv`).
    pub fn subscribe(
        &mut self,
        name: &'static str,
        capacity: usize,
    ) -> mpsc::Receiver<Arc<EstimateMsg>> {
        let (tx, rx) = mpsc::channel(capacity.max(1));
        self.sinks.push(Sink {
            name,
            tx,
            dropped: Arc::new(AtomicU64::new(0)),
        });
        rx
    }

    /// Hand `m` to every sink without waiting; a full or closed queue counts a drop for its
    /// sink only.
    pub fn publish(&self, m: &Arc<EstimateMsg>) {
        for s in &self.sinks {
            if s.tx.try_send(m.clone()).is_err() {
                s.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Estimates each sink lost, by sink name.
    pub fn dropped(&self) -> Vec<(&'static str, u64)> {
        self.sinks
            .iter()
            .map(|s| (s.name, s.dropped.load(Ordering::Relaxed)))
            .collect()
    }
}

/// The newest motor reading: host time ns, tendon mm.
pub type MotorReading = Option<(u64, f64)>;

/// What one estimate cost, as the estimator measured it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EstimateSample {
    /// Cascade time, ns.
    pub latency_ns: u64,
    /// The regressor (CNN–FiLM) ran: a contact frame (or one regressed anyway).
    pub regressed: bool,
    /// The thread was preempted during the estimate (or the OS does not say).
    pub preempted: bool,
    /// Minor page faults the thread took during the estimate (`None`: the OS does not say).
    pub minor_faults: Option<u32>,
    /// From the frame's receipt (its host time) to the start of its estimate, ns: the
    /// estimator's wake-up, and any rehearsal the frame arrived during.
    pub waited_ns: u64,
    /// A rehearsal ([`WarmUp`]) ran since the previous estimate.
    pub warmed: bool,
    /// The frame arrived while that rehearsal ran (or while the thread slept just before it).
    pub arrived_during_warm_up: bool,
}

/// The rehearsals the estimator ran.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct WarmUpStats {
    pub count: u64,
    /// Rehearsals the cascade refused (the frame it ran on was refused too).
    pub refused: u64,
    pub total_ns: u64,
    pub max_ns: u64,
    /// The rehearsal that took longer than its budget ([`WarmUp::budget`]), after which the
    /// estimator stopped rehearsing: its duration and the budget, ns.
    pub stopped: Option<(u64, u64)>,
}

impl WarmUpStats {
    fn record(&mut self, took: Duration, ok: bool) {
        let ns = u64::try_from(took.as_nanos()).unwrap_or(u64::MAX);
        self.count += 1;
        self.refused += u64::from(!ok);
        self.total_ns = self.total_ns.saturating_add(ns);
        self.max_ns = self.max_ns.max(ns);
    }
}

/// What the estimator did.
#[derive(Debug, Default, Clone)]
pub struct EstimatorStats {
    pub frames: u64,
    pub estimates: u64,
    pub contact: u64,
    pub refused: u64,
    /// Every estimate's measurements, in order.
    pub samples: Vec<EstimateSample>,
    /// What the thread's scheduling is ([`prioritise_current_thread`]).
    pub priority: String,
    /// The rehearsal before each frame, if any, and what it cost.
    pub warm_up: Option<WarmUp>,
    pub warm_ups: WarmUpStats,
    /// The estimate that took more than a quarter of the stream's period while the thread ran
    /// ahead of ordinary work, after which it went back to normal priority: its latency and
    /// that quarter, ns, and what the OS said.
    pub demoted: Option<(u64, u64, String)>,
    /// Estimates lost per sink.
    pub dropped: Vec<(&'static str, u64)>,
    /// The shape sink's summary line.
    pub shapes: Option<String>,
}

/// `p50 .., p99 .., max ..` of some samples' latencies (µs), `n: ` first when `count`.
fn latency_text(samples: impl Iterator<Item = EstimateSample>, count: bool) -> Option<String> {
    let ns: Vec<u64> = samples.map(|s| s.latency_ns).collect();
    let l = clf_infer::metrics::LatencySummary::from_ns(&ns)?;
    let n = if count {
        format!("{}: ", l.count)
    } else {
        String::new()
    };
    Some(format!(
        "{n}p50 {:.1}, p99 {:.1}, max {:.1}",
        l.p50_us, l.p99_us, l.max_us
    ))
}

impl EstimatorStats {
    /// One line for the log: the cascade latency over every estimate; apart, over those the
    /// thread was not preempted in, and those split by contact (regressor ran) and free
    /// frames; the page faults the estimates took; the thread's priority; the time from each
    /// frame's receipt to its estimate's start; the rehearsals ([`WarmUp`]).
    pub fn text(&self) -> String {
        let all = self.samples.iter().copied();
        let lat = latency_text(all.clone(), false).map_or_else(
            || "no estimate".to_string(),
            |overall| {
                let clean = || all.clone().filter(|s| !s.preempted);
                let clean_text = latency_text(clean(), false).map_or_else(
                    || "none".to_string(),
                    |t| format!("{} of {}: {t}", clean().count(), self.samples.len()),
                );
                let split = |regressed: bool| {
                    latency_text(clean().filter(|s| s.regressed == regressed), true)
                        .unwrap_or_else(|| "none".to_string())
                };
                let from_receipt = |to_estimate: bool| {
                    latency_text(
                        all.clone().map(|s| EstimateSample {
                            latency_ns: s.waited_ns
                                + if to_estimate { s.latency_ns } else { 0 },
                            ..s
                        }),
                        false,
                    )
                    .unwrap_or_default()
                };
                format!(
                    "cascade µs {overall} (not preempted, {clean_text}; of those contact {}, free {}; {}; {}); from the frame's receipt µs: to the cascade's start {}, to the estimate {}; {}",
                    split(true),
                    split(false),
                    self.fault_text(),
                    self.priority_text(),
                    from_receipt(false),
                    from_receipt(true),
                    self.warm_up_text(),
                )
            },
        );
        let dropped: Vec<String> = self
            .dropped
            .iter()
            .map(|(n, d)| format!("{n} {d}"))
            .collect();
        let mut s = format!(
            "estimates: {} frames taken, {} estimates ({} contact), {} refused; {lat}; dropped per sink: {}",
            self.frames,
            self.estimates,
            self.contact,
            self.refused,
            dropped.join(", ")
        );
        if let Some(sh) = &self.shapes {
            s.push('\n');
            s.push_str(sh.trim_end());
        }
        s
    }

    /// The rehearsals: how long before each frame, how many, their cost, and how many frames
    /// followed one or arrived during one.
    fn warm_up_text(&self) -> String {
        let Some(w) = self.warm_up else {
            return "no warm-up".to_string();
        };
        let n = &self.warm_ups;
        #[allow(clippy::cast_precision_loss)]
        let mean_us = n.total_ns as f64 / n.count.max(1) as f64 / 1000.0;
        #[allow(clippy::cast_precision_loss)]
        let max_us = n.max_ns as f64 / 1000.0;
        let after = self.samples.iter().filter(|s| s.warmed).count();
        let during = self
            .samples
            .iter()
            .filter(|s| s.arrived_during_warm_up)
            .count();
        let stopped = match n.stopped {
            #[allow(clippy::cast_precision_loss)]
            Some((took, budget)) => format!(
                "; stopped after a rehearsal of {:.1} µs, over its budget of {:.1} µs",
                took as f64 / 1000.0,
                budget as f64 / 1000.0
            ),
            None => String::new(),
        };
        format!(
            "warm-up {} µs before each frame: {} rehearsals (mean {mean_us:.1}, max {max_us:.1} µs; {} refused), {after} of {} estimates after one, {during} frames arrived during one{stopped}",
            w.lead.as_micros(),
            n.count,
            n.refused,
            self.samples.len(),
        )
    }

    /// The thread's priority, and whether it gave it up.
    fn priority_text(&self) -> String {
        match &self.demoted {
            #[allow(clippy::cast_precision_loss)]
            Some((took, quarter, how)) => format!(
                "{}, then {how} after an estimate of {:.1} µs, over a quarter of the stream's period ({:.1} µs)",
                self.priority,
                *took as f64 / 1000.0,
                *quarter as f64 / 1000.0
            ),
            None => self.priority.clone(),
        }
    }

    /// `page faults N in M estimates (max K)`, or that the OS does not count them.
    fn fault_text(&self) -> String {
        let counted: Vec<u32> = self.samples.iter().filter_map(|s| s.minor_faults).collect();
        if counted.is_empty() {
            return "page faults not counted".to_string();
        }
        let total: u64 = counted.iter().map(|&f| u64::from(f)).sum();
        let with = counted.iter().filter(|&&f| f > 0).count();
        let max = counted.iter().copied().max().unwrap_or(0);
        format!("page faults {total} in {with} estimates (max {max})")
    }
}

/// The running estimator.
pub struct Estimator {
    stop: Arc<AtomicBool>,
    wake: watch::Sender<bool>,
    join: std::thread::JoinHandle<EstimatorStats>,
}

impl Estimator {
    /// Stop after the estimate in progress and return what it did.
    pub fn finish(self) -> EstimatorStats {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.wake.send(true);
        self.join.join().unwrap_or_default()
    }
}

/// Rehearsing the cascade shortly before the next frame is due. At the stream's rate (100 Hz
/// on the virtual rig, frames 10 ms apart) the estimator sleeps between frames and finds its
/// working set (the CNN–FiLM's weights and buffers, the trees, the code) evicted by whatever
/// ran meanwhile, so a contact frame costs several times its back-to-back time; a rehearsal on
/// the last frame (through the regressor, its result dropped) brings it back just in time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WarmUp {
    /// How long before the next frame is due the rehearsal starts.
    pub lead: Duration,
}

impl WarmUp {
    /// The longest a rehearsal may take: its lead (a longer one is still running when the
    /// frame arrives, which then waits for it) and a quarter of the stream's period (the
    /// estimator runs ahead of ordinary work, and a slow cascade, such as a debug build or a
    /// large model on a slow machine, rehearsing every frame would take the device threads'
    /// core from them). After one rehearsal over it the estimator stops rehearsing.
    pub fn budget(self, period: Option<Duration>) -> Duration {
        period.map_or(self.lead, |p| self.lead.min(p / 4))
    }
}

/// Intervals [`Cadence`] keeps.
const CADENCE_KEPT: usize = 16;
/// Intervals [`Cadence`] needs before it predicts.
const CADENCE_MIN: usize = 4;

/// The stream's cadence from the times frames reached the estimator: the next frame is due
/// one median interval (of the last 16) after the last one. Frames skipped by the newest-only
/// hand-over or lost by the stream lengthen single intervals, which the median ignores.
#[derive(Debug, Clone, Default)]
pub struct Cadence {
    last: Option<Instant>,
    intervals: [Duration; CADENCE_KEPT],
    len: usize,
    next: usize,
}

impl Cadence {
    /// A frame reached the estimator at `at`.
    pub fn arrived(&mut self, at: Instant) {
        if let Some(last) = self.last {
            self.intervals[self.next] = at.saturating_duration_since(last);
            self.next = (self.next + 1) % CADENCE_KEPT;
            self.len = (self.len + 1).min(CADENCE_KEPT);
        }
        self.last = Some(at);
    }

    /// The median of the recent intervals, once there are enough of them.
    pub fn period(&self) -> Option<Duration> {
        if self.len < CADENCE_MIN {
            return None;
        }
        let mut v = self.intervals;
        let recent = &mut v[..self.len];
        recent.sort_unstable();
        Some(recent[self.len / 2])
    }

    /// When the next frame is due.
    pub fn next_due(&self) -> Option<Instant> {
        Some(self.last? + self.period()?)
    }

    /// When to rehearse for the next frame with `warm_up`: `lead` before it is due, if that is
    /// still ahead of `now` and the period is more than twice the lead (a faster stream keeps
    /// the cascade warm by itself, and rehearsing would take a large share of its period).
    pub fn rehearsal_at(&self, warm_up: WarmUp, now: Instant) -> Option<Instant> {
        if self.period()? <= 2 * warm_up.lead {
            return None;
        }
        self.next_due()?
            .checked_sub(warm_up.lead)
            .filter(|&at| at > now)
    }
}

/// One rehearsal: the whole cascade on `data` at tendon travel `mm`, the regressor run whatever
/// the classifier says; the output goes into `out` (its buffers reused from one rehearsal to
/// the next) and nowhere else. `false` if the cascade refused the frame.
pub fn rehearse(cascade: &mut Cascade, data: &[f32], mm: f64, out: &mut Option<Estimate>) -> bool {
    let m = MotorInput::Assumed(mm);
    match out.as_mut() {
        Some(o) => cascade.estimate_into(data, m, true, o).is_ok(),
        None => cascade
            .estimate_with(data, m, true)
            .map(|e| *out = Some(e))
            .is_ok(),
    }
}

/// tokio's timer ticks in milliseconds: the estimator sleeps on it until this long before a
/// rehearsal, then the rest on the thread's own precise sleep.
const COARSE_MARGIN: Duration = Duration::from_millis(2);

/// Start the estimator: `cascade` on each newest frame of `newest`, with the newest reading of
/// `motor` (polled every `motor_period`), published to `ros2` (on this thread) and to `fanout`;
/// with `warm_up`, the cascade rehearsed before each frame is due.
pub fn spawn_estimator(
    mut cascade: Cascade,
    mut newest: watch::Receiver<Option<Arc<odisi::Received>>>,
    motor: watch::Receiver<MotorReading>,
    motor_period: Duration,
    fanout: Fanout,
    ros2: Option<crate::ros2::Ros2Handle>,
    warm_up: Option<WarmUp>,
) -> anyhow::Result<Estimator> {
    let stop = Arc::new(AtomicBool::new(false));
    let (wake, mut woken) = watch::channel(false);
    let stopped = stop.clone();
    let period_ns = u64::try_from(motor_period.as_nanos()).unwrap_or(u64::MAX);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()?;
    let join = std::thread::Builder::new()
        .name("clf-rig-estimator".into())
        .spawn(move || {
            let mut stats = EstimatorStats {
                priority: prioritise_current_thread(),
                warm_up,
                ..EstimatorStats::default()
            };
            tracing::debug!("estimator thread: {}", stats.priority);
            let mut cadence = Cadence::default();
            // The frame and tendon travel the next rehearsal runs on, and its output.
            let mut last: Option<(Arc<odisi::Received>, f64)> = None;
            let mut rehearsal_out: Option<Estimate> = None;
            let mut rehearse_at: Option<Instant> = None;
            // A rehearsal ran since the last estimate; a frame arrived while it ran.
            let (mut warmed, mut arrived_during) = (false, false);
            // Only what arrives from now on.
            newest.mark_unchanged();
            rt.block_on(async {
                loop {
                    let frame_came = match rehearse_at {
                        None => {
                            tokio::select! {
                                r = newest.changed() => if r.is_err() { break },
                                _ = woken.changed() => {}
                            }
                            true
                        }
                        Some(at) => {
                            let coarse = at.checked_sub(COARSE_MARGIN).unwrap_or(at);
                            tokio::select! {
                                r = newest.changed() => if r.is_err() { break } else { true },
                                _ = woken.changed() => true,
                                () = tokio::time::sleep_until(coarse.into()) => false,
                            }
                        }
                    };
                    if stopped.load(Ordering::Relaxed) {
                        break;
                    }
                    if let (false, Some(at)) = (frame_came, rehearse_at.take()) {
                        // No frame yet: sleep the rest precisely, then rehearse unless one came.
                        std::thread::sleep(at.saturating_duration_since(Instant::now()));
                        if let (Ok(false), Some((f, mm))) = (newest.has_changed(), &last) {
                            let t0 = Instant::now();
                            let ok = rehearse(
                                &mut cascade,
                                &f.measurement.data,
                                *mm,
                                &mut rehearsal_out,
                            );
                            let took = t0.elapsed();
                            stats.warm_ups.record(took, ok);
                            warmed = true;
                            arrived_during = newest.has_changed().unwrap_or(false);
                            if let Some(w) = warm_up {
                                let budget = w.budget(cadence.period());
                                if took > budget {
                                    let ns = |d: Duration| {
                                        u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
                                    };
                                    stats.warm_ups.stopped = Some((ns(took), ns(budget)));
                                    tracing::warn!(
                                        "estimator: a rehearsal took {} µs, over its budget of {} µs; no more rehearsals",
                                        took.as_micros(),
                                        budget.as_micros()
                                    );
                                }
                            }
                        }
                        continue;
                    }
                    let Some(frame) = newest.borrow_and_update().clone() else {
                        continue;
                    };
                    let reached = Instant::now();
                    cadence.arrived(reached);
                    stats.frames += 1;
                    let now = odisi::system_now_ns();
                    let motor_in = match *motor.borrow() {
                        None => MotorInput::Missing,
                        Some((t, mm)) => {
                            let age_ns = now.saturating_sub(t);
                            if age_ns <= 2 * period_ns {
                                MotorInput::Measured(mm)
                            } else {
                                MotorInput::LastKnown {
                                    position_mm: mm,
                                    age_ns,
                                }
                            }
                        }
                    };
                    let waited_ns = now.saturating_sub(frame.host_time_ns);
                    let before = thread_usage();
                    let t0 = Instant::now();
                    let result = cascade.estimate(&frame.measurement.data, motor_in);
                    let latency_ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
                    let after = thread_usage();
                    if let (None, Some(p)) = (&stats.demoted, cadence.period()) {
                        let quarter = u64::try_from((p / 4).as_nanos()).unwrap_or(u64::MAX);
                        if latency_ns > quarter && raised_priority(&stats.priority) {
                            let how = normal_priority_for_current_thread();
                            tracing::warn!(
                                "estimator: an estimate took {} µs, over a quarter of the stream's period ({} µs): {how}, so that the device threads keep their core",
                                latency_ns / 1000,
                                quarter / 1000
                            );
                            stats.demoted = Some((latency_ns, quarter, how));
                        }
                    }
                    let motor_mm = crate::live_view::motor_mm(motor_in);
                    match result {
                        Ok(estimate) => {
                            stats.estimates += 1;
                            stats.contact += u64::from(estimate.contact);
                            stats.samples.push(EstimateSample {
                                waited_ns,
                                warmed,
                                arrived_during_warm_up: arrived_during,
                                ..EstimateSample::new(
                                    latency_ns,
                                    estimate.tau.is_some(),
                                    before,
                                    after,
                                )
                            });
                            let made_ns = odisi::system_now_ns().max(frame.host_time_ns);
                            if let Some(r) = &ros2 {
                                r.offer(crate::messages::estimate(
                                    frame.host_time_ns,
                                    made_ns,
                                    &estimate,
                                ));
                            }
                            fanout.publish(&Arc::new(EstimateMsg {
                                frame_host_time_ns: frame.host_time_ns,
                                sequence: frame.measurement.sequence,
                                host_time_ns: made_ns,
                                latency_ns,
                                estimate,
                                motor_mm,
                                frame: frame.clone(),
                            }));
                        }
                        Err(e) => {
                            stats.refused += 1;
                            if stats.refused <= 5 || stats.refused.is_power_of_two() {
                                tracing::warn!(
                                    "estimator: frame {} refused ({} so far): {e}",
                                    frame.measurement.sequence,
                                    stats.refused
                                );
                            }
                        }
                    }
                    (warmed, arrived_during) = (false, false);
                    if let (Some(w), None) = (warm_up, stats.warm_ups.stopped) {
                        // The rehearsal runs the regressor on this frame at the tendon travel
                        // it was given (the last one known, else the start).
                        let mm = motor_mm.or(last.as_ref().map(|l| l.1)).unwrap_or(0.0);
                        last = Some((frame, mm));
                        rehearse_at = cadence.rehearsal_at(w, Instant::now());
                    }
                }
            });
            stats.dropped = fanout.dropped();
            stats
        })?;
    Ok(Estimator { stop, wake, join })
}

/// Asks the OS to run the calling thread ahead of ordinary work: real-time `SCHED_FIFO` at
/// the lowest real-time priority, else a nice value of -10, else nothing. Without root these
/// need `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` / `RLIMIT_NICE` allowance (e.g. `@realtime -
/// rtprio 10` in `/etc/security/limits.conf`); when both are refused the thread runs as
/// before and the answer says so. Returns what was obtained, for the summary.
pub fn prioritise_current_thread() -> String {
    #[cfg(target_os = "linux")]
    {
        let fifo_err = match set_scheduler(libc::SCHED_FIFO, 1) {
            Ok(()) => return "priority SCHED_FIFO 1".to_string(),
            Err(e) => e,
        };
        match set_nice(-10) {
            Ok(()) => format!("priority nice -10 (SCHED_FIFO refused: {fifo_err})"),
            Err(nice_err) => format!(
                "priority unchanged (SCHED_FIFO and nice -10 refused: {fifo_err}; {nice_err})"
            ),
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        "priority unchanged (not Linux)".to_string()
    }
}

/// The calling thread's scheduling policy and priority (`sched_setscheduler`).
#[cfg(target_os = "linux")]
fn set_scheduler(policy: libc::c_int, priority: libc::c_int) -> std::io::Result<()> {
    // SAFETY: sched_param is a plain struct; 0 means the calling thread; the return value is
    // checked. No memory is shared with the kernel past the call.
    #[allow(unsafe_code)]
    let rc = unsafe {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        libc::sched_setscheduler(0, policy, &raw const param)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The calling thread's nice value (Linux applies nice per thread).
#[cfg(target_os = "linux")]
fn set_nice(nice: libc::c_int) -> std::io::Result<()> {
    // SAFETY: gettid has no arguments and cannot fail.
    #[allow(unsafe_code)]
    let tid = unsafe { libc::gettid() };
    // SAFETY: setpriority on this thread's id; the return value is checked.
    #[allow(unsafe_code, clippy::cast_sign_loss)]
    let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, nice) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Whether [`prioritise_current_thread`]'s answer is a raised priority.
fn raised_priority(answer: &str) -> bool {
    answer.starts_with("priority SCHED_FIFO") || answer.starts_with("priority nice -10")
}

/// Puts the calling thread back among ordinary work (`SCHED_OTHER`, nice 0): an estimator
/// whose cascade takes a large share of the stream's period must not hold a core ahead of the
/// threads that talk to the devices. Returns what was done, for the summary.
pub fn normal_priority_for_current_thread() -> String {
    #[cfg(target_os = "linux")]
    {
        // Leaving a real-time policy and raising the nice value are always permitted.
        let policy = set_scheduler(libc::SCHED_OTHER, 0);
        match policy.and(set_nice(0)) {
            Ok(()) => "back to normal priority".to_string(),
            Err(e) => format!("normal priority refused ({e})"),
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        "priority unchanged (not Linux)".to_string()
    }
}

/// What the OS counts for the calling thread (`getrusage(RUSAGE_THREAD)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ThreadUsage {
    /// Involuntary context switches so far: a change across an estimate means the thread was
    /// preempted during it and its latency includes other work.
    pub involuntary_switches: i64,
    /// Minor page faults so far (memory the thread touched that was not mapped yet).
    pub minor_faults: i64,
}

/// The calling thread's counters, `None` where the OS does not count them per thread.
pub fn thread_usage() -> Option<ThreadUsage> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: an all-zero rusage is valid; the kernel fills it; the return value is checked.
        #[allow(unsafe_code)]
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: `ru` is a valid, writable rusage.
        #[allow(unsafe_code)]
        let rc = unsafe { libc::getrusage(libc::RUSAGE_THREAD, &raw mut ru) };
        (rc == 0).then_some(ThreadUsage {
            involuntary_switches: ru.ru_nivcsw,
            minor_faults: ru.ru_minflt,
        })
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

impl EstimateSample {
    /// One estimate of `latency_ns` from the thread's counters before and after it: preempted
    /// when the involuntary switches moved or either reading is missing.
    pub fn new(
        latency_ns: u64,
        regressed: bool,
        before: Option<ThreadUsage>,
        after: Option<ThreadUsage>,
    ) -> Self {
        let (preempted, minor_faults) = match (before, after) {
            (Some(b), Some(a)) => (
                a.involuntary_switches != b.involuntary_switches,
                u32::try_from(a.minor_faults.saturating_sub(b.minor_faults)).ok(),
            ),
            _ => (true, None),
        };
        Self {
            latency_ns,
            regressed,
            preempted,
            minor_faults,
            waited_ns: 0,
            warmed: false,
            arrived_during_warm_up: false,
        }
    }
}

/// The virtual rig's recent true tips (host time ns, x mm, y mm), which the recorder receives
/// with the truth and the shape sink scores its shapes against.
#[derive(Debug, Clone, Default)]
pub struct TruthTips(Arc<std::sync::Mutex<std::collections::VecDeque<(u64, f64, f64)>>>);

/// True tips kept (a few seconds of the truth stream).
const TRUTH_TIPS_KEPT: usize = 512;
/// Oldest truth still paired with a frame, ns.
const TRUTH_TIP_MAX_AGE_NS: u64 = 50_000_000;

impl TruthTips {
    pub fn push(&self, host_time_ns: u64, x_mm: f64, y_mm: f64) {
        if let Ok(mut q) = self.0.lock() {
            if q.len() >= TRUTH_TIPS_KEPT {
                q.pop_front();
            }
            q.push_back((host_time_ns, x_mm, y_mm));
        }
    }

    /// The latest true tip at or before `t_ns`, at most 50 ms older.
    fn at(&self, t_ns: u64) -> Option<(f64, f64)> {
        let q = self.0.lock().ok()?;
        q.iter()
            .rev()
            .find(|(t, _, _)| *t <= t_ns)
            .filter(|(t, _, _)| t_ns - t <= TRUTH_TIP_MAX_AGE_NS)
            .map(|&(_, x, y)| (x, y))
    }
}

/// Where the shape sink of `record --infer` sends the live view's messages and reads the
/// layout of the gauges.
pub struct ShapeSinkConfig {
    pub live: Option<live::LiveSender>,
    pub metadata: watch::Receiver<Option<Arc<odisi::Metadata>>>,
    pub channel: u8,
}

/// Live estimates while recording: the estimator, its MCAP sink (into whichever file is being
/// written, [`LiveEstimates::attach`]) and an optional JSON-lines sink.
pub struct LiveEstimates {
    estimator: Estimator,
    current: Arc<std::sync::Mutex<Option<(crate::writer::WriterHandle, u64)>>>,
    written: Arc<AtomicU64>,
    sinks: Vec<std::thread::JoinHandle<()>>,
    shapes: std::thread::JoinHandle<String>,
    tips: TruthTips,
}

/// Estimates a sink's queue holds (about 10 s at 100 Hz).
pub const SINK_QUEUE: usize = 1024;

impl LiveEstimates {
    /// Start the estimator with an MCAP sink and, with `jsonl`, a sink writing one
    /// [`clf_infer::EstimateLine`] per estimate to that file (flushed per line; a FIFO works);
    /// with `ros2`, each estimate published on the ROS 2 graph from the estimator's thread;
    /// with `warm_up`, the cascade rehearsed before each frame is due.
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        cascade: Cascade,
        newest: watch::Receiver<Option<Arc<odisi::Received>>>,
        motor: watch::Receiver<MotorReading>,
        motor_period: Duration,
        jsonl: Option<&Path>,
        ros2: Option<crate::ros2::Ros2Handle>,
        shape: ShapeSinkConfig,
        warm_up: Option<WarmUp>,
    ) -> anyhow::Result<Self> {
        let mut fanout = Fanout::default();
        let current: Arc<std::sync::Mutex<Option<(crate::writer::WriterHandle, u64)>>> =
            Arc::default();
        let written = Arc::new(AtomicU64::new(0));
        let mut sinks = Vec::new();

        let mut rx = fanout.subscribe("mcap", SINK_QUEUE);
        let (cur, count) = (current.clone(), written.clone());
        sinks.push(
            std::thread::Builder::new()
                .name("clf-rig-estimate-mcap".into())
                .spawn(move || {
                    while let Some(m) = rx.blocking_recv() {
                        let Ok(guard) = cur.lock() else { return };
                        // Only estimates of frames that arrived since the file began.
                        if let Some((w, from)) = guard.as_ref()
                            && m.frame_host_time_ns >= *from
                            && w.send(crate::messages::estimate(
                                m.frame_host_time_ns,
                                m.host_time_ns,
                                &m.estimate,
                            ))
                        {
                            count.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                })?,
        );

        if let Some(path) = jsonl {
            let file = std::fs::OpenOptions::new()
                .create(true)
                .write(true)
                .truncate(true)
                .open(path)
                .map_err(|e| anyhow!("opening {} for the estimates: {e}", path.display()))?;
            let mut rx = fanout.subscribe("jsonl", SINK_QUEUE);
            let shown = path.display().to_string();
            sinks.push(
                std::thread::Builder::new()
                    .name("clf-rig-estimate-jsonl".into())
                    .spawn(move || {
                        use std::io::Write;
                        let mut out = std::io::BufWriter::new(file);
                        while let Some(m) = rx.blocking_recv() {
                            let line = clf_infer::EstimateLine::new(
                                m.frame_host_time_ns,
                                m.sequence,
                                m.latency_ns,
                                &m.estimate,
                            );
                            let r = serde_json::to_writer(&mut out, &line)
                                .map_err(std::io::Error::from)
                                .and_then(|()| writeln!(out))
                                .and_then(|()| out.flush());
                            if let Err(e) = r {
                                // Its reader went away: this sink stops, the others go on.
                                tracing::warn!("estimates to {shown}: {e}; that sink stops");
                                return;
                            }
                        }
                    })?,
            );
        }
        let tips = TruthTips::default();
        let shapes = {
            let mut rx = fanout.subscribe("shape", SINK_QUEUE);
            let (cur, tips) = (current.clone(), tips.clone());
            std::thread::Builder::new()
                .name("clf-rig-estimate-shape".into())
                .spawn(move || shape_sink(&mut rx, &cur, &tips, &shape))?
        };
        let estimator =
            spawn_estimator(cascade, newest, motor, motor_period, fanout, ros2, warm_up)?;
        Ok(Self {
            estimator,
            current,
            written,
            sinks,
            shapes,
            tips,
        })
    }

    /// Log estimates into `w` from now on: those of frames that arrive from now on (an
    /// estimate of an earlier frame still in a sink's queue is not of this file).
    pub fn attach(&self, w: crate::writer::WriterHandle) {
        if let Ok(mut c) = self.current.lock() {
            *c = Some((w, odisi::system_now_ns()));
        }
        self.written.store(0, Ordering::Relaxed);
    }

    /// Stop logging into the current file; returns how many estimates went into it.
    pub fn detach(&self) -> u64 {
        if let Ok(mut c) = self.current.lock() {
            *c = None;
        }
        self.written.load(Ordering::Relaxed)
    }

    /// The true tips the shape sink compares with (fed by the recorder from the virtual rig).
    pub fn truth_tips(&self) -> &TruthTips {
        &self.tips
    }

    /// Stop the estimator and its sinks.
    pub fn finish(self) -> EstimatorStats {
        let mut stats = self.estimator.finish();
        for s in self.sinks {
            let _ = s.join();
        }
        stats.shapes = self.shapes.join().ok();
        stats
    }
}

/// The shape of every estimate's frame (`/clf/shape`, `/clf/scene`) into the file being
/// written and to the live view, with the live estimate; returns its summary line.
fn shape_sink(
    rx: &mut mpsc::Receiver<Arc<EstimateMsg>>,
    current: &std::sync::Mutex<Option<(crate::writer::WriterHandle, u64)>>,
    tips: &TruthTips,
    cfg: &ShapeSinkConfig,
) -> String {
    let mut stream = crate::live_view::ShapeStream::new();
    let (mut shapes, mut errors) = (0u64, 0u64);
    let mut tip_errors = Vec::new();
    while let Some(m) = rx.blocking_recv() {
        let now = odisi::system_now_ns();
        if let Some(l) = &cfg.live {
            l.offer(recording::AnyMessage::ContactEstimate(
                crate::messages::estimate(m.frame_host_time_ns, m.host_time_ns, &m.estimate),
            ));
        }
        let md = cfg.metadata.borrow().clone();
        let (pitch, first) = crate::messages::gauge_layout(md.as_deref(), cfg.channel);
        let est = &m.estimate;
        let contact_at = est
            .contact
            .then(|| est.refined_location_mm.or(est.location_mm))
            .flatten();
        let out = stream.frame(&crate::live_view::ShapeFrame {
            strain_ue: &m.frame.measurement.data,
            first_gauge_mm: first,
            pitch_mm: pitch,
            motor_mm: m.motor_mm,
            contact: contact_at.map(|c| (c, est.force_n.unwrap_or(f64::NAN))),
            truth_contact_mm: None,
            host_time_ns: now,
            frame_host_time_ns: m.frame_host_time_ns,
            sequence: m.sequence,
        });
        let out = match out {
            Ok(o) => o,
            Err(e) => {
                errors += 1;
                if errors <= 3 {
                    tracing::warn!("frame {}: no shape: {e}", m.sequence);
                }
                continue;
            }
        };
        shapes += 1;
        if let Some((tx, ty)) = tips.at(m.frame_host_time_ns) {
            let (x, y) = out.shape.tip();
            tip_errors.push((x - tx).hypot(y - ty));
        }
        if let Some(l) = &cfg.live {
            l.offer(recording::AnyMessage::Shape(out.message.clone()));
            l.offer(recording::AnyMessage::Scene(out.scene.clone()));
        }
        if let Ok(guard) = current.lock()
            && let Some((w, from)) = guard.as_ref()
            && m.frame_host_time_ns >= *from
        {
            w.send(out.message);
            w.send(out.scene);
        }
    }
    crate::live_view::shape_text(shapes, errors, &tip_errors)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(i: u32) -> Arc<EstimateMsg> {
        Arc::new(EstimateMsg {
            frame_host_time_ns: u64::from(i),
            sequence: i,
            host_time_ns: u64::from(i),
            latency_ns: 1,
            estimate: Estimate {
                contact_probability: 0.5,
                contact: false,
                force_n: None,
                location_mm: None,
                refined_location_mm: None,
                region: None,
                tau: None,
                flags: clf_infer::Flags {
                    nan_gauges: 0,
                    motor: clf_infer::MotorStatus::Missing,
                    regressor_skipped: false,
                },
            },
            frame: Arc::new(odisi::Received {
                host_time_ns: u64::from(i),
                checksum_ok: None,
                measurement: odisi::Measurement::default(),
            }),
            motor_mm: None,
        })
    }

    #[test]
    fn thread_priority_is_obtained_or_its_refusal_named() {
        let got = std::thread::spawn(prioritise_current_thread)
            .join()
            .unwrap();
        assert!(
            got.starts_with("priority SCHED_FIFO")
                || got.starts_with("priority nice -10 (SCHED_FIFO refused: ")
                || got.starts_with("priority unchanged (SCHED_FIFO and nice -10 refused: "),
            "{got}"
        );
    }

    /// A thread raised ahead of ordinary work goes back to `SCHED_OTHER` at nice 0.
    #[test]
    fn a_raised_thread_goes_back_to_normal_priority() {
        let (raised, back, policy) = std::thread::spawn(|| {
            let raised = prioritise_current_thread();
            let back = normal_priority_for_current_thread();
            // SAFETY: sched_getscheduler of the calling thread has no memory arguments.
            #[allow(unsafe_code)]
            let policy = unsafe { libc::sched_getscheduler(0) };
            (raised, back, policy)
        })
        .join()
        .unwrap();
        assert_eq!(back, "back to normal priority", "after {raised}");
        assert_eq!(policy, libc::SCHED_OTHER);
        assert!(raised_priority("priority SCHED_FIFO 1"));
        assert!(raised_priority("priority nice -10 (SCHED_FIFO refused: x)"));
        assert!(!raised_priority(
            "priority unchanged (SCHED_FIFO and nice -10 refused: x; y)"
        ));
    }

    #[test]
    fn thread_counters_are_read_and_never_decrease() {
        let a = thread_usage().expect("Linux counts per thread");
        std::thread::yield_now();
        // Touch memory the thread never touched: at least one new page.
        let v = vec![1u8; 1 << 20];
        assert_eq!(v.iter().map(|&b| u64::from(b)).sum::<u64>(), 1 << 20);
        let b = thread_usage().unwrap();
        assert!(a.involuntary_switches >= 0, "{a:?}");
        assert!(
            b.involuntary_switches >= a.involuntary_switches,
            "{a:?} -> {b:?}"
        );
        assert!(b.minor_faults > a.minor_faults, "{a:?} -> {b:?}");
    }

    fn usage(switches: i64, faults: i64) -> Option<ThreadUsage> {
        Some(ThreadUsage {
            involuntary_switches: switches,
            minor_faults: faults,
        })
    }

    #[test]
    fn a_sample_is_preempted_when_the_switches_move_or_are_unknown() {
        let s = EstimateSample::new(5, true, usage(3, 10), usage(3, 12));
        assert!(!s.preempted && s.regressed);
        assert_eq!(s.minor_faults, Some(2));
        let s = EstimateSample::new(5, false, usage(3, 10), usage(4, 10));
        assert!(s.preempted);
        assert_eq!(s.minor_faults, Some(0));
        let s = EstimateSample::new(5, false, None, usage(4, 10));
        assert!(s.preempted);
        assert_eq!(s.minor_faults, None);
    }

    fn sample(us: u64, regressed: bool, preempted: bool, faults: u32) -> EstimateSample {
        EstimateSample {
            minor_faults: Some(faults),
            waited_ns: 50_000,
            ..EstimateSample::new(us * 1000, regressed, None, None)
        }
        .with_preempted(preempted)
    }

    impl EstimateSample {
        fn with_preempted(self, preempted: bool) -> Self {
            Self { preempted, ..self }
        }
    }

    #[test]
    fn the_summary_shows_all_undisturbed_contact_and_free_latencies_faults_and_priority() {
        let stats = EstimatorStats {
            estimates: 4,
            samples: vec![
                sample(10, false, false, 0),
                sample(20, false, false, 0),
                sample(100, true, false, 3),
                sample(900, true, true, 1),
            ],
            priority: "priority unchanged (x)".into(),
            ..EstimatorStats::default()
        };
        let t = stats.text();
        // Overall: every estimate, the preempted one included.
        // (Percentiles interpolate between neighbours, as in every latency summary.)
        assert!(
            t.contains("cascade µs p50 60.0, p99 876.0, max 900.0"),
            "{t}"
        );
        assert!(
            t.contains("(not preempted, 3 of 4: p50 20.0, p99 98.4, max 100.0;"),
            "{t}"
        );
        assert!(
            t.contains("of those contact 1: p50 100.0, p99 100.0, max 100.0, free 2: p50 15.0"),
            "{t}"
        );
        assert!(
            t.contains("page faults 4 in 2 estimates (max 3); priority unchanged (x))"),
            "{t}"
        );
    }

    #[test]
    fn the_summary_says_when_a_kind_of_frame_never_came() {
        let stats = EstimatorStats {
            estimates: 1,
            samples: vec![EstimateSample {
                minor_faults: None,
                ..sample(10, false, false, 0)
            }],
            priority: "p".into(),
            ..EstimatorStats::default()
        };
        let t = stats.text();
        assert!(t.contains("of those contact none, free 1: p50 10.0"), "{t}");
        assert!(t.contains("page faults not counted; p)"), "{t}");
        assert!(EstimatorStats::default().text().contains("; no estimate;"));
    }

    #[test]
    fn the_cadence_predicts_the_next_frame_from_the_median_interval() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut c = Cadence::default();
        let w = WarmUp { lead: ms(2) };
        // Four intervals are needed first.
        for i in 0..4u64 {
            c.arrived(t0 + ms(10 * i));
            assert_eq!(c.period(), None);
            assert_eq!(c.rehearsal_at(w, t0), None);
        }
        c.arrived(t0 + ms(40));
        assert_eq!(c.period(), Some(ms(10)));
        assert_eq!(c.next_due(), Some(t0 + ms(50)));
        assert_eq!(c.rehearsal_at(w, t0 + ms(40)), Some(t0 + ms(48)));
        // Too late for this frame's rehearsal: none.
        assert_eq!(c.rehearsal_at(w, t0 + ms(48)), None);
        // One skipped frame (a 20 ms interval) and one early one (7 ms) move the median not.
        c.arrived(t0 + ms(60));
        c.arrived(t0 + ms(67));
        assert_eq!(c.period(), Some(ms(10)));
        // Only the last 16 intervals count: a stream that slows to 20 ms is followed.
        for i in 1..=16u64 {
            c.arrived(t0 + ms(67 + 20 * i));
        }
        assert_eq!(c.period(), Some(ms(20)));
        // A period of at most twice the lead is not rehearsed for.
        assert!(
            c.rehearsal_at(WarmUp { lead: ms(9) }, t0 + ms(387))
                .is_some()
        );
        assert_eq!(c.rehearsal_at(WarmUp { lead: ms(10) }, t0 + ms(387)), None);
    }

    fn default_cascade() -> (Cascade, Vec<(Vec<f32>, f64)>) {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default");
        let cascade = load_cascade(&dir).expect("models/default loads");
        let bundle = clf_infer::Bundle::load(&dir).unwrap();
        let golden = clf_infer::Golden::from_json(&bundle.golden_json).unwrap();
        let frames = golden
            .cases
            .iter()
            .map(|c| (c.frame(), c.motor_mm))
            .collect();
        (cascade, frames)
    }

    /// A rehearsal runs the regressor (even on a free frame) and changes no later estimate.
    #[test]
    fn rehearsals_run_the_regressor_and_leave_the_estimates_unchanged() {
        let (mut plain, frames) = default_cascade();
        let (mut rehearsed, _) = default_cascade();
        assert!(frames.len() >= 2);
        let mut out = None;
        let mut free_rehearsed = false;
        for (i, (f, mm)) in frames.iter().enumerate() {
            let want = plain.estimate(f, MotorInput::Measured(*mm)).unwrap();
            // Rehearse on the previous frame, as the estimator does, then estimate this one.
            let (prev, prev_mm) = &frames[(i + frames.len() - 1) % frames.len()];
            assert!(rehearse(&mut rehearsed, prev, *prev_mm, &mut out));
            let r = out.as_ref().unwrap();
            assert!(r.tau.is_some(), "the rehearsal ran the regressor");
            free_rehearsed |= !r.contact;
            let got = rehearsed.estimate(f, MotorInput::Measured(*mm)).unwrap();
            assert_eq!(got, want, "case {i}");
        }
        assert!(free_rehearsed, "the golden cases include a free frame");
        // A frame the cascade refuses is a refused rehearsal, not a panic.
        assert!(!rehearse(&mut rehearsed, &[1.0; 3], 0.0, &mut out));
    }

    #[test]
    fn the_summary_reports_the_warm_up_and_the_time_from_receipt() {
        let warmed = |us, during| EstimateSample {
            warmed: true,
            arrived_during_warm_up: during,
            ..sample(us, true, false, 0)
        };
        let mut stats = EstimatorStats {
            estimates: 3,
            samples: vec![
                warmed(100, false),
                warmed(200, true),
                sample(10, false, false, 0),
            ],
            priority: "p".into(),
            warm_up: Some(WarmUp {
                lead: Duration::from_micros(1500),
            }),
            ..EstimatorStats::default()
        };
        stats.warm_ups.record(Duration::from_micros(300), true);
        stats.warm_ups.record(Duration::from_micros(500), false);
        let t = stats.text();
        assert!(
            t.contains("warm-up 1500 µs before each frame: 2 rehearsals (mean 400.0, max 500.0 µs; 1 refused), 2 of 3 estimates after one, 1 frames arrived during one"),
            "{t}"
        );
        // 50 µs from receipt to start each; to the estimate adds each one's cascade time.
        assert!(
            t.contains("from the frame's receipt µs: to the cascade's start p50 50.0, p99 50.0, max 50.0, to the estimate p50 150.0, p99 248.0, max 250.0;"),
            "{t}"
        );
        stats.warm_ups.stopped = Some((27_000_000, 1_500_000));
        assert!(
            stats.text().contains("1 frames arrived during one; stopped after a rehearsal of 27000.0 µs, over its budget of 1500.0 µs;"),
            "{}",
            stats.text()
        );
        stats.warm_up = None;
        assert!(stats.text().contains("; no warm-up;"), "{}", stats.text());
        assert!(
            stats.text().contains("; p); from the frame's"),
            "{}",
            stats.text()
        );
        stats.demoted = Some((28_000_000, 2_500_000, "back to normal priority".into()));
        assert!(
            stats.text().contains("; p, then back to normal priority after an estimate of 28000.0 µs, over a quarter of the stream's period (2500.0 µs)); from the frame's"),
            "{}",
            stats.text()
        );
    }

    /// A rehearsal may take its lead at most, and a quarter of the stream's period.
    #[test]
    fn a_rehearsal_budget_is_its_lead_and_a_quarter_of_the_period() {
        let us = Duration::from_micros;
        let w = WarmUp { lead: us(1500) };
        assert_eq!(w.budget(None), us(1500));
        assert_eq!(w.budget(Some(us(10_000))), us(1500));
        assert_eq!(w.budget(Some(us(4_000))), us(1000));
    }

    #[test]
    fn a_stalled_sink_loses_only_its_own_estimates() {
        let mut f = Fanout::default();
        let mut fast = f.subscribe("fast", 4);
        let _stalled = f.subscribe("stalled", 2);
        for i in 0..10 {
            f.publish(&msg(i));
            // The fast sink keeps up.
            assert_eq!(fast.try_recv().unwrap().sequence, i);
        }
        assert_eq!(f.dropped(), vec![("fast", 0), ("stalled", 8)]);
        // A sink that went away counts drops and blocks nobody.
        drop(fast);
        f.publish(&msg(10));
        assert_eq!(f.dropped(), vec![("fast", 1), ("stalled", 9)]);
    }
}
