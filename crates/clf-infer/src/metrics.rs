//! Offline metrics, as the paper's Evaluation Metrics section defines them, plus latency.
//!
//! One implementation for `clf-rig replay`, the summaries and the Python package
//! (`clf_rig.metrics` calls these functions through the bindings). Sums are numpy's (pairwise,
//! [`sum`]), so the Python cross-validation gives the numbers it gave when it computed them in
//! numpy, to the bit.
//!
//! * **ROC-AUC** of the contact probability against the ground-truth label, threshold-free:
//!   the trapezoidal area under the ROC curve with one step per distinct score (ties count one
//!   half), as scikit-learn's `roc_auc_score`. Undefined (`None`) when the labels hold one
//!   class only.
//! * **Precision** `TP / (TP + FP)` and **recall** `TP / (TP + FN)` of the thresholded
//!   decision (`probability >= threshold`); undefined (`None`, JSON `null`) when the
//!   denominator is zero, as the Python package reports NaN (never a silent 0 or 1).
//! * **Force MAE** `mean |F - max_j tau_j|` and **localisation MAE** `mean |s_c - s_{j*}|` over
//!   the ground-truth contact frames (the paper evaluates the regressor on the contact frames of
//!   the held-out test id, independently of the classifier); [`mae`] needs finite values, and
//!   replay leaves out the pairs without a finite truth ([`ErrorPairs`]). This needs the regressor output on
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

/// Why a metric could not be computed from its inputs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    #[error("{a} and {b} differ in length: {len_a} vs {len_b}")]
    Length {
        a: &'static str,
        b: &'static str,
        len_a: usize,
        len_b: usize,
    },
    #[error("score must be finite (score[{index}] is {value})")]
    NonFiniteScore { index: usize, value: f64 },
    #[error("mae needs finite values (pair {index} is {truth} vs {predicted})")]
    NonFiniteError {
        index: usize,
        truth: f64,
        predicted: f64,
    },
}

fn same_length(
    a: &'static str,
    len_a: usize,
    b: &'static str,
    len_b: usize,
) -> Result<(), MetricsError> {
    if len_a == len_b {
        Ok(())
    } else {
        Err(MetricsError::Length { a, b, len_a, len_b })
    }
}

