//! Offline metrics, as the paper's Evaluation Metrics section defines them, plus latency.
//!
//! * **ROC-AUC** of the contact probability against the ground-truth label, threshold-free:
//!   the Mann–Whitney statistic with ties counted one half, which equals the trapezoidal area
//!   under the ROC curve that scikit-learn's `roc_auc_score` computes. Undefined (`None`) when
//!   the labels hold one class only.
//! * **Precision** `TP / (TP + FP)` and **recall** `TP / (TP + FN)` of the thresholded
//!   decision (`probability >= threshold`); undefined (`None`, JSON `null`) when the
//!   denominator is zero, as the Python package reports NaN (never a silent 0 or 1).
//! * **Force MAE** `mean |F - max_j tau_j|` and **localisation MAE** `mean |s_c - s_{j*}|` over
//!   the ground-truth contact frames (the paper evaluates the regressor on the contact frames of
//!   the held-out test id, independently of the classifier). This needs the regressor output on
//!   every ground-truth contact frame: replay with
//!   [`crate::Cascade::estimate_with`]`(frame, motor, truth.contact)` (or
//!   [`crate::RegressorPolicy::Always`]). Frames
//!   with contact but no regressor output are counted in `contact_frames_without_regression`.
//!   Localisation needs a finite true location.
//! * **Cascade MAEs** (`cascade_force_mae_n`, `cascade_loc_mae_mm`): the same errors over the
//!   frames the cascade would actually report, true positives only.
//! * **Refined localisation MAE** uses the parabola-refined location.
//! * **Latency percentiles**: linear interpolation between order statistics (numpy's default).

use serde::Serialize;

use crate::cascade::Estimate;

/// ROC-AUC of `scores` for binary `labels` (`None` with a single class or mismatched lengths).
pub fn roc_auc(labels: &[bool], scores: &[f64]) -> Option<f64> {
    if labels.len() != scores.len() {
        return None;
    }
    let pos = labels.iter().filter(|&&l| l).count();
    let neg = labels.len() - pos;
    if pos == 0 || neg == 0 {
        return None;
    }
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    // Sum of the (average, 1-based) ranks of the positives.
    let mut rank_sum = 0.0f64;
    let mut i = 0;
    while i < idx.len() {
        let mut j = i + 1;
        while j < idx.len() && scores[idx[j]] == scores[idx[i]] {
            j += 1;
        }
        #[allow(clippy::cast_precision_loss)]
        let avg = (i + 1 + j) as f64 / 2.0;
        let p = idx[i..j].iter().filter(|&&k| labels[k]).count();
        #[allow(clippy::cast_precision_loss)]
        let pf = p as f64;
        rank_sum += avg * pf;
        i = j;
    }
    #[allow(clippy::cast_precision_loss)]
    let (p, n) = (pos as f64, neg as f64);
    Some((rank_sum - p * (p + 1.0) / 2.0) / (p * n))
}

/// Confusion counts of a binary decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Confusion {
    pub tp: u64,
    pub fp: u64,
    pub tn: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
}

impl Confusion {
    pub fn push(&mut self, truth: bool, predicted: bool) {
        match (truth, predicted) {
            (true, true) => self.tp += 1,
            (false, true) => self.fp += 1,
            (false, false) => self.tn += 1,
            (true, false) => self.fn_ += 1,
        }
    }

    pub fn from_pairs(truth: &[bool], predicted: &[bool]) -> Self {
        let mut c = Self::default();
        for (&t, &p) in truth.iter().zip(predicted) {
            c.push(t, p);
        }
        c
    }

    /// `TP / (TP + FP)`; `None` when nothing was predicted positive.
    pub fn precision(&self) -> Option<f64> {
        ratio(self.tp, self.tp + self.fp)
    }

    /// `TP / (TP + FN)`; `None` when there is no positive.
    pub fn recall(&self) -> Option<f64> {
        ratio(self.tp, self.tp + self.fn_)
    }
}

fn ratio(a: u64, b: u64) -> Option<f64> {
    #[allow(clippy::cast_precision_loss)]
    (b > 0).then(|| a as f64 / b as f64)
}

