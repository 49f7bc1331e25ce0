//! Probe calibration: the mount-marker layout and the probe-circle centre in the mount frame.
//!
//! Three ways to obtain a [`ProbeCalibration`]:
//! 1. **Configured**: the layout and centre measured on the gauge mount (CAD or calipers), given
//!    in one frame attached to the mount.
//! 2. **Touch at a known arc length** ([`calibrate_probe_at_arc`]): one frame in which the body
//!    touches the probe at a known arc length (e.g. a marked point on the body) on a known side.
//!    The centre is the centreline point plus (r + r_p) along the normal.
//! 3. **Recorded touch** ([`calibrate_probe_from_touch`]): frames recorded while the body is
//!    pressed against the fixed probe with a changing bend (the contact phase of an ordinary
//!    approach run: gauge force above the contact threshold, or several runs at one jig
//!    position). The probe centre is fixed in the mount frame, so it is the point whose
//!    in-plane distance to every frame's centreline equals r + r_p and which lies in the bending
//!    plane. It is found by least squares; the routine reports the residual gap and an
//!    uncertainty of the centre, and refuses touches whose contact normals are too nearly
//!    parallel to pin the centre down along the body.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::{Deserialize, Serialize};

use crate::backbone::{BackboneFit, reconstruct_backbone};
use crate::config::{LabelConfig, ProbeCalibration};
use crate::error::{MocapError, RigidBody};
use crate::flag::Severity;
use crate::frame::{MOUNT_MARKERS, MarkerFrame};
use crate::label::probe_in_base;
use crate::lm;
use crate::rigid::{MIN_TRIANGLE_AREA_MM2, Pose, triangle_area};

/// The mount-marker layout as seen in `frame`, in a frame built from the markers themselves:
/// origin at their centroid, x from `mount_1` to `mount_2`, z normal to the triangle
/// (right-handed with `mount_3`), y = z × x.
pub fn mount_layout_from_frame(frame: &MarkerFrame) -> Result<[[f64; 3]; 3], MocapError> {
    let m = [
        frame.require(MOUNT_MARKERS[0])?,
        frame.require(MOUNT_MARKERS[1])?,
        frame.require(MOUNT_MARKERS[2])?,
    ];
    let area = triangle_area(&m);
    if !crate::at_most(MIN_TRIANGLE_AREA_MM2, area) {
        return Err(MocapError::DegenerateTriangle {
            body: RigidBody::Mount,
            area_mm2: area,
            min_mm2: MIN_TRIANGLE_AREA_MM2,
        });
    }
    let v: Vec<Vector3<f64>> = m.iter().map(|p| Vector3::from(*p)).collect();
    let o = (v[0] + v[1] + v[2]) / 3.0;
    let x = (v[1] - v[0]).normalize();
    let z = x.cross(&(v[2] - v[0])).normalize();
    let y = z.cross(&x);
    let mut out = [[0.0; 3]; 3];
    for (row, p) in out.iter_mut().zip(&v) {
        let d = p - o;
        *row = [x.dot(&d), y.dot(&d), z.dot(&d)];
    }
    Ok(out)
}

/// Side of the centreline the probe is on, in the base frame's bending plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ProbeSide {
    /// Along the left normal (−sin θ, cos θ): the +y side for an unbent body.
    Left,
    /// Along the right normal (sin θ, −cos θ).
    Right,
}

fn usable_fit(frame: &MarkerFrame, config: &LabelConfig) -> Result<BackboneFit, MocapError> {
    let fit = reconstruct_backbone(frame, config)?;
    if let Some(flag) = fit.flags.iter().find(|f| f.severity() == Severity::Invalid) {
        return Err(MocapError::CalibrationFrameFlagged {
            frame: frame.frame,
            flag: flag.clone(),
        });
    }
    Ok(fit)
}

