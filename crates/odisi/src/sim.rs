//! Simulated interrogator: an OMSP server that streams like an ODiSI.
//!
//! On accept it sends the acknowledgement (a metadata message with no sensors), then metadata
//! every [`SimConfig::metadata_period`] with `system status`, and, while measuring, one
//! measurement message per channel at [`SimConfig::rate_hz`] from a [`StrainSource`]. Each
//! message goes out in one `write` with `TCP_NODELAY`, so it starts a TCP segment (best
//! effort, as on the device). One client is served at a time; the sequence number keeps
//! counting while no client is connected (the device does not resend what a client missed).
//! Faults are injected through the cloneable [`SimHandle`].

use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{Notify, watch};
use tokio::task::JoinHandle;
use tokio::time::{Instant, MissedTickBehavior};

use crate::checksum::CrcMode;
use crate::decoder::SequenceScope;
use crate::error::Error;
use crate::message::{
    DeviceTime, Measurement, Metadata, Segment, Sensor, SystemStatus, Tare, finish_frame,
    measurement_json, metadata_json, tare_json,
};

/// One simulated sensor (channel): a single segment of `gauge_count` gauges.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorSpec {
    /// Channel 1..=8.
    pub channel: u8,
    /// Sensor (and segment) name.
    pub name: String,
    /// Gauges streamed per measurement.
    pub gauge_count: usize,
    /// Gauge pitch, mm.
    pub pitch_mm: f64,
    /// Location of the first gauge along the sensor, mm.
    pub first_location_mm: f64,
}

/// The sensor layout a [`StrainSource`] streams; it becomes the metadata's `sensors`.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorLayout {
    /// One entry per active channel.
    pub sensors: Vec<SensorSpec>,
}

impl SensorLayout {
    /// The robot's default: one channel, 263 gauges at 0.65 mm from 0 mm.
    pub fn robot() -> Self {
        Self::robot_with_extra(0)
    }

    /// The robot's layout with `extra` more gauges beyond the tip (the fiber runs past it).
    pub fn robot_with_extra(extra: usize) -> Self {
        SensorLayout {
            sensors: vec![SensorSpec {
                channel: 1,
                name: "robot".into(),
                gauge_count: 263 + extra,
                pitch_mm: 0.65,
                first_location_mm: 0.0,
            }],
        }
    }

    /// `channels` channels (1..) of `gauges` gauges each at `pitch_mm`.
    pub fn uniform(channels: u8, gauges: usize, pitch_mm: f64) -> Self {
        SensorLayout {
            sensors: (1..=channels)
                .map(|c| SensorSpec {
                    channel: c,
                    name: format!("sensor {c}"),
                    gauge_count: gauges,
                    pitch_mm,
                    first_location_mm: 0.0,
                })
                .collect(),
        }
    }
}

/// What the simulator streams. The virtual rig implements it; [`ProfileSource`] is a simple
/// built-in one.
pub trait StrainSource: Send + 'static {
    /// Sensor layout for the metadata (per channel: name, gauge count, pitch, first location).
    fn layout(&self) -> SensorLayout;
    /// Fill strain (µε, NaN = null) and quality for `channel` at host time `t_ns`. The
    /// buffers arrive cleared; `number of gages` is the length of `strain`.
    fn sample(&mut self, channel: u8, t_ns: u64, strain: &mut Vec<f32>, quality: &mut Vec<f32>);
}

/// The shape a [`ProfileSource`] streams.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// The same value at every gauge, always.
    Constant(f32),
    /// A fixed profile (repeated/truncated to the gauge count).
    Static(Vec<f32>),
    /// `offset + amplitude * sin(2π (f t - x / wavelength))`: a wave travelling along the
    /// fiber, useful to see that data moves when testing a network setup.
    Sine {
        /// Amplitude, µε.
        amplitude: f32,
        /// Temporal frequency, Hz.
        frequency_hz: f64,
        /// Spatial wavelength, mm.
        wavelength_mm: f64,
        /// Offset, µε.
        offset: f32,
    },
}

/// A built-in [`StrainSource`]: a [`Profile`] on every channel of a layout, quality 1.0.
#[derive(Debug, Clone)]
pub struct ProfileSource {
    layout: SensorLayout,
    profile: Profile,
}

