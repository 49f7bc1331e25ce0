//! The simulated gauge serving one byte stream: replies timed like a serial line, faults
//! injected through a [`SimHandle`].

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use super::config::{SimConfig, WireModel};
use super::model::{SimGauge, SimState};
use super::source::ForceSource;
use crate::clock::Clock;
use crate::codec::{Command, LineDecoder};
use crate::error::FrameError;

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fault {
    /// Normal operation.
    #[default]
    None,
    /// Commands are read and ignored: no replies (a hung gauge, a cable pulled on the RX side).
    Silent,
    /// Every reply is replaced by a line of random bytes.
    Garbage,
    /// Every reply loses its second half and its terminator.
    Truncate,
    /// Reading replies repeat the last reading given before the fault.
    Stuck,
}

/// Counters of the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    /// Command lines received.
    pub commands: u64,
    /// Reply lines written.
    pub replies: u64,
    /// Commands not answered because of a fault.
    pub suppressed: u64,
    /// Received lines that were not valid text.
    pub bad_lines: u64,
}

#[derive(Debug, Default)]
struct Shared {
    fault: Fault,
    extra_latency: Duration,
    stats: SimStats,
    state: Option<SimState>,
    inject: Vec<Vec<u8>>,
    shutdown: bool,
}

/// Control of a running simulator: fault injection, counters, state.
#[derive(Debug, Clone, Default)]
pub struct SimHandle {
    shared: Arc<Mutex<Shared>>,
}

impl SimHandle {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Set the fault (`Fault::None` to heal).
    pub fn set_fault(&self, fault: Fault) {
        self.lock().fault = fault;
    }

    /// The fault now.
    pub fn fault(&self) -> Fault {
        self.lock().fault
    }

    /// Add latency on top of the configured reply latency.
    pub fn set_extra_latency(&self, latency: Duration) {
        self.lock().extra_latency = latency;
    }

    /// Write these bytes, unsolicited, before the next reply (a stray line, a burst of noise).
    pub fn inject(&self, bytes: &[u8]) {
        self.lock().inject.push(bytes.to_vec());
    }

    /// Ask [`Simulator::serve_blocking`] to return (within its port's read timeout).
    pub fn shutdown(&self) {
        self.lock().shutdown = true;
    }

    /// Counters.
    pub fn stats(&self) -> SimStats {
        self.lock().stats
    }

    /// The gauge state after the last command.
    pub fn state(&self) -> Option<SimState> {
        self.lock().state.clone()
    }
}

/// The simulated gauge serving one byte stream.
pub struct Simulator<S> {
    gauge: SimGauge<S>,
    handle: SimHandle,
    clock: Arc<dyn Clock>,
}

impl<S: ForceSource> Simulator<S> {
    /// A simulator for `source` with `config`, stamping time with `clock`.
    pub fn new(config: SimConfig, source: S, clock: Arc<dyn Clock>) -> Self {
        Self {
            gauge: SimGauge::new(config, source),
            handle: SimHandle::default(),
            clock,
        }
    }

    /// The control handle.
    pub fn handle(&self) -> SimHandle {
        self.handle.clone()
    }

