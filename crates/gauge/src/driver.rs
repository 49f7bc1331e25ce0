//! Async DFG55 driver: connect (identity, units, filters, zero, settings check), then poll `?C`.
//!
//! The driver is generic over the port (`AsyncRead + AsyncWrite + Unpin`): a
//! `tokio_serial::SerialStream` for a real gauge ([`open_serial`]), a pty, or a
//! `tokio::io::duplex` pipe in tests. Time for timestamps comes from an injected [`Clock`];
//! timeouts use tokio's timer, so tests run with paused time.
//!
//! Outputs of a running driver ([`GaugeHandle`]):
//! - `readings`: a bounded channel with every reading, for the recorder. If it is full the reading
//!   is dropped and counted (`Health::dropped`); the poll loop never blocks on a slow consumer.
//! - `newest`: a `watch` with the newest reading, for the protocol runner.
//! - `health`: a `watch` with [`Health`]: time of the last good reading, its state, counters of
//!   every defect.

use std::sync::Arc;
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::{mpsc, oneshot, watch};
use tokio::time::Instant;
use tracing::{debug, warn};

use crate::clock::Clock;
use crate::codec::{
    Command, DEFAULT_MAX_LINE, GaugeErrorCode, IdentityField, LineDecoder, ListSettings,
    ParsedReading, Polarity, ReadingFormat, ReadingKind, parse_reading, parse_text,
};
use crate::error::{DriverError, FrameError, ReplyError};
use crate::units::Unit;

/// Longest wait for the line to go quiet before connect.
pub const CONNECT_QUIET_LIMIT: Duration = Duration::from_secs(1);

/// One reading of the gauge.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceReading {
    /// Host time when the reply line arrived, ns since the Unix epoch.
    pub host_time_ns: u64,
    /// Host time when the `?C` was written, ns since the Unix epoch.
    pub request_time_ns: u64,
    /// Poll number since the driver started (gaps show lost polls).
    pub seq: u64,
    /// Force, N, sign convention applied: positive = the manipulator pushes the probe.
    pub force_n: f64,
    /// The reply line as received, without terminator.
    pub raw: String,
    /// The unit of the reply (or the selected unit for numeric-only replies).
    pub unit: Unit,
}

impl ForceReading {
    /// Round trip from request to reply, ns.
    pub fn latency_ns(&self) -> u64 {
        self.host_time_ns.saturating_sub(self.request_time_ns)
    }
}

/// How often to poll.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PollRate {
    /// Send the next `?C` as soon as the previous reply arrives.
    AsFastAsPossible,
    /// A fixed rate, Hz. A late reply delays the next poll rather than bunching polls.
    Hz(f64),
}

/// Driver configuration. The defaults suit a DFG55 at 115 200 baud, compression positive, pushed
/// by the manipulator.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfig {
    /// Poll rate.
    pub poll: PollRate,
    /// How long to wait for each reply before counting a timeout and resynchronising.
    pub reply_timeout: Duration,
    /// Health goes `Stale` when the last good reading is older than this. `None`: 1.5 poll
    /// periods for a fixed rate (so a silent gauge is flagged within two periods even with the
    /// timer's 1 ms granularity and some reply jitter), 20 ms when polling as fast as possible.
    pub health_max_age: Option<Duration>,
    /// Unit to select on connect (`N`); `None` leaves the gauge's unit (replies are still
    /// converted to newtons).
    pub unit: Option<Unit>,
    /// Sign convention.
    pub polarity: Polarity,
    /// Gauge capacity, N (for the plausibility limit).
    pub capacity_n: f64,
    /// Readings beyond `capacity_n × overload_factor` are rejected as implausible.
    pub overload_factor: f64,
    /// `FLTPn` to set on connect (filter of the current reading, 2^n samples); `None` leaves it.
    pub filter_current: Option<u8>,
    /// `FLTCn` to set on connect (filter of the displayed reading); `None` leaves it.
    pub filter_displayed: Option<u8>,
    /// Send `Z` (zero and clear peaks) on connect.
    pub zero_on_connect: bool,
    /// Refuse a gauge whose `RM` reply does not start with this.
    pub expected_model: Option<String>,
    /// Read `LIST` after the settings and check that they took.
    pub verify_with_list: bool,
    /// A reply whose unit differs from the selected one is an error (else converted).
    pub strict_unit: bool,
    /// Wait per connect-time command.
    pub command_timeout: Duration,
    /// Wait for an optional acknowledgement after a setting command.
    pub ack_window: Duration,
    /// After a timeout or a defect, input must be quiet this long before polling resumes.
    pub resync_quiet: Duration,
    /// Replies arriving sooner than this after the request must have been in flight already and
    /// are dropped as stale. Set it from the line speed on an RS-232 link (e.g. the wire time of
    /// `?C\r` plus the shortest reply); leave it `None` on USB or a pty.
    pub min_round_trip: Option<Duration>,
    /// Health reports `Stuck` when the raw reply has not changed for this long.
    pub stuck_after: Option<Duration>,
    /// Bound on a received line.
    pub max_line: usize,
    /// Capacity of the lossless readings channel.
    pub readings_capacity: usize,
}