fn mount_pose(
    frame: &MarkerFrame,
    fit: &BackboneFit,
    layout: &[[f64; 3]; 3],
    config: &LabelConfig,
) -> Result<Pose, MocapError> {
    let cal = ProbeCalibration {
        mount_layout_mm: *layout,
        probe_centre_mm: [0.0; 3],
    };
    probe_in_base(frame, &fit.base_pose, &cal, config).map(|p| p.mount_pose)
}

/// Calibrate from one frame in which the body touches the probe at arc length `s_mm` on `side`.
pub fn calibrate_probe_at_arc(
    frame: &MarkerFrame,
    s_mm: f64,
    side: ProbeSide,
    mount_layout_mm: &[[f64; 3]; 3],
    config: &LabelConfig,
) -> Result<ProbeCalibration, MocapError> {
    let l = config.geometry.length_mm;
    if !(0.0..=l).contains(&s_mm) {
        return Err(MocapError::ArcLengthOutOfRange { s_mm, length_mm: l });
    }
    let fit = usable_fit(frame, config)?;
    let pose = mount_pose(frame, &fit, mount_layout_mm, config)?;
    let p = fit.curve.point(s_mm);
    let th = fit.curve.angle(s_mm);
    let sign = match side {
        ProbeSide::Left => 1.0,
        ProbeSide::Right => -1.0,
    };
    let r = config.geometry.contact_distance_mm();
    let c = [p[0] - sign * r * th.sin(), p[1] + sign * r * th.cos(), 0.0];
    Ok(ProbeCalibration {
        mount_layout_mm: *mount_layout_mm,
        probe_centre_mm: pose.inverse().apply(c),
    })
}

/// Acceptance limits of [`calibrate_probe_from_touch`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TouchLimits {
    /// Fewest usable frames.
    pub min_frames: usize,
    /// Largest accepted 1-σ uncertainty of the centre along its worst direction, mm.
    pub max_uncertainty_mm: f64,
    /// Largest accepted RMS gap between body surface and probe over the frames, mm.
    pub max_rms_gap_mm: f64,
    /// Gap noise assumed at least, mm (keeps a perfect fit from claiming zero uncertainty).
    pub noise_floor_mm: f64,
}

impl Default for TouchLimits {
    fn default() -> Self {
        Self {
            min_frames: 5,
            max_uncertainty_mm: 0.5,
            max_rms_gap_mm: 0.5,
            noise_floor_mm: 0.05,
        }
    }
}

/// Result of a recorded-touch calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TouchCalibration {
    pub calibration: ProbeCalibration,
    /// Frames that entered the fit.
    pub frames_used: usize,
    /// Frames skipped (error or invalidating flag in the backbone or mount).
    pub frames_skipped: usize,
    /// RMS of the gap (distance − (r + r_p)) over the used frames, mm.
    pub rms_gap_mm: f64,
    /// Largest |gap|, mm.
    pub max_gap_mm: f64,
    /// 1-σ uncertainty of the centre along its worst-determined direction, mm.
    pub uncertainty_mm: f64,
    /// Range of the contact-normal directions over the frames, degrees.
    pub normal_spread_deg: f64,
}

