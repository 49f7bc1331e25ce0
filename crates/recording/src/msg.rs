//! Message types of the recording topics, with CDR encoding that matches the `.msg` files of
//! `ros/clf_msgs/msg/` field for field, in the same order.
//!
//! Every stamped type carries `host_time_ns` (host receive time, ns since the Unix epoch) as its
//! first field rather than a `std_msgs/Header`: it is the project's one time base, it is the MCAP
//! `log_time` of the message, and it costs 8 bytes instead of a `builtin_interfaces/Time` plus a
//! `frame_id` string. Device counters (OMSP sequence, Dynamixel Realtime Tick, mocap frame) sit
//! beside it. `/odisi/metadata` is a plain `std_msgs/msg/String`; its time is the MCAP log time.

use crate::cdr::{CdrReader, CdrWriter};
use crate::error::CdrError;

/// ros2msg texts, embedded from the interface package (one source of truth).
pub mod schema_text {
    pub const STRAIN_FRAME: &str = include_str!("../../../ros/clf_msgs/msg/StrainFrame.msg");
    pub const ACTUATOR_STATE: &str = include_str!("../../../ros/clf_msgs/msg/ActuatorState.msg");
    pub const ACTUATOR_COMMAND: &str =
        include_str!("../../../ros/clf_msgs/msg/ActuatorCommand.msg");
    pub const FORCE: &str = include_str!("../../../ros/clf_msgs/msg/Force.msg");
    pub const MARKER: &str = include_str!("../../../ros/clf_msgs/msg/Marker.msg");
    pub const MARKERS: &str = include_str!("../../../ros/clf_msgs/msg/Markers.msg");
    pub const PROTOCOL_EVENT: &str = include_str!("../../../ros/clf_msgs/msg/ProtocolEvent.msg");
    pub const CONTACT_ESTIMATE: &str =
        include_str!("../../../ros/clf_msgs/msg/ContactEstimate.msg");
    pub const CONTACT_TRUTH: &str = include_str!("../../../ros/clf_msgs/msg/ContactTruth.msg");
    pub const SHAPE: &str = include_str!("../../../ros/clf_msgs/msg/Shape.msg");
    /// `std_msgs/msg/String` as shipped with ROS 2 (its comment lines left out).
    pub const STD_STRING: &str = "string data\n";
}

/// Separator line between a message definition and each dependency (ros2msg in MCAP).
const DEPENDENCY_SEPARATOR: &str =
    "================================================================================";

/// Schema data for a top-level type: its text, then each dependency preceded by a line of 80
/// `=` and `MSG: pkg/msg/Type`.
pub fn ros2msg_schema(top: &str, dependencies: &[(&str, &str)]) -> String {
    let mut out = String::from(top);
    for (name, text) in dependencies {
        if !out.ends_with('\n') {
            out.push('\n');
        }
        out.push_str(DEPENDENCY_SEPARATOR);
        out.push('\n');
        out.push_str("MSG: ");
        out.push_str(name);
        out.push('\n');
        out.push_str(text);
    }
    out
}

/// The recording's topics (ARCHITECTURE.md, MCAP layout).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    Strain,
    OdisiMetadata,
    ActuatorState,
    ActuatorCommand,
    Force,
    Markers,
    ProtocolEvent,
    ContactEstimate,
    ContactTruth,
    Shape,
    Scene,
}

impl Topic {
    pub const ALL: [Topic; 11] = [
        Topic::Strain,
        Topic::OdisiMetadata,
        Topic::ActuatorState,
        Topic::ActuatorCommand,
        Topic::Force,
        Topic::Markers,
        Topic::ProtocolEvent,
        Topic::ContactEstimate,
        Topic::ContactTruth,
        Topic::Shape,
        Topic::Scene,
    ];