impl Default for DriverConfig {
    fn default() -> Self {
        Self {
            poll: PollRate::AsFastAsPossible,
            reply_timeout: Duration::from_millis(100),
            health_max_age: None,
            unit: Some(Unit::Newton),
            polarity: Polarity::default(),
            capacity_n: 10.0,
            overload_factor: 1.5,
            filter_current: None,
            filter_displayed: None,
            zero_on_connect: true,
            expected_model: None,
            verify_with_list: true,
            strict_unit: false,
            command_timeout: Duration::from_millis(300),
            ack_window: Duration::from_millis(50),
            resync_quiet: Duration::from_millis(20),
            min_round_trip: None,
            stuck_after: None,
            max_line: DEFAULT_MAX_LINE,
            readings_capacity: 4096,
        }
    }
}

impl DriverConfig {
    /// The age at which health goes stale.
    pub fn max_age(&self) -> Duration {
        self.health_max_age.unwrap_or(match self.poll {
            PollRate::Hz(hz) if hz > 0.0 => Duration::from_secs_f64(1.5 / hz),
            _ => Duration::from_millis(20),
        })
    }

    fn period(&self) -> Result<Option<Duration>, DriverError> {
        match self.poll {
            PollRate::AsFastAsPossible => Ok(None),
            PollRate::Hz(hz) if hz.is_finite() && hz > 0.0 && hz <= 100_000.0 => {
                Ok(Some(Duration::from_secs_f64(1.0 / hz)))
            }
            PollRate::Hz(hz) => Err(DriverError::Config(format!(
                "poll rate {hz} Hz is not in (0, 100000]"
            ))),
        }
    }

    fn reading_format(&self, unit: Unit) -> ReadingFormat {
        ReadingFormat {
            unit,
            strict_unit: self.strict_unit,
            polarity: self.polarity,
            limit_n: self.capacity_n * self.overload_factor,
        }
    }

    fn validate(&self) -> Result<(), DriverError> {
        self.period()?;
        if !(self.capacity_n.is_finite() && self.capacity_n > 0.0) {
            return Err(DriverError::Config(format!(
                "capacity {} N must be positive",
                self.capacity_n
            )));
        }
        if !(self.overload_factor.is_finite() && self.overload_factor >= 1.0) {
            return Err(DriverError::Config(format!(
                "overload factor {} must be at least 1",
                self.overload_factor
            )));
        }
        for f in [self.filter_current, self.filter_displayed]
            .into_iter()
            .flatten()
        {
            if f > crate::codec::MAX_FILTER {
                return Err(DriverError::Config(format!("filter {f} is above 10")));
            }
        }
        if self.reply_timeout.is_zero() || self.readings_capacity == 0 {
            return Err(DriverError::Config(
                "reply timeout and readings capacity must be non-zero".into(),
            ));
        }
        Ok(())
    }
}

/// Line speeds a Series 5 gauge's menu offers, bits per second. Inferred from the Mark-10
/// Series 5 family (the DFG55's own list is unverified): configurations outside it are refused.
pub const BAUD_RATES: [u32; 5] = [9_600, 19_200, 38_400, 57_600, 115_200];

/// Open a real gauge: 8N1, no flow control, at `baud` (115 200 by default on Series 5).
pub fn open_serial(path: &str, baud: u32) -> Result<tokio_serial::SerialStream, DriverError> {
    use tokio_serial::SerialPort;
    let builder = tokio_serial::new(path, baud)
        .data_bits(tokio_serial::DataBits::Eight)
        .parity(tokio_serial::Parity::None)
        .stop_bits(tokio_serial::StopBits::One)
        .flow_control(tokio_serial::FlowControl::None);
    let port = tokio_serial::SerialStream::open(&builder).map_err(|source| DriverError::Open {
        source,
        path: path.to_owned(),
    })?;
    // Stale bytes from before we opened would be read as replies.
    port.clear(tokio_serial::ClearBuffer::All)
        .map_err(|source| DriverError::Open {
            source,
            path: path.to_owned(),
        })?;
    Ok(port)
}