    /// Handle one received line: the bytes to send back (if any), the time from the command's
    /// arrival until they may start to leave, and their own time on the line.
    fn respond(
        &mut self,
        line: Result<String, FrameError>,
        last: &mut Option<String>,
    ) -> Option<Planned> {
        let line = match line {
            Ok(l) => l,
            Err(_) => {
                self.handle.lock().stats.bad_lines += 1;
                // The gauge answers unreadable input as an illegal command.
                "\u{1}".to_owned()
            }
        };
        if line.trim().is_empty() {
            // A bare terminator (or the LF of a CRLF after a lone CR) is not a command.
            return None;
        }
        let t_ns = self.clock.now_ns();
        let (fault, extra, injected) = {
            let mut s = self.handle.lock();
            s.stats.commands += 1;
            (s.fault, s.extra_latency, std::mem::take(&mut s.inject))
        };
        let is_reading = matches!(Command::parse(&line), Ok(Command::Read(_)));
        let reply = self.gauge.handle_line(&line, t_ns);
        self.handle.lock().state = Some(self.gauge.state().clone());
        let mut reply = reply?;
        if is_reading && !reply.starts_with('*') {
            if fault == Fault::Stuck {
                if let Some(l) = last.as_ref() {
                    reply = l.clone();
                }
            } else {
                *last = Some(reply.clone());
            }
        }
        let mut bytes = Vec::with_capacity(reply.len() + 2);
        for b in injected {
            bytes.extend_from_slice(&b);
        }
        match fault {
            Fault::Silent => {
                self.handle.lock().stats.suppressed += 1;
                return None;
            }
            Fault::Garbage => bytes.extend_from_slice(&garbage_line(self.gauge.rng_mut())),
            Fault::Truncate => {
                let keep = reply.len() / 2;
                bytes.extend_from_slice(reply.as_bytes().get(..keep).unwrap_or_default());
            }
            Fault::None | Fault::Stuck => {
                bytes.extend_from_slice(reply.as_bytes());
                bytes.extend_from_slice(b"\r\n");
            }
        }
        let latency = self.gauge.config().reply_latency + extra;
        Some(match self.gauge.config().wire {
            // The command needed its own wire time to arrive; the reply needs its own to leave.
            Some(wire) => Planned::on_wire(bytes, wire.time(line.len() + 1) + latency, wire),
            None => Planned {
                delay: latency,
                on_wire: Duration::ZERO,
                last_byte: Duration::ZERO,
                held: 0,
                bytes,
            },
        })
    }

    /// Serve `port` until it closes or fails. Returns the counters.
    pub async fn serve<P>(mut self, mut port: P) -> std::io::Result<SimStats>
    where
        P: AsyncRead + AsyncWrite + Unpin,
    {
        let mut decoder = LineDecoder::new(256);
        let mut buf = [0u8; 512];
        let mut last_reading: Option<String> = None;
        let mut tx_free_at = tokio::time::Instant::now();
        loop {
            let n = match port.read(&mut buf).await {
                Ok(0) => break,
                Ok(n) => n,
                // A pty whose other side closed reports EIO.
                Err(e) if e.raw_os_error() == Some(5) => break,
                Err(e) => return Err(e),
            };
            let arrived = tokio::time::Instant::now();
            decoder.feed(buf.get(..n).unwrap_or_default());
            while let Some(line) = decoder.next_line() {
                let Some(plan) = self.respond(line, &mut last_reading) else {
                    continue;
                };
                // After any reply still on the line.
                let ready = (arrived + plan.delay).max(tx_free_at) + plan.on_wire;
                tx_free_at = ready;
                // In one piece: a second timed wait on the runtime costs more than it saves.
                wait_until(ready, self.gauge.config().precise_timing).await;
                port.write_all(&plan.bytes).await?;
                port.flush().await?;
                self.handle.lock().stats.replies += 1;
            }
        }
        Ok(self.handle.stats())
    }