    /// Topic name in the MCAP channel.
    pub const fn name(self) -> &'static str {
        match self {
            Topic::Strain => "/odisi/strain",
            Topic::OdisiMetadata => "/odisi/metadata",
            Topic::ActuatorState => "/actuator/state",
            Topic::ActuatorCommand => "/actuator/command",
            Topic::Force => "/gauge/force",
            Topic::Markers => "/mocap/markers",
            Topic::ProtocolEvent => "/protocol/event",
            Topic::ContactEstimate => "/clf/estimate",
            Topic::ContactTruth => "/sim/truth",
            Topic::Shape => "/clf/shape",
            Topic::Scene => "/clf/scene",
        }
    }

    /// ROS 2 type name, also the MCAP schema name.
    pub const fn type_name(self) -> &'static str {
        match self {
            Topic::Strain => "clf_msgs/msg/StrainFrame",
            Topic::OdisiMetadata => "std_msgs/msg/String",
            Topic::ActuatorState => "clf_msgs/msg/ActuatorState",
            Topic::ActuatorCommand => "clf_msgs/msg/ActuatorCommand",
            Topic::Force => "clf_msgs/msg/Force",
            Topic::Markers => "clf_msgs/msg/Markers",
            Topic::ProtocolEvent => "clf_msgs/msg/ProtocolEvent",
            Topic::ContactEstimate => "clf_msgs/msg/ContactEstimate",
            Topic::ContactTruth => "clf_msgs/msg/ContactTruth",
            Topic::Shape => "clf_msgs/msg/Shape",
            Topic::Scene => "visualization_msgs/msg/MarkerArray",
        }
    }

    /// The ros2msg schema data (with dependencies concatenated).
    pub fn schema(self) -> String {
        use schema_text as s;
        match self {
            Topic::Strain => ros2msg_schema(s::STRAIN_FRAME, &[]),
            Topic::OdisiMetadata => ros2msg_schema(s::STD_STRING, &[]),
            Topic::ActuatorState => ros2msg_schema(s::ACTUATOR_STATE, &[]),
            Topic::ActuatorCommand => ros2msg_schema(s::ACTUATOR_COMMAND, &[]),
            Topic::Force => ros2msg_schema(s::FORCE, &[]),
            Topic::Markers => ros2msg_schema(s::MARKERS, &[("clf_msgs/msg/Marker", s::MARKER)]),
            Topic::ProtocolEvent => ros2msg_schema(s::PROTOCOL_EVENT, &[]),
            Topic::ContactEstimate => ros2msg_schema(s::CONTACT_ESTIMATE, &[]),
            Topic::ContactTruth => ros2msg_schema(s::CONTACT_TRUTH, &[]),
            Topic::Shape => ros2msg_schema(s::SHAPE, &[]),
            Topic::Scene => ros2msg_schema(
                crate::scene::schema_text::MARKER_ARRAY,
                &crate::scene::schema_text::DEPENDENCIES,
            ),
        }
    }

    /// The topic with this channel name, if it is one of ours.
    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// A message type of one topic.
pub trait RosMessage: Sized {
    const TOPIC: Topic;

    /// The time stored as MCAP `log_time` (host time, ns since the Unix epoch).
    fn log_time_ns(&self) -> u64;

    /// The MCAP `sequence` to store: the device's own counter where it has one (the OMSP
    /// sequence number of a strain frame), else `None` for the writer's per-channel count.
    fn mcap_sequence(&self) -> Option<u32> {
        None
    }

    /// Append the payload (after the encapsulation header) to `w`.
    fn encode(&self, w: &mut CdrWriter);

    /// Decode the payload. `log_time_ns` is the MCAP log time, used by unstamped types.
    fn decode(r: &mut CdrReader<'_>, log_time_ns: u64) -> Result<Self, CdrError>;

    /// Header and payload as one buffer.
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.encode(&mut w);
        w.into_bytes()
    }

    /// Decode a whole CDR buffer (trailing padding is accepted).
    fn from_cdr(bytes: &[u8], log_time_ns: u64) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Self::decode(&mut r, log_time_ns)
    }
}

/// The OMSP device clock as sent (`"year"` .. `"milliseconds"`, `"time zone"`).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DeviceTime {
    pub year: u16,
    pub month: u8,
    pub day: u8,
    pub hour: u8,
    pub minute: u8,
    pub second: u8,
    pub millisecond: u16,
    pub time_zone: String,
}

/// Quality factor steps: stored value = round(clamp(q, 0, 1) * 250).
pub const QUALITY_STEPS: u8 = 250;
/// Stored where the interrogator gave no quality number (NaN).
pub const QUALITY_UNAVAILABLE: u8 = 255;

/// Quantise an OMSP quality factor to the stored byte (see `StrainFrame.msg`).
pub fn quantise_quality(q: f32) -> u8 {
    if q.is_nan() {
        return QUALITY_UNAVAILABLE;
    }
    let scaled = (q.clamp(0.0, 1.0) * f32::from(QUALITY_STEPS)).round();
    // In 0..=250 after the clamp, so the cast cannot truncate.
    scaled as u8
}

/// The quality factor a stored byte stands for (NaN for [`QUALITY_UNAVAILABLE`]).
pub fn dequantise_quality(b: u8) -> f32 {
    if b > QUALITY_STEPS {
        f32::NAN
    } else {
        f32::from(b) / f32::from(QUALITY_STEPS)
    }
}