/// What the gauge said about itself on connect.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GaugeInfo {
    /// `RN` (None if the gauge answered `*10`).
    pub name: Option<String>,
    /// `RM`.
    pub model: String,
    /// `RV`.
    pub firmware: Option<String>,
    /// `RS`.
    pub serial: Option<String>,
    /// `LIST` after the settings (None if not read or not supported).
    pub settings: Option<ListSettings>,
    /// The unit replies are in.
    pub unit: Unit,
    /// Whether replies carry the unit (false: "Numeric only").
    pub unit_in_reply: bool,
    /// The first reading, taken during connect.
    pub first_reading: Option<ForceReading>,
}

/// State of the health signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HealthState {
    /// Connected, no reading yet.
    #[default]
    Starting,
    /// The last good reading is younger than the limit.
    Good,
    /// No good reading for longer than the limit (silence, garbage, timeouts).
    Stale,
    /// Readings arrive but the raw reply has not changed for `stuck_after`.
    Stuck,
    /// The driver stopped (port closed, error, stop requested).
    Stopped,
}

/// The health signal the protocol runner watches.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Health {
    /// State.
    pub state: HealthState,
    /// Host time of the last good reading, ns.
    pub last_good_ns: Option<u64>,
    /// Host time this value was published, ns.
    pub updated_ns: u64,
    /// The age limit in force.
    pub max_age: Duration,
    /// Good readings.
    pub readings: u64,
    /// Polls that got no reply in time.
    pub timeouts: u64,
    /// Replies dropped as stale (late or unsolicited lines).
    pub stale: u64,
    /// Lines that failed framing (too long, non-ASCII).
    pub frame_errors: u64,
    /// Lines that failed parsing (bad number, unknown unit, empty, too many tokens).
    pub parse_errors: u64,
    /// Error replies (`*NN`) to polls.
    pub gauge_errors: u64,
    /// Readings beyond the plausible range.
    pub out_of_range: u64,
    /// Bytes of partial lines discarded.
    pub partial_bytes: u64,
    /// Readings dropped because the readings channel was full.
    pub dropped: u64,
    /// Replies whose unit differed from the selected unit (converted).
    pub unit_changes: u64,
    /// Why the driver stopped, if it did.
    pub stop_reason: Option<String>,
}

impl Health {
    /// Age of the last good reading at host time `now_ns` (None before the first reading).
    pub fn age(&self, now_ns: u64) -> Option<Duration> {
        self.last_good_ns
            .map(|t| Duration::from_nanos(now_ns.saturating_sub(t)))
    }

    /// Whether a consumer should trust the newest reading at `now_ns`: state good and the reading
    /// younger than the limit.
    pub fn is_good_at(&self, now_ns: u64) -> bool {
        self.state == HealthState::Good && self.age(now_ns).is_some_and(|a| a <= self.max_age)
    }
}

enum Control {
    Command(
        Command,
        oneshot::Sender<Result<Option<String>, DriverError>>,
    ),
}

/// The handle to a running driver.
pub struct GaugeHandle {
    /// Every reading, in order (bounded; see the module docs).
    pub readings: mpsc::Receiver<ForceReading>,
    /// The newest reading.
    pub newest: watch::Receiver<Option<ForceReading>>,
    /// The health signal.
    pub health: watch::Receiver<Health>,
    /// What the gauge said on connect.
    pub info: GaugeInfo,
    control: mpsc::Sender<Control>,
    stop: watch::Sender<bool>,
    task: Option<tokio::task::JoinHandle<Result<Health, DriverError>>>,
}

impl Drop for GaugeHandle {
    fn drop(&mut self) {
        // Dropping the handle stops the poll loop (it sees the stop signal or the closed sender).
        let _ = self.stop.send(true);
    }
}

impl GaugeHandle {
    /// Send a command between polls (e.g. `Command::Zero`), returning the reply line if one came
    /// within the acknowledgement window (queries wait for the command timeout).
    pub async fn command(&self, command: Command) -> Result<Option<String>, DriverError> {
        let (tx, rx) = oneshot::channel();
        self.control
            .send(Control::Command(command, tx))
            .await
            .map_err(|_| DriverError::Stopped)?;
        rx.await.map_err(|_| DriverError::Stopped)?
    }

