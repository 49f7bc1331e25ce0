//! `/clf/scene`: the robot's shape, the probe and the contact as a
//! `visualization_msgs/msg/MarkerArray`, the ROS type that Foxglove's and Lichtblick's 3D panels
//! (and RViz) draw. It is made from the same estimate and shape as `/clf/shape` and written to
//! the MCAP file beside it, so one layout's 3D panel serves a live rig and a recording.
//!
//! The definitions are ROS 2 Jazzy's (`visualization_msgs` 5.3, with the texture and mesh-file
//! fields added in Iron); the CDR encodes them field for field. Positions are in metres, in the
//! frame [`SCENE_FRAME`] (the robot's base: x along its axis, y in the bending plane).

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::CdrError;
use crate::msg::{RosMessage, Shape, Topic};

/// Points of the shape's line strips in a scene (at most one more: the tip).
pub const SCENE_POINTS: usize = 64;

/// The frame of every marker: the robot's base.
pub const SCENE_FRAME: &str = "clf_base";

/// ros2msg texts of `visualization_msgs/msg/MarkerArray` and its dependencies (ROS 2 Jazzy,
/// comment lines left out), in the order the schema concatenates them. The dependencies are
/// named `pkg/Type`, as the fields refer to them (Foxglove's parser matches a qualified field
/// type to a `MSG:` name exactly).
pub mod schema_text {
    pub const MARKER_ARRAY: &str = "visualization_msgs/Marker[] markers\n";
    pub const MARKER: &str = "\
int32 ARROW=0
int32 CUBE=1
int32 SPHERE=2
int32 CYLINDER=3
int32 LINE_STRIP=4
int32 LINE_LIST=5
int32 CUBE_LIST=6
int32 SPHERE_LIST=7
int32 POINTS=8
int32 TEXT_VIEW_FACING=9
int32 MESH_RESOURCE=10
int32 TRIANGLE_LIST=11
int32 ARROW_STRIP=12
int32 ADD=0
int32 MODIFY=0
int32 DELETE=2
int32 DELETEALL=3
std_msgs/Header header
string ns
int32 id
int32 type
int32 action
geometry_msgs/Pose pose
geometry_msgs/Vector3 scale
std_msgs/ColorRGBA color
builtin_interfaces/Duration lifetime
bool frame_locked
geometry_msgs/Point[] points
std_msgs/ColorRGBA[] colors
string texture_resource
sensor_msgs/CompressedImage texture
UVCoordinate[] uv_coordinates
string text
string mesh_resource
MeshFile mesh_file
bool mesh_use_embedded_materials
";
    pub const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
    pub const TIME: &str = "int32 sec\nuint32 nanosec\n";
    pub const POSE: &str = "Point position\nQuaternion orientation\n";
    pub const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
    pub const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
    pub const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
    pub const COLOR_RGBA: &str = "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n";
    pub const DURATION: &str = "int32 sec\nuint32 nanosec\n";
    pub const COMPRESSED_IMAGE: &str = "std_msgs/Header header\nstring format\nuint8[] data\n";
    pub const UV_COORDINATE: &str = "float32 u\nfloat32 v\n";
    pub const MESH_FILE: &str = "string filename\nuint8[] data\n";

    /// (type name, text) of every dependency of the array.
    pub const DEPENDENCIES: [(&str, &str); 12] = [
        ("visualization_msgs/Marker", MARKER),
        ("std_msgs/Header", HEADER),
        ("builtin_interfaces/Time", TIME),
        ("geometry_msgs/Pose", POSE),
        ("geometry_msgs/Point", POINT),
        ("geometry_msgs/Quaternion", QUATERNION),
        ("geometry_msgs/Vector3", VECTOR3),
        ("std_msgs/ColorRGBA", COLOR_RGBA),
        ("builtin_interfaces/Duration", DURATION),
        ("sensor_msgs/CompressedImage", COMPRESSED_IMAGE),
        ("visualization_msgs/UVCoordinate", UV_COORDINATE),
        ("visualization_msgs/MeshFile", MESH_FILE),
    ];
}

/// Marker types used here (`visualization_msgs/Marker` constants).
pub mod kind {
    pub const ARROW: i32 = 0;
    pub const SPHERE: i32 = 2;
    pub const CYLINDER: i32 = 3;
    pub const LINE_STRIP: i32 = 4;
    pub const TEXT_VIEW_FACING: i32 = 9;
}