/// `/odisi/strain`: `clf_msgs/msg/StrainFrame`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StrainFrame {
    pub host_time_ns: u64,
    pub sequence: u32,
    pub channel: u8,
    pub device_time: DeviceTime,
    pub gauge_pitch_mm: f32,
    pub first_gauge_location_mm: f32,
    /// µε, NaN where OMSP sent `null`.
    pub strain: Vec<f32>,
    /// Quantised quality factors ([`quantise_quality`]), one per gauge, or empty.
    pub quality: Vec<u8>,
}

impl StrainFrame {
    /// Decode into `self`, reusing the strain and quality buffers.
    pub fn decode_into(&mut self, r: &mut CdrReader<'_>) -> Result<(), CdrError> {
        self.host_time_ns = r.u64("host_time_ns")?;
        self.sequence = r.u32("sequence")?;
        self.channel = r.u8("channel")?;
        self.device_time.year = r.u16("device_year")?;
        self.device_time.month = r.u8("device_month")?;
        self.device_time.day = r.u8("device_day")?;
        self.device_time.hour = r.u8("device_hour")?;
        self.device_time.minute = r.u8("device_minute")?;
        self.device_time.second = r.u8("device_second")?;
        self.device_time.millisecond = r.u16("device_millisecond")?;
        self.device_time.time_zone = r.string("device_time_zone")?;
        self.gauge_pitch_mm = r.f32("gauge_pitch_mm")?;
        self.first_gauge_location_mm = r.f32("first_gauge_location_mm")?;
        r.f32_seq_into("strain", &mut self.strain)?;
        r.u8_seq_into("quality", &mut self.quality)?;
        if !self.quality.is_empty() && self.quality.len() != self.strain.len() {
            return Err(CdrError::WrongLength {
                field: "quality",
                expected: self.strain.len(),
                found: self.quality.len(),
            });
        }
        Ok(())
    }

    /// The `channel` field of an encoded frame without decoding the rest (it sits at a fixed
    /// offset: header 4, `host_time_ns` 8, `sequence` 4).
    pub fn peek_channel(cdr: &[u8]) -> Option<u8> {
        cdr.get(16).copied()
    }

    /// Location of gauge `k` along the fiber, mm.
    pub fn gauge_location_mm(&self, k: usize) -> f64 {
        f64::from(self.first_gauge_location_mm) + k as f64 * f64::from(self.gauge_pitch_mm)
    }
}

impl RosMessage for StrainFrame {
    const TOPIC: Topic = Topic::Strain;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn mcap_sequence(&self) -> Option<u32> {
        Some(self.sequence)
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.u32(self.sequence);
        w.u8(self.channel);
        w.u16(self.device_time.year);
        w.u8(self.device_time.month);
        w.u8(self.device_time.day);
        w.u8(self.device_time.hour);
        w.u8(self.device_time.minute);
        w.u8(self.device_time.second);
        w.u16(self.device_time.millisecond);
        w.string(&self.device_time.time_zone);
        w.f32(self.gauge_pitch_mm);
        w.f32(self.first_gauge_location_mm);
        w.f32_seq(&self.strain);
        w.u8_seq(&self.quality);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        let mut m = StrainFrame::default();
        m.decode_into(r)?;
        Ok(m)
    }
}

/// `/odisi/metadata`: `std_msgs/msg/String` holding the OMSP metadata JSON.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OdisiMetadata {
    /// Host receive time (MCAP log time; not part of the payload).
    pub host_time_ns: u64,
    pub json: String,
}

impl RosMessage for OdisiMetadata {
    const TOPIC: Topic = Topic::OdisiMetadata;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.string(&self.json);
    }

    fn decode(r: &mut CdrReader<'_>, log_time_ns: u64) -> Result<Self, CdrError> {
        Ok(Self {
            host_time_ns: log_time_ns,
            json: r.string("data")?,
        })
    }
}

/// `/actuator/state`: `clf_msgs/msg/ActuatorState`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActuatorState {
    pub host_time_ns: u64,
    pub realtime_tick: u16,
    pub ticks: i32,
    pub position_mm: f64,
    pub velocity_rpm: f64,
    pub velocity_mm_s: f64,
    pub current_ma: f64,
    pub moving: bool,
    pub moving_status: u8,
    pub hardware_error: u8,
}

impl RosMessage for ActuatorState {
    const TOPIC: Topic = Topic::ActuatorState;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.u16(self.realtime_tick);
        w.i32(self.ticks);
        w.f64(self.position_mm);
        w.f64(self.velocity_rpm);
        w.f64(self.velocity_mm_s);
        w.f64(self.current_ma);
        w.bool(self.moving);
        w.u8(self.moving_status);
        w.u8(self.hardware_error);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        Ok(Self {
            host_time_ns: r.u64("host_time_ns")?,
            realtime_tick: r.u16("realtime_tick")?,
            ticks: r.i32("ticks")?,
            position_mm: r.f64("position_mm")?,
            velocity_rpm: r.f64("velocity_rpm")?,
            velocity_mm_s: r.f64("velocity_mm_s")?,
            current_ma: r.f64("current_ma")?,
            moving: r.bool("moving")?,
            moving_status: r.u8("moving_status")?,
            hardware_error: r.u8("hardware_error")?,
        })
    }
}

