//! The read-only servo of `infer --motor`: a poll task reading Present Position, and the motor
//! input each frame takes from the newest reading.

use std::sync::Arc;
use std::time::Duration;

use actuator::driver::Xm430;
use anyhow::Context;
use clf_infer::{MotorInput, MotorStatus};
use tokio::sync::watch;

use crate::cli::InferArgs;
use crate::config::Config;
use crate::rig;

/// The newest motor reading: host time ns, tendon mm.
pub(super) type MotorReading = Option<(u64, f64)>;

pub(super) struct Motor {
    pub(super) driver: Arc<Xm430>,
    pub(super) readings: watch::Receiver<MotorReading>,
    pub(super) errors: watch::Receiver<u64>,
    pub(super) task: tokio::task::JoinHandle<()>,
    pub(super) poll_period_ns: u64,
}

pub(super) async fn open_motor(
    args: &InferArgs,
    cfg: &Config,
    path: &str,
) -> anyhow::Result<Motor> {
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
    pub(super) fn input(&self, now_ns: u64) -> MotorInput {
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

    pub(super) async fn close(self) -> u64 {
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

pub(super) fn status_name(s: MotorStatus) -> &'static str {
    match s {
        MotorStatus::Measured => "measured",
        MotorStatus::LastKnown => "last_known",
        MotorStatus::Assumed => "assumed",
        MotorStatus::Stale => "stale",
        MotorStatus::Missing => "missing",
    }
}
