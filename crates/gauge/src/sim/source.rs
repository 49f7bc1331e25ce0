//! The true force the simulated gauge measures.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// True force along the gauge axis, as the virtual rig sees it.
pub trait ForceSource: Send + 'static {
    /// True force along the gauge axis at host time `t_ns`, N, compression positive.
    fn force_n(&mut self, t_ns: u64) -> f64;
}

impl<F: FnMut(u64) -> f64 + Send + 'static> ForceSource for F {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        self(t_ns)
    }
}

/// A constant force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantForce(pub f64);

impl ForceSource for ConstantForce {
    fn force_n(&mut self, _t_ns: u64) -> f64 {
        self.0
    }
}

/// A triangle wave from 0 up to `peak_n` and back over `period_s`, starting at `t0_ns`; useful
/// for checking a setup by eye (sign, unit, rate). Before `t0_ns` it is 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangleForce {
    /// Peak force, N (negative for tension).
    pub peak_n: f64,
    /// Full period (up and down), s.
    pub period_s: f64,
    /// Start time, ns since the epoch.
    pub t0_ns: u64,
}

impl ForceSource for TriangleForce {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        if self.period_s <= 0.0 || t_ns < self.t0_ns {
            return 0.0;
        }
        // Precision loss is irrelevant for a test waveform.
        #[allow(clippy::cast_precision_loss)]
        let t = (t_ns - self.t0_ns) as f64 * 1e-9;
        let phase = (t / self.period_s).fract();
        let up = if phase < 0.5 { phase } else { 1.0 - phase };
        self.peak_n * 2.0 * up
    }
}

/// A force that another task sets (tests, a rig that pushes values rather than being asked).
#[derive(Debug, Clone)]
pub struct SettableForce {
    bits: Arc<AtomicU64>,
}

impl SettableForce {
    /// A settable source starting at `initial_n`.
    pub fn new(initial_n: f64) -> Self {
        Self {
            bits: Arc::new(AtomicU64::new(initial_n.to_bits())),
        }
    }

    /// Set the force, N, compression positive.
    pub fn set(&self, force_n: f64) {
        self.bits.store(force_n.to_bits(), Ordering::Relaxed);
    }

    /// The force now.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.bits.load(Ordering::Relaxed))
    }
}

impl ForceSource for SettableForce {
    fn force_n(&mut self, _t_ns: u64) -> f64 {
        self.get()
    }
}