/// Marker actions.
pub mod action {
    pub const ADD: i32 = 0;
    pub const DELETE_ALL: i32 = 3;
}

/// One `visualization_msgs/Marker`. The texture and mesh fields are encoded empty (and read
/// and dropped on decode).
#[derive(Debug, Clone, PartialEq)]
pub struct VizMarker {
    /// Header stamp, ns since the Unix epoch.
    pub stamp_ns: u64,
    pub frame_id: String,
    pub ns: String,
    pub id: i32,
    pub kind: i32,
    pub action: i32,
    /// Pose position, m.
    pub position: [f64; 3],
    /// Pose orientation (x, y, z, w).
    pub orientation: [f64; 4],
    pub scale: [f64; 3],
    /// r, g, b, a in 0..1.
    pub color: [f32; 4],
    /// 0 = forever.
    pub lifetime_ns: u64,
    pub frame_locked: bool,
    /// Points of a line strip, m.
    pub points: Vec<[f64; 3]>,
    pub text: String,
}

impl Default for VizMarker {
    fn default() -> Self {
        Self {
            stamp_ns: 0,
            frame_id: SCENE_FRAME.to_string(),
            ns: String::new(),
            id: 0,
            kind: kind::SPHERE,
            action: action::ADD,
            position: [0.0; 3],
            orientation: [0.0, 0.0, 0.0, 1.0],
            scale: [1.0; 3],
            color: [1.0; 4],
            lifetime_ns: 0,
            frame_locked: false,
            points: Vec::new(),
            text: String::new(),
        }
    }
}

fn time_parts(ns: u64) -> (i32, u32) {
    let sec = i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX);
    // The remainder is below 1e9, which fits in u32.
    #[allow(clippy::cast_possible_truncation)]
    let nanosec = (ns % 1_000_000_000) as u32;
    (sec, nanosec)
}

fn time_ns(sec: i32, nanosec: u32) -> u64 {
    u64::try_from(sec).unwrap_or(0) * 1_000_000_000 + u64::from(nanosec)
}

impl VizMarker {
    fn encode(&self, w: &mut CdrWriter) {
        let (sec, nanosec) = time_parts(self.stamp_ns);
        w.i32(sec);
        w.u32(nanosec);
        w.string(&self.frame_id);
        w.string(&self.ns);
        w.i32(self.id);
        w.i32(self.kind);
        w.i32(self.action);
        for v in self
            .position
            .iter()
            .chain(&self.orientation)
            .chain(&self.scale)
        {
            w.f64(*v);
        }
        for c in self.color {
            w.f32(c);
        }
        let (sec, nanosec) = time_parts(self.lifetime_ns);
        w.i32(sec);
        w.u32(nanosec);
        w.bool(self.frame_locked);
        w.seq_len(self.points.len());
        for p in &self.points {
            w.f64_array(p);
        }
        w.seq_len(0); // colors
        w.string(""); // texture_resource
        w.i32(0); // texture.header.stamp
        w.u32(0);
        w.string(""); // texture.header.frame_id
        w.string(""); // texture.format
        w.u8_seq(&[]); // texture.data
        w.seq_len(0); // uv_coordinates
        w.string(&self.text);
        w.string(""); // mesh_resource
        w.string(""); // mesh_file.filename
        w.u8_seq(&[]); // mesh_file.data
        w.bool(false); // mesh_use_embedded_materials
    }

