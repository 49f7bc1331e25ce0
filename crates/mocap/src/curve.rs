//! Planar centreline from a piecewise-linear curvature profile, parametrised by arc length.
//!
//! θ(s) = ∫κ is piecewise quadratic and evaluated exactly; x(s), y(s) = ∫(cos θ, sin θ) are
//! integrated by Simpson's rule on cells of at most `step` mm. The base is clamped at the origin
//! with tangent +x. Arc length is exact by construction (the curve is inextensible).

use serde::{Deserialize, Serialize};

use crate::error::MocapError;

/// Curvature κ(s) (1/mm, positive bends toward +y), linear between nodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvatureProfile {
    nodes_mm: Vec<f64>,
    kappa_per_mm: Vec<f64>,
    theta_at_nodes: Vec<f64>,
}

impl CurvatureProfile {
    /// A profile from node arc lengths (first 0, strictly increasing) and curvatures there.
    pub fn new(nodes_mm: Vec<f64>, kappa_per_mm: Vec<f64>) -> Result<Self, MocapError> {
        if nodes_mm.len() < 2 || nodes_mm.len() != kappa_per_mm.len() {
            return Err(MocapError::InvalidConfig {
                field: "curvature nodes",
                value: nodes_mm.len() as f64,
                reason: "need at least 2 nodes and one curvature per node",
            });
        }
        if nodes_mm.first().copied() != Some(0.0) {
            return Err(MocapError::InvalidConfig {
                field: "curvature nodes",
                value: nodes_mm.first().copied().unwrap_or(f64::NAN),
                reason: "the first node must be at s = 0",
            });
        }
        for w in nodes_mm.windows(2) {
            if w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) {
                return Err(MocapError::InvalidConfig {
                    field: "curvature nodes",
                    value: w[1],
                    reason: "nodes must increase strictly",
                });
            }
        }
        let mut p = Self {
            nodes_mm,
            kappa_per_mm,
            theta_at_nodes: Vec::new(),
        };
        p.update_angles();
        Ok(p)
    }

    fn update_angles(&mut self) {
        let mut theta = Vec::with_capacity(self.nodes_mm.len());
        let mut acc = 0.0;
        theta.push(0.0);
        for j in 1..self.nodes_mm.len() {
            let h = self.nodes_mm[j] - self.nodes_mm[j - 1];
            acc += 0.5 * h * (self.kappa_per_mm[j] + self.kappa_per_mm[j - 1]);
            theta.push(acc);
        }
        self.theta_at_nodes = theta;
    }

    /// Replace the curvatures (same nodes). Panics never: extra or missing values are ignored.
    pub(crate) fn set_kappa(&mut self, kappa: &[f64]) {
        for (k, v) in self.kappa_per_mm.iter_mut().zip(kappa) {
            *k = *v;
        }
        self.update_angles();
    }

    /// Node arc lengths, mm.
    pub fn nodes_mm(&self) -> &[f64] {
        &self.nodes_mm
    }

    /// Curvature at the nodes, 1/mm.
    pub fn kappa_per_mm(&self) -> &[f64] {
        &self.kappa_per_mm
    }

    /// Index j of the segment [node j, node j+1] holding s (clamped to the first/last one).
    fn segment(&self, s: f64) -> usize {
        let last = self.nodes_mm.len() - 2;
        match self.nodes_mm.iter().position(|&n| n > s) {
            Some(0) => 0,
            Some(i) => (i - 1).min(last),
            None => last,
        }
    }

    /// κ(s), 1/mm (linear extrapolation outside the nodes).
    pub fn curvature(&self, s: f64) -> f64 {
        let j = self.segment(s);
        let (s0, s1) = (self.nodes_mm[j], self.nodes_mm[j + 1]);
        let (k0, k1) = (self.kappa_per_mm[j], self.kappa_per_mm[j + 1]);
        k0 + (k1 - k0) * (s - s0) / (s1 - s0)
    }

    /// Tangent angle θ(s) = ∫₀ˢ κ, rad.
    pub fn angle(&self, s: f64) -> f64 {
        let j = self.segment(s);
        let (s0, s1) = (self.nodes_mm[j], self.nodes_mm[j + 1]);
        let (k0, k1) = (self.kappa_per_mm[j], self.kappa_per_mm[j + 1]);
        let u = s - s0;
        self.theta_at_nodes[j] + k0 * u + 0.5 * (k1 - k0) / (s1 - s0) * u * u
    }

    /// Simpson step of (x, y) from `a` to `b`.
    fn simpson(&self, a: f64, b: f64) -> [f64; 2] {
        let (t0, tm, t1) = (self.angle(a), self.angle(0.5 * (a + b)), self.angle(b));
        let w = (b - a) / 6.0;
        [
            w * (t0.cos() + 4.0 * tm.cos() + t1.cos()),
            w * (t0.sin() + 4.0 * tm.sin() + t1.sin()),
        ]
    }

    /// End of the integration cell starting at `at`: at most `step` on, never past `target`
    /// or the next node (θ is one polynomial per cell, so Simpson stays accurate).
    fn cell_end(&self, at: f64, step: f64, target: f64) -> f64 {
        let node = self
            .nodes_mm
            .iter()
            .copied()
            .find(|&n| n > at)
            .unwrap_or(f64::INFINITY);
        (at + step).min(target).min(node)
    }

    /// Centreline positions at increasing arc lengths `s` (mm), integrating with cells of at
    /// most `step` mm that end at every node. Values of `s` must be sorted ascending and
    /// non-negative.
    pub(crate) fn positions_at(&self, s: &[f64], step: f64) -> Vec<[f64; 2]> {
        let mut out = Vec::with_capacity(s.len());
        let (mut x, mut y, mut at) = (0.0, 0.0, 0.0);
        for &target in s {
            while at < target {
                let next = self.cell_end(at, step, target);
                let d = self.simpson(at, next);
                x += d[0];
                y += d[1];
                at = next;
            }
            out.push([x, y]);
        }
        out
    }
}

