//! Static setup: base and gauge mount fixed over a run, their poses averaged over its frames.
//!
//! The base mount and the gauge jig are fixed to the optical table during a run (the gauge is
//! moved only between jig locations). Averaging their markers over the run's frames removes
//! most of the per-frame pose noise from the labels: with 0.1 mm marker noise the contact
//! arc-length error falls from about 0.19 mm to about 0.07 mm RMS in the test generator. The
//! scatter of each marker about its mean is checked, so a bumped jig is an error, not a
//! silently averaged pose.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::backbone::reconstruct_backbone_with_base;
use crate::config::{LabelConfig, ProbeCalibration};
use crate::error::{MocapError, RigidBody};
use crate::frame::{BASE_MARKERS, MOUNT_MARKERS, MarkerFrame};
use crate::label::{FrameLabel, locate_contact};
use crate::rigid::{Pose, check_rigid, fit_pose};

/// Base pose and probe centre of a run, averaged over its frames.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StaticSetup {
    /// Base frame in the world frame.
    pub base_pose: Pose,
    /// Mount frame in the base frame.
    pub mount_pose: Pose,
    /// Probe-circle centre in the base frame, mm.
    pub probe_centre_mm: [f64; 3],
    /// Frames in which all three base markers were seen.
    pub base_frames: usize,
    /// Frames in which all three mount markers were seen.
    pub mount_frames: usize,
    /// RMS distance of the base markers from their means, mm.
    pub base_scatter_mm: f64,
    /// RMS distance of the mount markers from their means, mm.
    pub mount_scatter_mm: f64,
}

fn mean_triangle(
    frames: &[MarkerFrame],
    names: &[&str; 3],
    body: RigidBody,
    limit_mm: f64,
) -> Result<([[f64; 3]; 3], usize, f64), MocapError> {
    let mut sets: Vec<[Vector3<f64>; 3]> = Vec::new();
    for f in frames {
        let (Ok(a), Ok(b), Ok(c)) = (
            f.require(names[0]),
            f.require(names[1]),
            f.require(names[2]),
        ) else {
            continue;
        };
        sets.push([Vector3::from(a), Vector3::from(b), Vector3::from(c)]);
    }
    if sets.is_empty() {
        return Err(MocapError::MissingMarker {
            name: format!("{} (in every frame)", names[0]),
        });
    }
    let n = sets.len() as f64;
    let mut mean = [Vector3::zeros(); 3];
    for s in &sets {
        for k in 0..3 {
            mean[k] += s[k] / n;
        }
    }
    let sq: f64 = sets
        .iter()
        .map(|s| (0..3).map(|k| (s[k] - mean[k]).norm_squared()).sum::<f64>())
        .sum();
    let scatter = (sq / (3.0 * n)).sqrt();
    if !crate::at_most(scatter, limit_mm) {
        return Err(MocapError::SetupMoved {
            body,
            scatter_mm: scatter,
            limit_mm,
        });
    }
    Ok((
        [
            [mean[0].x, mean[0].y, mean[0].z],
            [mean[1].x, mean[1].y, mean[1].z],
            [mean[2].x, mean[2].y, mean[2].z],
        ],
        sets.len(),
        scatter,
    ))
}

/// Average the base and mount markers of a run. `max_scatter_mm` bounds the RMS motion of the
/// markers about their means (marker noise included: 0.1 mm per coordinate is ~0.17 mm).
pub fn estimate_static_setup(
    frames: &[MarkerFrame],
    config: &LabelConfig,
    calibration: &ProbeCalibration,
    max_scatter_mm: f64,
) -> Result<StaticSetup, MocapError> {
    config.validate()?;
    let tol = config.tolerances.rigid_mm;
    let (base_mean, base_frames, base_scatter) =
        mean_triangle(frames, &BASE_MARKERS, RigidBody::Base, max_scatter_mm)?;
    let layout = &config.geometry.base_layout_mm;
    check_rigid(RigidBody::Base, &BASE_MARKERS, layout, &base_mean, tol)?;
    let base_pose = fit_pose(RigidBody::Base, layout, &base_mean)?;

    let (mount_mean, mount_frames, mount_scatter) =
        mean_triangle(frames, &MOUNT_MARKERS, RigidBody::Mount, max_scatter_mm)?;
    let to_base = base_pose.inverse();
    let mount_base = [
        to_base.apply(mount_mean[0]),
        to_base.apply(mount_mean[1]),
        to_base.apply(mount_mean[2]),
    ];
    let ml = &calibration.mount_layout_mm;
    check_rigid(RigidBody::Mount, &MOUNT_MARKERS, ml, &mount_base, tol)?;
    let mount_pose = fit_pose(RigidBody::Mount, ml, &mount_base)?;
    Ok(StaticSetup {
        base_pose,
        mount_pose,
        probe_centre_mm: mount_pose.apply(calibration.probe_centre_mm),
        base_frames,
        mount_frames,
        base_scatter_mm: base_scatter,
        mount_scatter_mm: mount_scatter,
    })
}

/// Label one frame against a static setup: the backbone markers of the frame, the base pose
/// and probe centre of the run.
pub fn label_frame_static(
    frame: &MarkerFrame,
    config: &LabelConfig,
    setup: &StaticSetup,
) -> Result<FrameLabel, MocapError> {
    let fit = reconstruct_backbone_with_base(frame, config, &setup.base_pose)?;
    let (contact, contact_flags) = locate_contact(&fit, setup.probe_centre_mm, config);
    let mut flags = fit.flags.clone();
    flags.extend(contact_flags);
    Ok(FrameLabel {
        frame: frame.frame,
        host_time_ns: frame.host_time_ns,
        contact,
        backbone_rms_mm: fit.rms_residual_mm,
        backbone_max_residual_mm: fit.max_residual_mm,
        out_of_plane_rms_mm: fit.out_of_plane_rms_mm,
        backbone_markers_used: fit.used.len(),
        flags,
    })
}

/// Relabel one run (fixed base and gauge) with a calibration: estimate the static setup, then
/// label every frame against it. Plain inputs, so bindings can call it directly.
pub fn relabel_static(
    frames: &[MarkerFrame],
    config: &LabelConfig,
    calibration: &ProbeCalibration,
    max_scatter_mm: f64,
) -> Result<(StaticSetup, Vec<Result<FrameLabel, MocapError>>), MocapError> {
    let setup = estimate_static_setup(frames, config, calibration, max_scatter_mm)?;
    let labels = frames
        .iter()
        .map(|f| label_frame_static(f, config, &setup))
        .collect();
    Ok((setup, labels))
}