/// What an [`ActuatorCommand`] asks for (`KIND_*` constants of `ActuatorCommand.msg`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CommandKind {
    #[default]
    GoalPosition,
    Stop,
    TorqueOff,
    TorqueOn,
    /// A value this version does not know (kept as read).
    Other(u8),
}

impl CommandKind {
    pub fn to_u8(self) -> u8 {
        match self {
            CommandKind::GoalPosition => 0,
            CommandKind::Stop => 1,
            CommandKind::TorqueOff => 2,
            CommandKind::TorqueOn => 3,
            CommandKind::Other(v) => v,
        }
    }

    pub fn from_u8(v: u8) -> Self {
        match v {
            0 => CommandKind::GoalPosition,
            1 => CommandKind::Stop,
            2 => CommandKind::TorqueOff,
            3 => CommandKind::TorqueOn,
            v => CommandKind::Other(v),
        }
    }
}

/// `/actuator/command`: `clf_msgs/msg/ActuatorCommand`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ActuatorCommand {
    pub host_time_ns: u64,
    pub kind: CommandKind,
    pub goal_position_mm: f64,
    pub goal_ticks: i32,
    pub profile_velocity_mm_s: f64,
    pub reason: String,
}

impl RosMessage for ActuatorCommand {
    const TOPIC: Topic = Topic::ActuatorCommand;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.u8(self.kind.to_u8());
        w.f64(self.goal_position_mm);
        w.i32(self.goal_ticks);
        w.f64(self.profile_velocity_mm_s);
        w.string(&self.reason);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        Ok(Self {
            host_time_ns: r.u64("host_time_ns")?,
            kind: CommandKind::from_u8(r.u8("kind")?),
            goal_position_mm: r.f64("goal_position_mm")?,
            goal_ticks: r.i32("goal_ticks")?,
            profile_velocity_mm_s: r.f64("profile_velocity_mm_s")?,
            reason: r.string("reason")?,
        })
    }
}

/// `/gauge/force`: `clf_msgs/msg/Force`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Force {
    pub host_time_ns: u64,
    pub force_n: f64,
    pub unit: String,
    pub raw: String,
}

impl RosMessage for Force {
    const TOPIC: Topic = Topic::Force;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.f64(self.force_n);
        w.string(&self.unit);
        w.string(&self.raw);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        Ok(Self {
            host_time_ns: r.u64("host_time_ns")?,
            force_n: r.f64("force_n")?,
            unit: r.string("unit")?,
            raw: r.string("raw")?,
        })
    }
}

/// One marker of a [`Markers`] frame: `clf_msgs/msg/Marker`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Marker {
    pub name: String,
    pub position_mm: [f64; 3],
    pub occluded: bool,
}

/// `/mocap/markers`: `clf_msgs/msg/Markers`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Markers {
    pub host_time_ns: u64,
    pub frame: u64,
    pub markers: Vec<Marker>,
}

impl RosMessage for Markers {
    const TOPIC: Topic = Topic::Markers;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.u64(self.frame);
        w.seq_len(self.markers.len());
        for m in &self.markers {
            w.string(&m.name);
            w.f64_array(&m.position_mm);
            w.bool(m.occluded);
        }
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        let host_time_ns = r.u64("host_time_ns")?;
        let frame = r.u64("frame")?;
        // Each marker takes at least 4 (name length) + 1 (NUL) + 24 + 1 bytes.
        let n = r.seq_len("markers", 30)?;
        let mut markers = Vec::with_capacity(n);
        for _ in 0..n {
            markers.push(Marker {
                name: r.string("markers.name")?,
                position_mm: r.f64_array::<3>("markers.position_mm")?,
                occluded: r.bool("markers.occluded")?,
            });
        }
        Ok(Self {
            host_time_ns,
            frame,
            markers,
        })
    }
}

/// What a [`ProtocolEvent`] reports (`KIND_*` constants of `ProtocolEvent.msg`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EventKind {
    #[default]
    TestStart,
    Phase,
    Stop,
    TestEnd,
    Abort,
    Other(u8),
}

impl EventKind {
    pub fn to_u8(self) -> u8 {
        match self {
            EventKind::TestStart => 0,
            EventKind::Phase => 1,
            EventKind::Stop => 2,
            EventKind::TestEnd => 3,
            EventKind::Abort => 4,
            EventKind::Other(v) => v,
        }
    }

