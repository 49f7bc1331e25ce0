//! Test generator: physically shaped backbones touching a fixed probe, markers placed per the
//! documented layout with Gaussian noise. Written independently of the crate's own curve code
//! (closed-form θ, its own Simpson integration, its own frames), so a bug in one is not
//! silently mirrored in the other.
//!
//! Shape model (physics.md §2.3): with a point contact at s_c and force F the curvature is the
//! free tendon curvature κ_f distal to s_c and falls linearly toward the base proximal to it,
//! κ(s) = b·(κ_f − (F/EI)·(s_c − s)) for s < s_c. For each force the pair (κ_f, s_c) is solved
//! so that the body surface touches the fixed probe circle tangentially — the probe is placed
//! at onset (F = 0, constant curvature) at the jig location s_k on the concave side, as in
//! physics.md §2.7.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use mocap::{
    AccuracySummary, FrameLabel, LabelConfig, Marker, MarkerFrame, ProbeCalibration,
    compare_locations, label_frame,
};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};

/// Marker noise, mm, per coordinate.
pub const SIGMA_MM: f64 = 0.1;
/// Bending stiffness, N·mm² (1e-3 N·m², physics.md §2.8).
pub const EI_NMM2: f64 = 1000.0;
/// Jig locations s_k, mm (8 along the body; deliberately not at marker arc lengths).
pub const JIG_S_MM: [f64; 8] = [15.0, 33.0, 52.0, 71.0, 90.0, 108.0, 127.0, 145.0];
/// Contact thresholds of the protocol: onset to stop force, N.
pub const STOP_FORCE_N: f64 = 0.1;

/// Deterministic normal deviates (splitmix64 + Box–Muller).
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// True centreline: b = ±1 bending direction, κ_f free curvature (1/mm, > 0), a = F/EI
/// (1/mm²), s_c contact arc length.
#[derive(Debug, Clone, Copy)]
pub struct TrueShape {
    pub b: f64,
    pub kappa_free: f64,
    pub a: f64,
    pub s_c: f64,
}

impl TrueShape {
    pub fn theta(&self, s: f64) -> f64 {
        let q = if s < self.s_c {
            self.a * (self.s_c * s - 0.5 * s * s)
        } else {
            0.5 * self.a * self.s_c * self.s_c
        };
        self.b * (self.kappa_free * s - q)
    }