/// Calibrate the probe centre from frames in which the body touches the fixed probe.
pub fn calibrate_probe_from_touch(
    frames: &[MarkerFrame],
    mount_layout_mm: &[[f64; 3]; 3],
    config: &LabelConfig,
    limits: &TouchLimits,
) -> Result<TouchCalibration, MocapError> {
    config.validate()?;
    let mut used: Vec<(BackboneFit, Pose)> = Vec::new();
    for f in frames {
        let Ok(fit) = usable_fit(f, config) else {
            continue;
        };
        let Ok(pose) = mount_pose(f, &fit, mount_layout_mm, config) else {
            continue;
        };
        used.push((fit, pose));
    }
    let required = limits.min_frames.max(3);
    if used.len() < required {
        return Err(MocapError::NotEnoughTouchFrames {
            usable: used.len(),
            given: frames.len(),
            required,
        });
    }
    let rc = config.geometry.contact_distance_mm();
    let gap = |fit: &BackboneFit, pose: &Pose, cm: [f64; 3]| -> (f64, f64, [f64; 3]) {
        let c = pose.apply(cm);
        let (s, d) = fit.curve.closest([c[0], c[1]]);
        (d - rc, s, c)
    };

    // Initial guess: scan both offset curves of the first frame, score on a subset of frames.
    let stride = (used.len() / 10).max(1);
    let subset: Vec<&(BackboneFit, Pose)> = used.iter().step_by(stride).collect();
    let (fit0, pose0) = (&used[0].0, &used[0].1);
    let inv0 = pose0.inverse();
    let mut best = ([0.0; 3], f64::INFINITY);
    let l = config.geometry.length_mm;
    let steps = (l / 2.0).ceil() as usize;
    for k in 1..steps {
        let s = l * k as f64 / steps as f64;
        let p = fit0.curve.point(s);
        let th = fit0.curve.angle(s);
        for sign in [1.0, -1.0] {
            let q = [
                p[0] - sign * rc * th.sin(),
                p[1] + sign * rc * th.cos(),
                0.0,
            ];
            let cm = inv0.apply(q);
            let cost: f64 = subset.iter().map(|(f, ps)| gap(f, ps, cm).0.powi(2)).sum();
            if cost < best.1 {
                best = (cm, cost);
            }
        }
    }

    let res = lm::minimise(
        |x, r| {
            r.clear();
            let cm = [x[0], x[1], x[2]];
            for (f, ps) in &used {
                let (g, _, c) = gap(f, ps, cm);
                r.push(g);
                r.push(c[2]);
            }
        },
        best.0.to_vec(),
        &[1e-4, 1e-4, 1e-4],
        100,
    );
    let cm = [res.params[0], res.params[1], res.params[2]];

    let mut sq = 0.0;
    let mut max: f64 = 0.0;
    let mut angles = Vec::with_capacity(used.len());
    for (f, ps) in &used {
        let (g, s, c) = gap(f, ps, cm);
        sq += g * g;
        max = max.max(g.abs());
        let foot = f.curve.point(s);
        angles.push((c[1] - foot[1]).atan2(c[0] - foot[0]));
    }
    let n = used.len() as f64;
    let rms = (sq / n).sqrt();
    let spread = angles.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
        - angles.iter().fold(f64::INFINITY, |a, &b| a.min(b));
    let sigma = (sq / (n - 2.0).max(1.0)).sqrt().max(limits.noise_floor_mm);
    let jtj = Matrix3::from_fn(|i, j| res.jtj.get((i, j)).copied().unwrap_or(0.0));
    let uncertainty = match jtj.try_inverse() {
        Some(inv) => {
            let eig = SymmetricEigen::new(inv);
            sigma * eig.eigenvalues.max().max(0.0).sqrt()
        }
        None => f64::INFINITY,
    };
    if !crate::at_most(rms, limits.max_rms_gap_mm) {
        return Err(MocapError::CalibrationResidual {
            rms_gap_mm: rms,
            limit_mm: limits.max_rms_gap_mm,
        });
    }
    if !crate::at_most(uncertainty, limits.max_uncertainty_mm) {
        return Err(MocapError::CalibrationIllConditioned {
            uncertainty_mm: uncertainty,
            limit_mm: limits.max_uncertainty_mm,
            normal_spread_deg: spread.to_degrees(),
        });
    }
    Ok(TouchCalibration {
        calibration: ProbeCalibration {
            mount_layout_mm: *mount_layout_mm,
            probe_centre_mm: cm,
        },
        frames_used: used.len(),
        frames_skipped: frames.len() - used.len(),
        rms_gap_mm: rms,
        max_gap_mm: max,
        uncertainty_mm: uncertainty,
        normal_spread_deg: spread.to_degrees(),
    })
}
