//! Probe pose, contact arc length and per-frame labels.

use serde::{Deserialize, Serialize};

use crate::backbone::{BackboneFit, reconstruct_backbone};
use crate::config::{LabelConfig, ProbeCalibration};
use crate::error::{MocapError, RigidBody};
use crate::flag::{Flag, Severity};
use crate::frame::{MOUNT_MARKERS, MarkerFrame};
use crate::rigid::{Pose, check_rigid, fit_pose};

/// The gauge mount and probe centre in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProbeEstimate {
    /// Pose of the mount frame in the base frame.
    pub mount_pose: Pose,
    /// Probe-circle centre in the base frame, mm.
    pub centre_mm: [f64; 3],
}

/// Pose the gauge mount from `mount_1..3` (world frame) and place the probe centre, both in the
/// base frame given by `base_pose` (base → world).
pub fn probe_in_base(
    frame: &MarkerFrame,
    base_pose: &Pose,
    calibration: &ProbeCalibration,
    config: &LabelConfig,
) -> Result<ProbeEstimate, MocapError> {
    if !calibration.probe_centre_mm.iter().all(|v| v.is_finite()) {
        return Err(MocapError::InvalidConfig {
            field: "probe_centre_mm",
            value: calibration
                .probe_centre_mm
                .iter()
                .copied()
                .find(|v| !v.is_finite())
                .unwrap_or(f64::NAN),
            reason: "must be finite",
        });
    }
    let to_base = base_pose.inverse();
    let measured = [
        to_base.apply(frame.require(MOUNT_MARKERS[0])?),
        to_base.apply(frame.require(MOUNT_MARKERS[1])?),
        to_base.apply(frame.require(MOUNT_MARKERS[2])?),
    ];
    let layout = &calibration.mount_layout_mm;
    check_rigid(
        RigidBody::Mount,
        &MOUNT_MARKERS,
        layout,
        &measured,
        config.tolerances.rigid_mm,
    )?;
    let mount_pose = fit_pose(RigidBody::Mount, layout, &measured)?;
    Ok(ProbeEstimate {
        mount_pose,
        centre_mm: mount_pose.apply(calibration.probe_centre_mm),
    })
}

/// Where the body surface meets the probe.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    /// Contact arc length: the centreline point closest to the probe centre, mm from the base.
    pub s_mm: f64,
    /// Residual: in-plane distance from the centreline to the probe centre minus (r + r_p), mm.
    /// 0 when the body surface exactly touches the probe circle; positive = a gap, negative =
    /// overlap.
    pub gap_mm: f64,
    /// Centreline point at `s_mm`, base frame, mm.
    pub foot_mm: [f64; 3],
    /// Unit in-plane normal from the foot point toward the probe centre, base frame.
    pub normal: [f64; 3],
    /// Probe-circle centre, base frame, mm.
    pub probe_centre_mm: [f64; 3],
    /// Distance of the probe centre from the bending plane, mm (signed, along +z).
    pub probe_out_of_plane_mm: f64,
}

/// Contact arc length on a fitted backbone for a probe centre given in the base frame.
pub fn locate_contact(
    fit: &BackboneFit,
    probe_centre_mm: [f64; 3],
    config: &LabelConfig,
) -> (Contact, Vec<Flag>) {
    let geom = &config.geometry;
    let tol = &config.tolerances;
    let c = [probe_centre_mm[0], probe_centre_mm[1]];
    let (s, dist) = fit.curve.closest(c);
    let foot = fit.curve.point(s);
    let (dx, dy) = (c[0] - foot[0], c[1] - foot[1]);
    let normal = if dist > 0.0 {
        [dx / dist, dy / dist, 0.0]
    } else {
        [0.0, 0.0, 0.0]
    };
    let gap = dist - geom.contact_distance_mm();
    let mut flags = Vec::new();
    if s <= 1e-6 || s >= geom.length_mm - 1e-6 {
        flags.push(Flag::ContactAtEnd { s_mm: s });
    }
    if !crate::at_most(gap.abs(), tol.contact_gap_mm) {
        if gap < 0.0 {
            flags.push(Flag::ProbePenetrates {
                gap_mm: gap,
                tolerance_mm: tol.contact_gap_mm,
            });
        } else {
            // also a NaN gap: never a silent label
            flags.push(Flag::ProbeFar {
                gap_mm: gap,
                tolerance_mm: tol.contact_gap_mm,
            });
        }
    }
    if !crate::at_most(s - fit.last_seen_mm, tol.max_extrapolation_mm) {
        flags.push(Flag::ContactBeyondMarkers {
            s_mm: s,
            last_seen_mm: fit.last_seen_mm,
            tolerance_mm: tol.max_extrapolation_mm,
        });
    }
    let z = probe_centre_mm[2];
    if !crate::at_most(z.abs(), tol.probe_out_of_plane_mm) {
        flags.push(Flag::ProbeOutOfPlane {
            offset_mm: z,
            tolerance_mm: tol.probe_out_of_plane_mm,
        });
    }
    (
        Contact {
            s_mm: s,
            gap_mm: gap,
            foot_mm: [foot[0], foot[1], 0.0],
            normal,
            probe_centre_mm,
            probe_out_of_plane_mm: z,
        },
        flags,
    )
}

