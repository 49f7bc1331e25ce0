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
//!   `/odisi/strain`, and the shape from strain, `/clf/shape`) with writes that never make the
//!   estimator wait ([`crate::ros2`]). `infer` reads no gauge and only the servo's position, so
//!   `/gauge/force` and `/actuator/state` are `record`'s.
//!   `--mcap` also records the shape from each frame's strain (`/clf/shape`,
//!   [`clf_infer::shape`]); with `--sim-control` the summary gives the shape's tip error
//!   against the rig's true tip.
//! * **Live view** (`--live [ADDR]`, off by default, `--live` alone = 127.0.0.1:8765): the
//!   same messages (and `/sim/truth` on the virtual rig) over the Foxglove WebSocket protocol
//!   ([`crate::live_view`], crate `live`). Handing them over never blocks this loop; slow
//!   clients lose frames, counted in the summary.
//! * **End**: `--duration`, Ctrl-C or SIGTERM (exit 130), or stdout closed; the summary (frames
//!   seen, estimates, refused, dropped, rate-skipped, latency percentiles) goes to stderr.
//!
//! # Module map
//! - this file: the rig from `--config` and flags, the checks of the arguments, `run`;
//! - [`stream`]: the loop over the newest frames (stream check, motor input, cascade, stdout);
//! - [`sinks`]: where each estimate goes after stdout (shape from strain, live view, MCAP);
//! - [`motor`]: the read-only servo poll and the motor input of each frame;
//! - [`truth`]: the virtual rig's ground truth beside each frame;
//! - [`summary`]: the summary printed at the end.

mod motor;
mod sinks;
mod stream;
mod summary;
mod truth;

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Context, anyhow};

use crate::cli::InferArgs;
use crate::config::Config;
use crate::estimate::load_cascade;
use crate::{exit, rig};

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
    let summary = rt.block_on(stream::live(args, cfg, cascade, timing))?;
    eprint!("{}", summary.text());
    Ok(exit::code(if summary.end == End::Operator {
        exit::OPERATOR
    } else {
        exit::OK
    }))
}

pub(super) struct Timing {
    duration: Option<Duration>,
    min_period: Option<Duration>,
    connect_timeout: Duration,
    metadata_timeout: Duration,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum End {
    Duration,
    Operator,
    StdoutClosed,
    StreamEnded,
}