    pub fn from_u8(v: u8) -> Self {
        match v {
            0 => EventKind::TestStart,
            1 => EventKind::Phase,
            2 => EventKind::Stop,
            3 => EventKind::TestEnd,
            4 => EventKind::Abort,
            v => EventKind::Other(v),
        }
    }
}

/// `/protocol/event`: `clf_msgs/msg/ProtocolEvent`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ProtocolEvent {
    pub host_time_ns: u64,
    pub kind: EventKind,
    /// The protocol's own name for the event (`phase`, `stop-force`, `peak`, `finished`, ...).
    pub event: String,
    pub test_id: String,
    pub repetition: u8,
    pub phase: String,
    pub reason: String,
}

impl RosMessage for ProtocolEvent {
    const TOPIC: Topic = Topic::ProtocolEvent;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.u8(self.kind.to_u8());
        w.string(&self.event);
        w.string(&self.test_id);
        w.u8(self.repetition);
        w.string(&self.phase);
        w.string(&self.reason);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        Ok(Self {
            host_time_ns: r.u64("host_time_ns")?,
            kind: EventKind::from_u8(r.u8("kind")?),
            event: r.string("event")?,
            test_id: r.string("test_id")?,
            repetition: r.u8("repetition")?,
            phase: r.string("phase")?,
            reason: r.string("reason")?,
        })
    }
}

/// `/clf/estimate`: `clf_msgs/msg/ContactEstimate`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ContactEstimate {
    pub host_time_ns: u64,
    pub frame_host_time_ns: u64,
    pub contact_probability: f64,
    pub contact: bool,
    pub location_mm: f64,
    pub refined_location_mm: f64,
    pub force_n: f64,
    pub force_distribution: Vec<f32>,
}

impl RosMessage for ContactEstimate {
    const TOPIC: Topic = Topic::ContactEstimate;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.u64(self.frame_host_time_ns);
        w.f64(self.contact_probability);
        w.bool(self.contact);
        w.f64(self.location_mm);
        w.f64(self.refined_location_mm);
        w.f64(self.force_n);
        w.f32_seq(&self.force_distribution);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        let mut m = Self {
            host_time_ns: r.u64("host_time_ns")?,
            frame_host_time_ns: r.u64("frame_host_time_ns")?,
            contact_probability: r.f64("contact_probability")?,
            contact: r.bool("contact")?,
            location_mm: r.f64("location_mm")?,
            refined_location_mm: r.f64("refined_location_mm")?,
            force_n: r.f64("force_n")?,
            force_distribution: Vec::new(),
        };
        r.f32_seq_into("force_distribution", &mut m.force_distribution)?;
        Ok(m)
    }
}

/// `/sim/truth`: `clf_msgs/msg/ContactTruth`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ContactTruth {
    pub host_time_ns: u64,
    pub contact: bool,
    pub location_mm: f64,
    pub force_n: f64,
}

impl RosMessage for ContactTruth {
    const TOPIC: Topic = Topic::ContactTruth;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.bool(self.contact);
        w.f64(self.location_mm);
        w.f64(self.force_n);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        Ok(Self {
            host_time_ns: r.u64("host_time_ns")?,
            contact: r.bool("contact")?,
            location_mm: r.f64("location_mm")?,
            force_n: r.f64("force_n")?,
        })
    }
}

/// `/clf/shape`: `clf_msgs/msg/Shape`, the backbone reconstructed from one strain frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Shape {
    pub host_time_ns: u64,
    pub frame_host_time_ns: u64,
    pub sequence: u32,
    pub s_mm: Vec<f32>,
    pub x_mm: Vec<f32>,
    pub y_mm: Vec<f32>,
    pub curvature_per_m: Vec<f32>,
    pub tip_x_mm: f64,
    pub tip_y_mm: f64,
    pub tip_angle_deg: f64,
    pub contact_s_mm: f64,
    pub contact_x_mm: f64,
    pub contact_y_mm: f64,
    pub force_n: f64,
}

impl RosMessage for Shape {
    const TOPIC: Topic = Topic::Shape;

    fn log_time_ns(&self) -> u64 {
        self.host_time_ns
    }

    fn encode(&self, w: &mut CdrWriter) {
        w.u64(self.host_time_ns);
        w.u64(self.frame_host_time_ns);
        w.u32(self.sequence);
        w.f32_seq(&self.s_mm);
        w.f32_seq(&self.x_mm);
        w.f32_seq(&self.y_mm);
        w.f32_seq(&self.curvature_per_m);
        w.f64(self.tip_x_mm);
        w.f64(self.tip_y_mm);
        w.f64(self.tip_angle_deg);
        w.f64(self.contact_s_mm);
        w.f64(self.contact_x_mm);
        w.f64(self.contact_y_mm);
        w.f64(self.force_n);
    }

