//! Contact location from motion capture: `/mocap/markers` frames labelled by the `mocap` crate
//! (backbone fit, probe pose from the calibrated mount, closest point).

use crate::dataset::LocationSource;
use crate::error::CdrError;
use crate::msg::{Marker, Markers, RosMessage, Topic};

impl From<&Markers> for mocap::MarkerFrame {
    fn from(m: &Markers) -> Self {
        mocap::MarkerFrame {
            frame: m.frame,
            host_time_ns: m.host_time_ns,
            markers: m
                .markers
                .iter()
                .map(|k| mocap::Marker {
                    name: k.name.clone(),
                    position_mm: k.position_mm,
                    occluded: k.occluded,
                })
                .collect(),
        }
    }
}

impl From<&mocap::MarkerFrame> for Markers {
    fn from(f: &mocap::MarkerFrame) -> Self {
        Markers {
            host_time_ns: f.host_time_ns,
            frame: f.frame,
            markers: f
                .markers
                .iter()
                .map(|k| Marker {
                    name: k.name.clone(),
                    position_mm: k.position_mm,
                    occluded: k.occluded,
                })
                .collect(),
        }
    }
}

/// Location from `/mocap/markers` with a probe calibration: the mocap crate's
/// [`mocap::label_frame`] on the frame each tick uses. A frame the mocap crate refuses, or whose
/// label is invalid (flags that invalidate it, probe not touching within tolerance), gives no
/// location (NaN); [`MocapLocation::refused`] and [`MocapLocation::invalid`] count them.
#[derive(Debug, Clone, Default)]
pub struct MocapLocation {
    pub config: mocap::LabelConfig,
    pub calibration: mocap::ProbeCalibration,
    /// Frames the mocap crate refused (missing base/mount markers, non-rigid triangles, ...).
    pub refused: u64,
    /// Frames labelled but not valid.
    pub invalid: u64,
}

impl MocapLocation {
    pub fn new(config: mocap::LabelConfig, calibration: mocap::ProbeCalibration) -> Self {
        Self {
            config,
            calibration,
            refused: 0,
            invalid: 0,
        }
    }
}

impl LocationSource for MocapLocation {
    fn topic(&self) -> Topic {
        Topic::Markers
    }

    fn describe(&self) -> &'static str {
        "contact location from /mocap/markers"
    }

    fn location_mm(&mut self, log_time_ns: u64, data: &[u8]) -> Result<f64, CdrError> {
        let markers = Markers::from_cdr(data, log_time_ns)?;
        let frame = mocap::MarkerFrame::from(&markers);
        match mocap::label_frame(&frame, &self.config, &self.calibration) {
            Ok(label) => Ok(label.location_mm().unwrap_or_else(|| {
                self.invalid += 1;
                f64::NAN
            })),
            Err(e) => {
                tracing::debug!(frame = markers.frame, error = %e, "mocap frame refused");
                self.refused += 1;
                Ok(f64::NAN)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight manipulator along the base x axis touching the probe at `s_c` from +y.
    fn frame(s_c: f64, probe_gap_mm: f64, t: u64) -> Markers {
        let config = mocap::LabelConfig::default();
        let cal = mocap::ProbeCalibration::default();
        let g = &config.geometry;
        let backbone: Vec<[f64; 2]> = g.backbone_arc_mm.iter().map(|s| [*s, 0.0]).collect();
        let centre = [s_c, g.body_radius_mm + g.probe_radius_mm + probe_gap_mm];
        let mount = mocap::mount_pose_for_probe(centre, [0.0, 1.0], &cal);
        let markers =
            mocap::synthesize_markers(&config, &cal, &mocap::Pose::identity(), &backbone, &mount)
                .unwrap();
        Markers::from(&mocap::MarkerFrame {
            frame: t,
            host_time_ns: t,
            markers,
        })
    }

    #[test]
    fn locates_a_touch_and_refuses_what_mocap_refuses() {
        let mut src = MocapLocation::default();
        let m = frame(100.0, 0.0, 5);
        let s = src.location_mm(5, &m.to_cdr()).unwrap();
        assert!((s - 100.0).abs() < 0.5, "{s}");
        // Back and forth through the CDR message loses nothing the mocap crate reads.
        let back = mocap::MarkerFrame::from(&Markers::from_cdr(&m.to_cdr(), 5).unwrap());
        assert_eq!(Markers::from(&back), m);
        // Probe 10 mm away: labelled, but no contact location.
        let far = frame(100.0, 10.0, 6);
        assert!(src.location_mm(6, &far.to_cdr()).unwrap().is_nan());
        assert_eq!(src.invalid, 1);
        // Without the base markers the mocap crate refuses the frame.
        let mut broken = frame(60.0, 0.0, 7);
        broken.markers.retain(|k| !k.name.starts_with("base_"));
        assert!(src.location_mm(7, &broken.to_cdr()).unwrap().is_nan());
        assert_eq!(src.refused, 1);
        // A payload that is not a Markers message is an error, not a NaN.
        assert!(src.location_mm(8, &[0, 1, 0, 0, 1]).is_err());
    }
}