impl ProfileSource {
    /// `profile` on every channel of `layout`.
    pub fn new(layout: SensorLayout, profile: Profile) -> Self {
        ProfileSource { layout, profile }
    }
}

impl Default for ProfileSource {
    /// The robot layout with a 100 µε, 0.5 Hz, 50 mm travelling wave.
    fn default() -> Self {
        ProfileSource::new(
            SensorLayout::robot(),
            Profile::Sine {
                amplitude: 100.0,
                frequency_hz: 0.5,
                wavelength_mm: 50.0,
                offset: 0.0,
            },
        )
    }
}

impl StrainSource for ProfileSource {
    fn layout(&self) -> SensorLayout {
        self.layout.clone()
    }

    fn sample(&mut self, channel: u8, t_ns: u64, strain: &mut Vec<f32>, quality: &mut Vec<f32>) {
        let Some(spec) = self.layout.sensors.iter().find(|s| s.channel == channel) else {
            return;
        };
        let n = spec.gauge_count;
        match &self.profile {
            Profile::Constant(v) => strain.resize(n, *v),
            Profile::Static(p) => {
                strain.extend(
                    p.iter()
                        .copied()
                        .cycle()
                        .take(if p.is_empty() { 0 } else { n }),
                );
                strain.resize(n, 0.0);
            }
            Profile::Sine {
                amplitude,
                frequency_hz,
                wavelength_mm,
                offset,
            } => {
                let t = t_ns as f64 * 1e-9;
                let tau = std::f64::consts::TAU;
                strain.extend((0..n).map(|k| {
                    let x = spec.first_location_mm + k as f64 * spec.pitch_mm;
                    let phase = tau * (frequency_hz * t - x / wavelength_mm);
                    offset + amplitude * phase.sin() as f32
                }));
            }
        }
        quality.resize(n, 1.0);
    }
}

/// Simulator settings.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Address to bind (default `127.0.0.1:50000`; use port 0 in tests).
    pub bind: SocketAddr,
    /// Measurements per second per channel (default 100; up to 1000 tested).
    pub rate_hz: f64,
    /// Period of the metadata messages (default 2 s).
    pub metadata_period: Duration,
    /// Checksum written (default CRC-16/ARC with CRLF; `Off` writes ARC too).
    pub crc_mode: CrcMode,
    /// Whether the sequence number counts per channel or across channels.
    pub sequence_scope: SequenceScope,
    /// `system status` at start (default measuring).
    pub status: SystemStatus,
    /// `product`.
    pub product: String,
    /// `system serial number`.
    pub serial: String,
    /// `message version` written (default 2).
    pub version: u32,
    /// `test name`.
    pub test_name: String,
    /// First sequence number (default 0; set near `u32::MAX` to exercise the wrap).
    pub first_sequence: u32,
    /// Host clock in ns since the Unix epoch (sampling time and device time).
    pub clock: fn() -> u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], 50000)),
            rate_hz: 100.0,
            metadata_period: Duration::from_secs(2),
            crc_mode: CrcMode::ArcWithCrlf,
            sequence_scope: SequenceScope::PerChannel,
            status: SystemStatus::Measuring,
            product: "ODiSI 6000".into(),
            serial: "SIM0001".into(),
            version: 2,
            test_name: "clf-rig simulation".into(),
            first_sequence: 0,
            clock: crate::system_now_ns,
        }
    }
}

/// Counters of the simulator.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
#[allow(missing_docs)]
pub struct SimStats {
    /// Clients accepted.
    pub connections: u64,
    pub messages: u64,
    pub measurements: u64,
    pub metadata: u64,
    pub tares: u64,
    pub bytes: u64,
    /// Messages whose `write` was partial and needed more calls.
    pub partial_writes: u64,
    /// Measurement sequence numbers consumed while no client was connected or stalled.
    pub unsent_measurements: u64,
}

#[derive(Debug, Default)]
struct Faults {
    nan_gauges: Vec<usize>,
    empty_frames: u32,
    skip_sequence: u32,
    bad_crc: u32,
    truncate: u32,
    drop_connection: bool,
    stall_until: Option<Instant>,
    tare: bool,
    status: SystemStatus,
    status_changed: bool,
}