/// The motion-capture label of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameLabel {
    /// Motion-capture frame number.
    pub frame: u64,
    /// Host time, ns since the Unix epoch.
    pub host_time_ns: u64,
    /// Closest approach of the probe to the body (always computed).
    pub contact: Contact,
    /// In-plane marker residual RMS of the backbone fit, mm.
    pub backbone_rms_mm: f64,
    /// Largest in-plane marker residual of the backbone fit, mm.
    pub backbone_max_residual_mm: f64,
    /// Out-of-plane RMS of the backbone markers, mm.
    pub out_of_plane_rms_mm: f64,
    /// Backbone markers the fit used.
    pub backbone_markers_used: usize,
    /// Everything worked around or wrong, from reconstruction and contact.
    pub flags: Vec<Flag>,
}

impl FrameLabel {
    /// True when no flag invalidates the label.
    pub fn is_valid(&self) -> bool {
        self.flags.iter().all(|f| f.severity() == Severity::Warning)
    }

    /// The contact arc length if the label is valid (the body surface touches the probe within
    /// tolerance and nothing invalidating was flagged), else `None`.
    pub fn location_mm(&self) -> Option<f64> {
        self.is_valid().then_some(self.contact.s_mm)
    }
}

/// Label one frame, also returning the reconstructed backbone.
pub fn label_frame_with_backbone(
    frame: &MarkerFrame,
    config: &LabelConfig,
    calibration: &ProbeCalibration,
) -> Result<(FrameLabel, BackboneFit), MocapError> {
    let fit = reconstruct_backbone(frame, config)?;
    let probe = probe_in_base(frame, &fit.base_pose, calibration, config)?;
    let (contact, contact_flags) = locate_contact(&fit, probe.centre_mm, config);
    let mut flags = fit.flags.clone();
    flags.extend(contact_flags);
    let label = FrameLabel {
        frame: frame.frame,
        host_time_ns: frame.host_time_ns,
        contact,
        backbone_rms_mm: fit.rms_residual_mm,
        backbone_max_residual_mm: fit.max_residual_mm,
        out_of_plane_rms_mm: fit.out_of_plane_rms_mm,
        backbone_markers_used: fit.used.len(),
        flags,
    };
    Ok((label, fit))
}

/// Label one frame: backbone, probe, contact arc length, residual and flags.
pub fn label_frame(
    frame: &MarkerFrame,
    config: &LabelConfig,
    calibration: &ProbeCalibration,
) -> Result<FrameLabel, MocapError> {
    label_frame_with_backbone(frame, config, calibration).map(|(l, _)| l)
}

/// Relabel a whole recording with a (possibly new) calibration: one result per frame, in order.
/// Plain inputs, so bindings can call it directly.
pub fn relabel(
    frames: &[MarkerFrame],
    config: &LabelConfig,
    calibration: &ProbeCalibration,
) -> Vec<Result<FrameLabel, MocapError>> {
    frames
        .iter()
        .map(|f| label_frame(f, config, calibration))
        .collect()
}
