//! Deterministic synthetic rig streams, for tests, benches and the examples that produce
//! fixture recordings. Not a physics model (that is rig-sim): a tendon ramp, a contact once the
//! tendon passes a threshold, a strain profile that follows the bending, sensor-like noise, and
//! every other topic at its usual rate, all from a seed.

use crate::msg::*;

/// Rates and sizes of the synthetic streams.
#[derive(Debug, Clone)]
pub struct SynthConfig {
    pub start_ns: u64,
    pub duration_s: f64,
    pub strain_hz: f64,
    pub gauges: usize,
    pub actuator_hz: f64,
    pub force_hz: f64,
    pub mocap_hz: f64,
    pub truth_hz: f64,
    pub estimate_hz: f64,
    /// OMSP metadata JSON is re-sent this often (s).
    pub metadata_period_s: f64,
    /// One approach/return cycle (s); a protocol test starts at each cycle.
    pub cycle_s: f64,
    /// Strain noise, µε (one standard deviation).
    pub noise_ue: f64,
    /// Strain rounded to this many decimals as OMSP JSON would send it (`None`: full f32).
    pub strain_decimals: Option<i32>,
    pub seed: u64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            start_ns: 1_796_000_000_000_000_000,
            duration_s: 10.0,
            strain_hz: 1000.0,
            gauges: 263,
            actuator_hz: 100.0,
            force_hz: 50.0,
            mocap_hz: 100.0,
            truth_hz: 100.0,
            estimate_hz: 20.0,
            metadata_period_s: 10.0,
            cycle_s: 8.0,
            noise_ue: 3.0,
            strain_decimals: Some(1),
            seed: 1,
        }
    }
}

/// xorshift64* with a Box-Muller-free normal approximation (sum of four uniforms).
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Approximately standard normal.
    fn normal(&mut self) -> f64 {
        let s: f64 = (0..4).map(|_| self.uniform()).sum();
        (s - 2.0) * (3.0f64).sqrt()
    }
}

/// Tendon travel (mm), true contact location (mm) and force (N) at time `t` (s from start).
fn state(cfg: &SynthConfig, t: f64) -> (f64, bool, f64, f64) {
    let cycle = (t / cfg.cycle_s).floor();
    let phase = t / cfg.cycle_s - cycle;
    // Triangle: 0 -> 6 mm -> 0 over a cycle.
    let pos = 6.0 * (1.0 - (2.0 * phase - 1.0).abs());
    let location = 20.0 + 18.0 * (cycle % 8.0);
    let force = if pos > 4.0 { 0.05 * (pos - 4.0) } else { 0.0 };
    (pos, force > 0.0, location, force)
}

const MARKER_NAMES: [&str; 15] = [
    "base_1", "base_2", "base_3", "cm_1", "cm_2", "cm_3", "cm_4", "cm_5", "cm_6", "cm_7", "cm_8",
    "cm_9", "mount_1", "mount_2", "mount_3",
];

/// The synthetic streams in log-time order.
#[derive(Debug, Clone)]
pub struct SynthRig {
    cfg: SynthConfig,
    rng: Rng,
    /// Next emission index per stream: strain, actuator, force, mocap, truth, estimate, metadata, event.
    next: [u64; 8],
    sequence: u32,
}