#[derive(Debug)]
struct Shared {
    faults: Mutex<Faults>,
    stats: Mutex<SimStats>,
    wake: Notify,
    connected: watch::Sender<u64>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A poisoned lock only means a panic elsewhere; the data is plain counters.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Cloneable control of a running simulator: faults, `system status`, tare, counters.
#[derive(Debug, Clone)]
pub struct SimHandle {
    shared: Arc<Shared>,
    addr: SocketAddr,
}

impl SimHandle {
    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }
    /// Send `null` for these gauge indices (every channel) from now on; empty to stop.
    pub fn set_nan_gauges(&self, gauges: Vec<usize>) {
        lock(&self.shared.faults).nan_gauges = gauges;
    }
    /// The next `n` measurement messages carry empty `data` (and `number of gages` 0).
    pub fn send_empty_frames(&self, n: u32) {
        lock(&self.shared.faults).empty_frames += n;
    }
    /// Skip `n` sequence numbers before the next measurement.
    pub fn skip_sequence(&self, n: u32) {
        lock(&self.shared.faults).skip_sequence += n;
    }
    /// The next `n` messages carry a wrong checksum.
    pub fn corrupt_checksum(&self, n: u32) {
        lock(&self.shared.faults).bad_crc += n;
    }
    /// The next `n` measurement messages are cut in half (no trailer, no NUL); the stream
    /// continues with the next message.
    pub fn truncate_messages(&self, n: u32) {
        lock(&self.shared.faults).truncate += n;
    }
    /// Close the current connection now (the server then accepts the next client).
    pub fn drop_connection(&self) {
        lock(&self.shared.faults).drop_connection = true;
        self.shared.wake.notify_one();
    }
    /// Send nothing for `d` with the connection open. Measurements due meanwhile consume
    /// sequence numbers, so the client sees a gap afterwards.
    pub fn stall_for(&self, d: Duration) {
        lock(&self.shared.faults).stall_until = Some(Instant::now() + d);
    }
    /// Change `system status`; a metadata message is sent at once.
    pub fn set_status(&self, status: SystemStatus) {
        let mut f = lock(&self.shared.faults);
        f.status = status;
        f.status_changed = true;
        drop(f);
        self.shared.wake.notify_one();
    }
    /// Send a tare message per channel now.
    pub fn send_tare(&self) {
        lock(&self.shared.faults).tare = true;
        self.shared.wake.notify_one();
    }
    /// Counters so far.
    pub fn stats(&self) -> SimStats {
        lock(&self.shared.stats).clone()
    }
    /// Waits until at least `n` clients have been accepted since start.
    pub async fn wait_for_connections(&self, n: u64) {
        let mut rx = self.shared.connected.subscribe();
        let _ = rx.wait_for(|&c| c >= n).await;
    }
}

/// A running simulator. Dropping it does not stop it; call [`SimServer::abort`].
#[derive(Debug)]
pub struct SimServer {
    handle: SimHandle,
    task: JoinHandle<()>,
}

impl SimServer {
    /// Binds and starts serving in a tokio task.
    pub async fn spawn<S: StrainSource>(config: SimConfig, source: S) -> Result<Self, Error> {
        let listener = TcpListener::bind(config.bind)
            .await
            .map_err(|source| Error::Io {
                op: "bind",
                addr: config.bind.to_string(),
                source,
            })?;
        let addr = listener.local_addr().map_err(|source| Error::Io {
            op: "local address of",
            addr: config.bind.to_string(),
            source,
        })?;
        let (connected, _) = watch::channel(0);
        let shared = Arc::new(Shared {
            faults: Mutex::new(Faults {
                status: config.status.clone(),
                ..Faults::default()
            }),
            stats: Mutex::new(SimStats::default()),
            wake: Notify::new(),
            connected,
        });
        let handle = SimHandle {
            shared: shared.clone(),
            addr,
        };
        let task = tokio::spawn(serve(listener, config, source, shared));
        Ok(SimServer { handle, task })
    }

    /// The control handle.
    pub fn handle(&self) -> SimHandle {
        self.handle.clone()
    }

