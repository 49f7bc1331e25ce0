//! Probe calibration: the mount-marker layout and the probe-circle centre in the mount frame.
//!
//! Three ways to obtain a [`ProbeCalibration`]:
//! 1. **Configured**: the layout and centre measured on the gauge mount (CAD or calipers), given
//!    in one frame attached to the mount.
//! 2. **Pointer touch** ([`calibrate_probe_from_pointer`], the recommended one): a short
//!    recording in which a tracked pointer marker (or a temporary reflective marker) is held on
//!    the probe axis at a known height above the bending plane. The centre is the mean of the
//!    per-frame estimates in the mount frame; their scatter is the residual. Well conditioned
//!    in every direction.
//! 3. **Touch at a known arc length** ([`calibrate_probe_at_arc`]): one frame in which the body
//!    touches the probe at a known arc length (e.g. a marked point on the body) on a known side.
//!    The centre is the centreline point plus (r + r_p) along the normal.
//!
//! Not offered: solving the centre from body touches alone (frames of an approach run pressed
//! on the probe, centre at distance r + r_p from every centreline). Within one run the contact
//! normal turns by only ~12°, so the centre is pinned across the body but not along it — in a
//! trial with 33 frames and 0.1 mm marker noise the fit left an RMS gap of 0.16 mm with the
//! centre 20 mm off along the body, exactly the direction that moves the contact arc length.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::backbone::{BackboneFit, reconstruct_backbone};
use crate::config::{LabelConfig, ProbeCalibration};
use crate::error::{MocapError, RigidBody};
use crate::flag::Severity;
use crate::frame::{MOUNT_MARKERS, MarkerFrame};
use crate::label::probe_in_base;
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

/// Result of a pointer-touch calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointerCalibration {
    pub calibration: ProbeCalibration,
    /// Frames that entered the mean.
    pub frames_used: usize,
    /// Frames skipped (pointer marker missing, base or mount refused).
    pub frames_skipped: usize,
    /// RMS scatter of the per-frame centre estimates about their mean, mm (the residual).
    pub rms_scatter_mm: f64,
}

/// Calibrate from a recording in which a tracked pointer marker (or a temporary marker) named
/// `marker` is held on the probe axis, `height_mm` above the bending plane (along +z of the
/// base frame; 0 if the marker centre is in the plane). The probe centre in the mount frame is
/// the mean over frames; the scatter is reported and bounded by `max_scatter_mm`.
pub fn calibrate_probe_from_pointer(
    frames: &[MarkerFrame],
    marker: &str,
    height_mm: f64,
    mount_layout_mm: &[[f64; 3]; 3],
    config: &LabelConfig,
    max_scatter_mm: f64,
) -> Result<PointerCalibration, MocapError> {
    config.validate()?;
    let mut pts: Vec<[f64; 3]> = Vec::new();
    for f in frames {
        let Ok(base) = crate::backbone::base_pose(f, config) else {
            continue;
        };
        let cal = ProbeCalibration {
            mount_layout_mm: *mount_layout_mm,
            probe_centre_mm: [0.0; 3],
        };
        let Ok(probe) = probe_in_base(f, &base, &cal, config) else {
            continue;
        };
        let Ok(p) = f.require(marker) else {
            continue;
        };
        let mut q = base.inverse().apply(p);
        q[2] -= height_mm;
        pts.push(probe.mount_pose.inverse().apply(q));
    }
    if pts.is_empty() {
        return Err(MocapError::NotEnoughTouchFrames {
            usable: 0,
            given: frames.len(),
            required: 1,
        });
    }
    let n = pts.len() as f64;
    let mut mean = [0.0; 3];
    for p in &pts {
        for k in 0..3 {
            mean[k] += p[k] / n;
        }
    }
    let scatter = (pts
        .iter()
        .map(|p| (0..3).map(|k| (p[k] - mean[k]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / n)
        .sqrt();
    if !crate::at_most(scatter, max_scatter_mm) {
        return Err(MocapError::CalibrationResidual {
            rms_mm: scatter,
            limit_mm: max_scatter_mm,
        });
    }
    Ok(PointerCalibration {
        calibration: ProbeCalibration {
            mount_layout_mm: *mount_layout_mm,
            probe_centre_mm: mean,
        },
        frames_used: pts.len(),
        frames_skipped: frames.len() - pts.len(),
        rms_scatter_mm: scatter,
    })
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