    fn decode(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let stamp_ns = time_ns(r.i32("header.stamp.sec")?, r.u32("header.stamp.nanosec")?);
        let frame_id = r.string("header.frame_id")?;
        let ns = r.string("ns")?;
        let id = r.i32("id")?;
        let kind = r.i32("type")?;
        let action = r.i32("action")?;
        let position = r.f64_array::<3>("pose.position")?;
        let orientation = r.f64_array::<4>("pose.orientation")?;
        let scale = r.f64_array::<3>("scale")?;
        let color = [
            r.f32("color.r")?,
            r.f32("color.g")?,
            r.f32("color.b")?,
            r.f32("color.a")?,
        ];
        let lifetime_ns = time_ns(r.i32("lifetime.sec")?, r.u32("lifetime.nanosec")?);
        let frame_locked = r.bool("frame_locked")?;
        let n = r.seq_len("points", 24)?;
        let mut points = Vec::with_capacity(n);
        for _ in 0..n {
            points.push(r.f64_array::<3>("points")?);
        }
        let n = r.seq_len("colors", 16)?;
        for _ in 0..n {
            for field in ["colors.r", "colors.g", "colors.b", "colors.a"] {
                r.f32(field)?;
            }
        }
        r.string("texture_resource")?;
        r.i32("texture.header.stamp.sec")?;
        r.u32("texture.header.stamp.nanosec")?;
        r.string("texture.header.frame_id")?;
        r.string("texture.format")?;
        let mut scratch = Vec::new();
        r.u8_seq_into("texture.data", &mut scratch)?;
        let n = r.seq_len("uv_coordinates", 8)?;
        for _ in 0..n {
            r.f32("uv_coordinates.u")?;
            r.f32("uv_coordinates.v")?;
        }
        let text = r.string("text")?;
        r.string("mesh_resource")?;
        r.string("mesh_file.filename")?;
        r.u8_seq_into("mesh_file.data", &mut scratch)?;
        r.bool("mesh_use_embedded_materials")?;
        Ok(Self {
            stamp_ns,
            frame_id,
            ns,
            id,
            kind,
            action,
            position,
            orientation,
            scale,
            color,
            lifetime_ns,
            frame_locked,
            points,
            text,
        })
    }
}

/// `/clf/scene`: `visualization_msgs/msg/MarkerArray`. Unstamped at the top level: its time
/// is the MCAP log time.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    /// MCAP log time (not part of the payload; every marker's header carries it too).
    pub host_time_ns: u64,
    pub markers: Vec<VizMarker>,
}

impl RosMessage for Scene {
    const TOPIC: Topic = Topic::Scene;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.seq_len(self.markers.len());
        for m in &self.markers {
            m.encode(w);
        }
    }

    fn decode(r: &mut CdrReader<'_>, log_time_ns: u64) -> Result<Self, CdrError> {
        // A marker takes 200 bytes at least.
        let n = r.seq_len("markers", 200)?;
        let mut markers = Vec::with_capacity(n);
        for _ in 0..n {
            markers.push(VizMarker::decode(r)?);
        }
        Ok(Self {
            host_time_ns: log_time_ns,
            markers,
        })
    }
}

/// The rig's dimensions the scene draws (docs/physics.md 2.3, 2.8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneGeometry {
    /// Body radius r, mm.
    pub body_radius_mm: f64,
    /// Probe radius r_p, mm.
    pub probe_radius_mm: f64,
    /// Force arrow length per newton, mm/N.
    pub arrow_mm_per_n: f64,
}

impl Default for SceneGeometry {
    fn default() -> Self {
        Self {
            body_radius_mm: 7.5,
            probe_radius_mm: 2.0,
            arrow_mm_per_n: 200.0,
        }
    }
}