impl CurvatureProfile {
    /// Φ_j(s) = ∫₀ˢ φ_j, the integral of the hat function of node j (so θ = Σ κ_j Φ_j).
    fn hat_integral(&self, j: usize, s: f64) -> f64 {
        let n = &self.nodes_mm;
        let b = n[j];
        let mut acc = 0.0;
        if j > 0 {
            let a = n[j - 1];
            if s <= a {
                return 0.0;
            }
            let u = s.min(b) - a;
            acc += 0.5 * u * u / (b - a);
        }
        if j + 1 < n.len() && s > b {
            let c = n[j + 1];
            let u = s.min(c) - b;
            acc += u - 0.5 * u * u / (c - b);
        }
        acc
    }

    /// Centreline positions at increasing arc lengths `s` and their derivatives with respect to
    /// every node curvature: `jac[i][j] = ∂p(s_i)/∂κ_j = ∫₀^{s_i} Φ_j(u) (−sin θ, cos θ) du`.
    pub(crate) fn positions_and_jacobian(
        &self,
        s: &[f64],
        step: f64,
    ) -> (Vec<[f64; 2]>, Vec<Vec<[f64; 2]>>) {
        let nk = self.nodes_mm.len();
        let mut pos = Vec::with_capacity(s.len());
        let mut jac = Vec::with_capacity(s.len());
        let (mut x, mut y, mut at) = (0.0, 0.0, 0.0);
        let mut d = vec![[0.0f64; 2]; nk];
        // Φ_j is the full hat area for nodes wholly behind u, zero for nodes ahead of it.
        let full: Vec<f64> = (0..nk)
            .map(|j| self.hat_integral(j, self.nodes_mm[nk - 1]))
            .collect();
        let integrand = |u: f64, w: f64, x: &mut f64, y: &mut f64, d: &mut [[f64; 2]]| {
            let k = self.segment(u);
            let th = self.angle(u);
            let (sn, cs) = th.sin_cos();
            *x += w * cs;
            *y += w * sn;
            let (ws, wc) = (w * sn, w * cs);
            for (j, dj) in d.iter_mut().enumerate().take((k + 2).min(nk)) {
                let phi = if j < k {
                    full[j]
                } else {
                    self.hat_integral(j, u)
                };
                dj[0] -= phi * ws;
                dj[1] += phi * wc;
            }
        };
        for &target in s {
            while at < target {
                let next = self.cell_end(at, step, target);
                let h = (next - at) / 6.0;
                integrand(at, h, &mut x, &mut y, &mut d);
                integrand(0.5 * (at + next), 4.0 * h, &mut x, &mut y, &mut d);
                integrand(next, h, &mut x, &mut y, &mut d);
                at = next;
            }
            pos.push([x, y]);
            jac.push(d.clone());
        }
        (pos, jac)
    }
}

