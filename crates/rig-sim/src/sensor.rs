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

/// Local bending of the ribbon under the probe, as a beam on an elastic (Winkler) foundation
/// loaded at the contact point: adds to `out` the strain of each gauge, µε, averaged exactly
/// over the gauge.
///
/// An infinite beam of bending stiffness `EI` on a foundation with characteristic length
/// `1/β` under a point load `P` at `x = 0` carries `M(x) = P/(4β)·f(β|x|)` with
/// `f(u) = e^(−u)(cos u − sin u)` (Hetényi): a peak of sagging moment under the load with
/// shallow hogging lobes beside it. `f(|u|)` integrates to `sgn(u)·e^(−|u|)·sin|u|`, which gives
/// the gauge average in closed form. The load pushes the rod away from the probe, so the local
/// curvature points toward the probe: `curvature_sign` is +1 when the probe is on the +y side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactBending {
    /// Contact arc length, mm.
    pub s_c_mm: f64,
    /// Force reaching the ribbon (share × normal contact force), N.
    pub force_n: f64,
    /// +1 when the probe is on the +y side (the local curvature points toward it).
    pub curvature_sign: f64,
    /// Characteristic length 1/β, mm.
    pub length_mm: f64,
    /// Ribbon bending stiffness, N·m².
    pub ribbon_ei_nm2: f64,
}

impl ContactBending {
    /// Add the local strain to `out` (one value per gauge of `layout`).
    pub fn add_to(&self, layout: &GaugeLayout, fiber: FiberScale, out: &mut [f64]) {
        if !(self.force_n > 0.0 && self.s_c_mm.is_finite() && self.ribbon_ei_nm2 > 0.0) {
            return;
        }
        let lb = self.length_mm;
        // Peak moment P/(4β) in N·m, curvature M/EI in 1/m, strain δ·κ in µε.
        let peak_m = self.force_n * lb * 1e-3 / 4.0;
        let scale = fiber.sign * self.curvature_sign * fiber.delta_mm * 1e-3 * peak_m
            / self.ribbon_ei_nm2
            * 1e6;
        let anti = |x_mm: f64| -> f64 {
            let u = x_mm / lb;
            u.signum() * (-u.abs()).exp() * u.abs().sin()
        };
        let g = layout.length_mm;
        for (o, &c) in out.iter_mut().zip(&layout.centres_mm) {
            let x1 = c - 0.5 * g - self.s_c_mm;
            let x2 = c + 0.5 * g - self.s_c_mm;
            if x1 > 20.0 * lb || x2 < -20.0 * lb {
                continue; // e^-20 of the peak: nothing left
            }
            *o += scale * (anti(x2) - anti(x1)) * lb / g;
        }
    }
}

/// Tensile imprint of the probe on the fiber: a Gaussian peak of `peak_ue` (µε) and width
/// `sigma_mm` (1σ) at the contact point, the same sign whichever way the rod bends, averaged
/// over each gauge (8 points per gauge).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactImprint {
    /// Contact arc length, mm.
    pub s_c_mm: f64,
    /// Peak strain, µε.
    pub peak_ue: f64,
    /// Width (1σ), mm.
    pub sigma_mm: f64,
}

