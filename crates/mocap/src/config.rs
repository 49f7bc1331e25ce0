//! Rig geometry, tolerances, fit options and the probe calibration.

use serde::{Deserialize, Serialize};

use crate::error::MocapError;
use crate::frame::backbone_marker_name;

/// Geometry of the manipulator and of the marker layout the code expects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigGeometry {
    /// Backbone length L, mm (paper: 170).
    pub length_mm: f64,
    /// Body radius r, mm (paper: 15 mm diameter, so 7.5).
    pub body_radius_mm: f64,
    /// Probe circle radius r_p in the bending plane, mm.
    pub probe_radius_mm: f64,
    /// Height of the backbone marker centres above the centreline along +z of the base frame, mm.
    pub marker_height_mm: f64,
    /// Arc lengths of `cm_1..cm_n`, mm from the base, strictly increasing, in (0, L].
    pub backbone_arc_mm: Vec<f64>,
    /// Positions of `base_1..3` in the base frame, mm (origin at the manipulator base centre,
    /// x along the undeformed axis, y in the bending plane, z up, normal to the bending plane).
    pub base_layout_mm: [[f64; 3]; 3],
}

impl Default for RigGeometry {
    fn default() -> Self {
        let length_mm = 170.0;
        Self {
            length_mm,
            body_radius_mm: 7.5,
            probe_radius_mm: 2.0,
            marker_height_mm: 7.5 + 4.7,
            backbone_arc_mm: (1..=9).map(|i| f64::from(i) * length_mm / 9.0).collect(),
            base_layout_mm: [
                [-20.0, -25.0, 10.0],
                [-20.0, 25.0, 10.0],
                [-50.0, 0.0, 10.0],
            ],
        }
    }
}

impl RigGeometry {
    /// Names of the backbone markers, `cm_1..cm_n`.
    pub fn backbone_names(&self) -> Vec<String> {
        (1..=self.backbone_arc_mm.len())
            .map(backbone_marker_name)
            .collect()
    }

    /// Distance from the centreline to the probe centre at contact, r + r_p.
    pub fn contact_distance_mm(&self) -> f64 {
        self.body_radius_mm + self.probe_radius_mm
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<(), MocapError> {
        positive("length_mm", self.length_mm)?;
        positive("body_radius_mm", self.body_radius_mm)?;
        non_negative("probe_radius_mm", self.probe_radius_mm)?;
        if !self.marker_height_mm.is_finite() {
            return Err(MocapError::InvalidConfig {
                field: "marker_height_mm",
                value: self.marker_height_mm,
                reason: "must be finite",
            });
        }
        if self.backbone_arc_mm.len() < 3 {
            return Err(MocapError::InvalidConfig {
                field: "backbone_arc_mm",
                value: self.backbone_arc_mm.len() as f64,
                reason: "at least 3 backbone markers are needed",
            });
        }
        let mut prev = 0.0;
        for &s in &self.backbone_arc_mm {
            if !(s.is_finite() && s > prev && s <= self.length_mm + 1e-9) {
                return Err(MocapError::InvalidConfig {
                    field: "backbone_arc_mm",
                    value: s,
                    reason: "arc lengths must increase strictly within (0, length_mm]",
                });
            }
            prev = s;
        }
        Ok(())
    }
}

/// Limits beyond which a frame is refused or flagged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tolerances {
    /// Largest allowed change of an inter-marker distance of a rigid triangle, mm.
    pub rigid_mm: f64,
    /// Fewest usable backbone markers with which a backbone is still reconstructed.
    pub min_backbone_markers: usize,
    /// Largest in-plane marker residual RMS of the backbone fit before the frame is flagged, mm.
    pub fit_rms_mm: f64,
    /// Largest out-of-plane RMS of the backbone markers (after removing the marker height), mm.
    pub out_of_plane_mm: f64,
    /// Largest |gap| between the body surface and the probe circle for a valid contact label, mm.
    pub contact_gap_mm: f64,
    /// Largest distance of the probe centre from the bending plane, mm.
    pub probe_out_of_plane_mm: f64,
    /// Largest distance a contact may lie distal to the last visible backbone marker, mm.
    /// Default: one nominal marker spacing (170/9 mm), so a missing tip marker alone costs no
    /// labels while two missing distal markers do for contacts beyond the gap.
    pub max_extrapolation_mm: f64,
}

