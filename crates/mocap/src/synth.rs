//! Marker positions for a known state: what the virtual rig publishes, by the same layout
//! rules this crate reads them with (so simulator and reconstruction cannot drift apart).

use nalgebra::{Matrix3, Vector3};

use crate::config::{LabelConfig, ProbeCalibration};
use crate::error::MocapError;
use crate::frame::{BASE_MARKERS, MOUNT_MARKERS, Marker, backbone_marker_name};
use crate::rigid::Pose;

/// Noise-free markers in the world frame. `backbone_mm` holds the centreline (x, y) in the
/// base frame at each configured backbone-marker arc length, in `backbone_arc_mm` order; the
/// markers are placed `marker_height_mm` above it along +z. `mount_in_base` is the pose of the
/// mount frame (the frame of `calibration.mount_layout_mm`) in the base frame. Add noise and
/// occlusion afterwards.
pub fn synthesize_markers(
    config: &LabelConfig,
    calibration: &ProbeCalibration,
    world_from_base: &Pose,
    backbone_mm: &[[f64; 2]],
    mount_in_base: &Pose,
) -> Result<Vec<Marker>, MocapError> {
    let geom = &config.geometry;
    if backbone_mm.len() != geom.backbone_arc_mm.len() {
        return Err(MocapError::InvalidConfig {
            field: "backbone_mm",
            value: backbone_mm.len() as f64,
            reason: "need one centreline point per configured backbone marker",
        });
    }
    let mut out = Vec::with_capacity(6 + backbone_mm.len());
    for (name, p) in BASE_MARKERS.iter().zip(&geom.base_layout_mm) {
        out.push(Marker::new(*name, world_from_base.apply(*p)));
    }
    for (i, p) in backbone_mm.iter().enumerate() {
        out.push(Marker::new(
            backbone_marker_name(i + 1),
            world_from_base.apply([p[0], p[1], geom.marker_height_mm]),
        ));
    }
    let world_from_mount = world_from_base.compose(mount_in_base);
    for (name, p) in MOUNT_MARKERS.iter().zip(&calibration.mount_layout_mm) {
        out.push(Marker::new(*name, world_from_mount.apply(*p)));
    }
    Ok(out)
}

/// Mount pose in the base frame that puts the probe centre at `centre_mm` (bending plane)
/// with the gauge axis along `toward_mount` (unit, from the probe toward the gauge body), for
/// calibrations whose mount +x is that direction and whose mount z is normal to the bending
/// plane — as [`ProbeCalibration::default`] and the virtual rig.
pub fn mount_pose_for_probe(
    centre_mm: [f64; 2],
    toward_mount: [f64; 2],
    calibration: &ProbeCalibration,
) -> Pose {
    let n = (toward_mount[0].powi(2) + toward_mount[1].powi(2)).sqrt();
    let (ux, uy) = if n > 0.0 {
        (toward_mount[0] / n, toward_mount[1] / n)
    } else {
        (1.0, 0.0)
    };
    let x = Vector3::new(ux, uy, 0.0);
    let z = Vector3::new(0.0, 0.0, 1.0);
    let y = z.cross(&x);
    let r = Matrix3::from_columns(&[x, y, z]);
    let t = Vector3::new(centre_mm[0], centre_mm[1], 0.0)
        - r * Vector3::from(calibration.probe_centre_mm);
    Pose::from_parts(&r, &t)
}

impl Pose {
    /// Rotation by `angle_rad` about `axis` (normalised here), then translation.
    pub fn from_axis_angle(axis: [f64; 3], angle_rad: f64, translation_mm: [f64; 3]) -> Self {
        let a = nalgebra::Unit::new_normalize(Vector3::from(axis));
        let r = nalgebra::Rotation3::from_axis_angle(&a, angle_rad);
        Self::from_parts(r.matrix(), &Vector3::from(translation_mm))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::MarkerFrame;
    use crate::label::label_frame;

    #[test]
    fn synthesized_arc_is_labelled_where_the_probe_touches() {
        let config = LabelConfig::default();
        let cal = ProbeCalibration::default();
        let k = 0.008;
        let arc = |s: f64| [(k * s).sin() / k, (1.0 - (k * s).cos()) / k];
        let backbone: Vec<[f64; 2]> = config
            .geometry
            .backbone_arc_mm
            .iter()
            .map(|&s| arc(s))
            .collect();
        let s_c = 101.0;
        let n = [-(k * s_c).sin(), (k * s_c).cos()];
        let p = arc(s_c);
        let rc = config.geometry.contact_distance_mm();
        let c = [p[0] + rc * n[0], p[1] + rc * n[1]];
        let mount = mount_pose_for_probe(c, n, &cal);
        // the default puts the mount origin 40 mm behind the probe along the gauge axis
        let o = mount.apply([0.0; 3]);
        assert!(
            (o[0] - c[0] - 40.0 * n[0]).abs() < 1e-9 && (o[1] - c[1] - 40.0 * n[1]).abs() < 1e-9
        );
        let world = Pose::from_axis_angle([0.1, 1.0, 0.2], 2.0, [100.0, 200.0, 300.0]);
        let markers = synthesize_markers(&config, &cal, &world, &backbone, &mount).unwrap();
        let frame = MarkerFrame {
            frame: 0,
            host_time_ns: 0,
            markers,
        };
        let l = label_frame(&frame, &config, &cal).unwrap();
        assert!(l.is_valid(), "{:?}", l.flags);
        assert!((l.contact.s_mm - s_c).abs() < 0.05, "{}", l.contact.s_mm);
        assert!(l.contact.gap_mm.abs() < 0.02);
        assert!(l.backbone_rms_mm < 0.01);
        assert!(synthesize_markers(&config, &cal, &world, &backbone[..3], &mount).is_err());
    }
}
