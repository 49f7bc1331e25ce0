//! Fiber strain along the gauges (physics.md 2.6) and ODiSI-like measurement noise (2.9).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::params::{FiberParams, OdisiNoiseParams};
use crate::rod::{Equilibrium, Rod};

/// Gauge layout along the fiber.
#[derive(Debug, Clone, PartialEq)]
pub struct GaugeLayout {
    /// Arc length of each gauge centre on the rod, mm (registration offset applied).
    pub centres_mm: Vec<f64>,
    /// Gauge length (= pitch), mm.
    pub length_mm: f64,
}

impl GaugeLayout {
    /// Layout from the fiber parameters and a registration offset (mm).
    pub fn new(p: &FiberParams, registration_mm: f64) -> Self {
        #[allow(clippy::cast_precision_loss)] // gauge counts are small
        let centres_mm = (0..p.gauges)
            .map(|i| p.first_centre_mm + registration_mm + p.pitch_mm * i as f64)
            .collect();
        Self {
            centres_mm,
            length_mm: p.pitch_mm,
        }
    }
}

/// Run values of the fiber model used by [`bending_strain`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FiberScale {
    /// Fiber offset δ, mm.
    pub delta_mm: f64,
    /// Strain sign s_f for positive curvature.
    pub sign: f64,
    /// Fraction of the notch ripple the fiber sees.
    pub ripple: f64,
}

/// Noise-free mechanical strain of each gauge, µε: `s_f·δ·κ̄` with κ̄ the fiber curvature
/// averaged over the gauge, where the fiber curvature is the homogenised curvature plus
/// `ripple` times the notch ripple. Parts of a gauge outside the rod (behind the clamp or past
/// the tip) see no bending. `cumulative` is scratch space.
pub fn bending_strain(
    rod: &Rod,
    eq: &Equilibrium,
    layout: &GaugeLayout,
    fiber: FiberScale,
    cumulative: &mut Vec<f64>,
    out: &mut [f64],
) {
    let FiberScale {
        delta_mm,
        sign,
        ripple,
    } = fiber;
    let h = rod.cell_length();
    let hom = rod.homogenised_compliance();
    // Cumulative fiber angle at each node.
    cumulative.clear();
    cumulative.push(0.0);
    let mut acc = 0.0;
    for ((&dth, &m), &v) in eq
        .shape
        .dtheta
        .iter()
        .zip(&eq.shape.moment)
        .zip(&eq.shape.visc)
    {
        let hom_dth = m * hom + v;
        acc += hom_dth + ripple * (dth - hom_dth);
        cumulative.push(acc);
    }
    let n = cumulative.len() - 1;
    let angle_at = |s_m: f64| -> f64 {
        if s_m <= 0.0 || n == 0 {
            return 0.0;
        }
        let u = s_m / h;
        #[allow(clippy::cast_precision_loss)]
        if u >= n as f64 {
            return acc;
        }
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // 0 <= u < n
        let j = u.floor() as usize;
        #[allow(clippy::cast_precision_loss)]
        let t = u - j as f64;
        match (cumulative.get(j), cumulative.get(j + 1)) {
            (Some(a), Some(b)) => a + t * (b - a),
            _ => acc,
        }
    };
    let g = layout.length_mm * 1e-3;
    let scale = sign * delta_mm * 1e-3 / g * 1e6;
    for (o, &c) in out.iter_mut().zip(&layout.centres_mm) {
        let s = c * 1e-3;
        *o = scale * (angle_at(s + 0.5 * g) - angle_at(s - 0.5 * g));
    }
}

/// What happened to one frame in the noise model.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NoiseReport {
    /// Gauges set to an outlier value.
    pub outliers: usize,
    /// Gauges dropped (NaN).
    pub dropouts: usize,
}

/// Apply ODiSI-like noise to a strain frame in place, and write the quality factor.
pub fn apply_odisi_noise(
    p: &OdisiNoiseParams,
    gauge_length_mm: f64,
    rng: &mut ChaCha8Rng,
    strain: &mut [f64],
    quality: &mut Vec<f32>,
) -> NoiseReport {
    quality.clear();
    let mut report = NoiseReport::default();
    if !p.enabled {
        quality.resize(strain.len(), 1.0);
        return report;
    }
    let sigma = p.white_ue * (0.65 / gauge_length_mm).sqrt();
    // Gradient before noise: dropouts grow where the strain changes fast along the fiber.
    let n = strain.len();
    let mut grad = vec![0.0; n];
    for i in 0..n {
        let a = strain[i.saturating_sub(1)];
        let b = strain[(i + 1).min(n - 1)];
        #[allow(clippy::cast_precision_loss)]
        let span = ((i + 1).min(n - 1) - i.saturating_sub(1)).max(1) as f64;
        grad[i] = ((b - a) / (span * gauge_length_mm)).abs();
    }
    for (e, g) in strain.iter_mut().zip(grad) {
        let z: f64 = rng.sample(StandardNormal);
        *e += sigma * z;
        let mut q = p.quality_nominal - 0.3 * (g / p.dropout_gradient_ue_per_mm).min(2.0)
            + 0.01 * rng.sample::<f64, _>(StandardNormal);
        let p_drop = (p.dropout_prob * (g / p.dropout_gradient_ue_per_mm).exp()).min(0.5);
        if rng.random::<f64>() < p_drop {
            *e = f64::NAN;
            q *= 0.2;
            report.dropouts += 1;
        } else if rng.random::<f64>() < p.outlier_prob {
            let mag = rng.random_range(p.outlier_min_ue..=p.outlier_max_ue);
            *e += if rng.random::<bool>() { mag } else { -mag };
            q *= 0.6;
            report.outliers += 1;
        }
        #[allow(clippy::cast_possible_truncation)] // quality is a 0..1 figure
        quality.push(q.clamp(0.0, 1.0) as f32);
    }
    report
}

/// A smooth random pattern along the fiber (sum of a few sinusoids), scaled to `rms` µε.
pub fn smooth_pattern(rng: &mut ChaCha8Rng, centres_mm: &[f64], rms: f64) -> Vec<f64> {
    let terms: Vec<(f64, f64, f64)> = (0..6)
        .map(|_| {
            let wavelength = rng.random_range(12.0..200.0);
            let phase = rng.random_range(0.0..std::f64::consts::TAU);
            let amp: f64 = rng.sample(StandardNormal);
            (std::f64::consts::TAU / wavelength, phase, amp)
        })
        .collect();
    let mut v: Vec<f64> = centres_mm
        .iter()
        .map(|s| terms.iter().map(|(k, ph, a)| a * (k * s + ph).sin()).sum())
        .collect();
    #[allow(clippy::cast_precision_loss)]
    let current = (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    if current > 0.0 {
        for x in &mut v {
            *x *= rms / current;
        }
    }
    v
}