    /// The bound address.
    pub fn local_addr(&self) -> SocketAddr {
        self.handle.addr
    }

    /// Stops the server (and closes the current connection).
    pub fn abort(&self) {
        self.task.abort();
    }

    /// Waits for the server task (it only ends when aborted).
    pub async fn join(self) {
        let _ = self.task.await;
    }
}

struct Streamer<S> {
    config: SimConfig,
    source: S,
    layout: SensorLayout,
    shared: Arc<Shared>,
    /// Next sequence number per channel slot (0 = global).
    next_seq: [u32; 9],
    strain: Vec<f32>,
    quality: Vec<f32>,
    out: Vec<u8>,
}

async fn serve<S: StrainSource>(
    listener: TcpListener,
    config: SimConfig,
    source: S,
    shared: Arc<Shared>,
) {
    let layout = source.layout();
    let mut st = Streamer {
        next_seq: [config.first_sequence; 9],
        config,
        source,
        layout,
        shared,
        strain: Vec::new(),
        quality: Vec::new(),
        out: Vec::new(),
    };
    let period = Duration::from_secs_f64(1.0 / st.config.rate_hz.max(1e-3));
    let mut last_end: Option<Instant> = None;
    loop {
        let Ok((stream, _peer)) = listener.accept().await else {
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        // The device kept measuring while nobody listened: those sequence numbers are gone.
        if let Some(end) = last_end {
            let missed = (end.elapsed().as_secs_f64() * st.config.rate_hz) as u64;
            st.advance_unsent(missed);
        }
        lock(&st.shared.faults).drop_connection = false;
        {
            let mut s = lock(&st.shared.stats);
            s.connections += 1;
            let c = s.connections;
            drop(s);
            st.shared.connected.send_replace(c);
        }
        let _ = stream.set_nodelay(true);
        let _ = st.connection(stream, period).await;
        last_end = Some(Instant::now());
    }
}

impl<S: StrainSource> Streamer<S> {
    fn advance_unsent(&mut self, ticks: u64) {
        if ticks == 0 || lock(&self.shared.faults).status != SystemStatus::Measuring {
            return;
        }
        let n = self.layout.sensors.len() as u64;
        let per_slot = ticks as u32;
        match self.config.sequence_scope {
            SequenceScope::PerChannel => {
                for s in &self.layout.sensors {
                    if let Some(q) = self.next_seq.get_mut(usize::from(s.channel)) {
                        *q = q.wrapping_add(per_slot);
                    }
                }
            }
            SequenceScope::Global => {
                self.next_seq[0] = self.next_seq[0].wrapping_add((ticks * n) as u32);
            }
        }
        lock(&self.shared.stats).unsent_measurements += ticks * n;
    }

    async fn connection(&mut self, mut stream: TcpStream, period: Duration) -> std::io::Result<()> {
        // Acknowledgement: an empty metadata message.
        self.out.clear();
        let ack = Metadata {
            version: self.config.version,
            product: self.config.product.clone(),
            serial: self.config.serial.clone(),
            ..Metadata::default()
        };
        metadata_json(&ack, &mut self.out);
        self.finish_and_send(&mut stream, Kind::Metadata).await?;
        self.send_metadata(&mut stream).await?;

        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(MissedTickBehavior::Burst);
        let mut meta = tokio::time::interval(self.config.metadata_period);
        meta.tick().await; // the first tick is immediate; metadata was just sent
        let shared = self.shared.clone();
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    if self.stalled() {
                        self.advance_unsent(1);
                        continue;
                    }
                    if lock(&self.shared.faults).status == SystemStatus::Measuring {
                        self.send_measurements(&mut stream).await?;
                    }
                }
                _ = meta.tick() => {
                    if !self.stalled() {
                        self.send_metadata(&mut stream).await?;
                    }
                }
                _ = shared.wake.notified() => {}
            }
            let (drop_now, status_changed, tare) = {
                let mut f = lock(&self.shared.faults);
                (
                    std::mem::take(&mut f.drop_connection),
                    std::mem::take(&mut f.status_changed),
                    std::mem::take(&mut f.tare),
                )
            };
            if drop_now {
                let _ = stream.shutdown().await;
                return Ok(());
            }
            if status_changed {
                self.send_metadata(&mut stream).await?;
            }
            if tare {
                self.send_tares(&mut stream).await?;
            }
        }
    }

    fn stalled(&self) -> bool {
        let mut f = lock(&self.shared.faults);
        match f.stall_until {
            Some(until) if Instant::now() < until => true,
            Some(_) => {
                f.stall_until = None;
                false
            }
            None => false,
        }
    }

    fn metadata(&self) -> Metadata {
        let status = lock(&self.shared.faults).status.clone();
        Metadata {
            version: self.config.version,
            product: self.config.product.clone(),
            serial: self.config.serial.clone(),
            status: Some(status),
            test_name: self.config.test_name.clone(),
            notes: String::new(),
            software_version: concat!("clf-rig odisi simulator ", env!("CARGO_PKG_VERSION")).into(),
            hardware_version: "simulated".into(),
            firmware_version: "simulated".into(),
            measurement_rate_hz: Some(self.config.rate_hz),
            sensors: self
                .layout
                .sensors
                .iter()
                .map(|s| Sensor {
                    channel: s.channel,
                    name: s.name.clone(),
                    sensor_type: "strain".into(),
                    gauge_pitch_mm: Some(s.pitch_mm),
                    length_m: Some(
                        (s.first_location_mm + s.gauge_count as f64 * s.pitch_mm) / 1000.0,
                    ),
                    units: "microstrain".into(),
                    gauges: Vec::new(),
                    segments: vec![Segment {
                        name: s.name.clone(),
                        location_mm: s.first_location_mm,
                        size: s.gauge_count,
                    }],
                })
                .collect(),
            checksum: 0,
            raw_json: String::new(),
        }
    }

    async fn send_metadata(&mut self, stream: &mut TcpStream) -> std::io::Result<()> {
        let md = self.metadata();
        self.out.clear();
        metadata_json(&md, &mut self.out);
        self.finish_and_send(stream, Kind::Metadata).await
    }

    async fn send_tares(&mut self, stream: &mut TcpStream) -> std::io::Result<()> {
        let now = (self.config.clock)();
        for i in 0..self.layout.sensors.len() {
            let Some(channel) = self.layout.sensors.get(i).map(|s| s.channel) else {
                continue;
            };
            self.strain.clear();
            self.quality.clear();
            self.source
                .sample(channel, now, &mut self.strain, &mut self.quality);
            let t = Tare {
                channel,
                serial: self.config.serial.clone(),
                product: self.config.product.clone(),
                version: self.config.version,
                data: std::mem::take(&mut self.strain),
            };
            self.out.clear();
            tare_json(&t, &mut self.out);
            self.strain = t.data;
            self.finish_and_send(stream, Kind::Tare).await?;
        }
        Ok(())
    }

    async fn send_measurements(&mut self, stream: &mut TcpStream) -> std::io::Result<()> {
        let now = (self.config.clock)();
        let device_time = device_time_utc(now);
        for i in 0..self.layout.sensors.len() {
            let Some(channel) = self.layout.sensors.get(i).map(|s| s.channel) else {
                continue;
            };
            let (nan, empty, skip, truncate) = {
                let mut f = lock(&self.shared.faults);
                let empty = f.empty_frames > 0;
                f.empty_frames = f.empty_frames.saturating_sub(1);
                let skip = std::mem::take(&mut f.skip_sequence);
                let truncate = f.truncate > 0;
                f.truncate = f.truncate.saturating_sub(1);
                (f.nan_gauges.clone(), empty, skip, truncate)
            };
            let slot = match self.config.sequence_scope {
                SequenceScope::PerChannel => usize::from(channel),
                SequenceScope::Global => 0,
            };
            let Some(seq) = self.next_seq.get_mut(slot) else {
                continue;
            };
            *seq = seq.wrapping_add(skip);
            let sequence = *seq;
            *seq = seq.wrapping_add(1);

            self.strain.clear();
            self.quality.clear();
            if !empty {
                self.source
                    .sample(channel, now, &mut self.strain, &mut self.quality);
                for &g in &nan {
                    if let Some(v) = self.strain.get_mut(g) {
                        *v = f32::NAN;
                    }
                }
            }
            let m = Measurement {
                channel,
                sequence,
                device_time: device_time.clone(),
                serial: self.config.serial.clone(),
                product: self.config.product.clone(),
                version: self.config.version,
                data: std::mem::take(&mut self.strain),
                quality: std::mem::take(&mut self.quality),
            };
            self.out.clear();
            measurement_json(&m, &mut self.out);
            self.strain = m.data;
            self.quality = m.quality;
            if truncate {
                let half = self.out.len() / 2;
                self.out.truncate(half);
                self.send(stream, Kind::Measurement).await?;
            } else {
                self.finish_and_send(stream, Kind::Measurement).await?;
            }
        }
        Ok(())
    }

    async fn finish_and_send(&mut self, stream: &mut TcpStream, kind: Kind) -> std::io::Result<()> {
        let crc = finish_frame(&mut self.out, 0, self.config.crc_mode);
        let corrupt = {
            let mut f = lock(&self.shared.faults);
            let c = f.bad_crc > 0;
            f.bad_crc = f.bad_crc.saturating_sub(1);
            c
        };
        if corrupt {
            // Rewrite the 4 hex digits before the NUL with a different value.
            let n = self.out.len();
            self.out.truncate(n.saturating_sub(5));
            crate::checksum::push_hex4(&mut self.out, crc ^ 0x5A5A);
            self.out.push(0);
        }
        self.send(stream, kind).await
    }

    async fn send(&mut self, stream: &mut TcpStream, kind: Kind) -> std::io::Result<()> {
        let mut written = stream.write(&self.out).await?;
        let mut partial = false;
        while written < self.out.len() {
            partial = true;
            let rest = self.out.get(written..).unwrap_or_default();
            let n = stream.write(rest).await?;
            if n == 0 {
                return Err(std::io::ErrorKind::WriteZero.into());
            }
            written += n;
        }
        let mut s = lock(&self.shared.stats);
        s.messages += 1;
        s.bytes += self.out.len() as u64;
        s.partial_writes += u64::from(partial);
        match kind {
            Kind::Measurement => s.measurements += 1,
            Kind::Metadata => s.metadata += 1,
            Kind::Tare => s.tares += 1,
        }
        Ok(())
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Measurement,
    Metadata,
    Tare,
}