fn pairwise(v: &[f64]) -> f64 {
    const BLOCK: usize = 128;
    let n = v.len();
    if n < 8 {
        v.iter().fold(0.0, |r, &x| r + x)
    } else if n <= BLOCK {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&v[..8]);
        let whole = n - n % 8;
        for chunk in v[8..whole].chunks_exact(8) {
            for (acc, &x) in r.iter_mut().zip(chunk) {
                *acc += x;
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &v[whole..] {
            res += x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise(&v[..n2]) + pairwise(&v[n2..])
    }
}

/// The sum of `v` as numpy's `np.sum` adds a float64 array (pairwise, eight accumulators per
/// block of up to 128 values), to the bit: the metrics are defined on these sums, and the
/// Python package's numbers stay those it computed with numpy.
pub fn sum(v: &[f64]) -> f64 {
    0.0 + pairwise(v)
}

/// `np.mean`: [`sum`] over the count; `None` when empty.
pub fn mean(v: &[f64]) -> Option<f64> {
    #[allow(clippy::cast_precision_loss)]
    (!v.is_empty()).then(|| sum(v) / v.len() as f64)
}

/// The mean of the finite values of `v` (`None` when there is none): the paper's mean row over
/// folds, a fold whose metric is undefined left out.
pub fn mean_of_finite(v: &[f64]) -> Option<f64> {
    let good: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    mean(&good)
}

/// False- and true-positive rates of a ROC curve.
pub type RocCurve = (Vec<f64>, Vec<f64>);

/// The ROC curve: false- and true-positive rates as the threshold sweeps down through the
/// scores, one point per distinct score (ties form one step), from (0, 0) to (1, 1). `None`
/// when the labels hold one class only.
pub fn roc_curve(labels: &[bool], scores: &[f64]) -> Result<Option<RocCurve>, MetricsError> {
    same_length("labels", labels.len(), "scores", scores.len())?;
    if let Some(index) = scores.iter().position(|s| !s.is_finite()) {
        return Err(MetricsError::NonFiniteScore {
            index,
            value: scores[index],
        });
    }
    let pos = labels.iter().filter(|&&l| l).count();
    let neg = labels.len() - pos;
    if pos == 0 || neg == 0 {
        return Ok(None);
    }
    // Descending score, stable (ties keep their order; they end up in one step anyway).
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| {
        scores[b]
            .partial_cmp(&scores[a])
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    #[allow(clippy::cast_precision_loss)]
    let (p, n) = (pos as f64, neg as f64);
    let (mut fpr, mut tpr) = (vec![0.0], vec![0.0]);
    let (mut tp, mut fp) = (0u64, 0u64);
    for (k, &i) in idx.iter().enumerate() {
        if labels[i] {
            tp += 1;
        } else {
            fp += 1;
        }
        let last_of_tie = idx.get(k + 1).is_none_or(|&next| scores[next] != scores[i]);
        if last_of_tie {
            #[allow(clippy::cast_precision_loss)]
            {
                tpr.push(tp as f64 / p);
                fpr.push(fp as f64 / n);
            }
        }
    }
    Ok(Some((fpr, tpr)))
}

/// ROC-AUC of `scores` for binary `labels`: the trapezoidal area under [`roc_curve`] (ties
/// count one half, as scikit-learn's `roc_auc_score`). `None` with a single class.
pub fn roc_auc(labels: &[bool], scores: &[f64]) -> Result<Option<f64>, MetricsError> {
    let Some((fpr, tpr)) = roc_curve(labels, scores)? else {
        return Ok(None);
    };
    let areas: Vec<f64> = fpr
        .windows(2)
        .zip(tpr.windows(2))
        .map(|(f, t)| (f[1] - f[0]) * (t[1] + t[0]) / 2.0)
        .collect();
    Ok(Some(sum(&areas)))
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

    /// The counts of paired decisions.
    pub fn from_pairs(truth: &[bool], predicted: &[bool]) -> Result<Self, MetricsError> {
        same_length("truth", truth.len(), "predicted", predicted.len())?;
        let mut c = Self::default();
        for (&t, &p) in truth.iter().zip(predicted) {
            c.push(t, p);
        }
        Ok(c)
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

/// Mean absolute error `mean |truth - predicted|` ([`mean`] of the errors); `None` with no
/// pair. Every value must be finite: choose the frames to score first.
pub fn mae(truth: &[f64], predicted: &[f64]) -> Result<Option<f64>, MetricsError> {
    same_length("truth", truth.len(), "predicted", predicted.len())?;
    let mut errors = Vec::with_capacity(truth.len());
    for (index, (&t, &p)) in truth.iter().zip(predicted).enumerate() {
        if !(t.is_finite() && p.is_finite()) {
            return Err(MetricsError::NonFiniteError {
                index,
                truth: t,
                predicted: p,
            });
        }
        errors.push((t - p).abs());
    }
    Ok(mean(&errors))
}

/// Pairs `(truth, predicted)` collected for [`mae`]; pairs with a non-finite value (a frame
/// without a known true location) are left out and not counted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ErrorPairs {
    truth: Vec<f64>,
    predicted: Vec<f64>,
}

impl ErrorPairs {
    pub fn push(&mut self, truth: f64, predicted: f64) {
        if truth.is_finite() && predicted.is_finite() {
            self.truth.push(truth);
            self.predicted.push(predicted);
        }
    }

    pub fn count(&self) -> u64 {
        self.truth.len() as u64
    }

    /// [`mae`] of the pairs kept; `None` with none.
    pub fn mae(&self) -> Option<f64> {
        mae(&self.truth, &self.predicted).ok().flatten()
    }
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
    force: ErrorPairs,
    loc: ErrorPairs,
    refined: ErrorPairs,
    cascade_force: ErrorPairs,
    cascade_loc: ErrorPairs,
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
            // Labels and scores are pushed in pairs; a non-finite probability is no AUC.
            roc_auc: roc_auc(&self.labels, &self.scores).ok().flatten(),
            precision: self.confusion.precision(),
            recall: self.confusion.recall(),
            force_mae_n: self.force.mae(),
            loc_mae_mm: self.loc.mae(),
            refined_loc_mae_mm: self.refined.mae(),
            cascade_force_mae_n: self.cascade_force.mae(),
            cascade_loc_mae_mm: self.cascade_loc.mae(),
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
        assert_eq!(roc_auc(&labels, &scores), Ok(Some(3.5 / 4.0)));
        assert_eq!(roc_auc(&[true, true], &[0.1, 0.2]), Ok(None));
        assert_eq!(roc_auc(&[true, false], &[0.1, 0.2]), Ok(Some(0.0)));
        assert!(matches!(
            roc_auc(&[true, false], &[f64::NAN, 0.2]),
            Err(MetricsError::NonFiniteScore { index: 0, .. })
        ));
        assert!(matches!(
            roc_auc(&[true], &[0.1, 0.2]),
            Err(MetricsError::Length { .. })
        ));
        let (fpr, tpr) = roc_curve(&labels, &scores).unwrap().unwrap();
        assert_eq!(fpr, vec![0.0, 0.0, 0.5, 1.0]);
        assert_eq!(tpr, vec![0.0, 0.5, 1.0, 1.0]);
    }

    #[test]
    fn precision_recall_and_zero_division() {
        let c = Confusion::from_pairs(
            &[true, true, false, false, true],
            &[true, false, true, false, true],
        )
        .unwrap();
        assert_eq!((c.tp, c.fp, c.tn, c.fn_), (2, 1, 1, 1));
        assert!((c.precision().unwrap() - 2.0 / 3.0).abs() < 1e-15);
        assert!((c.recall().unwrap() - 2.0 / 3.0).abs() < 1e-15);
        let none = Confusion::from_pairs(&[true], &[false]).unwrap();
        assert_eq!(none.precision(), None);
        assert_eq!(none.recall(), Some(0.0));
        assert_eq!(
            Confusion::from_pairs(&[false], &[false]).unwrap().recall(),
            None
        );
        assert!(Confusion::from_pairs(&[false], &[]).is_err());
    }

    #[test]
    fn sums_are_numpys_pairwise_sums() {
        // 0.1 + ... in eight accumulators: not the left-to-right sum of the same values.
        let v: Vec<f64> = (0..1000).map(|i| 0.1 * f64::from(i % 7) + 1e-3).collect();
        let seq = v.iter().fold(0.0, |a, &b| a + b);
        let pw = sum(&v);
        assert!((pw - seq).abs() < 1e-9);
        // Small arrays add left to right.
        assert_eq!(sum(&[0.1, 0.2, 0.3]), 0.1 + 0.2 + 0.3);
        assert_eq!(sum(&[]), 0.0);
        assert_eq!(mean(&[]), None);
        assert_eq!(mean(&[1.0, 2.0]), Some(1.5));
        assert_eq!(mean_of_finite(&[1.0, f64::NAN, 3.0]), Some(2.0));
        assert_eq!(mean_of_finite(&[f64::NAN]), None);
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
    fn mae_refuses_non_finite_and_pairs_leave_them_out() {
        assert_eq!(mae(&[1.0, 3.0], &[2.0, 0.0]), Ok(Some(2.0)));
        assert_eq!(mae(&[], &[]), Ok(None));
        assert!(matches!(
            mae(&[1.0, f64::NAN], &[2.0, 0.0]),
            Err(MetricsError::NonFiniteError { index: 1, .. })
        ));
        assert!(matches!(mae(&[1.0], &[]), Err(MetricsError::Length { .. })));
        let mut p = ErrorPairs::default();
        p.push(1.0, 2.0);
        p.push(f64::NAN, 0.0);
        p.push(3.0, 0.0);
        assert_eq!((p.count(), p.mae()), (2, Some(2.0)));
    }
}