    fn simpson(&self, a: f64, b: f64) -> [f64; 2] {
        if b <= a {
            return [0.0, 0.0];
        }
        let n = (((b - a) / 0.5).ceil() as usize).max(1) * 2;
        let h = (b - a) / n as f64;
        let (mut x, mut y) = (0.0, 0.0);
        for i in 0..=n {
            let w = if i == 0 || i == n {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            let t = self.theta(a + i as f64 * h);
            x += w * t.cos();
            y += w * t.sin();
        }
        [x * h / 3.0, y * h / 3.0]
    }

    /// Centreline point (base frame, bending plane), mm.
    pub fn point(&self, s: f64) -> [f64; 2] {
        let split = self.s_c.min(s);
        let p1 = self.simpson(0.0, split);
        let p2 = self.simpson(split, s);
        [p1[0] + p2[0], p1[1] + p2[1]]
    }

    /// Concave-side unit normal at s (toward the centre of curvature for b = +1 bending).
    pub fn concave_normal(&self, s: f64) -> [f64; 2] {
        let t = self.theta(s);
        [-self.b * t.sin(), self.b * t.cos()]
    }
}

/// One of the 16 test ids.
#[derive(Debug, Clone)]
pub struct TestId {
    pub name: String,
    /// +1 for cv (bending toward +y), −1 for cc.
    pub b: f64,
    pub s_k: f64,
    /// Tip angle at contact onset, rad.
    pub onset_tip_angle: f64,
    /// Jig angle between the gauge axis and the contact normal, rad.
    pub jig_angle: f64,
}

pub fn test_ids() -> Vec<TestId> {
    let angles_deg = [-20.0, -10.0, 0.0, 10.0, 20.0, -15.0, 5.0, 15.0];
    let mut out = Vec::new();
    for (prefix, b) in [("cv", 1.0), ("cc", -1.0)] {
        for (k, &s_k) in JIG_S_MM.iter().enumerate() {
            out.push(TestId {
                name: format!("{prefix}{}", k + 1),
                b,
                s_k,
                onset_tip_angle: (40.0 + 4.0 * k as f64 + if b > 0.0 { 0.0 } else { 3.0 })
                    .to_radians(),
                jig_angle: f64::to_radians(angles_deg[k] * b),
            });
        }
    }
    out
}

/// A test id's run: the fixed probe centre and the shapes from onset to the stop force.
pub struct Scenario {
    pub test: TestId,
    /// Probe-circle centre, base frame, mm (z = 0).
    pub probe_centre: [f64; 2],
    /// Unit direction of the gauge axis from the probe toward the mount (base frame): the
    /// onset contact normal turned by the jig angle. Fixed for the run.
    pub gauge_dir: [f64; 2],
    /// (force N, shape) from onset (F = 0) to the stop force.
    pub shapes: Vec<(f64, TrueShape)>,
}

fn contact_residual(shape: &TrueShape, c: [f64; 2], rc: f64) -> [f64; 2] {
    let p = shape.point(shape.s_c);
    let d = [p[0] - c[0], p[1] - c[1]];
    let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let t = shape.theta(shape.s_c);
    [dist - rc, (t.cos() * d[0] + t.sin() * d[1]) / dist]
}

/// Newton on (κ_f, s_c) with a finite-difference Jacobian, from the current values.
fn solve_contact(cur: &mut TrueShape, c: [f64; 2], rc: f64) {
    for _ in 0..50 {
        let r = contact_residual(cur, c, rc);
        if r[0].abs() < 1e-10 && r[1].abs() < 1e-12 {
            break;
        }
        let (hk, hs) = (1e-8, 1e-5);
        let mut sk = *cur;
        sk.kappa_free += hk;
        let rk = contact_residual(&sk, c, rc);
        let mut ss = *cur;
        ss.s_c += hs;
        let rs = contact_residual(&ss, c, rc);
        let j = [
            [(rk[0] - r[0]) / hk, (rs[0] - r[0]) / hs],
            [(rk[1] - r[1]) / hk, (rs[1] - r[1]) / hs],
        ];
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        let dk = -(j[1][1] * r[0] - j[0][1] * r[1]) / det;
        let ds = -(-j[1][0] * r[0] + j[0][0] * r[1]) / det;
        cur.kappa_free += dk;
        cur.s_c += ds;
    }
}

/// Build a scenario with `steps` force levels from 0 to the stop force.
pub fn scenario(test: &TestId, config: &LabelConfig, steps: usize) -> Scenario {
    let rc = config.geometry.contact_distance_mm();
    let l = config.geometry.length_mm;
    let onset = TrueShape {
        b: test.b,
        kappa_free: test.onset_tip_angle / l,
        a: 0.0,
        s_c: test.s_k,
    };
    let p = onset.point(test.s_k);
    let n = onset.concave_normal(test.s_k);
    let c = [p[0] + rc * n[0], p[1] + rc * n[1]];
    let mut shapes = vec![(0.0, onset)];
    let mut cur = onset;
    let mut f_done = 0.0;
    for i in 1..steps {
        let f = STOP_FORCE_N * i as f64 / (steps - 1) as f64;
        // Continuation in force sub-steps of at most 5 mN keeps Newton on the physical branch.
        let sub = ((f - f_done) / 0.005).ceil().max(1.0) as usize;
        for k in 1..=sub {
            cur.a = (f_done + (f - f_done) * k as f64 / sub as f64) / EI_NMM2;
            solve_contact(&mut cur, c, rc);
        }
        f_done = f;
        let r = contact_residual(&cur, c, rc);
        assert!(
            r[0].abs() < 1e-8 && r[1].abs() < 1e-8 && cur.s_c > test.s_k - 1.0 && cur.s_c < l,
            "{}: contact solve failed at F = {f}: {r:?}, s_c {}",
            test.name,
            cur.s_c
        );
        shapes.push((f, cur));
    }
    let (sj, cj) = test.jig_angle.sin_cos();
    Scenario {
        test: test.clone(),
        probe_centre: c,
        gauge_dir: [cj * n[0] - sj * n[1], sj * n[0] + cj * n[1]],
        shapes,
    }
}

/// The motion-capture world pose of the base frame used by the generator.
pub fn world_from_base() -> (Matrix3<f64>, Vector3<f64>) {
    let axis = Unit::new_normalize(Vector3::new(0.3, -0.2, 1.0));
    let r = Rotation3::from_axis_angle(&axis, 0.8);
    (*r.matrix(), Vector3::new(412.0, -237.5, 903.0))
}

/// Mount pose (mount → base) for a probe centre `c` and gauge direction `u` (unit, from the
/// probe toward the mount). Mount +x is `u` (the compression direction), mount z = base z.
pub fn mount_from(
    c: [f64; 2],
    u: [f64; 2],
    cal: &ProbeCalibration,
) -> (Matrix3<f64>, Vector3<f64>) {
    let x = Vector3::new(u[0], u[1], 0.0);
    let z = Vector3::new(0.0, 0.0, 1.0);
    let y = z.cross(&x);
    let r = Matrix3::from_columns(&[x, y, z]);
    let t = Vector3::new(c[0], c[1], 0.0) - r * Vector3::from(cal.probe_centre_mm);
    (r, t)
}

/// Noisy marker frame for a shape and probe. `occlude` lists backbone marker indices (0-based)
/// to mark occluded.
#[allow(clippy::too_many_arguments)]
pub fn make_frame(
    config: &LabelConfig,
    cal: &ProbeCalibration,
    shape: &TrueShape,
    probe_centre: [f64; 2],
    gauge_dir: [f64; 2],
    rng: &mut Rng,
    frame_no: u64,
    occlude: &[usize],
) -> MarkerFrame {
    let (rw, tw) = world_from_base();
    let mut noisy = |p_base: Vector3<f64>| -> [f64; 3] {
        let q = rw * p_base + tw;
        [
            q.x + SIGMA_MM * rng.normal(),
            q.y + SIGMA_MM * rng.normal(),
            q.z + SIGMA_MM * rng.normal(),
        ]
    };
    let mut markers = Vec::new();
    for (i, p) in config.geometry.base_layout_mm.iter().enumerate() {
        markers.push(Marker::new(
            format!("base_{}", i + 1),
            noisy(Vector3::from(*p)),
        ));
    }
    let h = config.geometry.marker_height_mm;
    for (i, &s) in config.geometry.backbone_arc_mm.iter().enumerate() {
        let name = format!("cm_{}", i + 1);
        let p = shape.point(s);
        let pos = noisy(Vector3::new(p[0], p[1], h));
        if occlude.contains(&i) {
            markers.push(Marker::occluded(name));
        } else {
            markers.push(Marker::new(name, pos));
        }
    }
    let (rm, tm) = mount_from(probe_centre, gauge_dir, cal);
    for (i, p) in cal.mount_layout_mm.iter().enumerate() {
        let q = rm * Vector3::from(*p) + tm;
        markers.push(Marker::new(format!("mount_{}", i + 1), noisy(q)));
    }
    MarkerFrame {
        frame: frame_no,
        host_time_ns: 1_700_000_000_000_000_000 + frame_no * 10_000_000,
        markers,
    }
}

/// All frames of all 16 test ids (`reps` noise repetitions, `steps` force levels), with truth.
pub fn dataset(
    config: &LabelConfig,
    cal: &ProbeCalibration,
    steps: usize,
    reps: usize,
    seed: u64,
    occlude: &[usize],
) -> (Vec<MarkerFrame>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    for t in test_ids() {
        let sc = scenario(&t, config, steps);
        for _ in 0..reps {
            for (_, shape) in &sc.shapes {
                let n = frames.len() as u64;
                frames.push(make_frame(
                    config,
                    cal,
                    shape,
                    sc.probe_centre,
                    sc.gauge_dir,
                    &mut rng,
                    n,
                    occlude,
                ));
                truth.push(shape.s_c);
            }
        }
    }
    (frames, truth)
}

/// The reusable accuracy check: label `frames` and compare with `truth_s` (mm). Frames that
/// are refused or flagged invalid count as `missing` in the summary.
pub fn contact_accuracy(
    frames: &[MarkerFrame],
    truth_s: &[f64],
    config: &LabelConfig,
    cal: &ProbeCalibration,
) -> (AccuracySummary, Vec<Result<FrameLabel, mocap::MocapError>>) {
    let labels: Vec<_> = frames.iter().map(|f| label_frame(f, config, cal)).collect();
    let est: Vec<Option<f64>> = labels
        .iter()
        .map(|l| l.as_ref().ok().and_then(FrameLabel::location_mm))
        .collect();
    (compare_locations(&est, truth_s).unwrap(), labels)
}
