//! `clf-rig infer`: live contact estimates from the ODiSI stream.
//!
//! * **The rig**: `--config rig.toml` (the file `record` and `sim` read; without it the built-in
//!   configuration) gives the interrogator's address, channel, CRC mode and connect timeout and
//!   the servo's id, baud, lead and direction; `--odisi`, `--channel`, `--baud`, `--id`,
//!   `--lead`, `--reverse` and `--connect-timeout` override single values, within the same
//!   bounds ([`rig_config`]).
//! * **Strain**: an OMSP client on `--odisi HOST:PORT`, newest-only (one `watch` per channel):
//!   the cascade always runs on the newest frame; frames the interrogator sent while the cascade
//!   was busy are not queued but counted (`dropped`, from sequence-number gaps).
//! * **Stream check**: the first frame's gauge count, and the gauge pitch of the channel in the
//!   interrogator's metadata, are checked against the bundle (`Cascade::check_stream`) before
//!   any estimate; a mismatch ends the run with exit 2 and says what differs. Frames that arrive
//!   while the metadata is awaited (up to `--metadata-timeout`, the ODiSI repeats it every few
//!   seconds) are skipped and counted; without metadata by then the pitch stays unchecked and a
//!   warning says so. Later metadata is checked again (a mismatch then ends the run), and a
//!   frame whose gauge count differs from the checked one is refused and counted.
//! * **Motor position**, read-only: with `--motor PATH` a poll task reads Present Position
//!   (the 10-byte read of 126..135) at `--motor-poll-hz`; the driver is never brought up, no
//!   goal is written and torque is never enabled. Ticks become mm on the configured screw
//!   (`motor.lead_mm_per_rev`, `motor.direction`) from `--home-ticks T` (the servo's Present Position at the rig's home) or
//!   `--home-here` (the present position is 0 mm). On exit the handle is closed through the
//!   driver's `shutdown`, whose one write is Torque Enable = 0 (its safe state). Each frame
//!   takes the newest reading: `measured` when it is at most two poll periods old, otherwise
//!   `last_known` with its age (used up to 100 ms, then `stale`: regressor skipped).
//!   **Without a motor**: `--motor-mm MM` states a fixed position (estimates flagged
//!   `assumed`); with neither, the classifier still runs on every frame and each line carries
//!   the contact probability and contact only, flagged `motor: "missing"` and
//!   `regressor_skipped: true` when the classifier said contact. No estimate ever uses an
//!   invented position.
//! * **Virtual rig** (`--sim-control HOST:PORT`, the `control` endpoint `clf-rig sim` prints):
//!   infer reads the rig's ground-truth stream (`{"truth":{...}}` lines, see
//!   [`crate::sim_control`]) and keeps the last few seconds of it. For each frame it takes the
//!   truth sample nearest at or before the frame's host time and (a) adds it to the JSON line as
//!   `truth: {contact, location_mm, force_n, age_ms}` (`force_n` is the force along the gauge
//!   axis, `location_mm` the true contact point; `null` when there is no contact), and (b) feeds
//!   it with the estimate to clf-infer's `ReplayAccumulator`, so the summary adds detection
//!   precision/recall and force and location MAE against the truth. Frames with no truth sample
//!   at or before them (the stream starts, or the rig stopped polling its gauge, which is what
//!   produces truth samples) carry `truth: null` and are counted, not scored. When neither
//!   `--motor` nor `--motor-mm` is given, the tendon position is the truth sample's
//!   `travel_mm`: the servo's pty can be held by one process only (e.g. `clf-rig record`
//!   driving the protocol), so this is how infer follows the motor on the virtual rig. It is
//!   not a reading this process took from the servo, so it enters the cascade as a
//!   `last_known` position whose age is the frame time minus the truth sample's time (flagged
//!   `motor: "last_known"`, and `stale`, regressor skipped, beyond clf-infer's 100 ms limit),
//!   never as `measured`.
//! * **Output**: one JSON line per estimate on stdout (`clf_infer::EstimateLine`), flushed per
//!   line; `--mcap OUT.mcap` also records each strain frame used (`/odisi/strain`) and each
//!   estimate with its force distribution (`/clf/estimate`); `--ros2` publishes each estimate on
//!   the ROS 2 graph (`/clf/estimate`, and with `--ros2-streams` the strain frames used,
//!   `/odisi/strain`) through a queue that never makes the estimator wait ([`crate::ros2`]).
//!   `--mcap` also records the shape from each frame's strain (`/clf/shape`,
//!   [`clf_infer::shape`]); with `--sim-control` the summary gives the shape's tip error
//!   against the rig's true tip.
//! * **Live view** (`--live [ADDR]`, off by default, `--live` alone = 127.0.0.1:8765): the
//!   same messages (and `/sim/truth` on the virtual rig) over the Foxglove WebSocket protocol
//!   ([`crate::live_view`], crate `live`). Handing them over never blocks this loop; slow
//!   clients lose frames, counted in the summary.
//! * **End**: `--duration`, Ctrl-C or SIGTERM (exit 130), or stdout closed; the summary (frames
//!   seen, estimates, refused, dropped, rate-skipped, latency percentiles) goes to stderr.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use actuator::driver::Xm430;
use anyhow::{Context, anyhow, bail};
use clf_infer::metrics::LatencySummary;
use clf_infer::{
    Cascade, EstimateLine, MotorInput, MotorStatus, ReplayAccumulator, ReplayMetrics, Truth,
};
use odisi::{Client, Metadata, Received};
use recording::{RecordingInfo, RecordingWriter, WriterOptions};
use serde::Serialize;
use tokio::sync::watch;