impl SynthRig {
    pub fn new(cfg: SynthConfig) -> Self {
        let seed = cfg.seed.max(1);
        Self {
            cfg,
            rng: Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1),
            next: [0; 8],
            sequence: 0,
        }
    }

    pub fn config(&self) -> &SynthConfig {
        &self.cfg
    }

    fn period_s(&self, stream: usize) -> f64 {
        let c = &self.cfg;
        let hz = match stream {
            0 => c.strain_hz,
            1 => c.actuator_hz,
            2 => c.force_hz,
            3 => c.mocap_hz,
            4 => c.truth_hz,
            5 => c.estimate_hz,
            6 => return c.metadata_period_s,
            _ => return c.cycle_s,
        };
        if hz > 0.0 { 1.0 / hz } else { f64::INFINITY }
    }

    fn time_s(&self, stream: usize) -> f64 {
        // Streams are offset by a few µs so that none shares a timestamp with another.
        self.next.get(stream).copied().unwrap_or(u64::MAX) as f64 * self.period_s(stream)
            + stream as f64 * 1.3e-5
    }

    fn ns(&self, t: f64) -> u64 {
        self.cfg.start_ns + (t * 1e9).round() as u64
    }

    /// One strain frame at time `t` (s from start).
    pub fn strain_frame(&mut self, t: f64) -> StrainFrame {
        let (pos, contact, loc, force) = state(&self.cfg, t);
        let n = self.cfg.gauges;
        let mut strain = Vec::with_capacity(n);
        let mut quality = Vec::with_capacity(n);
        for k in 0..n {
            let s = k as f64 * 0.65;
            let bend = 120.0 * pos * (1.0 - s / 175.0);
            let bump = if contact {
                4000.0 * force * (-(s - loc).powi(2) / 50.0).exp()
            } else {
                0.0
            };
            let v = bend + bump + self.cfg.noise_ue * self.rng.normal();
            strain.push(match self.cfg.strain_decimals {
                Some(d) => {
                    let scale = 10f64.powi(d);
                    ((v * scale).round() / scale) as f32
                }
                None => v as f32,
            });
            quality.push(quantise_quality((0.37 + 0.01 * self.rng.normal()) as f32));
        }
        let seq = self.sequence;
        self.sequence = self.sequence.wrapping_add(1);
        let ms = (t * 1000.0).floor() as u64;
        StrainFrame {
            host_time_ns: self.ns(t),
            sequence: seq,
            channel: 1,
            device_time: DeviceTime {
                year: 2026,
                month: 12,
                day: 13,
                hour: 8,
                minute: ((ms / 60_000) % 60) as u8,
                second: ((ms / 1000) % 60) as u8,
                millisecond: (ms % 1000) as u16,
                time_zone: "UTC-0".into(),
            },
            gauge_pitch_mm: 0.65,
            first_gauge_location_mm: 0.0,
            strain,
            quality,
        }
    }

    fn emit(&mut self, stream: usize, t: f64) -> AnyMessage {
        let host = self.ns(t);
        let (pos, contact, loc, force) = state(&self.cfg, t);
        match stream {
            0 => AnyMessage::Strain(self.strain_frame(t)),
            1 => AnyMessage::ActuatorState(ActuatorState {
                host_time_ns: host,
                realtime_tick: ((t * 1000.0) as u64 % 32768) as u16,
                ticks: (pos / 8.0 * 4096.0).round() as i32,
                position_mm: pos,
                velocity_rpm: 12.0 / self.cfg.cycle_s / 8.0 * 60.0,
                velocity_mm_s: 12.0 / self.cfg.cycle_s,
                current_ma: 40.0 + 300.0 * force,
                moving: true,
                moving_status: 0x03,
                hardware_error: 0,
            }),
            2 => {
                let f = force + 0.0005 * self.rng.normal();
                AnyMessage::Force(Force {
                    host_time_ns: host,
                    force_n: f,
                    unit: "N".into(),
                    raw: format!("{f:.4}N"),
                })
            }
            3 => {
                let frame = self.next.get(3).copied().unwrap_or_default();
                let markers = MARKER_NAMES
                    .iter()
                    .enumerate()
                    .map(|(i, name)| Marker {
                        name: (*name).into(),
                        position_mm: [
                            i as f64 * 10.0 + 0.05 * self.rng.normal(),
                            pos * i as f64 * 0.5,
                            12.2,
                        ],
                        occluded: false,
                    })
                    .collect();
                AnyMessage::Markers(Markers {
                    host_time_ns: host,
                    frame,
                    markers,
                })
            }
            4 => AnyMessage::ContactTruth(ContactTruth {
                host_time_ns: host,
                contact,
                location_mm: if contact { loc } else { f64::NAN },
                force_n: force,
            }),
            5 => {
                let dist: Vec<f32> = (0..64)
                    .map(|j| {
                        let s = (j as f64 + 0.5) * 170.0 / 64.0;
                        (force * (-(s - loc).powi(2) / (2.0 * 2.65 * 2.65)).exp()) as f32
                    })
                    .collect();
                AnyMessage::ContactEstimate(ContactEstimate {
                    host_time_ns: host,
                    frame_host_time_ns: host.saturating_sub(1_000_000),
                    contact_probability: if contact { 0.95 } else { 0.05 },
                    contact,
                    location_mm: if contact { loc } else { f64::NAN },
                    refined_location_mm: if contact { loc + 0.1 } else { f64::NAN },
                    force_n: if contact { force } else { f64::NAN },
                    force_distribution: if contact { dist } else { Vec::new() },
                })
            }
            6 => AnyMessage::OdisiMetadata(OdisiMetadata {
                host_time_ns: host,
                json: format!(
                    "{{\"message type\": \"metadata\", \"system status\": \"measuring\", \
                     \"sensors\": [{{\"channel\": 1, \"gage pitch (mm)\": 0.65, \
                     \"number of gages\": {}}}]}}",
                    self.cfg.gauges
                ),
            }),
            _ => {
                let cycle = self.next.get(7).copied().unwrap_or_default();
                let loc_index = cycle % 8 + 1;
                AnyMessage::ProtocolEvent(ProtocolEvent {
                    host_time_ns: host,
                    kind: EventKind::TestStart,
                    event: "phase".into(),
                    test_id: format!("cv{loc_index}"),
                    repetition: (cycle / 8 % 3 + 1) as u8,
                    phase: "approach".into(),
                    reason: String::new(),
                })
            }
        }
    }
}

impl Iterator for SynthRig {
    type Item = AnyMessage;

    fn next(&mut self) -> Option<AnyMessage> {
        let (stream, t) = (0..8)
            .map(|s| (s, self.time_s(s)))
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        if t >= self.cfg.duration_s {
            return None;
        }
        let msg = self.emit(stream, t);
        if let Some(n) = self.next.get_mut(stream) {
            *n += 1;
        }
        Some(msg)
    }
}

/// Write any decoded message with the matching writer call ([`RecordingWriter::write_any`]).
///
/// [`RecordingWriter::write_any`]: crate::writer::RecordingWriter::write_any
pub fn write_any<W: std::io::Write + std::io::Seek>(
    w: &mut crate::writer::RecordingWriter<W>,
    m: &AnyMessage,
) -> crate::error::Result<()> {
    w.write_any(m)
}
