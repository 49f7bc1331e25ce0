//! Backbone reconstruction: base frame from the base markers, then a curvature-profile fit.
//!
//! The centreline is modelled as an inextensible planar curve clamped at the base (position 0,
//! tangent +x of the base frame) whose curvature κ(s) is piecewise linear with nodes at s = 0,
//! at every configured backbone-marker arc length and at L. The node curvatures are found by
//! Levenberg–Marquardt so that the curve passes through the in-plane marker positions *at their
//! known arc lengths*, plus a small penalty on the change of slope of κ between segments. The
//! curve has length L by construction, so "scaling to 170 mm" is exact rather than a rescale.
//!
//! This fits the shapes the rig produces: with a point contact at s_c the curvature falls
//! linearly toward the base proximal to s_c and is constant distal to it (physics §2.3); a
//! piecewise-linear κ represents both parts, and the slope kink falls inside one segment.

use nalgebra::DMatrix;

use crate::config::LabelConfig;
use crate::curve::{CurvatureProfile, PlanarCurve};
use crate::error::{MocapError, RigidBody};
use crate::flag::Flag;
use crate::frame::{BASE_MARKERS, MarkerFrame, MarkerState};
use crate::lm;
use crate::rigid::{Pose, check_rigid, fit_pose};

/// A reconstructed backbone.
#[derive(Debug, Clone, PartialEq)]
pub struct BackboneFit {
    /// Pose of the base frame in the motion-capture world frame.
    pub base_pose: Pose,
    /// The centreline in the bending plane (x–y) of the base frame.
    pub curve: PlanarCurve,
    /// Backbone markers used by the fit.
    pub used: Vec<String>,
    /// Backbone markers occluded, absent or non-finite.
    pub missing: Vec<String>,
    /// RMS of the in-plane distance between markers and the fitted curve at their arc lengths, mm.
    pub rms_residual_mm: f64,
    /// Largest in-plane marker residual, mm.
    pub max_residual_mm: f64,
    /// RMS distance of the markers from the plane z = marker height, mm.
    pub out_of_plane_rms_mm: f64,
    /// Arc length of the most distal backbone marker the fit used, mm.
    pub last_seen_mm: f64,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Warnings and invalidating conditions found while reconstructing.
    pub flags: Vec<Flag>,
}

impl BackboneFit {
    /// Centreline point at arc length s, base frame, mm (z = 0).
    pub fn point_mm(&self, s_mm: f64) -> [f64; 3] {
        let p = self.curve.point(s_mm);
        [p[0], p[1], 0.0]
    }

    /// Centreline point at arc length s in the motion-capture world frame, mm.
    pub fn point_world_mm(&self, s_mm: f64) -> [f64; 3] {
        self.base_pose.apply(self.point_mm(s_mm))
    }

    /// Tangent angle in the bending plane at s, rad (0 along the base axis).
    pub fn angle_rad(&self, s_mm: f64) -> f64 {
        self.curve.angle(s_mm)
    }

    /// Curvature at s, 1/mm (positive bends toward +y of the base frame).
    pub fn curvature_per_mm(&self, s_mm: f64) -> f64 {
        self.curve.curvature(s_mm)
    }

    /// `n` equally spaced centreline points (base frame) from the base to the tip.
    pub fn sample_mm(&self, n: usize) -> Vec<[f64; 3]> {
        let l = self.curve.length_mm();
        let d = n.saturating_sub(1).max(1) as f64;
        (0..n).map(|k| self.point_mm(l * k as f64 / d)).collect()
    }
}

/// Pose of the base frame in the world frame from the three base markers.
pub fn base_pose(frame: &MarkerFrame, config: &LabelConfig) -> Result<Pose, MocapError> {
    let measured = [
        frame.require(BASE_MARKERS[0])?,
        frame.require(BASE_MARKERS[1])?,
        frame.require(BASE_MARKERS[2])?,
    ];
    let layout = &config.geometry.base_layout_mm;
    check_rigid(
        RigidBody::Base,
        &BASE_MARKERS,
        layout,
        &measured,
        config.tolerances.rigid_mm,
    )?;
    fit_pose(RigidBody::Base, layout, &measured)
}

/// Reconstruct the backbone of one frame.
pub fn reconstruct_backbone(
    frame: &MarkerFrame,
    config: &LabelConfig,
) -> Result<BackboneFit, MocapError> {
    config.validate()?;
    let pose = base_pose(frame, config)?;
    fit_in_base(frame, config, pose)
}

/// Reconstruct the backbone of one frame with a known base pose (base → world), e.g. one
/// averaged over a run by [`crate::estimate_static_setup`]; the frame's base markers are not
/// used.
pub fn reconstruct_backbone_with_base(
    frame: &MarkerFrame,
    config: &LabelConfig,
    base_pose: &Pose,
) -> Result<BackboneFit, MocapError> {
    config.validate()?;
    fit_in_base(frame, config, *base_pose)
}