/// A sampled centreline in the bending plane of the base frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanarCurve {
    profile: CurvatureProfile,
    length_mm: f64,
    step_mm: f64,
    points: Vec<[f64; 2]>,
}

impl PlanarCurve {
    /// Integrate `profile` over [0, length] with cells of about `step` mm.
    pub fn new(profile: CurvatureProfile, length_mm: f64, step_mm: f64) -> Self {
        let cells = ((length_mm / step_mm).ceil() as usize).max(1);
        let step = length_mm / cells as f64;
        let s: Vec<f64> = (0..=cells).map(|k| k as f64 * step).collect();
        let points = profile.positions_at(&s, step);
        Self {
            profile,
            length_mm,
            step_mm: step,
            points,
        }
    }

    /// The curvature profile.
    pub fn profile(&self) -> &CurvatureProfile {
        &self.profile
    }

    /// Length, mm.
    pub fn length_mm(&self) -> f64 {
        self.length_mm
    }

    /// Sample spacing, mm.
    pub fn step_mm(&self) -> f64 {
        self.step_mm
    }

    /// Samples at s = k · step, k = 0..=n.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Position at arc length s (clamped to [0, L]), mm.
    pub fn point(&self, s: f64) -> [f64; 2] {
        let s = s.clamp(0.0, self.length_mm);
        let n = self.points.len().saturating_sub(1);
        let k = ((s / self.step_mm).floor() as usize).min(n.saturating_sub(1));
        let s0 = k as f64 * self.step_mm;
        let base = self.points.get(k).copied().unwrap_or([0.0, 0.0]);
        if s <= s0 {
            return base;
        }
        let d = self.profile.simpson(s0, s);
        [base[0] + d[0], base[1] + d[1]]
    }

    /// Tangent angle at s, rad.
    pub fn angle(&self, s: f64) -> f64 {
        self.profile.angle(s.clamp(0.0, self.length_mm))
    }

    /// Curvature at s, 1/mm.
    pub fn curvature(&self, s: f64) -> f64 {
        self.profile.curvature(s.clamp(0.0, self.length_mm))
    }