    /// Zero the gauge (tare and clear peaks).
    pub async fn zero(&self) -> Result<(), DriverError> {
        self.command(Command::Zero).await.map(|_| ())
    }

    /// Stop polling and wait for the task; returns the final health counters, or the error that
    /// ended the driver. Readings already delivered stay in `readings`. A second call returns
    /// [`DriverError::Stopped`].
    pub async fn stop(&mut self) -> Result<Health, DriverError> {
        let _ = self.stop.send(true);
        let task = self.task.take().ok_or(DriverError::Stopped)?;
        task.await.map_err(|_| DriverError::Stopped)?
    }

    /// Whether the task has ended.
    pub fn is_finished(&self) -> bool {
        self.task.as_ref().is_none_or(|t| t.is_finished())
    }
}

/// The driver, connected and ready to poll.
pub struct Gauge<P> {
    port: P,
    decoder: LineDecoder,
    config: DriverConfig,
    clock: Arc<dyn Clock>,
    info: GaugeInfo,
    buf: Vec<u8>,
}

enum Wait {
    Line(Result<String, FrameError>, u64),
    Timeout,
}

impl<P: AsyncRead + AsyncWrite + Unpin + Send + 'static> Gauge<P> {
    /// Connect: flush, identity (`RN RM RV RS`), unit, filters, zero, `LIST` check, first reading.
    pub async fn connect(
        port: P,
        config: DriverConfig,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, DriverError> {
        config.validate()?;
        let mut g = Gauge {
            port,
            decoder: LineDecoder::new(config.max_line),
            clock,
            info: GaugeInfo {
                unit: config.unit.unwrap_or(Unit::Newton),
                ..GaugeInfo::default()
            },
            config,
            buf: vec![0u8; 256],
        };
        // A bare CR ends any half-sent command in the gauge's buffer; whatever it answers is
        // drained with any other stale input.
        g.write(b"\r").await?;
        g.drain_before_connect().await?;

        g.info.model =
            g.identity(IdentityField::Model)
                .await?
                .ok_or_else(|| DriverError::BadReply {
                    command: "RM".into(),
                    source: ReplyError::Gauge {
                        code: GaugeErrorCode::IllegalCommand,
                    },
                })?;
        if let Some(expected) = &g.config.expected_model
            && !g.info.model.starts_with(expected.as_str())
        {
            return Err(DriverError::WrongModel {
                expected: expected.clone(),
                got: g.info.model.clone(),
            });
        }
        g.info.name = g.identity(IdentityField::Name).await?;
        g.info.firmware = g.identity(IdentityField::Firmware).await?;
        g.info.serial = g.identity(IdentityField::Serial).await?;

        let mut settings: Vec<Command> = Vec::new();
        if let Some(u) = g.config.unit {
            settings.push(Command::SetUnit(u));
        }
        if let Some(n) = g.config.filter_current {
            settings.push(Command::FilterCurrent(n));
        }
        if let Some(n) = g.config.filter_displayed {
            settings.push(Command::FilterDisplayed(n));
        }
        if g.config.zero_on_connect {
            settings.push(Command::Zero);
        }
        for c in settings {
            g.setting(&c).await?;
        }

        if g.config.verify_with_list {
            g.verify_list().await?;
        }

        let first = g.first_reading().await?;
        g.info.first_reading = Some(first);
        debug!(model = %g.info.model, unit = %g.info.unit, with_unit = g.info.unit_in_reply, "gauge connected");
        Ok(g)
    }

    /// What the gauge said on connect.
    pub fn info(&self) -> &GaugeInfo {
        &self.info
    }

    async fn send(&mut self, c: &Command) -> Result<(), DriverError> {
        let bytes = c.to_bytes();
        self.write(&bytes).await
    }

    async fn write(&mut self, bytes: &[u8]) -> Result<(), DriverError> {
        self.port.write_all(bytes).await.map_err(io_error)?;
        self.port.flush().await.map_err(io_error)
    }

    /// Read until a line or the deadline.
    async fn next_line(&mut self, deadline: Instant) -> Result<Wait, DriverError> {
        loop {
            if let Some(line) = self.decoder.next_line() {
                return Ok(Wait::Line(line, self.clock.now_ns()));
            }
            tokio::select! {
                r = self.port.read(&mut self.buf) => {
                    let n = read_len(r)?;
                    let t = self.clock.now_ns();
                    self.decoder.feed(self.buf.get(..n).unwrap_or_default());
                    if let Some(line) = self.decoder.next_line() {
                        return Ok(Wait::Line(line, t));
                    }
                }
                () = tokio::time::sleep_until(deadline) => return Ok(Wait::Timeout),
            }
        }
    }

    /// Discard input until quiet for the acknowledgement window, for at most
    /// [`CONNECT_QUIET_LIMIT`]; a gauge that keeps talking is an error.
    async fn drain_before_connect(&mut self) -> Result<(), DriverError> {
        let quiet = self.config.ack_window;
        let give_up = Instant::now() + CONNECT_QUIET_LIMIT;
        self.decoder.clear();
        let mut lines = 0usize;
        loop {
            tokio::select! {
                r = self.port.read(&mut self.buf) => {
                    let n = read_len(r)?;
                    self.decoder.feed(self.buf.get(..n).unwrap_or_default());
                    while self.decoder.next_line().is_some() {
                        lines += 1;
                    }
                }
                () = tokio::time::sleep(quiet) => break,
                () = tokio::time::sleep_until(give_up) => {
                    return Err(DriverError::Unsolicited { lines, waited: CONNECT_QUIET_LIMIT });
                }
            }
        }
        self.decoder.clear();
        if lines > 1 {
            // One line is the answer to the bare CR (`*10` on a real gauge); more were stale.
            debug!(lines, "discarded stale input before connect");
        }
        Ok(())
    }

    /// Query a text reply; `Ok(None)` if the gauge answers `*10` (field not supported).
    async fn query_text(&mut self, c: &Command) -> Result<Option<String>, DriverError> {
        self.send(c).await?;
        let deadline = Instant::now() + self.config.command_timeout;
        loop {
            match self.next_line(deadline).await? {
                Wait::Timeout => {
                    return Err(DriverError::NoReply {
                        command: c.to_string(),
                        timeout: self.config.command_timeout,
                    });
                }
                Wait::Line(Err(source), _) => {
                    return Err(DriverError::Frame {
                        command: c.to_string(),
                        source,
                    });
                }
                // A stray acknowledgement of an earlier command.
                Wait::Line(Ok(l), _) if l.trim().is_empty() => continue,
                Wait::Line(Ok(l), _) => {
                    return match parse_text(&l) {
                        Ok(t) => Ok(Some(t)),
                        Err(ReplyError::Gauge {
                            code: GaugeErrorCode::IllegalCommand,
                        }) => Ok(None),
                        Err(source) => Err(DriverError::BadReply {
                            command: c.to_string(),
                            source,
                        }),
                    };
                }
            }
        }
    }

    async fn identity(&mut self, f: IdentityField) -> Result<Option<String>, DriverError> {
        self.query_text(&Command::Identity(f)).await
    }

    /// Send a setting command and wait for an optional acknowledgement. An error code is a
    /// rejection; any other line (empty, `R`, `OK`) or none at all is accepted.
    async fn setting(&mut self, c: &Command) -> Result<Option<String>, DriverError> {
        self.send(c).await?;
        let deadline = Instant::now() + self.config.ack_window;
        match self.next_line(deadline).await? {
            Wait::Timeout => Ok(None),
            Wait::Line(Err(source), _) => Err(DriverError::Frame {
                command: c.to_string(),
                source,
            }),
            Wait::Line(Ok(l), _) => match GaugeErrorCode::parse(&l) {
                Some(code) => Err(DriverError::Rejected {
                    command: c.to_string(),
                    code,
                }),
                None => Ok(Some(l)),
            },
        }
    }

    async fn verify_list(&mut self) -> Result<(), DriverError> {
        let Some(text) = self.query_text(&Command::List).await? else {
            warn!("gauge does not support LIST; settings are checked from the first reply only");
            return Ok(());
        };
        let list = ListSettings::parse(&text).map_err(|source| DriverError::BadReply {
            command: "LIST".into(),
            source,
        })?;
        if let Some(wanted) = self.config.unit {
            match list.unit {
                Some(u) if u == wanted => {}
                got => {
                    return Err(DriverError::SettingNotApplied {
                        setting: "unit",
                        wanted: wanted.to_string(),
                        got: got.map_or_else(|| format!("absent in {text:?}"), |u| u.to_string()),
                    });
                }
            }
        } else if let Some(u) = list.unit {
            self.info.unit = u;
        }
        for (setting, wanted, got) in [
            (
                "current filter",
                self.config.filter_current,
                list.filter_current,
            ),
            (
                "displayed filter",
                self.config.filter_displayed,
                list.filter_displayed,
            ),
        ] {
            if let Some(w) = wanted
                && got != Some(w)
            {
                return Err(DriverError::SettingNotApplied {
                    setting,
                    wanted: w.to_string(),
                    got: got.map_or_else(|| "absent".to_owned(), |g| g.to_string()),
                });
            }
        }
        self.info.settings = Some(list);
        Ok(())
    }

    async fn first_reading(&mut self) -> Result<ForceReading, DriverError> {
        let c = Command::Read(ReadingKind::Current);
        let request_time_ns = self.clock.now_ns();
        self.send(&c).await?;
        let deadline = Instant::now() + self.config.command_timeout;
        let (line, t) = loop {
            match self.next_line(deadline).await? {
                Wait::Timeout => {
                    return Err(DriverError::NoReply {
                        command: c.to_string(),
                        timeout: self.config.command_timeout,
                    });
                }
                Wait::Line(Err(source), _) => {
                    return Err(DriverError::Frame {
                        command: c.to_string(),
                        source,
                    });
                }
                Wait::Line(Ok(l), _) if l.trim().is_empty() => continue,
                Wait::Line(Ok(l), t) => break (l, t),
            }
        };
        let format = self.config.reading_format(self.info.unit);
        let parsed = parse_reading(&line, &format).map_err(|source| DriverError::BadReply {
            command: c.to_string(),
            source,
        })?;
        if parsed.unit_in_reply
            && let Some(wanted) = self.config.unit
            && parsed.unit != wanted
        {
            return Err(DriverError::SettingNotApplied {
                setting: "unit",
                wanted: wanted.to_string(),
                got: parsed.unit.to_string(),
            });
        }
        self.info.unit_in_reply = parsed.unit_in_reply;
        if parsed.unit_in_reply {
            self.info.unit = parsed.unit;
        }
        Ok(reading(&parsed, line, t, request_time_ns, 0))
    }

    /// Start polling on a task; returns the handle with the outputs.
    pub fn spawn(self) -> GaugeHandle {
        let (readings_tx, readings) = mpsc::channel(self.config.readings_capacity);
        let (newest_tx, newest) = watch::channel(self.info.first_reading.clone());
        let max_age = self.config.max_age();
        let now = self.clock.now_ns();
        let first_ns = self.info.first_reading.as_ref().map(|r| r.host_time_ns);
        let (health_tx, health) = watch::channel(Health {
            state: if first_ns.is_some() {
                HealthState::Good
            } else {
                HealthState::Starting
            },
            last_good_ns: first_ns,
            updated_ns: now,
            max_age,
            ..Health::default()
        });
        let (control, control_rx) = mpsc::channel(8);
        let (stop, stop_rx) = watch::channel(false);
        let info = self.info.clone();
        let task = tokio::spawn(self.run(Outputs {
            readings: readings_tx,
            newest: newest_tx,
            health: health_tx,
            control: control_rx,
            stop: stop_rx,
        }));
        GaugeHandle {
            readings,
            newest,
            health,
            info,
            control,
            stop,
            task: Some(task),
        }
    }

    async fn run(mut self, mut out: Outputs) -> Result<Health, DriverError> {
        let result = self.poll_loop(&mut out).await;
        let reason = match &result {
            Ok(()) => "stop requested".to_owned(),
            Err(e) => e.to_string(),
        };
        let now = self.clock.now_ns();
        out.health.send_modify(|h| {
            h.state = HealthState::Stopped;
            h.updated_ns = now;
            h.stop_reason = Some(reason);
        });
        let final_health = out.health.borrow().clone();
        result.map(|()| final_health)
    }

    async fn poll_loop(&mut self, out: &mut Outputs) -> Result<(), DriverError> {
        let period = self.config.period()?;
        let max_age = self.config.max_age();
        let poll = Command::Read(ReadingKind::Current).to_bytes();
        let mut seq: u64 = 0;
        let mut next_poll = Instant::now();
        // Base of the stale deadline: the last good reading, or the end of a control command.
        let mut last_good = Instant::now();
        let mut last_raw: Option<(String, Instant)> = None;
        // A good reading is published once the next request is on its way (or before any wait),
        // so that the consumers' wake-ups are not added to the time between reply and request.
        let mut pending: Option<Publish> = None;
        loop {
            // Between polls: the stop signal, control commands, the health deadline, the tick.
            loop {
                if *out.stop.borrow() {
                    out.publish(pending.take());
                    return Ok(());
                }
                if let Ok(c) = out.control.try_recv() {
                    out.publish(pending.take());
                    self.control(c).await;
                    // The gauge was busy with the command: the age limit restarts after it.
                    last_good = last_good.max(Instant::now());
                    continue;
                }
                if Instant::now() >= next_poll {
                    break;
                }
                out.publish(pending.take());
                tokio::select! {
                    () = tokio::time::sleep_until(next_poll) => {}
                    () = tokio::time::sleep_until(last_good + max_age), if out.is_good() => {
                        self.mark_stale(out);
                    }
                    _ = out.stop.changed() => {}
                    m = out.control.recv() => match m {
                        Some(c) => {
                            self.control(c).await;
                            last_good = last_good.max(Instant::now());
                        }
                        // Every handle is gone: nobody can read the outputs.
                        None => return Ok(()),
                    },
                }
            }
            if let Some(p) = period {
                next_poll += p;
                // After a stall, do not fire a burst of polls to catch up.
                let now = Instant::now();
                if next_poll < now {
                    next_poll = now;
                }
            }
            seq += 1;
            let request_time_ns = self.clock.now_ns();
            let sent_at = Instant::now();
            let written = self.write(&poll).await;
            out.publish(pending.take());
            written?;
            let reply_deadline = sent_at + self.config.reply_timeout;

            // Wait for the reply, watching the health deadline and the stop signal.
            let outcome = loop {
                if let Some(line) = self.decoder.next_line() {
                    break Some((line, self.clock.now_ns()));
                }
                tokio::select! {
                    r = self.port.read(&mut self.buf) => {
                        let n = read_len(r)?;
                        let t = self.clock.now_ns();
                        self.decoder.feed(self.buf.get(..n).unwrap_or_default());
                        if let Some(line) = self.decoder.next_line() {
                            break Some((line, t));
                        }
                    }
                    () = tokio::time::sleep_until(reply_deadline) => break None,
                    () = tokio::time::sleep_until(last_good + max_age), if out.is_good() => {
                        self.mark_stale(out);
                    }
                    _ = out.stop.changed() => {
                        if *out.stop.borrow() {
                            return Ok(());
                        }
                    }
                }
            };
            let Some((line, t)) = outcome else {
                out.count(|h| h.timeouts += 1);
                self.resync(out, last_good).await?;
                continue;
            };
            let line = match line {
                Ok(l) => l,
                Err(e) => {
                    debug!(error = %e, "bad line from gauge");
                    out.count(|h| h.frame_errors += 1);
                    self.resync(out, last_good).await?;
                    continue;
                }
            };
            if let Some(min) = self.config.min_round_trip
                && sent_at.elapsed() < min
            {
                out.count(|h| h.stale += 1);
                self.resync(out, last_good).await?;
                continue;
            }
            let format = self.config.reading_format(self.info.unit);
            match parse_reading(&line, &format) {
                Ok(parsed) => {
                    // Lines beyond the one reply mean the stream is out of step.
                    let mut extra = 0u64;
                    while self.decoder.next_line().is_some() {
                        extra += 1;
                    }
                    if extra > 0 {
                        out.count(|h| h.stale += extra);
                        self.resync(out, last_good).await?;
                        continue;
                    }
                    let unit_changed = parsed.unit_in_reply && parsed.unit != self.info.unit;
                    let r = reading(&parsed, line, t, request_time_ns, seq);
                    last_good = Instant::now();
                    let stuck = match &mut last_raw {
                        Some((raw, since)) if *raw == r.raw => self
                            .config
                            .stuck_after
                            .is_some_and(|limit| since.elapsed() >= limit),
                        _ => {
                            last_raw = Some((r.raw.clone(), last_good));
                            false
                        }
                    };
                    pending = Some(Publish {
                        reading: r,
                        stuck,
                        unit_changed,
                    });
                }
                Err(e) => {
                    debug!(error = %e, line = %line, "unusable reply");
                    match e {
                        ReplyError::Gauge { .. } => out.count(|h| h.gauge_errors += 1),
                        ReplyError::OutOfRange { .. } => out.count(|h| h.out_of_range += 1),
                        _ => out.count(|h| h.parse_errors += 1),
                    }
                    // A well-formed but unusable reply still answered this poll; anything else may
                    // have been part of a longer burst.
                    if !matches!(e, ReplyError::Gauge { .. } | ReplyError::OutOfRange { .. }) {
                        self.resync(out, last_good).await?;
                    }
                }
            }
        }
    }

    async fn control(&mut self, c: Control) {
        let Control::Command(c, reply) = c;
        let r = if c.is_query() {
            self.query_text(&c).await
        } else {
            self.setting(&c).await
        };
        // The caller may have given up waiting; nothing to do then.
        let _ = reply.send(r);
    }

    fn mark_stale(&self, out: &Outputs) {
        let now = self.clock.now_ns();
        out.health.send_modify(|h| {
            h.state = HealthState::Stale;
            h.updated_ns = now;
        });
    }

    /// After a timeout or a defect: drop the partial line and wait until input is quiet, counting
    /// late replies as stale. Health keeps being watched.
    async fn resync(&mut self, out: &mut Outputs, last_good: Instant) -> Result<(), DriverError> {
        let (lines, partial) = self.decoder.clear();
        let mut stale = lines as u64;
        let max_age = self.config.max_age();
        loop {
            tokio::select! {
                r = self.port.read(&mut self.buf) => {
                    let n = read_len(r)?;
                    self.decoder.feed(self.buf.get(..n).unwrap_or_default());
                    while self.decoder.next_line().is_some() {
                        stale += 1;
                    }
                }
                () = tokio::time::sleep(self.config.resync_quiet) => break,
                () = tokio::time::sleep_until(last_good + max_age), if out.is_good() => {
                    self.mark_stale(out);
                }
                _ = out.stop.changed() => {
                    if *out.stop.borrow() { break; }
                }
            }
        }
        let (more, partial2) = self.decoder.clear();
        stale += more as u64;
        let partial = (partial + partial2) as u64;
        out.count(|h| {
            h.stale += stale;
            h.partial_bytes += partial;
        });
        Ok(())
    }
}