    fn decode(r: &mut CdrReader<'_>, _log_time_ns: u64) -> Result<Self, CdrError> {
        let mut m = Self {
            host_time_ns: r.u64("host_time_ns")?,
            frame_host_time_ns: r.u64("frame_host_time_ns")?,
            sequence: r.u32("sequence")?,
            ..Self::default()
        };
        r.f32_seq_into("s_mm", &mut m.s_mm)?;
        r.f32_seq_into("x_mm", &mut m.x_mm)?;
        r.f32_seq_into("y_mm", &mut m.y_mm)?;
        r.f32_seq_into("curvature_per_m", &mut m.curvature_per_m)?;
        m.tip_x_mm = r.f64("tip_x_mm")?;
        m.tip_y_mm = r.f64("tip_y_mm")?;
        m.tip_angle_deg = r.f64("tip_angle_deg")?;
        m.contact_s_mm = r.f64("contact_s_mm")?;
        m.contact_x_mm = r.f64("contact_x_mm")?;
        m.contact_y_mm = r.f64("contact_y_mm")?;
        m.force_n = r.f64("force_n")?;
        Ok(m)
    }
}

/// Any message of the recording, decoded by topic.
#[derive(Debug, Clone, PartialEq)]
pub enum AnyMessage {
    Strain(StrainFrame),
    OdisiMetadata(OdisiMetadata),
    ActuatorState(ActuatorState),
    ActuatorCommand(ActuatorCommand),
    Force(Force),
    Markers(Markers),
    ProtocolEvent(ProtocolEvent),
    ContactEstimate(ContactEstimate),
    ContactTruth(ContactTruth),
    Shape(Shape),
    Scene(crate::scene::Scene),
}

macro_rules! any_message_from {
    ($($variant:ident($ty:ty)),* $(,)?) => {
        $(impl From<$ty> for AnyMessage {
            fn from(m: $ty) -> Self {
                AnyMessage::$variant(m)
            }
        })*
    };
}

any_message_from!(
    Strain(StrainFrame),
    OdisiMetadata(OdisiMetadata),
    ActuatorState(ActuatorState),
    ActuatorCommand(ActuatorCommand),
    Force(Force),
    Markers(Markers),
    ProtocolEvent(ProtocolEvent),
    ContactEstimate(ContactEstimate),
    ContactTruth(ContactTruth),
    Shape(Shape),
);

impl AnyMessage {
    /// Decode a payload of `topic`.
    pub fn decode(topic: Topic, bytes: &[u8], log_time_ns: u64) -> Result<Self, CdrError> {
        Ok(match topic {
            Topic::Strain => AnyMessage::Strain(StrainFrame::from_cdr(bytes, log_time_ns)?),
            Topic::OdisiMetadata => {
                AnyMessage::OdisiMetadata(OdisiMetadata::from_cdr(bytes, log_time_ns)?)
            }
            Topic::ActuatorState => {
                AnyMessage::ActuatorState(ActuatorState::from_cdr(bytes, log_time_ns)?)
            }
            Topic::ActuatorCommand => {
                AnyMessage::ActuatorCommand(ActuatorCommand::from_cdr(bytes, log_time_ns)?)
            }
            Topic::Force => AnyMessage::Force(Force::from_cdr(bytes, log_time_ns)?),
            Topic::Markers => AnyMessage::Markers(Markers::from_cdr(bytes, log_time_ns)?),
            Topic::ProtocolEvent => {
                AnyMessage::ProtocolEvent(ProtocolEvent::from_cdr(bytes, log_time_ns)?)
            }
            Topic::ContactEstimate => {
                AnyMessage::ContactEstimate(ContactEstimate::from_cdr(bytes, log_time_ns)?)
            }
            Topic::ContactTruth => {
                AnyMessage::ContactTruth(ContactTruth::from_cdr(bytes, log_time_ns)?)
            }
            Topic::Shape => AnyMessage::Shape(Shape::from_cdr(bytes, log_time_ns)?),
            Topic::Scene => AnyMessage::Scene(crate::scene::Scene::from_cdr(bytes, log_time_ns)?),
        })
    }

