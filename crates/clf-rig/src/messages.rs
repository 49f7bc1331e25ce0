//! One mapping from each device's reading to its recorded message, used by `record` and
//! `infer --mcap` alike.
//!
//! # The pitch rule
//! A strain frame's `gauge_pitch_mm` is the interrogator's `gage pitch (mm)` for the frame's
//! channel, or else the spacing of the first two named gauges in that channel's metadata; with
//! neither (no metadata yet, a full-fiber layout, a sensor without a pitch) it is **unknown and
//! recorded as NaN**, never a made-up number. `first_gauge_location_mm` is the location of the
//! first named gauge or else of the first segment, NaN when unknown. `replay` and the dataset
//! builder read NaN (and 0, which recordings made before this rule used) as unknown
//! ([`known_pitch`]). Nothing here allocates from a size in the metadata.

use recording::{ActuatorState, ContactEstimate, DeviceTime, Force, StrainFrame};

/// The gauge layout of `channel` per `metadata`: `(pitch mm, first gauge location mm)`, each
/// `None` when the metadata does not give it.
pub fn gauge_layout(metadata: Option<&odisi::Metadata>, channel: u8) -> (Option<f64>, Option<f64>) {
    let Some(sensor) = metadata.and_then(|m| m.sensor(channel)) else {
        return (None, None);
    };
    // Checked by the decoder's bounds (an invalid layout gives neither).
    let Some((first, pitch)) = sensor.first_gauge_and_pitch_mm() else {
        return (None, None);
    };
    let named = |i: usize| sensor.gauges.get(i).map(|g| g.location_mm);
    let pitch = pitch
        .or_else(|| Some(named(1)? - named(0)?))
        .filter(|p| p.is_finite() && *p > 0.0);
    (pitch, Some(first).filter(|x| x.is_finite()))
}

/// A recorded pitch as known or unknown: NaN, 0 and negative values are unknown.
pub fn known_pitch(p: f32) -> Option<f64> {
    (p.is_finite() && p > 0.0).then_some(f64::from(p))
}

/// `/odisi/strain` for one measurement, with the layout of its channel from `metadata`.
pub fn strain_frame(r: &odisi::Received, metadata: Option<&odisi::Metadata>) -> StrainFrame {
    let m = &r.measurement;
    let (pitch, first) = gauge_layout(metadata, m.channel);
    let d = &m.device_time;
    // f64 mm to the message's f32 fields: gauge positions are far inside f32's exact range.
    #[allow(clippy::cast_possible_truncation)]
    StrainFrame {
        host_time_ns: r.host_time_ns,
        sequence: m.sequence,
        channel: m.channel,
        device_time: DeviceTime {
            year: u16::try_from(d.year).unwrap_or(0),
            month: d.month,
            day: d.day,
            hour: d.hours,
            minute: d.minutes,
            second: d.seconds,
            millisecond: d.milliseconds,
            time_zone: d.time_zone.clone(),
        },
        gauge_pitch_mm: pitch.map_or(f32::NAN, |p| p as f32),
        first_gauge_location_mm: first.map_or(f32::NAN, |x| x as f32),
        strain: m.data.clone(),
        quality: m
            .quality
            .iter()
            .map(|&q| recording::quantise_quality(q))
            .collect(),
    }
}

/// `/actuator/state` for one servo poll (position NaN until homed).
pub fn actuator_state(s: &actuator::driver::ActuatorState) -> ActuatorState {
    ActuatorState {
        host_time_ns: s.host_time_ns,
        realtime_tick: s.realtime_tick,
        ticks: s.ticks,
        position_mm: s.position_mm.unwrap_or(f64::NAN),
        velocity_rpm: s.velocity_rpm,
        velocity_mm_s: s.velocity_mm_s,
        current_ma: s.current_ma,
        moving: s.moving,
        moving_status: s.moving_status,
        hardware_error: s.hardware_error,
    }
}

/// `/gauge/force` for one gauge reading.
pub fn force(r: &gauge::ForceReading) -> Force {
    Force {
        host_time_ns: r.host_time_ns,
        force_n: r.force_n,
        unit: r.unit.token().to_string(),
        raw: r.raw.clone(),
    }
}

