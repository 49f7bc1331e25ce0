//! A tap on the simulated servo's side of its serial link: every Goal Position write is
//! timestamped as its packet completes on the wire, so the latency of a stop command can be
//! measured where it matters (at the servo), not where it was issued.

use std::collections::VecDeque;
use std::pin::Pin;
use std::sync::{Arc, Mutex, MutexGuard};
use std::task::{Context, Poll};

use actuator::control_table as ct;
use actuator::protocol::{PacketFinder, ParsedInstruction};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};

/// A Goal Position write seen on the servo's wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GoalWrite {
    /// Host time the packet was complete on the servo's side, ns since the Unix epoch.
    pub wire_time_ns: u64,
    /// The goal written, ticks.
    pub ticks: i32,
}

#[derive(Debug, Default)]
struct Log {
    writes: VecDeque<GoalWrite>,
    dropped: u64,
}

/// The Goal Position writes seen by a [`WireTap`], kept until taken (cheap to clone). When
/// `capacity` writes are waiting the oldest is dropped and counted.
#[derive(Debug, Clone)]
pub struct GoalWriteLog {
    log: Arc<Mutex<Log>>,
    capacity: usize,
}

impl GoalWriteLog {
    /// An empty log keeping at most `capacity` writes (at least one).
    pub fn new(capacity: usize) -> Self {
        Self {
            log: Arc::new(Mutex::new(Log::default())),
            capacity: capacity.max(1),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Log> {
        // Plain data: keep serving it after a panic elsewhere.
        self.log
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn push(&self, write: GoalWrite) {
        let mut log = self.lock();
        if log.writes.len() >= self.capacity {
            log.writes.pop_front();
            log.dropped += 1;
        }
        log.writes.push_back(write);
    }

    /// Every write seen since the last call, oldest first.
    pub fn take(&self) -> Vec<GoalWrite> {
        self.lock().writes.drain(..).collect()
    }

    /// Writes dropped because the log was full.
    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }
}

/// Wraps the servo simulator's port; bytes pass through unchanged, and every complete Goal
/// Position write packet read from the client is logged with the host time it completed.
pub struct WireTap<P> {
    inner: P,
    finder: PacketFinder,
    log: GoalWriteLog,
    clock: fn() -> u64,
}

impl<P> std::fmt::Debug for WireTap<P> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WireTap").finish_non_exhaustive()
    }
}

impl<P> WireTap<P> {
    /// Tap `inner`, logging into `log` with the system clock.
    pub fn new(inner: P, log: GoalWriteLog) -> Self {
        Self::with_clock(inner, log, odisi::system_now_ns)
    }

    /// Tap `inner` with `clock` (host time, ns) stamping the writes.
    pub fn with_clock(inner: P, log: GoalWriteLog, clock: fn() -> u64) -> Self {
        Self {
            inner,
            finder: PacketFinder::new(),
            log,
            clock,
        }
    }

    fn observe(&mut self, bytes: &[u8], t_ns: u64) {
        self.finder.push(bytes);
        while let Some(p) = self.finder.next_packet() {
            let Ok(p) = p else { continue };
            if let Ok(ParsedInstruction::Write { addr, data }) = p.instruction()
                && addr == ct::GOAL_POSITION.addr
                && let Some(&[b0, b1, b2, b3]) = data.get(..4)
            {
                self.log.push(GoalWrite {
                    wire_time_ns: t_ns,
                    ticks: i32::from_le_bytes([b0, b1, b2, b3]),
                });
            }
        }
    }
}

impl<P: AsyncRead + Unpin> AsyncRead for WireTap<P> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let before = buf.filled().len();
        let r = Pin::new(&mut self.inner).poll_read(cx, buf);
        if let Poll::Ready(Ok(())) = r {
            let t = (self.clock)();
            let new = buf.filled().get(before..).unwrap_or_default();
            if !new.is_empty() {
                let new = new.to_vec();
                self.observe(&new, t);
            }
        }
        r
    }
}

impl<P: AsyncWrite + Unpin> AsyncWrite for WireTap<P> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }
    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use actuator::protocol::{Instruction, encode_instruction};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};

    fn packet(instruction: &Instruction<'_>) -> Vec<u8> {
        let mut out = Vec::new();
        encode_instruction(1, instruction, &mut out).unwrap();
        out
    }

    #[tokio::test]
    async fn goal_writes_are_logged_and_other_packets_pass_untouched() {
        let (mut client, servo) = tokio::io::duplex(1024);
        let log = GoalWriteLog::new(2);
        let mut tap = WireTap::with_clock(servo, log.clone(), || 42);
        let goal = (-1234i32).to_le_bytes();
        let mut bytes = packet(&Instruction::Read {
            addr: ct::PRESENT_POSITION.addr,
            len: 4,
        });
        bytes.extend(packet(&Instruction::Write {
            addr: ct::PROFILE_VELOCITY.addr,
            data: &[1, 0, 0, 0],
        }));
        let write = packet(&Instruction::Write {
            addr: ct::GOAL_POSITION.addr,
            data: &goal,
        });
        // The goal write split across two reads is logged once, when complete.
        let (a, b) = write.split_at(5);
        bytes.extend_from_slice(a);
        client.write_all(&bytes).await.unwrap();
        let mut got = vec![0u8; bytes.len()];
        tap.read_exact(&mut got).await.unwrap();
        assert_eq!(got, bytes);
        assert!(log.take().is_empty());
        client.write_all(b).await.unwrap();
        let mut rest = vec![0u8; b.len()];
        tap.read_exact(&mut rest).await.unwrap();
        assert_eq!(
            log.take(),
            vec![GoalWrite {
                wire_time_ns: 42,
                ticks: -1234
            }]
        );
        // Replies go through unchanged.
        tap.write_all(b"reply").await.unwrap();
        let mut reply = [0u8; 5];
        client.read_exact(&mut reply).await.unwrap();
        assert_eq!(&reply, b"reply");
        // A full log drops the oldest and counts it.
        for ticks in [1i32, 2, 3] {
            client
                .write_all(&packet(&Instruction::Write {
                    addr: ct::GOAL_POSITION.addr,
                    data: &ticks.to_le_bytes(),
                }))
                .await
                .unwrap();
        }
        let mut buf = [0u8; 256];
        while log.dropped() == 0 {
            let _ = tap.read(&mut buf).await.unwrap();
        }
        let kept: Vec<i32> = log.take().iter().map(|w| w.ticks).collect();
        assert_eq!(kept, vec![2, 3]);
        assert_eq!(log.dropped(), 1);
    }
}