    pub fn topic(&self) -> Topic {
        match self {
            AnyMessage::Strain(_) => Topic::Strain,
            AnyMessage::OdisiMetadata(_) => Topic::OdisiMetadata,
            AnyMessage::ActuatorState(_) => Topic::ActuatorState,
            AnyMessage::ActuatorCommand(_) => Topic::ActuatorCommand,
            AnyMessage::Force(_) => Topic::Force,
            AnyMessage::Markers(_) => Topic::Markers,
            AnyMessage::ProtocolEvent(_) => Topic::ProtocolEvent,
            AnyMessage::ContactEstimate(_) => Topic::ContactEstimate,
            AnyMessage::ContactTruth(_) => Topic::ContactTruth,
            AnyMessage::Shape(_) => Topic::Shape,
            AnyMessage::Scene(_) => Topic::Scene,
        }
    }

    /// The MCAP `log_time` of the message (its `host_time_ns`).
    pub fn log_time_ns(&self) -> u64 {
        match self {
            AnyMessage::Strain(m) => m.log_time_ns(),
            AnyMessage::OdisiMetadata(m) => m.log_time_ns(),
            AnyMessage::ActuatorState(m) => m.log_time_ns(),
            AnyMessage::ActuatorCommand(m) => m.log_time_ns(),
            AnyMessage::Force(m) => m.log_time_ns(),
            AnyMessage::Markers(m) => m.log_time_ns(),
            AnyMessage::ProtocolEvent(m) => m.log_time_ns(),
            AnyMessage::ContactEstimate(m) => m.log_time_ns(),
            AnyMessage::ContactTruth(m) => m.log_time_ns(),
            AnyMessage::Shape(m) => m.log_time_ns(),
            AnyMessage::Scene(m) => m.log_time_ns(),
        }
    }

    /// Append the CDR payload (header included) of the message to `w`, which is cleared first:
    /// the bytes a recording stores for it, and what a live view sends.
    pub fn encode_into(&self, w: &mut CdrWriter) {
        w.clear();
        match self {
            AnyMessage::Strain(m) => m.encode(w),
            AnyMessage::OdisiMetadata(m) => m.encode(w),
            AnyMessage::ActuatorState(m) => m.encode(w),
            AnyMessage::ActuatorCommand(m) => m.encode(w),
            AnyMessage::Force(m) => m.encode(w),
            AnyMessage::Markers(m) => m.encode(w),
            AnyMessage::ProtocolEvent(m) => m.encode(w),
            AnyMessage::ContactEstimate(m) => m.encode(w),
            AnyMessage::ContactTruth(m) => m.encode(w),
            AnyMessage::Shape(m) => m.encode(w),
            AnyMessage::Scene(m) => m.encode(w),
        }
    }

    /// The CDR payload (header included) of the message.
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.encode_into(&mut w);
        w.into_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip<M: RosMessage + PartialEq + std::fmt::Debug>(m: &M) {
        let bytes = m.to_cdr();
        let back = M::from_cdr(&bytes, m.log_time_ns()).unwrap();
        assert_eq!(&back, m);
        // Every proper prefix fails with a typed error rather than a panic or a wrong value.
        for cut in 0..bytes.len() {
            assert!(
                M::from_cdr(&bytes[..cut], 0).is_err(),
                "prefix {cut} decoded"
            );
        }
    }

    #[test]
    fn every_type_roundtrips_and_rejects_truncation() {
        roundtrip(&StrainFrame {
            host_time_ns: 1_700_000_000_123_456_789,
            sequence: 42,
            channel: 1,
            device_time: DeviceTime {
                year: 2026,
                month: 12,
                day: 13,
                hour: 8,
                minute: 30,
                second: 1,
                millisecond: 999,
                time_zone: "UTC-0".into(),
            },
            gauge_pitch_mm: 0.65,
            first_gauge_location_mm: 12.5,
            strain: vec![1.0, f32::MIN_POSITIVE, -3.5e3],
            quality: vec![0, 250, 255],
        });
        roundtrip(&OdisiMetadata {
            host_time_ns: 5,
            json: r#"{"system status":"measuring"}"#.into(),
        });
        roundtrip(&ActuatorState {
            host_time_ns: 9,
            realtime_tick: 32767,
            ticks: -4096,
            position_mm: 1.25,
            velocity_rpm: -2.0,
            velocity_mm_s: 0.5,
            current_ma: 120.0,
            moving: true,
            moving_status: 3,
            hardware_error: 0x20,
        });
        roundtrip(&ActuatorCommand {
            host_time_ns: 10,
            kind: CommandKind::Stop,
            goal_position_mm: 3.0,
            goal_ticks: 1234,
            profile_velocity_mm_s: 0.2,
            reason: "force limit 0.10 N reached".into(),
        });
        roundtrip(&Force {
            host_time_ns: 11,
            force_n: -0.0123,
            unit: "N".into(),
            raw: "-0.0123 N".into(),
        });
        roundtrip(&Markers {
            host_time_ns: 12,
            frame: 77,
            markers: vec![
                Marker {
                    name: "cm_1".into(),
                    position_mm: [1.0, 2.0, 3.0],
                    occluded: false,
                },
                Marker {
                    name: "mount_3".into(),
                    position_mm: [f64::NAN; 3].map(|_| -1.0),
                    occluded: true,
                },
            ],
        });
        roundtrip(&ProtocolEvent {
            host_time_ns: 13,
            kind: EventKind::TestStart,
            event: "phase".into(),
            test_id: "cv3".into(),
            repetition: 2,
            phase: "approach".into(),
            reason: String::new(),
        });
        roundtrip(&ContactEstimate {
            host_time_ns: 14,
            frame_host_time_ns: 13,
            contact_probability: 0.97,
            contact: true,
            location_mm: 120.2,
            refined_location_mm: 120.9,
            force_n: 0.052,
            force_distribution: vec![0.0; 64],
        });
        roundtrip(&ContactTruth {
            host_time_ns: 15,
            contact: false,
            location_mm: 100.0,
            force_n: 0.0,
        });
        roundtrip(&Shape {
            host_time_ns: 16,
            frame_host_time_ns: 15,
            sequence: 7,
            s_mm: vec![0.0, 85.0, 170.0],
            x_mm: vec![0.0, 84.0, 160.0],
            y_mm: vec![0.0, 5.0, 30.5],
            curvature_per_m: vec![1.0, 2.0, -0.5],
            tip_x_mm: 160.0,
            tip_y_mm: 30.5,
            tip_angle_deg: 22.0,
            contact_s_mm: 120.0,
            contact_x_mm: 118.0,
            contact_y_mm: 12.0,
            force_n: 0.05,
        });
    }