/// `/clf/estimate` for one estimate of the frame received at `frame_host_time_ns`, logged at
/// `now_ns` (never before its frame).
pub fn estimate(
    frame_host_time_ns: u64,
    now_ns: u64,
    est: &clf_infer::Estimate,
) -> ContactEstimate {
    ContactEstimate {
        host_time_ns: now_ns.max(frame_host_time_ns),
        frame_host_time_ns,
        contact_probability: est.contact_probability,
        contact: est.contact,
        location_mm: est.location_mm.unwrap_or(f64::NAN),
        refined_location_mm: est.refined_location_mm.unwrap_or(f64::NAN),
        force_n: est.force_n.unwrap_or(f64::NAN),
        force_distribution: est.tau.clone().unwrap_or_default(),
    }
}

/// `/sim/truth` for one truth line of the virtual rig.
pub fn contact_truth(t: &crate::sim_control::TruthLine) -> recording::ContactTruth {
    recording::ContactTruth {
        host_time_ns: t.host_time_ns,
        contact: t.in_contact,
        location_mm: t.s_c_mm.unwrap_or(f64::NAN),
        force_n: t.axial_force_n.unwrap_or(f64::NAN),
    }
}

/// `/mocap/markers` for one marker frame of the virtual rig.
pub fn markers(m: crate::sim_control::MarkerLine) -> recording::Markers {
    recording::Markers {
        host_time_ns: m.host_time_ns,
        frame: m.frame,
        markers: m
            .markers
            .into_iter()
            .map(|k| recording::Marker {
                position_mm: k.position_or_nan(),
                name: k.name,
                occluded: k.occluded,
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metadata(sensor: odisi::message::Sensor) -> odisi::Metadata {
        odisi::Metadata {
            sensors: vec![sensor],
            ..odisi::Metadata::default()
        }
    }

    #[test]
    fn the_pitch_comes_from_the_metadata_or_stays_unknown() {
        let with_pitch = metadata(odisi::message::Sensor {
            channel: 1,
            gauge_pitch_mm: Some(0.65),
            segments: vec![odisi::message::Segment {
                name: "s".into(),
                location_mm: 12.5,
                size: 263,
            }],
            ..odisi::message::Sensor::default()
        });
        assert_eq!(gauge_layout(Some(&with_pitch), 1), (Some(0.65), Some(12.5)));
        // Another channel, no metadata, a sensor without a pitch: unknown, not 0.65 or 0.
        assert_eq!(gauge_layout(Some(&with_pitch), 2), (None, None));
        assert_eq!(gauge_layout(None, 1), (None, None));
        let named = metadata(odisi::message::Sensor {
            channel: 1,
            gauges: vec![
                odisi::message::GaugeInfo {
                    name: "a".into(),
                    location_mm: 3.0,
                },
                odisi::message::GaugeInfo {
                    name: "b".into(),
                    location_mm: 3.5,
                },
            ],
            ..odisi::message::Sensor::default()
        });
        assert_eq!(gauge_layout(Some(&named), 1), (Some(0.5), Some(3.0)));
        let bare = metadata(odisi::message::Sensor {
            channel: 1,
            ..odisi::message::Sensor::default()
        });
        assert_eq!(gauge_layout(Some(&bare), 1), (None, None));

        let r = odisi::Received {
            host_time_ns: 7,
            checksum_ok: None,
            measurement: odisi::Measurement {
                channel: 1,
                data: vec![1.0, f32::NAN],
                ..odisi::Measurement::default()
            },
        };
        let f = strain_frame(&r, None);
        assert!(f.gauge_pitch_mm.is_nan() && f.first_gauge_location_mm.is_nan());
        assert_eq!(known_pitch(f.gauge_pitch_mm), None);
        assert_eq!(known_pitch(0.0), None);
        let f = strain_frame(&r, Some(&with_pitch));
        assert_eq!(known_pitch(f.gauge_pitch_mm), Some(f64::from(0.65f32)));
        assert_eq!(f.strain.len(), 2);
    }
}