/// Device time (UTC) for host time `t_ns` since the Unix epoch.
pub fn device_time_utc(t_ns: u64) -> DeviceTime {
    let secs = t_ns / 1_000_000_000;
    let ms = (t_ns / 1_000_000 % 1000) as u16;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let year = (yoe + era * 400 + i64::from(month <= 2)) as i32;
    DeviceTime {
        year,
        month,
        day,
        hours: (rem / 3600) as u8,
        minutes: (rem / 60 % 60) as u8,
        seconds: (rem % 60) as u8,
        milliseconds: ms,
        time_zone: "UTC-0".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates() {
        let t = device_time_utc(0);
        assert_eq!((t.year, t.month, t.day, t.hours), (1970, 1, 1, 0));
        // 2024-02-29T12:34:56.789Z = 1709210096789 ms
        let t = device_time_utc(1_709_210_096_789_000_000);
        assert_eq!(
            (
                t.year,
                t.month,
                t.day,
                t.hours,
                t.minutes,
                t.seconds,
                t.milliseconds
            ),
            (2024, 2, 29, 12, 34, 56, 789)
        );
    }

    #[test]
    fn profile_source_fills_every_gauge() {
        let mut src = ProfileSource::default();
        let (mut s, mut q) = (Vec::new(), Vec::new());
        src.sample(1, 123_000_000, &mut s, &mut q);
        assert_eq!((s.len(), q.len()), (263, 263));
        assert!(s.iter().all(|v| v.abs() <= 100.0));
        let mut st = ProfileSource::new(SensorLayout::robot(), Profile::Static(vec![1.0, 2.0]));
        s.clear();
        q.clear();
        st.sample(1, 0, &mut s, &mut q);
        assert_eq!(&s[..4], &[1.0, 2.0, 1.0, 2.0]);
        s.clear();
        st.sample(2, 0, &mut s, &mut q);
        assert!(s.is_empty(), "unknown channel yields nothing");
    }
}