/// Running mean of absolute errors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Mae {
    sum: f64,
    n: u64,
}

impl Mae {
    pub fn push(&mut self, truth: f64, predicted: f64) {
        let e = (truth - predicted).abs();
        if e.is_finite() {
            self.sum += e;
            self.n += 1;
        }
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    /// `None` with no sample.
    pub fn value(&self) -> Option<f64> {
        #[allow(clippy::cast_precision_loss)]
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

/// Mean absolute error of pairs `(truth, predicted)`; non-finite pairs are skipped.
pub fn mean_absolute_error(pairs: impl IntoIterator<Item = (f64, f64)>) -> Option<f64> {
    let mut m = Mae::default();
    for (t, p) in pairs {
        m.push(t, p);
    }
    m.value()
}

/// `q`-th percentile (0..=100) of sorted data, linear interpolation (numpy's default).
pub fn percentile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    #[allow(clippy::cast_precision_loss)]
    let pos = (q.clamp(0.0, 100.0) / 100.0) * last as f64;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(last);
    #[allow(clippy::cast_precision_loss)]
    let frac = pos - lo as f64;
    let (a, b) = (*sorted.get(lo)?, *sorted.get(hi)?);
    Some(a + (b - a) * frac)
}

/// Latency distribution, µs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencySummary {
    pub count: usize,
    pub mean_us: f64,
    pub min_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl LatencySummary {
    /// From latencies in nanoseconds; `None` when empty.
    pub fn from_ns(samples_ns: &[u64]) -> Option<Self> {
        #[allow(clippy::cast_precision_loss)]
        let mut us: Vec<f64> = samples_ns.iter().map(|&n| n as f64 / 1000.0).collect();
        us.sort_by(f64::total_cmp);
        #[allow(clippy::cast_precision_loss)]
        let mean = us.iter().sum::<f64>() / us.len().max(1) as f64;
        Some(Self {
            count: us.len(),
            mean_us: mean,
            min_us: *us.first()?,
            p50_us: percentile_sorted(&us, 50.0)?,
            p90_us: percentile_sorted(&us, 90.0)?,
            p99_us: percentile_sorted(&us, 99.0)?,
            p999_us: percentile_sorted(&us, 99.9)?,
            max_us: *us.last()?,
        })
    }
}

/// Ground truth for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub contact: bool,
    /// Measured contact force, N.
    pub force_n: f64,
    /// Contact arc length, mm (NaN when unknown or no contact).
    pub location_mm: f64,
}

/// The metrics of one replay (keys as the Python package's `report.json` where they overlap).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayMetrics {
    /// Frames offered.
    pub frames: u64,
    /// Frames that produced an estimate.
    pub estimated: u64,
    /// Frames refused (preprocessing, classifier or regressor error).
    pub refused: u64,
    pub contact_frames: u64,
    pub roc_auc: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub force_mae_n: Option<f64>,
    pub loc_mae_mm: Option<f64>,
    pub refined_loc_mae_mm: Option<f64>,
    pub cascade_force_mae_n: Option<f64>,
    pub cascade_loc_mae_mm: Option<f64>,
    pub force_samples: u64,
    pub loc_samples: u64,
    pub contact_frames_without_regression: u64,
    pub confusion: Confusion,
    pub latency: Option<LatencySummary>,
}

/// Collects per-frame outcomes of a replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayAccumulator {
    labels: Vec<bool>,
    scores: Vec<f64>,
    confusion: Confusion,
    force: Mae,
    loc: Mae,
    refined: Mae,
    cascade_force: Mae,
    cascade_loc: Mae,
    frames: u64,
    refused: u64,
    contact_frames: u64,
    no_regression: u64,
    latencies_ns: Vec<u64>,
}