    /// Serve a blocking port (e.g. the master of a [`Pty`] from [`Pty::into_blocking`]) on the
    /// calling thread until it closes, fails, or [`SimHandle::shutdown`] is called. Replies are
    /// timed with the thread's own sleep and a short spin, without an async runtime's wake-ups,
    /// which keeps an imitated 115 200 baud line accurate on a busy machine.
    ///
    /// With [`SimConfig::precise_timing`] and a wire model, the calling thread (which should be
    /// one dedicated to the simulator) asks for a 0.1 ms scheduler time slice, keeping its policy
    /// and nice value: on Linux 6.12 and later a thread that wakes up with a due reply then
    /// preempts a CPU-bound neighbour at once instead of waiting for the end of its slice (the
    /// main cause of late replies on a loaded machine). Other kernels ignore the hint.
    pub fn serve_blocking<P>(mut self, mut port: P) -> std::io::Result<SimStats>
    where
        P: std::io::Read + std::io::Write,
    {
        use std::io::ErrorKind;
        let mut decoder = LineDecoder::new(256);
        let mut buf = [0u8; 512];
        let mut last_reading: Option<String> = None;
        let mut tx_free_at = std::time::Instant::now();
        if self.gauge.config().precise_timing && self.gauge.config().wire.is_some() {
            // This thread is the gauge: let it preempt a CPU-bound neighbour when a reply is due.
            let _ = request_short_slice();
        }
        while !self.handle.lock().shutdown {
            let n = match port.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                Err(e) if e.raw_os_error() == Some(5) => break,
                Err(e) => return Err(e),
            };
            let arrived = std::time::Instant::now();
            decoder.feed(buf.get(..n).unwrap_or_default());
            while let Some(line) = decoder.next_line() {
                let Some(plan) = self.respond(line, &mut last_reading) else {
                    continue;
                };
                let ready = (arrived + plan.delay).max(tx_free_at) + plan.on_wire;
                tx_free_at = ready;
                let (head, last) = plan.split();
                sleep_until_precise(ready - plan.last_byte);
                port.write_all(head)?;
                port.flush()?;
                if !last.is_empty() {
                    sleep_until_precise(ready);
                    port.write_all(last)?;
                    port.flush()?;
                }
                self.handle.lock().stats.replies += 1;
            }
        }
        Ok(self.handle.stats())
    }
}

struct Planned {
    bytes: Vec<u8>,
    delay: Duration,
    on_wire: Duration,
    /// Wire time of the reply's line terminator (CR LF or CR). A line delivers a reply byte by
    /// byte, so everything before the terminator is on the receiving side that long before the
    /// reply is complete; the terminator itself (which completes the line for a reader that
    /// accepts CR alone as well as CR LF) is released when its last byte would have arrived, so a
    /// line is never complete earlier than on the wire. Zero without a wire model or without a
    /// terminator: the reply is written at once.
    last_byte: Duration,
    /// Bytes at the end of `bytes` (the terminator) released `last_byte` after the rest; 0 when
    /// the reply is written at once.
    held: usize,
}

/// Length of the line terminator at the end of `bytes`: 2 for CR LF, 1 for a lone CR or LF.
fn terminator_len(bytes: &[u8]) -> usize {
    match bytes {
        [.., b'\r', b'\n'] => 2,
        [.., b'\r' | b'\n'] => 1,
        _ => 0,
    }
}

impl Planned {
    /// A reply sent over `wire` after `delay`: the whole reply takes its wire time, and its line
    /// terminator is held back for the terminator's own wire time.
    fn on_wire(bytes: Vec<u8>, delay: Duration, wire: WireModel) -> Self {
        let held = terminator_len(&bytes);
        Self {
            delay,
            on_wire: wire.time(bytes.len()),
            last_byte: wire.time(held),
            held,
            bytes,
        }
    }

    /// The reply split where the line model delivers it: the text at `ready - last_byte`, the
    /// terminator at `ready`.
    fn split(&self) -> (&[u8], &[u8]) {
        self.bytes
            .split_at(self.bytes.len().saturating_sub(self.held))
    }
}

/// Sleep until `end`, then spin the last 150 µs (a thread's wake-up is late by tens of µs).
fn sleep_until_precise(end: std::time::Instant) {
    let spin = Duration::from_micros(150);
    let rest = end.saturating_duration_since(std::time::Instant::now());
    if rest > spin {
        std::thread::sleep(rest - spin);
    }
    while std::time::Instant::now() < end {
        std::hint::spin_loop();
    }
}