use crate::cli::InferArgs;
use crate::config::Config;
use crate::estimate::load_cascade;
use crate::signals::OperatorSignals;
use crate::sim_control::{self, TruthLine};
use crate::{exit, messages, rig, writer};

/// The rig `infer` runs against: the configuration (`--config`, or the built-in one) with the
/// flags applied, checked as a whole.
pub fn rig_config(args: &InferArgs) -> anyhow::Result<Config> {
    rig::apply(rig::load(args.config.as_deref())?, |c| {
        if let Some(a) = &args.odisi {
            c.odisi.address = if a.contains(':') {
                a.clone()
            } else {
                format!("{a}:50000")
            };
        }
        if let Some(ch) = args.channel {
            c.odisi.channel = ch;
        }
        if let Some(b) = args.baud {
            c.motor.baud = b;
        }
        if let Some(i) = args.id {
            c.motor.id = i;
        }
        if let Some(l) = args.lead {
            c.motor.lead_mm_per_rev = l;
        }
        if args.reverse {
            c.motor.direction = actuator::units::Direction::Reversed;
        }
        if let Some(t) = args.connect_timeout {
            c.odisi.connect_timeout_s = t;
        }
        // infer never drives the servo: the port it reads is `--motor`, and the hardware
        // checks for the ports `record` needs do not apply.
        c.rig.kind = crate::config::RigKind::Virtual;
    })
}

fn seconds(name: &str, v: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v).map_err(|_| {
        exit::usage(anyhow!(
            "{name} must be a non-negative number of seconds, got {v}"
        ))
    })
}

fn positive(name: &str, v: f64) -> anyhow::Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(exit::usage(anyhow!(
            "{name} must be a positive number, got {v}"
        )))
    }
}