    /// Closest point of the centreline to `c`: (s, distance). Global search over the samples,
    /// then golden-section refinement in the neighbouring cells.
    pub fn closest(&self, c: [f64; 2]) -> (f64, f64) {
        let d2 = |p: [f64; 2]| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2);
        let mut best = (0usize, f64::INFINITY);
        for (k, p) in self.points.iter().enumerate() {
            let d = d2(*p);
            if d < best.1 {
                best = (k, d);
            }
        }
        let sk = best.0 as f64 * self.step_mm;
        let (mut a, mut b) = (
            (sk - self.step_mm).max(0.0),
            (sk + self.step_mm).min(self.length_mm),
        );
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let f = |s: f64| d2(self.point(s));
        let mut x1 = b - g * (b - a);
        let mut x2 = a + g * (b - a);
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..60 {
            if f1 < f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - g * (b - a);
                f1 = f(x1);
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + g * (b - a);
                f2 = f(x2);
            }
        }
        // The ends of the bracket are candidates too (closest point at the base or tip).
        let mut s = 0.5 * (a + b);
        let mut dist = f(s);
        for e in [0.0, self.length_mm] {
            let de = f(e);
            if de < dist {
                s = e;
                dist = de;
            }
        }
        (s, dist.sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_curvature_is_a_circular_arc() {
        let k = 0.01;
        let p = CurvatureProfile::new(vec![0.0, 85.0, 170.0], vec![k, k, k]).unwrap();
        let c = PlanarCurve::new(p, 170.0, 0.5);
        for s in [0.0, 13.3, 85.0, 120.7, 170.0] {
            let q = c.point(s);
            let ex = [(k * s).sin() / k, (1.0 - (k * s).cos()) / k];
            assert!(
                (q[0] - ex[0]).abs() < 1e-9 && (q[1] - ex[1]).abs() < 1e-9,
                "{s}"
            );
            assert!((c.angle(s) - k * s).abs() < 1e-12);
        }
        // closest point to a point on the concave normal at s = 100 is s = 100
        let s0 = 100.0;
        let n = [-(k * s0).sin(), (k * s0).cos()];
        let q = c.point(s0);
        let (s, d) = c.closest([q[0] + 9.5 * n[0], q[1] + 9.5 * n[1]]);
        assert!((s - s0).abs() < 1e-6 && (d - 9.5).abs() < 1e-9, "{s} {d}");
    }

    #[test]
    fn linear_curvature_angle_is_quadratic() {
        let p = CurvatureProfile::new(vec![0.0, 100.0], vec![0.02, 0.0]).unwrap();
        // θ(s) = 0.02 s − 0.0001 s²
        for s in [0.0, 30.0, 100.0] {
            assert!((p.angle(s) - (0.02 * s - 0.0001 * s * s)).abs() < 1e-12);
        }
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let nodes = vec![0.0, 30.0, 70.0, 120.0, 170.0];
        let k = vec![0.004, 0.006, 0.009, 0.01, 0.01];
        let p = CurvatureProfile::new(nodes.clone(), k.clone()).unwrap();
        let s = [25.0, 70.0, 150.0, 170.0];
        let (pos, jac) = p.positions_and_jacobian(&s, 1.0);
        let plain = p.positions_at(&s, 1.0);
        for (a, b) in pos.iter().zip(&plain) {
            assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
        }
        for j in 0..nodes.len() {
            let mut kp = k.clone();
            kp[j] += 1e-7;
            let pp = CurvatureProfile::new(nodes.clone(), kp).unwrap();
            let fd = pp.positions_at(&s, 1.0);
            for i in 0..s.len() {
                for a in 0..2 {
                    let num = (fd[i][a] - pos[i][a]) / 1e-7;
                    assert!(
                        (num - jac[i][j][a]).abs() < 1e-4 * (1.0 + num.abs()),
                        "{i} {j} {a}: {num} vs {}",
                        jac[i][j][a]
                    );
                }
            }
        }
    }

    #[test]
    fn coarse_fit_integration_matches_fine_sampling() {
        let nodes = vec![
            0.0, 18.9, 37.8, 56.7, 75.6, 94.4, 113.3, 132.2, 151.1, 170.0,
        ];
        let k: Vec<f64> = nodes
            .iter()
            .map(|s| 0.002 + 1e-4 * (120.0f64 - s).max(0.0))
            .collect();
        let p = CurvatureProfile::new(nodes, k).unwrap();
        let targets = [10.0, 60.0, 113.3, 170.0];
        let coarse = p.positions_at(&targets, 5.0);
        let fine = p.positions_at(&targets, 0.05);
        for (a, b) in coarse.iter().zip(&fine) {
            assert!(
                (a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5,
                "{a:?} {b:?}"
            );
        }
    }

    #[test]
    fn bad_nodes_are_refused() {
        assert!(CurvatureProfile::new(vec![0.0, 0.0], vec![0.0, 0.0]).is_err());
        assert!(CurvatureProfile::new(vec![1.0, 2.0], vec![0.0, 0.0]).is_err());
        assert!(CurvatureProfile::new(vec![0.0, 2.0], vec![0.0]).is_err());
    }
}