struct Outputs {
    readings: mpsc::Sender<ForceReading>,
    newest: watch::Sender<Option<ForceReading>>,
    health: watch::Sender<Health>,
    control: mpsc::Receiver<Control>,
    stop: watch::Receiver<bool>,
}

/// A good reading waiting to be published, with what the health signal learns from it.
struct Publish {
    reading: ForceReading,
    stuck: bool,
    unit_changed: bool,
}

impl Outputs {
    fn count(&self, f: impl FnOnce(&mut Health)) {
        self.health.send_modify(f);
    }

    /// Send a reading to the channel and the `newest` watch, and update the health signal.
    fn publish(&self, p: Option<Publish>) {
        let Some(Publish {
            reading,
            stuck,
            unit_changed,
        }) = p
        else {
            return;
        };
        let dropped = self.readings.try_send(reading.clone()).is_err();
        let host = reading.host_time_ns;
        self.newest.send_replace(Some(reading));
        self.health.send_modify(|h| {
            h.readings += 1;
            h.last_good_ns = Some(host);
            h.updated_ns = host;
            h.state = if stuck {
                HealthState::Stuck
            } else {
                HealthState::Good
            };
            if dropped {
                h.dropped += 1;
            }
            if unit_changed {
                h.unit_changes += 1;
            }
        });
    }