/// Wait until `deadline`; with `precise`, to better than the timer wheel's 1 ms: tokio's timer for
/// the bulk, a blocking sleep on the blocking pool for most of the rest, and the last stretch
/// yielding on the task itself, so that the wake-up of the task after the sleep is not added to
/// the reply's delay.
async fn wait_until(deadline: tokio::time::Instant, precise: bool) {
    let now = tokio::time::Instant::now();
    if deadline <= now {
        return;
    }
    if !precise {
        tokio::time::sleep_until(deadline).await;
        return;
    }
    let coarse = Duration::from_millis(2);
    if deadline - now > coarse {
        tokio::time::sleep_until(deadline - coarse).await;
    }
    let rest = deadline.saturating_duration_since(tokio::time::Instant::now());
    // The same clock as tokio's when time is not paused; under paused time (a misuse) this ends
    // in real time rather than never.
    let end = std::time::Instant::now() + rest;
    if rest > TASK_SPIN {
        // A thread's sleep is precise to tens of µs, tokio's timer to 1 ms. If the pool is gone,
        // the yielding below only takes longer.
        let sleep = rest - TASK_SPIN;
        let _ = tokio::task::spawn_blocking(move || std::thread::sleep(sleep)).await;
    }
    // Other tasks (the driver's, on a shared runtime) run between the checks.
    while std::time::Instant::now() < end {
        tokio::task::yield_now().await;
    }
}

/// How long before a reply is due [`wait_until`] stops sleeping on the blocking pool and yields
/// on the task: a thread's oversleep (timer slack, wake-up) plus the wake-up of the task after it.
const TASK_SPIN: Duration = Duration::from_micros(200);

/// Ask the scheduler for a short time slice (0.1 ms) for the calling thread, keeping its policy
/// and nice value, so that it preempts a CPU-bound thread promptly when it wakes up rather than at
/// the end of that thread's slice. A latency hint for a thread that imitates a device: Linux 6.12
/// and later use `sched_runtime` as the slice of a normal (`SCHED_OTHER`) thread, older kernels
/// ignore it. Returns whether the kernel accepted it; nothing depends on that.
#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
pub fn request_short_slice() -> bool {
    const SLICE_NS: u64 = 100_000;
    let size = std::mem::size_of::<libc::sched_attr>();
    let mut attr = libc::sched_attr {
        size: u32::try_from(size).unwrap_or(0),
        sched_policy: 0,
        sched_flags: 0,
        sched_nice: 0,
        sched_priority: 0,
        sched_runtime: 0,
        sched_deadline: 0,
        sched_period: 0,
    };
    // SAFETY: `attr` is a valid, writable `sched_attr` of `size` bytes that outlives the call;
    // pid 0 is the calling thread; the kernel writes at most `size` bytes.
    let got = unsafe {
        libc::syscall(
            libc::SYS_sched_getattr,
            0,
            &raw mut attr,
            libc::c_uint::try_from(size).unwrap_or(0),
            0,
        )
    };
    if got != 0 || i64::from(attr.sched_policy) != i64::from(libc::SCHED_OTHER) {
        return false;
    }
    attr.sched_runtime = SLICE_NS;
    attr.size = u32::try_from(size).unwrap_or(0);
    // SAFETY: as above; the kernel only reads `attr`.
    let set = unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &raw const attr, 0) };
    set == 0
}

/// Not Linux: no such hint; returns false.
#[cfg(not(target_os = "linux"))]
pub fn request_short_slice() -> bool {
    false
}

fn garbage_line(rng: &mut ChaCha8Rng) -> Vec<u8> {
    use rand::RngExt;
    let len = rng.random_range(3..24usize);
    let mut v: Vec<u8> = (0..len)
        .map(|_| {
            let b: u8 = rng.random();
            // Keep terminators out so one garbage reply is one line.
            if b == b'\r' || b == b'\n' { b'#' } else { b }
        })
        .collect();
    v.extend_from_slice(b"\r\n");
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reply_is_released_as_its_text_then_its_terminator() {
        let wire = WireModel { baud: 115_200 };
        let plan = |bytes: &[u8]| Planned::on_wire(bytes.to_vec(), Duration::ZERO, wire);
        let p = plan(b"1.234 N\r\n");
        assert_eq!(p.split(), (&b"1.234 N"[..], &b"\r\n"[..]));
        assert_eq!(p.last_byte, wire.time(2));
        let p = plan(b"-0.250\r");
        assert_eq!(p.split(), (&b"-0.250"[..], &b"\r"[..]));
        // No terminator (a truncated reply): written at once.
        let p = plan(b"1.2");
        assert_eq!(p.split(), (&b"1.2"[..], &b""[..]));
        assert!(p.last_byte.is_zero());
    }
}