impl Default for Tolerances {
    fn default() -> Self {
        Self {
            rigid_mm: 1.0,
            min_backbone_markers: 7,
            fit_rms_mm: 1.0,
            out_of_plane_mm: 2.0,
            contact_gap_mm: 1.5,
            probe_out_of_plane_mm: 5.0,
            max_extrapolation_mm: 170.0 / 9.0,
        }
    }
}

/// Options of the curvature-profile fit (see [`crate::backbone`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// Sample spacing of the reconstructed centreline, mm.
    pub step_mm: f64,
    /// Integration step (Simpson, cells also end at every curvature node) used while fitting,
    /// mm. θ is quadratic within a cell, so 5 mm integrates to about 1e-5 mm over the length.
    pub fit_step_mm: f64,
    /// Weight of the curvature-smoothness term, mm² (0 disables it).
    pub smoothing_mm2: f64,
    /// Iteration limit of the Levenberg–Marquardt fit.
    pub max_iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            step_mm: 0.5,
            fit_step_mm: 5.0,
            smoothing_mm2: 20.0,
            max_iterations: 60,
        }
    }
}

/// Everything labelling needs apart from the probe calibration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LabelConfig {
    pub geometry: RigGeometry,
    pub tolerances: Tolerances,
    pub fit: FitOptions,
}

impl LabelConfig {
    /// Check ranges of all parts.
    pub fn validate(&self) -> Result<(), MocapError> {
        self.geometry.validate()?;
        positive("tolerances.rigid_mm", self.tolerances.rigid_mm)?;
        positive("tolerances.fit_rms_mm", self.tolerances.fit_rms_mm)?;
        positive(
            "tolerances.out_of_plane_mm",
            self.tolerances.out_of_plane_mm,
        )?;
        positive("tolerances.contact_gap_mm", self.tolerances.contact_gap_mm)?;
        positive(
            "tolerances.probe_out_of_plane_mm",
            self.tolerances.probe_out_of_plane_mm,
        )?;
        non_negative(
            "tolerances.max_extrapolation_mm",
            self.tolerances.max_extrapolation_mm,
        )?;
        if self.tolerances.min_backbone_markers < 3 {
            return Err(MocapError::InvalidConfig {
                field: "tolerances.min_backbone_markers",
                value: self.tolerances.min_backbone_markers as f64,
                reason: "at least 3 markers are needed to fit a curve",
            });
        }
        if self.tolerances.min_backbone_markers > self.geometry.backbone_arc_mm.len() {
            return Err(MocapError::InvalidConfig {
                field: "tolerances.min_backbone_markers",
                value: self.tolerances.min_backbone_markers as f64,
                reason: "more than the configured backbone markers",
            });
        }
        positive("fit.step_mm", self.fit.step_mm)?;
        positive("fit.fit_step_mm", self.fit.fit_step_mm)?;
        non_negative("fit.smoothing_mm2", self.fit.smoothing_mm2)?;
        if self.fit.max_iterations == 0 {
            return Err(MocapError::InvalidConfig {
                field: "fit.max_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        Ok(())
    }
}

/// Probe calibration: the gauge-mount marker layout and the probe-circle centre, both in the
/// mount frame (any rigid frame attached to the mount; the layout coordinates define it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProbeCalibration {
    /// Positions of `mount_1..3` in the mount frame, mm.
    pub mount_layout_mm: [[f64; 3]; 3],
    /// Centre of the probe circle in the mount frame, mm.
    pub probe_centre_mm: [f64; 3],
}

impl Default for ProbeCalibration {
    /// Default mount (the virtual rig's): mount x along the gauge axis in the compression
    /// direction (from the probe toward the gauge), z up (normal to the bending plane), origin
    /// 40 mm behind the probe centre; markers 15 mm above the bending plane.
    fn default() -> Self {
        Self {
            mount_layout_mm: [[0.0, -20.0, 15.0], [0.0, 20.0, 15.0], [30.0, 0.0, 15.0]],
            probe_centre_mm: [-40.0, 0.0, 0.0],
        }
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), MocapError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(MocapError::InvalidConfig {
            field,
            value,
            reason: "must be finite and positive",
        })
    }
}

fn non_negative(field: &'static str, value: f64) -> Result<(), MocapError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(MocapError::InvalidConfig {
            field,
            value,
            reason: "must be finite and non-negative",
        })
    }
}
