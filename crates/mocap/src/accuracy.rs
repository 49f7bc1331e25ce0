//! Compare contact arc lengths from markers with a reference (e.g. the virtual rig's truth).

use serde::{Deserialize, Serialize};

use crate::error::MocapError;

/// Error statistics of estimated against true arc lengths, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AccuracySummary {
    /// Frames compared (estimate present).
    pub compared: usize,
    /// Frames without an estimate (label invalid or frame refused).
    pub missing: usize,
    /// RMS of estimate − truth, mm.
    pub rms_mm: f64,
    /// Mean of estimate − truth, mm.
    pub mean_mm: f64,
    /// Largest |estimate − truth|, mm.
    pub max_abs_mm: f64,
    /// Index of the frame with the largest error.
    pub worst_index: usize,
}

/// Statistics of `estimates[i] − truth[i]` over the frames with an estimate.
pub fn compare_locations(
    estimates: &[Option<f64>],
    truth: &[f64],
) -> Result<AccuracySummary, MocapError> {
    if estimates.len() != truth.len() {
        return Err(MocapError::LengthMismatch {
            estimates: estimates.len(),
            truths: truth.len(),
        });
    }
    let mut s = AccuracySummary {
        compared: 0,
        missing: 0,
        rms_mm: f64::NAN,
        mean_mm: f64::NAN,
        max_abs_mm: 0.0,
        worst_index: 0,
    };
    let (mut sum, mut sq) = (0.0, 0.0);
    for (i, (e, t)) in estimates.iter().zip(truth).enumerate() {
        let Some(e) = e else {
            s.missing += 1;
            continue;
        };
        let d = e - t;
        s.compared += 1;
        sum += d;
        sq += d * d;
        if d.abs() > s.max_abs_mm {
            s.max_abs_mm = d.abs();
            s.worst_index = i;
        }
    }
    if s.compared > 0 {
        let n = s.compared as f64;
        s.rms_mm = (sq / n).sqrt();
        s.mean_mm = sum / n;
    }
    Ok(s)
}
