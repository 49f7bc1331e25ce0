//! Writes a short recording with every topic, and a JSON file of every value written, for the
//! Python check (`tests/python/test_recording_mcap.py`) that reads it with tools written
//! elsewhere (`mcap`, `mcap-ros2-support`).
//!
//! `cargo run -p recording --example write_fixture -- OUT.mcap OUT.json`
#![allow(clippy::unwrap_used, clippy::expect_used)]

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;
use serde_json::{Value, json};

fn f(v: f64) -> Value {
    // JSON has no NaN: null stands for it (the Python side maps it back).
    if v.is_finite() { json!(v) } else { Value::Null }
}

fn f32s(v: &[f32]) -> Value {
    Value::Array(v.iter().map(|x| f(f64::from(*x))).collect())
}

fn fields(m: &AnyMessage) -> Value {
    match m {
        AnyMessage::Strain(s) => json!({
            "host_time_ns": s.host_time_ns, "sequence": s.sequence, "channel": s.channel,
            "device_year": s.device_time.year, "device_month": s.device_time.month,
            "device_day": s.device_time.day, "device_hour": s.device_time.hour,
            "device_minute": s.device_time.minute, "device_second": s.device_time.second,
            "device_millisecond": s.device_time.millisecond,
            "device_time_zone": s.device_time.time_zone,
            "gauge_pitch_mm": f(f64::from(s.gauge_pitch_mm)),
            "first_gauge_location_mm": f(f64::from(s.first_gauge_location_mm)),
            "strain": f32s(&s.strain), "quality": s.quality,
        }),
        AnyMessage::OdisiMetadata(m) => json!({ "data": m.json }),
        AnyMessage::ActuatorState(a) => json!({
            "host_time_ns": a.host_time_ns, "realtime_tick": a.realtime_tick, "ticks": a.ticks,
            "position_mm": f(a.position_mm), "velocity_rpm": f(a.velocity_rpm),
            "velocity_mm_s": f(a.velocity_mm_s), "current_ma": f(a.current_ma),
            "moving": a.moving, "moving_status": a.moving_status,
            "hardware_error": a.hardware_error,
        }),
        AnyMessage::ActuatorCommand(c) => json!({
            "host_time_ns": c.host_time_ns, "kind": c.kind.to_u8(),
            "goal_position_mm": f(c.goal_position_mm), "goal_ticks": c.goal_ticks,
            "profile_velocity_mm_s": f(c.profile_velocity_mm_s), "reason": c.reason,
        }),
        AnyMessage::Force(x) => json!({
            "host_time_ns": x.host_time_ns, "force_n": f(x.force_n), "unit": x.unit, "raw": x.raw,
        }),
        AnyMessage::Markers(m) => json!({
            "host_time_ns": m.host_time_ns, "frame": m.frame,
            "markers": m.markers.iter().map(|k| json!({
                "name": k.name,
                "position_mm": k.position_mm.iter().map(|v| f(*v)).collect::<Vec<_>>(),
                "occluded": k.occluded,
            })).collect::<Vec<_>>(),
        }),
        AnyMessage::ProtocolEvent(e) => json!({
            "host_time_ns": e.host_time_ns, "kind": e.kind.to_u8(), "event": e.event,
            "test_id": e.test_id,
            "repetition": e.repetition, "phase": e.phase, "reason": e.reason,
        }),
        AnyMessage::ContactEstimate(e) => json!({
            "host_time_ns": e.host_time_ns, "frame_host_time_ns": e.frame_host_time_ns,
            "contact_probability": f(e.contact_probability), "contact": e.contact,
            "location_mm": f(e.location_mm), "refined_location_mm": f(e.refined_location_mm),
            "force_n": f(e.force_n), "force_distribution": f32s(&e.force_distribution),
        }),
        AnyMessage::ContactTruth(t) => json!({
            "host_time_ns": t.host_time_ns, "contact": t.contact,
            "location_mm": f(t.location_mm), "force_n": f(t.force_n),
        }),
        AnyMessage::Shape(x) => json!({
            "host_time_ns": x.host_time_ns, "frame_host_time_ns": x.frame_host_time_ns,
            "sequence": x.sequence, "s_mm": f32s(&x.s_mm), "x_mm": f32s(&x.x_mm),
            "y_mm": f32s(&x.y_mm), "curvature_per_m": f32s(&x.curvature_per_m),
            "tip_x_mm": f(x.tip_x_mm), "tip_y_mm": f(x.tip_y_mm),
            "tip_angle_deg": f(x.tip_angle_deg), "contact_s_mm": f(x.contact_s_mm),
            "contact_x_mm": f(x.contact_x_mm), "contact_y_mm": f(x.contact_y_mm),
            "force_n": f(x.force_n),
        }),
        AnyMessage::Scene(x) => json!({
            "markers": x.markers.iter().map(|m| json!({
                "header": {
                    "stamp": {
                        "sec": m.stamp_ns / 1_000_000_000,
                        "nanosec": m.stamp_ns % 1_000_000_000,
                    },
                    "frame_id": m.frame_id,
                },
                "ns": m.ns, "id": m.id, "type": m.kind, "action": m.action,
                "pose": {
                    "position": {"x": m.position[0], "y": m.position[1], "z": m.position[2]},
                    "orientation": {
                        "x": m.orientation[0], "y": m.orientation[1],
                        "z": m.orientation[2], "w": m.orientation[3],
                    },
                },
                "scale": {"x": m.scale[0], "y": m.scale[1], "z": m.scale[2]},
                "color": {
                    "r": f(f64::from(m.color[0])), "g": f(f64::from(m.color[1])),
                    "b": f(f64::from(m.color[2])), "a": f(f64::from(m.color[3])),
                },
                "frame_locked": m.frame_locked,
                "points": m.points.iter()
                    .map(|p| json!({"x": p[0], "y": p[1], "z": p[2]}))
                    .collect::<Vec<_>>(),
                "text": m.text,
                "texture_resource": "", "mesh_resource": "",
                "mesh_use_embedded_materials": false,
            })).collect::<Vec<_>>(),
        }),
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let mcap_path = args.next().expect("usage: write_fixture OUT.mcap OUT.json");
    let json_path = args.next().expect("usage: write_fixture OUT.mcap OUT.json");
    let cfg = SynthConfig {
        duration_s: 1.2,
        strain_hz: 200.0,
        metadata_period_s: 1.0,
        cycle_s: 1.0,
        ..Default::default()
    };
    let info = RecordingInfo {
        virtual_rig: true,
        test_id: "cv3".into(),
        software_version: env!("CARGO_PKG_VERSION").into(),
        rig_config_json: json!({"gauges": cfg.gauges, "pitch_mm": 0.65}).to_string(),
        sim_params_json: json!({"noise_ue": 3.0}).to_string(),
        sim_seed: Some(cfg.seed),
        extra: Default::default(),
    };
    let start = cfg.start_ns;
    let mut messages: Vec<AnyMessage> = SynthRig::new(cfg).collect();
    // Cases the synthetic streams do not produce on their own.
    if let Some(AnyMessage::Strain(s)) = messages
        .iter_mut()
        .find(|m| matches!(m, AnyMessage::Strain(_)))
    {
        s.strain[5] = f32::NAN;
        s.quality[5] = QUALITY_UNAVAILABLE;
    }
    messages.insert(
        3,
        AnyMessage::ActuatorCommand(ActuatorCommand {
            host_time_ns: start + 1,
            kind: CommandKind::GoalPosition,
            goal_position_mm: 6.0,
            goal_ticks: 3072,
            profile_velocity_mm_s: 1.5,
            reason: "approach cv3 rep 1 (ünïcode ok)".into(),
        }),
    );
    messages.push(AnyMessage::ActuatorCommand(ActuatorCommand {
        host_time_ns: start + 1_200_000_000,
        kind: CommandKind::Stop,
        goal_position_mm: f64::NAN,
        goal_ticks: 0,
        profile_velocity_mm_s: 0.0,
        reason: "force limit 0.10 N reached".into(),
    }));
    // The shape from strain (no synthetic stream of its own).
    messages.push(AnyMessage::Shape(Shape {
        host_time_ns: start + 1_100_000_000,
        frame_host_time_ns: start + 1_099_000_000,
        sequence: 42,
        s_mm: vec![0.0, 85.0, 170.0],
        x_mm: vec![0.0, 84.6, 167.2],
        y_mm: vec![0.0, 6.1, 24.3],
        curvature_per_m: vec![0.0, 1.25, 2.5],
        tip_x_mm: 167.2,
        tip_y_mm: 24.3,
        tip_angle_deg: 16.4,
        contact_s_mm: 100.0,
        contact_x_mm: 99.2,
        contact_y_mm: 8.4,
        force_n: 0.05,
    }));
    // The 3D scene drawn from that shape (`visualization_msgs/msg/MarkerArray`).
    let t = start + 1_100_000_000;
    messages.push(AnyMessage::Scene(Scene {
        host_time_ns: t,
        markers: vec![
            VizMarker {
                stamp_ns: t,
                action: scene::action::DELETE_ALL,
                ..VizMarker::default()
            },
            VizMarker {
                stamp_ns: t,
                ns: "shape".into(),
                id: 1,
                kind: scene::kind::LINE_STRIP,
                scale: [0.004, 0.0, 0.0],
                color: [0.25, 0.5, 1.0, 1.0],
                points: vec![
                    [0.0, 0.0, 0.0],
                    [0.0846, 0.0061, 0.0],
                    [0.1672, 0.0243, 0.0],
                ],
                ..VizMarker::default()
            },
            VizMarker {
                stamp_ns: t,
                ns: "contact".into(),
                id: 2,
                position: [0.0992, 0.0084, 0.0],
                scale: [0.006, 0.006, 0.006],
                color: [1.0, 0.2, 0.1, 1.0],
                text: "0.050 N".into(),
                ..VizMarker::default()
            },
        ],
    }));
    let mut w = RecordingWriter::create(&mcap_path, &info, WriterOptions::default()).unwrap();
    let mut expected = Vec::new();
    for m in &messages {
        write_any(&mut w, m).unwrap();
        let log_time = m.log_time_ns();
        expected.push(json!({
            "topic": m.topic().name(),
            "type": m.topic().type_name(),
            "log_time_ns": log_time,
            "fields": fields(m),
        }));
    }
    w.finish().unwrap();
    let doc = json!({
        "metadata": { "clf_rig": info.to_map() },
        "messages": expected,
    });
    std::fs::write(&json_path, serde_json::to_string(&doc).unwrap()).unwrap();
}