impl ContactImprint {
    /// Add the imprint to `out` (one value per gauge of `layout`).
    pub fn add_to(&self, layout: &GaugeLayout, out: &mut [f64]) {
        if !(self.peak_ue != 0.0 && self.s_c_mm.is_finite() && self.sigma_mm > 0.0) {
            return;
        }
        const POINTS: usize = 8;
        let g = layout.length_mm;
        let inv = 1.0 / (2.0 * self.sigma_mm * self.sigma_mm);
        for (o, &c) in out.iter_mut().zip(&layout.centres_mm) {
            if (c - self.s_c_mm).abs() > 8.0 * self.sigma_mm + g {
                continue;
            }
            let mut acc = 0.0;
            for k in 0..POINTS {
                #[allow(clippy::cast_precision_loss)] // k < 8
                let x = c - 0.5 * g + g * (k as f64 + 0.5) / POINTS as f64 - self.s_c_mm;
                acc += (-x * x * inv).exp();
            }
            #[allow(clippy::cast_precision_loss)]
            let mean = acc / POINTS as f64;
            *o += self.peak_ue * mean;
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn layout(n: usize, pitch: f64) -> GaugeLayout {
        #[allow(clippy::cast_precision_loss)]
        let centres_mm = (0..n).map(|i| 0.5 * pitch + pitch * i as f64).collect();
        GaugeLayout {
            centres_mm,
            length_mm: pitch,
        }
    }

    const FIBER: FiberScale = FiberScale {
        delta_mm: 0.16,
        sign: 1.0,
        ripple: 0.0,
    };

    fn bending(curvature_sign: f64) -> ContactBending {
        ContactBending {
            s_c_mm: 50.0,
            force_n: 0.1,
            curvature_sign,
            length_mm: 3.5,
            ribbon_ei_nm2: 1.8e-5,
        }
    }

    #[test]
    fn contact_bending_is_the_winkler_beam_moment_averaged_over_each_gauge() {
        let b = bending(1.0);
        let l = layout(200, 0.65);
        let mut out = vec![0.0; 200];
        b.add_to(&l, FIBER, &mut out);
        // Reference: the moment sampled finely and averaged over each gauge.
        let peak_ue = 0.16e-3 * (0.1 * 3.5e-3 / 4.0) / 1.8e-5 * 1e6;
        for (o, &c) in out.iter().zip(&l.centres_mm) {
            let n = 2000;
            let mut acc = 0.0;
            for k in 0..n {
                #[allow(clippy::cast_precision_loss)]
                let x = c - 0.325 + 0.65 * (f64::from(k) + 0.5) / f64::from(n) - 50.0;
                let u = x.abs() / 3.5;
                acc += (-u).exp() * (u.cos() - u.sin());
            }
            let want = peak_ue * acc / f64::from(n);
            assert!((o - want).abs() < 1e-6 * peak_ue, "at {c}: {o} vs {want}");
        }
        // A sagging peak under the load, hogging lobes beside it.
        let max = out.iter().copied().fold(f64::MIN, f64::max);
        assert!(max > 0.8 * peak_ue && max < peak_ue, "{max} vs {peak_ue}");
        assert!(out.iter().any(|&e| e < -0.15 * peak_ue));
    }

    #[test]
    fn contact_bending_follows_the_side_and_the_imprint_does_not() {
        let l = layout(200, 0.65);
        let (mut cv, mut cc) = (vec![0.0; 200], vec![0.0; 200]);
        bending(1.0).add_to(&l, FIBER, &mut cv);
        bending(-1.0).add_to(&l, FIBER, &mut cc);
        for (a, b) in cv.iter().zip(&cc) {
            assert!((a + b).abs() < 1e-12);
        }
        let imprint = ContactImprint {
            s_c_mm: 50.0,
            peak_ue: 400.0,
            sigma_mm: 1.5,
        };
        let mut out = vec![0.0; 200];
        imprint.add_to(&l, &mut out);
        assert!(out.iter().all(|&e| e >= 0.0));
        let (i, max) = out
            .iter()
            .copied()
            .enumerate()
            .fold((0, f64::MIN), |a, (i, e)| if e > a.1 { (i, e) } else { a });
        assert!(
            (l.centres_mm[i] - 50.0).abs() <= 0.65,
            "peak at {}",
            l.centres_mm[i]
        );
        assert!(max > 380.0 && max <= 400.0, "{max}");
        assert!(out[0].abs() < 1e-9 && out[199].abs() < 1e-9);
    }

    #[test]
    fn no_contact_force_adds_nothing() {
        let l = layout(50, 0.65);
        let mut out = vec![1.0; 50];
        let mut b = bending(1.0);
        b.force_n = 0.0;
        b.add_to(&l, FIBER, &mut out);
        ContactImprint {
            s_c_mm: f64::NAN,
            peak_ue: 400.0,
            sigma_mm: 1.5,
        }
        .add_to(&l, &mut out);
        assert!(out.iter().all(|&e| e == 1.0));
    }
}