pub fn run(args: InferArgs) -> anyhow::Result<ExitCode> {
    let cfg = rig_config(&args)?;
    if args.motor.is_some() && args.home_ticks.is_none() && !args.home_here {
        return Err(exit::usage(anyhow!(
            "--motor needs the home position: --home-ticks TICKS (Present Position at 0 mm) or --home-here"
        )));
    }
    if let Some(mm) = args.motor_mm
        && !mm.is_finite()
    {
        return Err(exit::usage(anyhow!("--motor-mm must be finite, got {mm}")));
    }
    let duration = args
        .duration
        .map(|d| seconds("--duration", d))
        .transpose()?;
    let min_period = args
        .rate
        .map(|r| positive("--rate", r).map(|r| Duration::from_secs_f64(1.0 / r)))
        .transpose()?;
    let connect_timeout = Duration::from_secs_f64(cfg.odisi.connect_timeout_s);
    let metadata_timeout = seconds("--metadata-timeout", args.metadata_timeout)?;
    positive("--motor-poll-hz", args.motor_poll_hz)?;

    let cascade = load_cascade(&args.model)?;
    tracing::info!(
        "model {} ({}): {} gauges from gauge {}, pitch {} mm",
        args.model.display(),
        cascade.manifest().name,
        cascade.manifest().preprocessing.gauge_count,
        cascade.manifest().preprocessing.first_gauge,
        cascade.manifest().preprocessing.gauge_pitch_mm
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let timing = Timing {
        duration,
        min_period,
        connect_timeout,
        metadata_timeout,
    };
    let summary = rt.block_on(live(args, cfg, cascade, timing))?;
    eprint!("{}", summary.text());
    Ok(exit::code(if summary.end == End::Operator {
        exit::OPERATOR
    } else {
        exit::OK
    }))
}

struct Timing {
    duration: Option<Duration>,
    min_period: Option<Duration>,
    connect_timeout: Duration,
    metadata_timeout: Duration,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum End {
    Duration,
    Operator,
    StdoutClosed,
    StreamEnded,
}

/// What the run did, printed on stderr at the end.
#[derive(Debug)]
struct Summary {
    end: End,
    elapsed: Duration,
    frames_seen: u64,
    estimates: u64,
    refused: u64,
    dropped: u64,
    rate_skipped: u64,
    awaiting_check: u64,
    contact: u64,
    motor: BTreeMap<&'static str, u64>,
    latencies_ns: Vec<u64>,
    motor_read_errors: u64,
    mcap: Option<(PathBuf, u64)>,
    client: odisi::ClientStats,
    /// The channel read (frames on others are shown as a defect).
    channel: u8,
    truth: Option<TruthStats>,
    /// The ROS 2 publisher's lines (`--ros2`).
    ros2: Option<String>,
    /// Shape from strain: frames reconstructed, refusals, and the tip error against the
    /// virtual rig's true tip, mm.
    shapes: u64,
    shape_errors: u64,
    tip_errors_mm: Vec<f64>,
    live: Option<String>,
}

/// Truth-based scores of a run with `--sim-control`.
#[derive(Debug)]
struct TruthStats {
    metrics: ReplayMetrics,
    /// Estimates with no truth sample at or before their frame.
    without_truth: u64,
    /// Truth lines received, and lines that did not parse.
    received: u64,
    unparsed: u64,
    /// Ages of the truth samples used (frame time minus truth time), ns.
    ages_ns: Vec<u64>,
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.3}{unit}"))
}

impl TruthStats {
    fn text(&self) -> String {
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

/// The rig's recent truth samples, oldest first, from the control-channel client.
struct TruthFeed {
    client: sim_control::Client,
    lines: std::collections::VecDeque<TruthLine>,
}

/// Truth samples kept: about 4 s of the rig's ~1 kHz stream.
const TRUTH_KEEP: usize = 4096;

async fn open_truth(addr: &str, token: &str, timeout: Duration) -> anyhow::Result<TruthFeed> {
    let client = sim_control::Client::open(addr, token, timeout).await?;
    tracing::info!("virtual rig control channel {addr}: reading its ground truth");
    Ok(TruthFeed {
        client,
        lines: std::collections::VecDeque::with_capacity(TRUTH_KEEP),
    })
}

/// The truth that goes with one frame, as it appears in the JSON line.
#[derive(Debug, Clone, Serialize)]
struct FrameTruth {
    contact: bool,
    location_mm: Option<f64>,
    force_n: Option<f64>,
    /// Frame host time minus the truth sample's host time, ms.
    age_ms: f64,
    #[serde(skip)]
    travel_mm: Option<f64>,
    #[serde(skip)]
    age_ns: u64,
    #[serde(skip)]
    tip_mm: Option<(f64, f64)>,
}

impl TruthFeed {
    /// Take what the client received, keeping the ring sorted by time (the rig's samples come
    /// in order) and at most [`TRUTH_KEEP`] long.
    fn drain(&mut self) {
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

    fn at(&mut self, frame_ns: u64) -> Option<FrameTruth> {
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

    fn counts(&self) -> (u64, u64, Option<String>) {
        let c = &self.client.counts;
        (
            c.truth.load(std::sync::atomic::Ordering::Relaxed),
            c.unparsed.load(std::sync::atomic::Ordering::Relaxed),
            c.ended(),
        )
    }

    fn close(self) {
        drop(self.client);
    }
}

/// A JSON line with the rig's truth beside the estimate.
#[derive(Serialize)]
struct LineWithTruth<'a> {
    #[serde(flatten)]
    line: &'a EstimateLine,
    truth: Option<&'a FrameTruth>,
}

impl Summary {
    fn text(&self) -> String {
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
            s.push_str(&shape_text(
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

/// The newest motor reading: host time ns, tendon mm.
type MotorReading = Option<(u64, f64)>;

struct Motor {
    driver: Arc<Xm430>,
    readings: watch::Receiver<MotorReading>,
    errors: watch::Receiver<u64>,
    task: tokio::task::JoinHandle<()>,
    poll_period_ns: u64,
}

async fn open_motor(args: &InferArgs, cfg: &Config, path: &str) -> anyhow::Result<Motor> {
    let screw = rig::screw(cfg);
    let driver = rig::open_motor_read_only(cfg, path).await?;
    let home = match args.home_ticks {
        Some(t) => t,
        None => i64::from(
            driver
                .poll()
                .await
                .context("reading the home position")?
                .ticks,
        ),
    };
    tracing::info!(
        "servo {path}: home at {home} ticks, {} mm/rev, {:?}",
        screw.lead_mm_per_rev,
        screw.direction
    );
    let driver = Arc::new(driver);
    let (tx, readings) = watch::channel(None);
    let (err_tx, errors) = watch::channel(0u64);
    let period = Duration::from_secs_f64(1.0 / args.motor_poll_hz);
    let poller = driver.clone();
    let task = tokio::spawn(async move {
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut failed = 0u64;
        loop {
            tick.tick().await;
            match poller.poll().await {
                Ok(s) => {
                    let mm = screw.ticks_to_mm(i64::from(s.ticks) - home);
                    let _ = tx.send(Some((s.host_time_ns, mm)));
                }
                Err(e) => {
                    failed += 1;
                    let _ = err_tx.send(failed);
                    if failed <= 5 || failed.is_power_of_two() {
                        tracing::warn!("motor read {failed} failed: {e}");
                    }
                }
            }
        }
    });
    Ok(Motor {
        driver,
        readings,
        errors,
        task,
        poll_period_ns: u64::try_from(period.as_nanos()).unwrap_or(u64::MAX),
    })
}

impl Motor {
    fn input(&self, now_ns: u64) -> MotorInput {
        match *self.readings.borrow() {
            None => MotorInput::Missing,
            Some((t, mm)) => {
                let age_ns = now_ns.saturating_sub(t);
                if age_ns <= 2 * self.poll_period_ns {
                    MotorInput::Measured(mm)
                } else {
                    MotorInput::LastKnown {
                        position_mm: mm,
                        age_ns,
                    }
                }
            }
        }
    }

    async fn close(self) -> u64 {
        self.task.abort();
        let _ = self.task.await;
        let errors = *self.errors.borrow();
        match Arc::try_unwrap(self.driver) {
            Ok(d) => {
                if let Err(e) = d.shutdown().await {
                    tracing::warn!("closing the servo: {e}");
                }
            }
            Err(_) => tracing::warn!("servo handle still shared at exit; closed on drop"),
        }
        errors
    }
}

fn status_name(s: MotorStatus) -> &'static str {
    match s {
        MotorStatus::Measured => "measured",
        MotorStatus::LastKnown => "last_known",
        MotorStatus::Assumed => "assumed",
        MotorStatus::Stale => "stale",
        MotorStatus::Missing => "missing",
    }
}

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

async fn live(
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
    let ros2 = crate::ros2::start(&args.ros2)?;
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
            let mut s = empty_summary(end, started, &client, channel);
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

    let mut s = Summary {
        end: End::Duration,
        elapsed: Duration::ZERO,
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
        client: odisi::ClientStats::default(),
        channel,
        truth: None,
        ros2: None,
        shapes: 0,
        shape_errors: 0,
        tip_errors_mm: Vec::new(),
        live: None,
    };
    let mut live_topics = vec![
        recording::Topic::Strain,
        recording::Topic::ContactEstimate,
        recording::Topic::Shape,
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
    let mut md_logged: Option<Arc<Metadata>> = None;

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
        // The ROS 2 sink first: it only queues, and a controller waits for it.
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
        let now = odisi::system_now_ns();
        let strain_msg = (writer.is_some() || live_server.is_some())
            .then(|| messages::strain_frame(&frame, last_md.as_deref()));
        let contact_at = est
            .contact
            .then(|| est.refined_location_mm.or(est.location_mm))
            .flatten();
        let shape = want_shape.then(|| {
            // Gauge positions from the metadata when the frame has them (a pitch), else the
            // defaults of the shape parameters.
            let (pitch, first) = messages::gauge_layout(last_md.as_deref(), m.channel);
            crate::live_view::shape_params(first.filter(|_| pitch.is_some()), pitch)
                .reconstruct(&m.data, contact_at)
        });
        match &shape {
            Some(Ok(sh)) => {
                s.shapes += 1;
                if let Some((tx, ty)) = frame_truth.as_ref().and_then(|t| t.tip_mm) {
                    let (x, y) = sh.tip();
                    s.tip_errors_mm.push((x - tx).hypot(y - ty));
                }
            }
            Some(Err(e)) => {
                s.shape_errors += 1;
                if s.shape_errors <= 3 {
                    tracing::warn!("frame {}: no shape: {e}", m.sequence);
                }
            }
            None => {}
        }
        let shape_msg = match &shape {
            Some(Ok(sh)) => Some(crate::live_view::shape_message(
                sh,
                now,
                frame.host_time_ns,
                m.sequence,
                contact_at.map(|c| (c, est.force_n.unwrap_or(f64::NAN))),
            )),
            _ => None,
        };
        if let Some(l) = &live_server {
            if let Some(sm) = &shape_msg {
                l.offer(recording::AnyMessage::Shape(sm.clone()));
            }
            if let Some(t) = &frame_truth {
                l.offer(recording::AnyMessage::ContactTruth(
                    recording::ContactTruth {
                        host_time_ns: frame.host_time_ns.saturating_sub(t.age_ns),
                        contact: t.contact,
                        location_mm: t.location_mm.unwrap_or(f64::NAN),
                        force_n: t.force_n.unwrap_or(f64::NAN),
                    },
                ));
            }
            if let Some(sm) = &strain_msg {
                l.offer(recording::AnyMessage::Strain(sm.clone()));
            }
            l.offer(recording::AnyMessage::ContactEstimate(messages::estimate(
                frame.host_time_ns,
                now,
                &est,
            )));
        }
        // Queued for the writer thread: encoding and compression happen there, not here.
        if let Some((w, _, _)) = writer.as_ref() {
            if let Some(md) = &last_md
                && !md_logged.as_ref().is_some_and(|l| Arc::ptr_eq(l, md))
            {
                w.odisi_metadata(now, &md.raw_json);
                md_logged = Some(md.clone());
            }
            if let Some(sm) = strain_msg {
                w.send(sm);
            }
            w.send(messages::estimate(frame.host_time_ns, made_ns, &est));
            if let Some(sm) = shape_msg {
                w.send(recording::AnyMessage::Shape(sm));
            }
            w.poll(now);
        }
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
    if let Some(l) = live_server {
        s.live = Some(crate::live_view::summary(l).0);
    }
    if let Some((handle, thread, path)) = writer {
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

fn empty_summary(end: End, started: Instant, client: &Client, channel: u8) -> Summary {
    Summary {
        end,
        elapsed: started.elapsed(),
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
        client: client.stats(),
        channel,
        truth: None,
        ros2: None,
        shapes: 0,
        shape_errors: 0,
        tip_errors_mm: Vec::new(),
        live: None,
    }
}

/// The shape-from-strain line of the summary.
fn shape_text(shapes: u64, errors: u64, tip_errors_mm: &[f64]) -> String {
    let mut e = tip_errors_mm.to_vec();
    e.sort_unstable_by(f64::total_cmp);
    let q = |p: f64| clf_infer::metrics::percentile_sorted(&e, p);
    #[allow(clippy::cast_precision_loss)]
    let mean = (!e.is_empty()).then(|| e.iter().sum::<f64>() / e.len() as f64);
    let mut s = format!("  shape from strain: {shapes} shapes ({errors} refused)");
    if e.is_empty() {
        s.push_str("; tip error: no true tip to compare with\n");
    } else {
        s.push_str(&format!(
            "; tip error against the rig's true tip mm: mean {}, p50 {}, p95 {}, max {} ({} frames)\n",
            opt(mean, ""),
            opt(q(50.0), ""),
            opt(q(95.0), ""),
            opt(q(100.0), ""),
            e.len()
        ));
    }
    s
}

/// The truth of one frame as clf-infer scores it (location NaN without contact, force 0 when
/// the rig has none).
fn score_truth(t: &FrameTruth) -> Truth {
    Truth {
        contact: t.contact,
        force_n: t.force_n.unwrap_or(0.0),
        location_mm: t.location_mm.unwrap_or(f64::NAN),
    }
}