    #[test]
    fn any_message_encodes_as_its_type() {
        let m = Shape {
            host_time_ns: 3,
            s_mm: vec![1.0],
            ..Shape::default()
        };
        let any = AnyMessage::Shape(m.clone());
        assert_eq!(any.to_cdr(), m.to_cdr());
        assert_eq!(any.log_time_ns(), 3);
        assert_eq!(
            AnyMessage::decode(Topic::Shape, &any.to_cdr(), 3).unwrap(),
            any
        );
    }

    #[test]
    fn random_payloads_never_panic() {
        // Deterministic pseudo-random bytes behind a valid header, every length up to 300.
        let mut x: u64 = 0x1234_5678_9ABC_DEF1;
        for len in 0..300usize {
            for _ in 0..8 {
                let mut bytes = vec![0u8, 1, 0, 0];
                for _ in 0..len {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    bytes.push((x & 0xFF) as u8);
                }
                for t in Topic::ALL {
                    let _ = AnyMessage::decode(t, &bytes, 0);
                }
            }
        }
    }

    #[test]
    fn peek_channel_reads_the_channel_field() {
        let m = StrainFrame {
            channel: 7,
            strain: vec![1.0],
            ..Default::default()
        };
        assert_eq!(StrainFrame::peek_channel(&m.to_cdr()), Some(7));
        assert_eq!(StrainFrame::peek_channel(&[0, 1, 0, 0]), None);
    }

    #[test]
    fn quality_quantisation() {
        assert_eq!(quantise_quality(0.0), 0);
        assert_eq!(quantise_quality(1.0), 250);
        assert_eq!(quantise_quality(7.0), 250);
        assert_eq!(quantise_quality(-1.0), 0);
        assert_eq!(quantise_quality(f32::NAN), QUALITY_UNAVAILABLE);
        assert!((dequantise_quality(quantise_quality(0.3544)) - 0.3544).abs() <= 0.002);
        assert!(dequantise_quality(QUALITY_UNAVAILABLE).is_nan());
    }

    #[test]
    fn schema_names_and_dependencies() {
        for t in Topic::ALL {
            let n = t.type_name();
            assert_eq!(n.split('/').nth(1), Some("msg"), "{n}");
            assert_eq!(Topic::from_name(t.name()), Some(t));
        }
        let s = Topic::Markers.schema();
        assert!(s.starts_with(schema_text::MARKERS));
        assert!(s.contains(&format!("{}\nMSG: clf_msgs/msg/Marker\n", "=".repeat(80))));
        assert!(s.ends_with(schema_text::MARKER));
    }

    #[test]
    fn quality_of_wrong_length_is_rejected() {
        let m = StrainFrame {
            strain: vec![1.0, 2.0],
            quality: vec![1],
            ..Default::default()
        };
        let err = StrainFrame::from_cdr(&m.to_cdr(), 0).unwrap_err();
        assert_eq!(
            err,
            CdrError::WrongLength {
                field: "quality",
                expected: 2,
                found: 1
            }
        );
    }
}