    fn is_good(&self) -> bool {
        matches!(
            self.health.borrow().state,
            HealthState::Good | HealthState::Stuck | HealthState::Starting
        )
    }
}

fn read_len(r: std::io::Result<usize>) -> Result<usize, DriverError> {
    match r {
        Ok(0) => Err(DriverError::Closed),
        Ok(n) => Ok(n),
        Err(e) => Err(io_error(e)),
    }
}

/// End of the stream in any of its spellings (a pty whose other side closed reports EIO, a
/// closed pipe `BrokenPipe`) is [`DriverError::Closed`].
fn io_error(e: std::io::Error) -> DriverError {
    use std::io::ErrorKind;
    if e.raw_os_error() == Some(5)
        || matches!(
            e.kind(),
            ErrorKind::BrokenPipe | ErrorKind::UnexpectedEof | ErrorKind::ConnectionReset
        )
    {
        DriverError::Closed
    } else {
        DriverError::Io(e)
    }
}

fn reading(
    parsed: &ParsedReading,
    raw: String,
    host_time_ns: u64,
    request_time_ns: u64,
    seq: u64,
) -> ForceReading {
    ForceReading {
        host_time_ns,
        request_time_ns,
        seq,
        force_n: parsed.force_n,
        raw,
        unit: parsed.unit,
    }
}
