//! Omega DFG55 force gauge (a Mark-10 Series 5; command language GCL2): codec, async driver and
//! simulated gauge.
//!
//! The gauge is both the obstacle and the ground truth for force in clf-rig: the protocol stops
//! the approach at 0.10 N and labels contact at 0.01 N, so a misread sign, unit or stale reading
//! corrupts every label. This crate is built so that each of those is either right by
//! construction or reported.
//!
//! # Layers
//! - [`codec`] (sans-IO): [`Command`] encoding and parsing, a [`LineDecoder`] that accepts CR,
//!   LF or CRLF and bounds line length, reading replies (`<value>[ <unit>]`, `*NN` error codes)
//!   parsed into newtons with a configured [`Polarity`], `LIST` parsing.
//! - [`units`]: the seven GCL2 units, converted exactly (the printed decimal times the exact
//!   decimal size of the unit, rounded once to `f64`).
//! - [`driver`]: [`Gauge::connect`] then [`Gauge::spawn`]; polls `?C`, stamps host time, and
//!   publishes every reading on a bounded channel, the newest on a `watch`, and a [`Health`]
//!   signal. Generic over the port (`AsyncRead + AsyncWrite + Unpin`).
//! - [`sim`]: a simulated gauge ([`Simulator`]) for the virtual rig, driven by a [`ForceSource`],
//!   with faults on demand through a [`SimHandle`]; `examples/dfg55_sim.rs` serves it on a pty.
//!
//! # Sign convention
//! `ForceReading::force_n` is positive when the manipulator pushes on the probe. The gauge's
//! factory setting prints compression positive and tension negative (`-18.78 lbF` is 18.78 lbF
//! of tension), and a probe pushed into the gauge is compression, so the default
//! [`Polarity`] passes the printed sign through. Two settings change that:
//! - [`GaugeSign`]: how the gauge's polarity menu is set: `CompressionPositive` (factory),
//!   `TensionPositive` (inverted), or `Omitted` (magnitudes only; every reading is then taken as
//!   a push, and a pull on the probe reads as a push: avoid it).
//! - [`PushLoads`]: how the gauge is mounted: `Compression` (the probe is pushed into the gauge),
//!   or `Tension` (a lever or hook turns a push into a pull on the shaft).
//!
//! The sign convention cannot be read from the gauge over GCL2 (the `LIST` token `POL` may be
//! it; unverified), so it must be configured to match the gauge menu and the mounting. Check it
//! once by pressing on the probe by hand: the driver's `force_n` must go positive.
//!
//! # Setting up a real DFG55
//! 1. **Link.** USB (a virtual COM port, `/dev/ttyACM*` or `/dev/ttyUSB*`) or RS-232 on the 15-pin
//!    connector (RX pin 3, TX pin 4, ground pin 1). Open it with [`open_serial`] at the gauge's
//!    baud rate, 8 data bits, no parity, 1 stop bit, no flow control. Series 5 gauges are used at
//!    **115 200 baud** by community drivers; the rate is a gauge menu setting: set the gauge and
//!    the driver to the same value (older Mark-10 code used 9 600).
//! 2. **Serial/USB menu.** Enable output on the port in use (RS-232 or USB), and set
//!    **Data Format**: "Numeric only" or with units both work. With units, every reply carries
//!    its unit and the driver converts it exactly and checks it; numeric-only replies are taken in
//!    the unit the driver selected on connect (`N`), which is only verified through `LIST`.
//!    Prefer **with units**: a unit changed on the front panel is then caught and still converted.
//!    Turn off any automatic/continuous output: unsolicited lines are counted as stale and make
//!    the driver resynchronise.
//! 3. **Polarity.** Leave the polarity menu at its factory setting (compression positive) and
//!    keep the default [`Polarity`], or set [`GaugeSign`] to match the menu. See above.
//! 4. **Capacity.** Set [`DriverConfig::capacity_n`] to the gauge's capacity (label: DFG55-2,
//!    -5, -10, ...; the default 10 N). Readings beyond `capacity_n × overload_factor` (1.5) are
//!    rejected as implausible (a misread unit or line noise) and counted.
//!
//! # What the driver does and checks on connect
//! 1. Writes a bare CR (ends any half-sent command) and discards input until quiet.
//! 2. Identity: `RM` (required; a gauge that does not answer fails with
//!    [`DriverError::NoReply`]; with [`DriverConfig::expected_model`] a different model fails
//!    with [`DriverError::WrongModel`]), then `RN`, `RV`, `RS` (a `*10` leaves the field empty).
//! 3. Settings: `N` (unit; [`DriverConfig::unit`]), then `FLTPn` / `FLTCn` if configured
//!    (averaging 2^n samples; `FLTP` filters the current reading that `?C` returns), then `Z`
//!    (zero and clear peaks) if [`DriverConfig::zero_on_connect`] (default on: connect with the
//!    probe free). Whether a real gauge acknowledges setting commands is not documented; the
//!    driver waits [`DriverConfig::ack_window`] for an optional line, treats `*NN` as
//!    [`DriverError::Rejected`] and anything else (or nothing) as accepted.
//! 4. `LIST` (if [`DriverConfig::verify_with_list`]): the unit must be the one set, and the
//!    filters the ones set, else [`DriverError::SettingNotApplied`]; a gauge without `LIST`
//!    (`*10`) skips this check with a warning.
//! 5. A first `?C`: it must parse; if it carries a unit, it must be the unit set, else
//!    [`DriverError::SettingNotApplied`]. Whether replies carry units is recorded in
//!    [`GaugeInfo::unit_in_reply`]. The display mode (`CUR`/`PT`/`PC`) is not changed: `?C`
//!    reads the current value in every mode.
//!
//! Any failure ends `connect` with a typed error; nothing is silently "fixed".
//!
//! # Polling, staleness and health
//! The driver sends `?C\r` at [`DriverConfig::poll`] (default: the next one as soon as a reply
//! arrives; at 115 200 baud that is about 960 polls/s with units) and waits
//! [`DriverConfig::reply_timeout`] (100 ms) for each reply. Host time is stamped when the reply's
//! bytes are read ([`ForceReading::host_time_ns`]) and when the request was written
//! ([`ForceReading::request_time_ns`]). A reading is published once the next request has been
//! written (or before the driver waits for anything else), so that waking its consumers does
//! not delay the next poll. How close the driver comes to
//! the wire limit against the simulated gauge, and where the rest of the time goes, is measured
//! by `benches/poll_rate.rs` (figures in its documentation).
//! Stale replies are never delivered as fresh readings: after a timeout, a framing error or a
//! garbled reply the driver discards input until it has been quiet for
//! [`DriverConfig::resync_quiet`], counting late replies as stale; lines beyond the one reply a
//! poll expects are dropped as stale too; on RS-232, [`DriverConfig::min_round_trip`] can drop
//! replies that arrive faster than the line allows.
//! [`Health`] (a `watch`) carries the host time of the last good reading, counters for every
//! defect, and a state that goes [`HealthState::Stale`] when the last good reading is older
//! than [`DriverConfig::max_age`] (1.5 poll periods at a fixed rate, so a silent gauge is
//! flagged within two periods; 20 ms when polling as fast as possible). A protocol runner should
//! treat anything but `Good` as "no force information" and stop the motor.
//!
//! # Unverified (keep configurable; settle on hardware)
//! The DFG55's capacity and resolution, its baud setting, whether setting commands are
//! acknowledged, the exact unit tokens other than `N` and `lbF`, the identity string formats, the
//! internal sampling rate (about 7 kHz is quoted for Series 5), and the achievable poll rate.

pub mod clock;
pub mod codec;
pub mod driver;
pub mod error;
pub mod sim;
pub mod units;

pub use clock::{Clock, SystemClock, TokioClock};
pub use codec::{Command, GaugeErrorCode, GaugeSign, LineDecoder, Polarity, PushLoads};
pub use driver::{
    BAUD_RATES, DriverConfig, ForceReading, Gauge, GaugeHandle, GaugeInfo, Health, HealthState,
    PollRate, open_serial,
};
pub use error::{CommandError, DriverError, FrameError, ReplyError};
pub use sim::{ForceSource, SimConfig, SimHandle, Simulator};
pub use units::{Decimal, Unit};