fn fit_in_base(
    frame: &MarkerFrame,
    config: &LabelConfig,
    pose: Pose,
) -> Result<BackboneFit, MocapError> {
    let geom = &config.geometry;
    let to_base = pose.inverse();

    let mut flags = Vec::new();
    let mut used = Vec::new();
    let mut missing = Vec::new();
    let mut data: Vec<(f64, [f64; 3])> = Vec::new();
    for (name, &s) in geom.backbone_names().into_iter().zip(&geom.backbone_arc_mm) {
        match frame.state(&name)? {
            MarkerState::Seen(p) => {
                data.push((s, to_base.apply(p)));
                used.push(name);
            }
            MarkerState::Missing => {
                flags.push(Flag::BackboneMarkerMissing { name: name.clone() });
                missing.push(name);
            }
            MarkerState::NonFinite(_) => {
                flags.push(Flag::NonFiniteMarker { name: name.clone() });
                flags.push(Flag::BackboneMarkerMissing { name: name.clone() });
                missing.push(name);
            }
        }
    }
    let required = config.tolerances.min_backbone_markers;
    if data.len() < required {
        return Err(MocapError::TooFewBackboneMarkers {
            present: data.len(),
            required,
            missing,
        });
    }

    let mut nodes = vec![0.0];
    nodes.extend(geom.backbone_arc_mm.iter().copied());
    if nodes.last().is_some_and(|&s| s < geom.length_mm - 1e-9) {
        nodes.push(geom.length_mm);
    }
    // Initial guess: the constant curvature whose chord from the base points at the farthest
    // marker (for an arc the chord angle is κs/2).
    let kappa0 = data
        .last()
        .map(|(s, p)| 2.0 * p[1].atan2(p[0]) / s)
        .unwrap_or(0.0);
    let mut profile = CurvatureProfile::new(nodes.clone(), vec![kappa0; nodes.len()])?;

    let s_data: Vec<f64> = data.iter().map(|(s, _)| *s).collect();
    let step = config.fit.fit_step_mm;
    let w = config.fit.smoothing_mm2;
    let nn = nodes.len();
    let mut work = profile.clone();
    let eval = |k: &[f64], r: &mut Vec<f64>, jac: Option<&mut DMatrix<f64>>| {
        work.set_kappa(k);
        r.clear();
        let rows = 2 * data.len() + if w > 0.0 { nn - 2 } else { 0 };
        let mut jm = jac;
        if let Some(j) = jm.as_deref_mut() {
            *j = DMatrix::zeros(rows, nn);
        }
        if let Some(j) = jm.as_deref_mut() {
            let (pos, d) = work.positions_and_jacobian(&s_data, step);
            for (i, (p, (_, m))) in pos.iter().zip(&data).enumerate() {
                r.push(p[0] - m[0]);
                r.push(p[1] - m[1]);
                for (c, dc) in d[i].iter().enumerate() {
                    j[(2 * i, c)] = dc[0];
                    j[(2 * i + 1, c)] = dc[1];
                }
            }
        } else {
            for (p, (_, m)) in work.positions_at(&s_data, step).iter().zip(&data) {
                r.push(p[0] - m[0]);
                r.push(p[1] - m[1]);
            }
        }
        if w > 0.0 {
            for jn in 1..nn - 1 {
                let h0 = nodes[jn] - nodes[jn - 1];
                let h1 = nodes[jn + 1] - nodes[jn];
                let f = w * 0.5 * (h0 + h1);
                let slope_change = (k[jn + 1] - k[jn]) / h1 - (k[jn] - k[jn - 1]) / h0;
                let row = r.len();
                r.push(f * slope_change);
                if let Some(j) = jm.as_deref_mut() {
                    j[(row, jn - 1)] = f / h0;
                    j[(row, jn)] = -f / h1 - f / h0;
                    j[(row, jn + 1)] = f / h1;
                }
            }
        }
    };
    // A curvature change of 1e-9 /mm moves the tip by ~1e-5 mm: converged below that.
    let scale = vec![1e-6; nn];
    let res = lm::minimise_with_jacobian(eval, vec![kappa0; nn], &scale, config.fit.max_iterations);
    profile.set_kappa(&res.params);
    let curve = PlanarCurve::new(profile, geom.length_mm, config.fit.step_mm);

    let mut sq = 0.0;
    let mut max: f64 = 0.0;
    let mut sq_z = 0.0;
    for (s, m) in &data {
        let p = curve.point(*s);
        let d2 = (p[0] - m[0]).powi(2) + (p[1] - m[1]).powi(2);
        sq += d2;
        max = max.max(d2.sqrt());
        sq_z += (m[2] - geom.marker_height_mm).powi(2);
    }
    let n = data.len() as f64;
    let rms = (sq / n).sqrt();
    let rms_z = (sq_z / n).sqrt();
    if !res.converged {
        return Err(MocapError::FitDidNotConverge {
            iterations: res.iterations,
            rms_mm: rms,
        });
    }
    if !crate::at_most(rms, config.tolerances.fit_rms_mm) {
        flags.push(Flag::BackboneFitPoor {
            rms_mm: rms,
            tolerance_mm: config.tolerances.fit_rms_mm,
        });
    }
    if !crate::at_most(rms_z, config.tolerances.out_of_plane_mm) {
        flags.push(Flag::BackboneOutOfPlane {
            rms_mm: rms_z,
            tolerance_mm: config.tolerances.out_of_plane_mm,
        });
    }
    Ok(BackboneFit {
        base_pose: pose,
        curve,
        used,
        missing,
        rms_residual_mm: rms,
        max_residual_mm: max,
        out_of_plane_rms_mm: rms_z,
        last_seen_mm: data.last().map(|(s, _)| *s).unwrap_or(0.0),
        iterations: res.iterations,
        flags,
    })
}