/// Position and tangent angle at arc length `s` along a shape's points (linear between points,
/// clamped to the ends), mm and rad.
fn pose_at(shape: &Shape, s: f64) -> Option<(f64, f64, f64)> {
    let (ss, xs, ys) = (&shape.s_mm, &shape.x_mm, &shape.y_mm);
    let n = ss.len().min(xs.len()).min(ys.len());
    if n < 2 {
        return None;
    }
    let i = ss[..n]
        .partition_point(|&v| f64::from(v) < s)
        .clamp(1, n - 1);
    let (sa, sb) = (f64::from(ss[i - 1]), f64::from(ss[i]));
    let t = if sb > sa {
        ((s - sa) / (sb - sa)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (xa, xb) = (f64::from(xs[i - 1]), f64::from(xs[i]));
    let (ya, yb) = (f64::from(ys[i - 1]), f64::from(ys[i]));
    Some((
        xa + t * (xb - xa),
        ya + t * (yb - ya),
        (yb - ya).atan2(xb - xa),
    ))
}

const MM: f64 = 1e-3;

impl Scene {
    /// The 3D scene of one shape (`/clf/shape`): the body (a tube of the body's diameter along
    /// the backbone), the backbone and its tip; with a contact estimate, the contact point on
    /// the body's surface, the probe touching it (on the concave side of the bend, where the
    /// jig places it, physics.md 2.7), the force as an arrow from the probe and a label; with
    /// the virtual rig's true contact location, a marker there. The first marker deletes the
    /// previous scene, so a viewer shows only the newest.
    pub fn from_shape(shape: &Shape, truth_contact_mm: Option<f64>, geom: SceneGeometry) -> Self {
        let t = shape.host_time_ns;
        let base = VizMarker {
            stamp_ns: t,
            ..VizMarker::default()
        };
        // At most SCENE_POINTS + 1 points along the line (every `step`-th, and the tip): a
        // 3D view needs no more, and the file carries a scene per estimate.
        let n = shape.x_mm.len().min(shape.y_mm.len());
        let step = n.div_ceil(SCENE_POINTS).max(1);
        let point = |i: usize| {
            let (x, y) = (shape.x_mm[i], shape.y_mm[i]);
            [f64::from(x) * MM, f64::from(y) * MM, 0.0]
        };
        let mut points: Vec<[f64; 3]> = (0..n).step_by(step).map(point).collect();
        if n > 0 && !(n - 1).is_multiple_of(step) {
            points.push(point(n - 1));
        }
        let mut markers = vec![
            VizMarker {
                action: action::DELETE_ALL,
                ..base.clone()
            },
            VizMarker {
                ns: "body".into(),
                id: 1,
                kind: kind::LINE_STRIP,
                scale: [2.0 * geom.body_radius_mm * MM, 0.0, 0.0],
                color: [0.55, 0.6, 0.7, 0.45],
                points: points.clone(),
                ..base.clone()
            },
            VizMarker {
                ns: "backbone".into(),
                id: 2,
                kind: kind::LINE_STRIP,
                scale: [0.0012, 0.0, 0.0],
                color: [0.1, 0.3, 0.9, 1.0],
                points,
                ..base.clone()
            },
            VizMarker {
                ns: "tip".into(),
                id: 3,
                position: [shape.tip_x_mm * MM, shape.tip_y_mm * MM, 0.0],
                scale: [0.004; 3],
                color: [0.1, 0.3, 0.9, 1.0],
                ..base.clone()
            },
        ];
        // Bending toward +y puts the concave side, and the probe, on the left of the tangent.
        let side = if shape.tip_angle_deg < 0.0 { -1.0 } else { 1.0 };
        if shape.contact_s_mm.is_finite()
            && let Some((x, y, th)) = pose_at(shape, shape.contact_s_mm)
        {
            let (nx, ny) = (-th.sin() * side, th.cos() * side);
            let r = geom.body_radius_mm;
            let rp = r + geom.probe_radius_mm;
            let (cx, cy) = (x + r * nx, y + r * ny);
            let (px, py) = (x + rp * nx, y + rp * ny);
            let force = if shape.force_n.is_finite() {
                shape.force_n.max(0.0)
            } else {
                0.0
            };
            let arrow = (force * geom.arrow_mm_per_n).max(3.0);
            markers.push(VizMarker {
                ns: "contact".into(),
                id: 4,
                position: [cx * MM, cy * MM, 0.0],
                scale: [0.005; 3],
                color: [0.95, 0.15, 0.1, 1.0],
                ..base.clone()
            });
            markers.push(VizMarker {
                ns: "probe".into(),
                id: 5,
                kind: kind::CYLINDER,
                position: [px * MM, py * MM, 0.0],
                scale: [
                    2.0 * geom.probe_radius_mm * MM,
                    2.0 * geom.probe_radius_mm * MM,
                    0.03,
                ],
                color: [0.35, 0.35, 0.35, 0.9],
                ..base.clone()
            });
            markers.push(VizMarker {
                ns: "force".into(),
                id: 6,
                kind: kind::ARROW,
                scale: [0.0015, 0.003, 0.003],
                color: [0.95, 0.15, 0.1, 1.0],
                points: vec![
                    [(cx + arrow * nx) * MM, (cy + arrow * ny) * MM, 0.0],
                    [cx * MM, cy * MM, 0.0],
                ],
                ..base.clone()
            });
            markers.push(VizMarker {
                ns: "label".into(),
                id: 7,
                kind: kind::TEXT_VIEW_FACING,
                position: [(px + 8.0 * nx) * MM, (py + 8.0 * ny) * MM, 0.0],
                scale: [0.0, 0.0, 0.008],
                color: [0.1, 0.1, 0.1, 1.0],
                text: format!("{force:.3} N at {:.1} mm", shape.contact_s_mm),
                ..base.clone()
            });
        }
        if let Some(s) = truth_contact_mm.filter(|s| s.is_finite())
            && let Some((x, y, _)) = pose_at(shape, s)
        {
            markers.push(VizMarker {
                ns: "truth".into(),
                id: 8,
                position: [x * MM, y * MM, 0.0],
                scale: [0.004; 3],
                color: [0.1, 0.75, 0.2, 1.0],
                ..base
            });
        }
        Self {
            host_time_ns: t,
            markers,
        }
    }
}

impl From<Scene> for crate::msg::AnyMessage {
    fn from(m: Scene) -> Self {
        crate::msg::AnyMessage::Scene(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Scene {
        Scene {
            host_time_ns: 1_700_000_000_123_456_789,
            markers: vec![
                VizMarker {
                    action: action::DELETE_ALL,
                    ..VizMarker::default()
                },
                VizMarker {
                    stamp_ns: 1_700_000_000_123_456_789,
                    ns: "shape".into(),
                    id: 1,
                    kind: kind::LINE_STRIP,
                    scale: [0.004, 0.0, 0.0],
                    color: [0.2, 0.4, 1.0, 1.0],
                    points: vec![[0.0, 0.0, 0.0], [0.1, 0.02, 0.0], [0.17, 0.08, 0.0]],
                    text: "x".into(),
                    ..VizMarker::default()
                },
            ],
        }
    }

    #[test]
    fn a_scene_round_trips_and_every_prefix_is_refused() {
        let s = scene();
        let bytes = s.to_cdr();
        assert_eq!(Scene::from_cdr(&bytes, s.host_time_ns).unwrap(), s);
        for cut in 0..bytes.len() {
            assert!(Scene::from_cdr(&bytes[..cut], 0).is_err(), "prefix {cut}");
        }
    }

    #[test]
    fn a_shape_with_a_contact_draws_the_probe_on_the_concave_side() {
        // A quarter circle of radius 100 mm bending toward +y, contact at 50 mm.
        let n: u32 = 50;
        let pts: Vec<(f32, f32, f32)> = (0..=n)
            .map(|i| {
                let s = 157.08 * f64::from(i) / f64::from(n);
                let a = s / 100.0;
                #[allow(clippy::cast_possible_truncation)]
                let p = (
                    s as f32,
                    (100.0 * a.sin()) as f32,
                    (100.0 * (1.0 - a.cos())) as f32,
                );
                p
            })
            .collect();
        let shape = Shape {
            host_time_ns: 7,
            s_mm: pts.iter().map(|p| p.0).collect(),
            x_mm: pts.iter().map(|p| p.1).collect(),
            y_mm: pts.iter().map(|p| p.2).collect(),
            tip_x_mm: 100.0,
            tip_y_mm: 100.0,
            tip_angle_deg: 90.0,
            contact_s_mm: 50.0,
            force_n: 0.05,
            ..Shape::default()
        };
        let g = SceneGeometry::default();
        let scene = Scene::from_shape(&shape, Some(60.0), g);
        let by = |ns: &str| scene.markers.iter().find(|m| m.ns == ns).unwrap();
        assert_eq!(scene.markers[0].action, action::DELETE_ALL);
        assert_eq!(by("backbone").points.len(), 51); // 51 points: all of them
        // The probe's centre is r + r_p from the backbone toward the centre of curvature.
        let p = by("probe").position;
        let d = ((p[0] - 0.0).hypot(p[1] - 0.1)) / MM;
        assert!((d - (100.0 - 9.5)).abs() < 0.2, "{d}");
        assert!(by("label").text.starts_with("0.050 N at 50.0 mm"));
        assert!(scene.markers.iter().any(|m| m.ns == "truth"));
        // Without a contact: no probe, no arrow.
        let free = Scene::from_shape(
            &Shape {
                contact_s_mm: f64::NAN,
                ..shape
            },
            None,
            g,
        );
        assert_eq!(free.markers.len(), 4);
    }

    #[test]
    fn the_schema_names_every_dependency_once() {
        let schema = Topic::Scene.schema();
        for (name, _) in schema_text::DEPENDENCIES {
            assert_eq!(
                schema.matches(&format!("MSG: {name}\n")).count(),
                1,
                "{name}"
            );
        }
        assert!(schema.starts_with("visualization_msgs/Marker[] markers\n"));
    }
}