impl ReplayAccumulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Record a frame that produced an estimate.
    pub fn push(&mut self, truth: &Truth, est: &Estimate) {
        self.frames += 1;
        self.labels.push(truth.contact);
        self.scores.push(est.contact_probability);
        self.confusion.push(truth.contact, est.contact);
        if !truth.contact {
            return;
        }
        self.contact_frames += 1;
        let (Some(f), Some(l), Some(r)) = (est.force_n, est.location_mm, est.refined_location_mm)
        else {
            self.no_regression += 1;
            return;
        };
        self.force.push(truth.force_n, f);
        self.loc.push(truth.location_mm, l);
        self.refined.push(truth.location_mm, r);
        if est.contact {
            self.cascade_force.push(truth.force_n, f);
            self.cascade_loc.push(truth.location_mm, l);
        }
    }

    /// Record a frame that was refused.
    pub fn push_refused(&mut self, truth: &Truth) {
        self.frames += 1;
        self.refused += 1;
        if truth.contact {
            self.contact_frames += 1;
            self.no_regression += 1;
        }
    }

    /// Record the cascade latency of one frame, ns.
    pub fn push_latency_ns(&mut self, ns: u64) {
        self.latencies_ns.push(ns);
    }

    pub fn finish(&self) -> ReplayMetrics {
        ReplayMetrics {
            frames: self.frames,
            estimated: self.frames - self.refused,
            refused: self.refused,
            contact_frames: self.contact_frames,
            roc_auc: roc_auc(&self.labels, &self.scores),
            precision: self.confusion.precision(),
            recall: self.confusion.recall(),
            force_mae_n: self.force.value(),
            loc_mae_mm: self.loc.value(),
            refined_loc_mae_mm: self.refined.value(),
            cascade_force_mae_n: self.cascade_force.value(),
            cascade_loc_mae_mm: self.cascade_loc.value(),
            force_samples: self.force.count(),
            loc_samples: self.loc.count(),
            contact_frames_without_regression: self.no_regression,
            confusion: self.confusion,
            latency: LatencySummary::from_ns(&self.latencies_ns),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_matches_hand_counts() {
        // pairs (pos, neg): (0.9 > 0.1), (0.9 > 0.5), (0.5 = 0.5 → ½), (0.5 > 0.1)
        let labels = [true, false, true, false];
        let scores = [0.9, 0.1, 0.5, 0.5];
        assert_eq!(roc_auc(&labels, &scores), Some(3.5 / 4.0));
        assert_eq!(roc_auc(&[true, true], &[0.1, 0.2]), None);
        assert_eq!(roc_auc(&[true, false], &[0.1, 0.2]), Some(0.0));
    }

    #[test]
    fn precision_recall_and_zero_division() {
        let c = Confusion::from_pairs(
            &[true, true, false, false, true],
            &[true, false, true, false, true],
        );
        assert_eq!((c.tp, c.fp, c.tn, c.fn_), (2, 1, 1, 1));
        assert!((c.precision().unwrap() - 2.0 / 3.0).abs() < 1e-15);
        assert!((c.recall().unwrap() - 2.0 / 3.0).abs() < 1e-15);
        let none = Confusion::from_pairs(&[true], &[false]);
        assert_eq!(none.precision(), None);
        assert_eq!(none.recall(), Some(0.0));
        assert_eq!(Confusion::from_pairs(&[false], &[false]).recall(), None);
    }

    #[test]
    fn percentiles_interpolate_like_numpy() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        // numpy.percentile(range(1, 11), [50, 90, 99]) = 5.5, 9.1, 9.91
        assert!((percentile_sorted(&v, 50.0).unwrap() - 5.5).abs() < 1e-12);
        assert!((percentile_sorted(&v, 90.0).unwrap() - 9.1).abs() < 1e-12);
        assert!((percentile_sorted(&v, 99.0).unwrap() - 9.91).abs() < 1e-12);
        assert_eq!(percentile_sorted(&[], 50.0), None);
        let s = LatencySummary::from_ns(&[1000, 3000, 2000]).unwrap();
        assert_eq!(
            (s.min_us, s.p50_us, s.max_us, s.mean_us),
            (1.0, 2.0, 3.0, 2.0)
        );
    }

    #[test]
    fn mae_skips_non_finite() {
        assert_eq!(
            mean_absolute_error([(1.0, 2.0), (f64::NAN, 0.0), (3.0, 0.0)]),
            Some(2.0)
        );
        assert_eq!(mean_absolute_error([]), None);
    }
}
