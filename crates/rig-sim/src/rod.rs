//! Quasi-static large-deflection planar rod (Kirchhoff, inextensible, unshearable) with a
//! tendon moment and a point contact, solved by shooting from the clamped base.
//!
//! Units inside this module are SI (m, N, rad). The rod is cut into `n` equal cells of length
//! `h`. In every cell the curvature is taken as constant, equal to the cell's exact integral of
//! `m(s)/EI(s)` (the moment at the cell midpoint times the cell's exact compliance
//! `∫ds/EI`, plus the viscoelastic term), and the cell is advanced as an exact circular arc.
//! The scheme is exact for a pure moment (any piecewise-constant EI aligned with the cells)
//! and second order otherwise; a sharp notch contrast is no harder than a uniform rod because
//! the compliance of each cell is integrated exactly, never differentiated.
//!
//! Moment at section s (physics.md 2.3, with capstan friction of the tendon):
//!
//! ```text
//! m(s) = b·d·T(s) + [(p_c − p(s)) × F]_z   for s < s_c,   b·d·T(s) beyond,
//! T(s) = T_base · exp(−c_f · |θ(s)|)       (c_f = ±μ_t, + while pulling, − while releasing)
//! ```
//!
//! Displacement control: the tendon travel Δl fixes the tip angle, `θ(L) = b·(Δl − T_base/k_t)/d`.
//!
//! The contact is located by its surface coordinate σ: the arc length along the rod's side up to
//! `L`, then `L + r·α` over the rounded tip (radius r, the contact normal turned by α from the
//! side's normal toward the rod's axis, about the tip's centreline point), to the pole at
//! `α = π/2`. Probe friction is Coulomb's, stick or slide, solved with the equilibrium
//! ([`Actuation::slip`]).

use nalgebra::{Matrix4, Vector4};

use crate::error::SimError;
use crate::params::RodParams;

/// Scale that makes position residuals (m) comparable with angles (rad) in the Newton norm.
const POSITION_SCALE: f64 = 0.01;
/// Convergence tolerance on the scaled residual (max norm): 1e-11 rad, 1e-13 m.
const TOLERANCE: f64 = 1e-11;
const MAX_ITERATIONS: usize = 40;

/// Discretised rod: cell compliances and geometry.
#[derive(Debug, Clone)]
pub struct Rod {
    length: f64,
    /// Body radius r, m: the radius of the rounded tip a contact can roll onto.
    radius: f64,
    h: f64,
    n: usize,
    /// ∫ ds / EI_inst over each cell, 1/(N·m)·m = 1/N... (rad per N·m of moment).
    compliance: Vec<f64>,
    /// Same for the homogenised (harmonic-mean) instantaneous stiffness.
    hom_compliance: f64,
    /// Instantaneous EI of each cell (mean over the cell of EI, for reporting), N·m².
    ei_inst_eff: f64,
    total_compliance: f64,
}

/// Bisection for the ligament body stiffness X in
/// `1/E = f/(r·X + w) + (1 − f)/(X + w)` (harmonic mean with the ribbon `w` in both sections).
fn ligament_body_stiffness(ei_eff: f64, f: f64, ratio: f64, ribbon: f64) -> f64 {
    let g = |x: f64| f / (ratio * x + ribbon) + (1.0 - f) / (x + ribbon) - 1.0 / ei_eff;
    // g(0) > 0 because the ribbon alone is softer than the rod; g(ei_eff/ratio) < 0.
    let (mut lo, mut hi) = (0.0_f64, ei_eff / ratio);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if g(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

impl Rod {
    /// Build the rod. `ei_scale` multiplies the stiffness (run-to-run spread); `visco_fraction`
    /// β makes the instantaneous stiffness `EI/(1 − β)` (0 without viscoelasticity).
    pub fn new(p: &RodParams, ei_scale: f64, visco_fraction: f64) -> Result<Self, SimError> {
        if !(ei_scale > 0.0 && ei_scale.is_finite()) {
            return Err(SimError::InvalidParameter {
                name: "ei_scale",
                value: ei_scale,
                reason: "must be finite and > 0",
            });
        }
        if !(0.0..0.9).contains(&visco_fraction) {
            return Err(SimError::InvalidParameter {
                name: "visco.fraction",
                value: visco_fraction,
                reason: "must be in [0, 0.9)",
            });
        }
        let length = p.length_mm * 1e-3;
        let n = p.cells;
        #[allow(clippy::cast_precision_loss)] // cells <= 100000
        let h = length / n as f64;
        let inst = ei_scale / (1.0 - visco_fraction);
        let ei_eff = p.ei_eff_nm2 * inst;
        let ribbon = p.ribbon_ei_nm2 * inst;
        let pitch = p.notch_pitch_mm * 1e-3;
        let width = p.notch_width_mm * 1e-3;
        let offset = p.notch_offset_mm * 1e-3;
        let f = width / pitch;
        let (ei_lig, ei_notch) = if width <= 0.0 || p.notch_ratio >= 1.0 {
            (ei_eff, ei_eff)
        } else {
            let x = ligament_body_stiffness(ei_eff, f, p.notch_ratio, ribbon);
            (x + ribbon, p.notch_ratio * x + ribbon)
        };
        let notch_overlap = |a: f64, b: f64| -> f64 {
            if width <= 0.0 {
                return 0.0;
            }
            let mut total = 0.0;
            let first = ((a - offset - width) / pitch).floor().max(0.0);
            let mut k = first;
            loop {
                let start = offset + k * pitch;
                if start >= b {
                    break;
                }
                let end = start + width;
                total += (end.min(b) - start.max(a)).max(0.0);
                k += 1.0;
            }
            total
        };
        let mut compliance = Vec::with_capacity(n);
        for j in 0..n {
            #[allow(clippy::cast_precision_loss)]
            let a = j as f64 * h;
            let b = a + h;
            let wn = notch_overlap(a, b).min(h);
            compliance.push(wn / ei_notch + (h - wn) / ei_lig);
        }
        let total_compliance = compliance.iter().sum();
        Ok(Self {
            length,
            radius: p.radius_mm * 1e-3,
            h,
            n,
            compliance,
            hom_compliance: h / ei_eff,
            ei_inst_eff: ei_eff,
            total_compliance,
        })
    }

    /// Rod length, m.
    pub fn length(&self) -> f64 {
        self.length
    }
    /// Body radius, m.
    pub fn radius(&self) -> f64 {
        self.radius
    }
    /// Largest contact surface coordinate σ (m, see [`ContactSolution::surface`]): the pole
    /// of the rounded tip, `L + r·π/2`. A contact beyond it has slid off the tip.
    pub fn surface_end(&self) -> f64 {
        self.length + self.radius * std::f64::consts::FRAC_PI_2
    }
    /// Cell length, m.
    pub fn cell_length(&self) -> f64 {
        self.h
    }
    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.n
    }
    /// Compliance `∫ds/EI_inst` of each cell, rad/(N·m).
    pub fn compliance(&self) -> &[f64] {
        &self.compliance
    }
    /// Homogenised compliance of one cell, rad/(N·m).
    pub fn homogenised_compliance(&self) -> f64 {
        self.hom_compliance
    }
    /// Homogenised instantaneous EI, N·m².
    pub fn ei_instantaneous(&self) -> f64 {
        self.ei_inst_eff
    }
    /// `∫_0^L ds/EI_inst`, rad/(N·m).
    pub fn total_compliance(&self) -> f64 {
        self.total_compliance
    }

    /// Integrate the rod from the clamped base under `load`. `visc` is either empty or holds,
    /// per cell, the viscoelastic angle increment `β·h·κ_v` (rad). With `shape` the full
    /// state at every node is written out.
    pub fn integrate(&self, load: &Load, visc: &[f64], mut shape: Option<&mut Shape>) -> EndState {
        let mut st = RodPoint {
            x: 0.0,
            y: 0.0,
            th: 0.0,
            c: 1.0,
            s: 0.0,
            t: load.tension_base,
        };
        let use_visc = visc.len() == self.n;
        let (s_c, pc, f) = match load.contact {
            Some(pl) => (pl.s_c, pl.p_c, pl.force),
            None => (f64::INFINITY, [0.0; 2], [0.0; 2]),
        };
        let mut contact_state = st;
        let mut contact_seen = load.contact.is_none();
        if let Some(sh) = shape.as_deref_mut() {
            sh.reset(self.n);
            sh.push_node(&st);
        }
        for (j, &comp) in self.compliance.iter().enumerate() {
            #[allow(clippy::cast_precision_loss)]
            let a = j as f64 * self.h;
            let b = a + self.h;
            let v = if use_visc {
                visc.get(j).copied().unwrap_or(0.0)
            } else {
                0.0
            };
            let (dth, m) = if a < s_c && s_c < b {
                let frac = (s_c - a) / self.h;
                let (d1, m1) = step(
                    &mut st,
                    self.h * frac,
                    comp * frac,
                    v * frac,
                    load,
                    true,
                    pc,
                    f,
                );
                contact_state = st;
                contact_seen = true;
                let (d2, m2) = step(
                    &mut st,
                    self.h * (1.0 - frac),
                    comp * (1.0 - frac),
                    v * (1.0 - frac),
                    load,
                    false,
                    pc,
                    f,
                );
                (d1 + d2, m1 * frac + m2 * (1.0 - frac))
            } else {
                step(&mut st, self.h, comp, v, load, b <= s_c, pc, f)
            };
            if !contact_seen && b >= s_c {
                contact_state = st;
                contact_seen = true;
            }
            if let Some(sh) = shape.as_deref_mut() {
                sh.dtheta.push(dth);
                sh.moment.push(m);
                sh.visc.push(v);
                sh.push_node(&st);
            }
        }
        if !contact_seen {
            contact_state = st;
        }
        EndState {
            theta_c: contact_state.th,
            p_c: [contact_state.x, contact_state.y],
            theta_l: st.th,
            p_l: [st.x, st.y],
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct RodPoint {
    x: f64,
    y: f64,
    th: f64,
    c: f64,
    s: f64,
    /// Tendon tension, N.
    t: f64,
}

const INV_2: f64 = 1.0 / 2.0;
const INV_3: f64 = 1.0 / 3.0;
const INV_6: f64 = 1.0 / 6.0;
const INV_12: f64 = 1.0 / 12.0;
const INV_20: f64 = 1.0 / 20.0;
const INV_30: f64 = 1.0 / 30.0;
const INV_42: f64 = 1.0 / 42.0;
const INV_56: f64 = 1.0 / 56.0;

/// sin(x), cos(x) and sin(x)/x of a small angle without a libm call (Taylor to 7th/8th
/// order, exact to 1e-16 for |x| < 0.02), falling back to libm for larger angles.
#[inline]
fn small_sin_cos_sinc(x: f64) -> (f64, f64, f64) {
    if x.abs() < 0.02 {
        let x2 = x * x;
        let sinc = 1.0 - x2 * INV_6 * (1.0 - x2 * INV_20 * (1.0 - x2 * INV_42));
        let c = 1.0 - x2 * INV_2 * (1.0 - x2 * INV_12 * (1.0 - x2 * INV_30 * (1.0 - x2 * INV_56)));
        (x * sinc, c, sinc)
    } else {
        let (s, c) = x.sin_cos();
        (s, c, s / x)
    }
}

/// exp(x) for the tiny capstan increments (|x| < 1e-2): Taylor to 4th order, else libm.
#[inline]
fn small_exp(x: f64) -> f64 {
    if x.abs() < 1e-2 {
        1.0 + x * (1.0 + x * 0.5 * (1.0 + x * INV_3 * (1.0 + x * 0.25)))
    } else {
        x.exp()
    }
}

/// Tendon tension at a section with tangent angle `th` (capstan law from the base).
#[inline]
fn tension_at(load: &Load, th: f64) -> f64 {
    if load.capstan == 0.0 {
        load.tension_base
    } else {
        load.tension_base * (-load.capstan * th.abs()).exp()
    }
}

#[inline]
fn moment_at(
    load: &Load,
    tension: f64,
    x: f64,
    y: f64,
    contact: bool,
    pc: [f64; 2],
    f: [f64; 2],
) -> f64 {
    let mut m = load.sign * load.offset * tension;
    if contact {
        m += (pc[0] - x) * f[1] - (pc[1] - y) * f[0];
    }
    m
}

/// Advance one (part) cell of length `len`: midpoint moment, constant curvature, exact arc.
/// Returns the angle increment and the midpoint moment. The tendon tension is carried along
/// as state and updated multiplicatively (capstan law), so no `exp` is evaluated per cell.
#[allow(clippy::too_many_arguments)] // hot inner step; a struct would only rename them
#[inline(always)]
fn step(
    st: &mut RodPoint,
    len: f64,
    comp: f64,
    visc: f64,
    load: &Load,
    contact: bool,
    pc: [f64; 2],
    f: [f64; 2],
) -> (f64, f64) {
    // Moment at the cell start and its analytic derivative along s give the midpoint
    // moment to second order with one evaluation: m' = −t×F (contact) − c_f·sgn(θ)·κ·m_t.
    let m_tendon = load.sign * load.offset * st.t;
    let mut m0 = m_tendon;
    let mut dm = 0.0;
    if contact {
        m0 += (pc[0] - st.x) * f[1] - (pc[1] - st.y) * f[0];
        dm -= st.c * f[1] - st.s * f[0];
    }
    if load.capstan != 0.0 && len > 0.0 {
        let dth0 = m0 * comp + visc;
        // Sign of θ over the cell (at the clamp θ = 0, so take the direction it moves).
        let sgn = (st.th + 0.5 * dth0).signum();
        dm -= load.capstan * sgn * (dth0 / len) * m_tendon;
    }
    let m = m0 + 0.5 * len * dm;
    let dth = m * comp + visc;
    let half = 0.5 * dth;
    let (sh, ch, sinc) = small_sin_cos_sinc(half);
    let ca = st.c * ch - st.s * sh;
    let sa = st.s * ch + st.c * sh;
    let chord = len * sinc;
    st.x += chord * ca;
    st.y += chord * sa;
    st.c = ca * ch - sa * sh;
    st.s = sa * ch + ca * sh;
    if load.capstan != 0.0 {
        st.t *= small_exp(-load.capstan * ((st.th + dth).abs() - st.th.abs()));
    }
    st.th += dth;
    (dth, m)
}

/// A point force on the rod.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointLoad {
    /// Arc length of the contact point, m.
    pub s_c: f64,
    /// Position the force is referred to (the contact point), m.
    pub p_c: [f64; 2],
    /// Force on the rod, N.
    pub force: [f64; 2],
}

/// Loads for one integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Load {
    /// Bending direction b = ±1 (which tendon).
    pub sign: f64,
    /// Tendon offset d, m.
    pub offset: f64,
    /// Tendon tension at the base (the motor side), N.
    pub tension_base: f64,
    /// Signed capstan coefficient: +μ_t while pulling, −μ_t while releasing, 0 frictionless.
    pub capstan: f64,
    /// Optional contact force.
    pub contact: Option<PointLoad>,
}

/// State at the contact point and at the tip after one integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EndState {
    /// Tangent angle at s_c, rad (at the tip if there is no contact).
    pub theta_c: f64,
    /// Position at s_c, m.
    pub p_c: [f64; 2],
    /// Tip angle, rad.
    pub theta_l: f64,
    /// Tip position, m.
    pub p_l: [f64; 2],
}

/// The full shape: node positions and angles, and per-cell increments.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Shape {
    /// Node x, m (n + 1 values, node j at s = j·h).
    pub x: Vec<f64>,
    /// Node y, m.
    pub y: Vec<f64>,
    /// Node tangent angle, rad.
    pub theta: Vec<f64>,
    /// Angle increment of each cell, rad (n values).
    pub dtheta: Vec<f64>,
    /// Internal bending moment at each cell's midpoint, N·m.
    pub moment: Vec<f64>,
    /// Viscoelastic part of each cell's angle increment, rad.
    pub visc: Vec<f64>,
}

impl Shape {
    fn reset(&mut self, n: usize) {
        for v in [&mut self.x, &mut self.y, &mut self.theta] {
            v.clear();
            v.reserve(n + 1);
        }
        for v in [&mut self.dtheta, &mut self.moment, &mut self.visc] {
            v.clear();
            v.reserve(n);
        }
    }
    fn push_node(&mut self, st: &RodPoint) {
        self.x.push(st.x);
        self.y.push(st.y);
        self.theta.push(st.th);
    }
    /// Position at arc length `s` (m), linear between nodes; clamped to the rod.
    pub fn point_at(&self, s: f64, h: f64) -> [f64; 2] {
        let (j, t) = self.locate(s, h);
        let (Some(&x0), Some(&x1), Some(&y0), Some(&y1)) = (
            self.x.get(j),
            self.x.get(j + 1),
            self.y.get(j),
            self.y.get(j + 1),
        ) else {
            return [0.0, 0.0];
        };
        [x0 + t * (x1 - x0), y0 + t * (y1 - y0)]
    }
    /// Tangent angle at arc length `s` (m), linear between nodes (exact for the cell arcs).
    pub fn theta_at(&self, s: f64, h: f64) -> f64 {
        let (j, t) = self.locate(s, h);
        match (self.theta.get(j), self.theta.get(j + 1)) {
            (Some(a), Some(b)) => a + t * (b - a),
            _ => 0.0,
        }
    }
    fn locate(&self, s: f64, h: f64) -> (usize, f64) {
        let n = self.dtheta.len();
        if n == 0 {
            return (0, 0.0);
        }
        let u = (s / h).clamp(0.0, n as f64);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // clamped to 0..=n
        let j = (u.floor() as usize).min(n - 1);
        #[allow(clippy::cast_precision_loss)]
        let t = u - j as f64;
        (j, t)
    }
}

/// The probe as the solver sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// Probe centre with no load, m.
    pub centre: [f64; 2],
    /// Contact distance r + r_p between rod centreline and probe centre, m.
    pub reach: f64,
    /// Unit gauge axis: the direction in which a push on the probe compresses the gauge.
    pub axis: [f64; 2],
    /// Probe compliance along the axis, m/N.
    pub compliance: f64,
}

impl Obstacle {
    /// Signed gap between the rod and the probe along a shape (min over nodes), m, and the
    /// arc length (m) where it is smallest (refined by a parabola through three nodes).
    pub fn gap(&self, shape: &Shape, h: f64) -> (f64, f64) {
        let mut best = (f64::INFINITY, 0usize);
        for (j, (x, y)) in shape.x.iter().zip(&shape.y).enumerate() {
            let d = (x - self.centre[0]).hypot(y - self.centre[1]) - self.reach;
            if d < best.0 {
                best = (d, j);
            }
        }
        let j = best.1;
        #[allow(clippy::cast_precision_loss)]
        let mut s = j as f64 * h;
        if j > 0 && j + 1 < shape.x.len() {
            let d = |k: usize| (shape.x[k] - self.centre[0]).hypot(shape.y[k] - self.centre[1]);
            let (a, b, c) = (d(j - 1), d(j), d(j + 1));
            let den = a - 2.0 * b + c;
            if den > 0.0 {
                s += h * (0.5 * (a - c) / den).clamp(-1.0, 1.0);
            }
        }
        (best.0, s)
    }
}

/// Actuation for one solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Bending direction b = ±1.
    pub sign: f64,
    /// Tendon offset d, m.
    pub offset: f64,
    /// Tendon travel at the motor from home, m (positive = pulling).
    pub travel: f64,
    /// Tendon stiffness k_t, N/m (infinite = inextensible).
    pub tendon_stiffness: f64,
    /// Signed capstan coefficient (see [`Load::capstan`]).
    pub capstan: f64,
    /// Signed Coulomb coefficient μ at the probe: the tangential force is `μ_eff·F_n` along
    /// the probe tangent `(−sin φ, cos φ)`. Without [`Self::slip`], `μ_eff` is this value.
    pub contact_friction: f64,
    /// Where the contact was at the previous step. With it the friction is Coulomb's, solved
    /// with the equilibrium: the contact slides over this step (`μ_eff = ±contact_friction`,
    /// `+` when the surface coordinate σ grows) or sticks at the previous σ (`|μ_eff| ≤ μ`), so
    /// that a reversal holds while the tangential force crosses the friction cone.
    pub slip: Option<Slip>,
}

/// The reference of the Coulomb friction at the probe over one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slip {
    /// Surface coordinate σ ([`ContactSolution::surface`]) of the previous step's contact, m.
    pub previous_surface: f64,
}

impl Actuation {
    fn theta_target(&self, tension_base: f64) -> f64 {
        let stretch = if self.tendon_stiffness.is_finite() {
            tension_base / self.tendon_stiffness
        } else {
            0.0
        };
        self.sign * (self.travel - stretch) / self.offset
    }
    fn load(&self, tension_base: f64, contact: Option<PointLoad>) -> Load {
        Load {
            sign: self.sign,
            offset: self.offset,
            tension_base,
            capstan: self.capstan,
            contact,
        }
    }
}

/// The contact part of an equilibrium.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSolution {
    /// Arc length of the contact point on the centreline, m (at most the rod length).
    pub s_c: f64,
    /// Surface coordinate σ of the contact, m: the arc length `s_c` along the side, and past
    /// the tip `L + r·α` on the rounded tip (radius r, the contact normal turned by α from the
    /// side's normal toward the tip's axis). `s_c = min(σ, L)`.
    pub surface: f64,
    /// Effective signed friction coefficient the equilibrium was solved with.
    pub friction: f64,
    /// Angle of the contact normal (from the probe centre to the rod centreline), rad.
    pub phi: f64,
    /// Normal force, N (≥ 0).
    pub normal_force: f64,
    /// Force on the rod, N.
    pub force: [f64; 2],
    /// Rod centreline point at contact, m.
    pub point: [f64; 2],
    /// Force along the gauge axis (compression positive), N: the force label.
    pub axial_force: f64,
    /// Probe centre under load (compliance applied), m.
    pub probe_centre: [f64; 2],
}

/// A solved quasi-static equilibrium.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Equilibrium {
    /// Tendon tension at the motor, N.
    pub tension_base: f64,
    /// Tendon tension at the tip anchor, N.
    pub tension_tip: f64,
    /// Tip angle, rad.
    pub theta_tip: f64,
    /// Contact, if any.
    pub contact: Option<ContactSolution>,
    /// Whether the tendon is slack (travel too small to tension it).
    pub slack: bool,
    /// The shape.
    pub shape: Shape,
    /// Residual evaluations (rod integrations) spent.
    pub evaluations: usize,
    /// The load the shape was integrated with.
    pub load: Option<Load>,
}

impl Equilibrium {
    /// Largest deviation, over all cells, between the internal moment implied by the shape's
    /// curvature and the moment of the external loads about the cell's midpoint, relative to
    /// the largest moment along the rod. Cells containing the contact point are skipped.
    ///
    /// This is an independent equilibrium check: it uses the node positions only.
    pub fn moment_balance_error(&self, rod: &Rod) -> f64 {
        let Some(load) = self.load else { return 0.0 };
        let h = rod.cell_length();
        let (s_c, pc, f) = match load.contact {
            Some(pl) => (pl.s_c, pl.p_c, pl.force),
            None => (f64::INFINITY, [0.0; 2], [0.0; 2]),
        };
        let mut worst: f64 = 0.0;
        let mut scale: f64 = 1e-12;
        let sh = &self.shape;
        for (j, (&dth, &v)) in sh.dtheta.iter().zip(&sh.visc).enumerate() {
            #[allow(clippy::cast_precision_loss)]
            let a = j as f64 * h;
            let b = a + h;
            if a <= s_c && s_c <= b {
                continue;
            }
            let (Some(&comp), Some(&x0), Some(&x1), Some(&y0), Some(&y1), Some(&t0), Some(&t1)) = (
                rod.compliance().get(j),
                sh.x.get(j),
                sh.x.get(j + 1),
                sh.y.get(j),
                sh.y.get(j + 1),
                sh.theta.get(j),
                sh.theta.get(j + 1),
            ) else {
                continue;
            };
            let implied = (dth - v) / comp;
            let xm = 0.5 * (x0 + x1);
            let ym = 0.5 * (y0 + y1);
            let tension = tension_at(&load, 0.5 * (t0 + t1));
            let expected = moment_at(&load, tension, xm, ym, b <= s_c, pc, f);
            worst = worst.max((implied - expected).abs());
            scale = scale.max(expected.abs());
        }
        worst / scale
    }
}

/// Warm-start memory of the solver between frames.
#[derive(Debug, Clone, Default)]
pub struct SolverState {
    /// Last tension, N.
    pub tension: Option<f64>,
    /// Last slope of the free-bending residual with respect to the tension, rad/N.
    free_slope: Option<f64>,
    /// Last contact unknowns (T_base, F_n, φ, s_c) and the travel they solved.
    contact: Option<(f64, Vector4<f64>)>,
    /// The contact solution before that, for a linear predictor in travel.
    previous: Option<(f64, Vector4<f64>)>,
    /// Last contact Jacobian and the friction mode it belongs to.
    jacobian: Option<(Mode, Matrix4<f64>)>,
    /// Effective friction coefficient of the last contact (the warm start of a sticking one).
    friction: f64,
}

impl SolverState {
    /// Whether the last solve was in contact.
    pub fn in_contact(&self) -> bool {
        self.contact.is_some()
    }
    /// Forget everything (cold start).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
    /// Warm start for the contact unknowns at `travel`: the last solution, extrapolated
    /// linearly in travel from the one before when the step is comparable.
    fn predict(&self, travel: f64) -> Option<Vector4<f64>> {
        let (t1, u1) = self.contact?;
        let Some((t0, u0)) = self.previous else {
            return Some(u1);
        };
        let dt = t1 - t0;
        let step = travel - t1;
        if dt.abs() < 1e-12 || step.abs() > 2.0 * dt.abs() {
            return Some(u1);
        }
        Some(u1 + (u1 - u0) * (step / dt))
    }
    fn accept_contact(&mut self, travel: f64, u: Vector4<f64>, friction: f64) {
        self.friction = friction;
        self.previous = self
            .contact
            .filter(|(t, _)| (t - travel).abs() > 1e-12)
            .or(self.previous);
        self.contact = Some((travel, u));
        self.tension = Some(u[0]);
    }
    fn leave_contact(&mut self) {
        self.contact = None;
        self.previous = None;
        self.jacobian = None;
    }
}

/// How the probe friction enters one contact solve, and what the fourth unknown is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Friction {
    /// A given effective coefficient; the unknowns are (T_base, F_n, φ, σ).
    Coefficient(f64),
    /// The contact sticks at this σ; the unknowns are (T_base, F_n, φ, μ_eff).
    Stick(f64),
}

/// The friction mode a Jacobian was built for.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// A coefficient given by the caller (no slip reference).
    Given,
    /// Sliding toward growing (`true`) or shrinking σ.
    Slide(bool),
    Stick,
}

struct ContactProblem<'a> {
    rod: &'a Rod,
    act: &'a Actuation,
    obstacle: &'a Obstacle,
    visc: &'a [f64],
    friction: Friction,
}

impl ContactProblem<'_> {
    /// Surface coordinate σ and effective friction coefficient of the unknowns `u`.
    fn surface_and_friction(&self, u: &Vector4<f64>) -> (f64, f64) {
        match self.friction {
            Friction::Coefficient(mu) => (u[3], mu),
            Friction::Stick(surface) => (surface, u[3]),
        }
    }

    fn point_load(&self, u: &Vector4<f64>) -> (PointLoad, [f64; 2], f64) {
        let (fnorm, phi) = (u[1], u[2]);
        let (surface, mu) = self.surface_and_friction(u);
        let s_c = surface.min(self.rod.length());
        let (sp, cp) = phi.sin_cos();
        let force = [fnorm * (cp - mu * sp), fnorm * (sp + mu * cp)];
        let axial = -(force[0] * self.obstacle.axis[0] + force[1] * self.obstacle.axis[1]);
        let shift = axial * self.obstacle.compliance;
        let centre = [
            self.obstacle.centre[0] + self.obstacle.axis[0] * shift,
            self.obstacle.centre[1] + self.obstacle.axis[1] * shift,
        ];
        let p_c = [
            centre[0] + self.obstacle.reach * cp,
            centre[1] + self.obstacle.reach * sp,
        ];
        (PointLoad { s_c, p_c, force }, centre, axial)
    }

    fn residual(&self, u: &Vector4<f64>) -> Vector4<f64> {
        let (pl, _, _) = self.point_load(u);
        let load = self.act.load(u[0], Some(pl));
        let end = self.rod.integrate(&load, self.visc, None);
        let r0 = end.theta_l - self.act.theta_target(u[0]);
        let r1 = (end.p_c[0] - pl.p_c[0]) / POSITION_SCALE;
        let r2 = (end.p_c[1] - pl.p_c[1]) / POSITION_SCALE;
        // On the rounded tip (σ > L) the contact normal turns from the side's normal toward the
        // tip's axis by α = (σ − L)/r, about the tip's centreline point.
        let (surface, _) = self.surface_and_friction(u);
        let cap = (surface - self.rod.length()).max(0.0) / self.rod.radius();
        let mut r3 = end.theta_c - u[2] - self.act.sign * (std::f64::consts::FRAC_PI_2 + cap);
        r3 = (r3 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        Vector4::new(r0, r1, r2, r3)
    }
}

fn max_norm(v: &Vector4<f64>) -> f64 {
    v.iter().fold(0.0_f64, |a, &b| a.max(b.abs()))
}

/// Quasi-static solver: free bending or contact, warm-started.
pub fn solve(
    rod: &Rod,
    act: &Actuation,
    obstacle: Option<&Obstacle>,
    visc: &[f64],
    state: &mut SolverState,
) -> Result<Equilibrium, SimError> {
    let mut evaluations = 0usize;
    if let (Some(obs), Some(u0)) = (obstacle, state.predict(act.travel)) {
        let mut outcome = solve_contact(
            rod,
            act,
            obs,
            visc,
            u0,
            state.friction,
            &mut state.jacobian,
            &mut evaluations,
        );
        if outcome.is_err()
            && let Some(from) = state.contact
        {
            // The warm start failed: walk the travel from the last converged contact.
            state.jacobian = None;
            outcome = continue_contact(
                rod,
                act,
                obs,
                visc,
                from,
                state.friction,
                &mut state.jacobian,
                &mut evaluations,
            );
        }
        match outcome {
            Ok((u, mu)) if u[1] >= 0.0 => {
                state.accept_contact(act.travel, u, mu);
                return Ok(finish_contact(rod, act, obs, visc, &u, mu, evaluations));
            }
            // Negative normal force: the rod has left the probe. Fall through to free bending.
            Ok(_) => {}
            // The contact slid over the pole of the rounded tip: the rod's tip passes the probe,
            // which the model does not follow (the rod would hook behind it on the way back).
            Err(e @ SimError::ContactOffRod { .. }) => return Err(e),
            // Otherwise the free shape decides: clear of the probe, or a fresh contact solve.
            Err(_) => {}
        }
        state.leave_contact();
    }
    let free = solve_free(rod, act, visc, state, &mut evaluations)?;
    let Some(obs) = obstacle else { return Ok(free) };
    let (gap, s_min) = obs.gap(&free.shape, rod.cell_length());
    if gap >= 0.0 || free.slack {
        return Ok(free);
    }
    let p = free.shape.point_at(s_min, rod.cell_length());
    let phi = (p[1] - obs.centre[1]).atan2(p[0] - obs.centre[0]);
    let u0 = Vector4::new(free.tension_base, 1e-6, phi, s_min);
    let mut jac = None;
    let (u, mu) = solve_contact(
        rod,
        act,
        obs,
        visc,
        u0,
        act.contact_friction,
        &mut jac,
        &mut evaluations,
    )?;
    if u[1] < 0.0 {
        // Penetration with a pulling contact force cannot happen for a convex probe on the
        // concave side; report it as non-convergence rather than return a wrong state.
        return Err(SimError::NoConvergence {
            stage: "contact (negative normal force)",
            iterations: 0,
            residual: u[1],
            travel_mm: act.travel * 1e3,
        });
    }
    state.accept_contact(act.travel, u, mu);
    state.jacobian = jac;
    Ok(finish_contact(rod, act, obs, visc, &u, mu, evaluations))
}

/// The equilibrium of converged contact unknowns `u` = (T_base, F_n, φ, σ) with the effective
/// friction coefficient `mu`.
fn finish_contact(
    rod: &Rod,
    act: &Actuation,
    obs: &Obstacle,
    visc: &[f64],
    u: &Vector4<f64>,
    mu: f64,
    evaluations: usize,
) -> Equilibrium {
    let problem = ContactProblem {
        rod,
        act,
        obstacle: obs,
        visc,
        friction: Friction::Coefficient(mu),
    };
    let (pl, centre, axial) = problem.point_load(u);
    let load = act.load(u[0], Some(pl));
    let mut shape = Shape::default();
    let end = rod.integrate(&load, visc, Some(&mut shape));
    Equilibrium {
        tension_base: u[0],
        tension_tip: u[0] * (-act.capstan * end.theta_l.abs()).exp(),
        theta_tip: end.theta_l,
        contact: Some(ContactSolution {
            s_c: pl.s_c,
            surface: u[3],
            friction: mu,
            phi: u[2],
            normal_force: u[1],
            force: pl.force,
            point: end.p_c,
            axial_force: axial,
            probe_centre: centre,
        }),
        slack: false,
        shape,
        evaluations: evaluations + 1,
        load: Some(load),
    }
}

fn solve_free(
    rod: &Rod,
    act: &Actuation,
    visc: &[f64],
    state: &mut SolverState,
    evaluations: &mut usize,
) -> Result<Equilibrium, SimError> {
    let resid = |t: f64, ev: &mut usize| -> f64 {
        *ev += 1;
        let end = rod.integrate(&act.load(t, None), visc, None);
        end.theta_l - act.theta_target(t)
    };
    let slack = |ev: &mut usize| -> Equilibrium {
        let load = act.load(0.0, None);
        let mut shape = Shape::default();
        let end = rod.integrate(&load, visc, Some(&mut shape));
        *ev += 1;
        Equilibrium {
            tension_base: 0.0,
            tension_tip: 0.0,
            theta_tip: end.theta_l,
            contact: None,
            slack: true,
            shape,
            evaluations: *ev,
            load: Some(load),
        }
    };
    // Residual slope dr/dT of a frictionless tendon (exact then: the tip angle is affine in T).
    let stretch = if act.tendon_stiffness.is_finite() {
        1.0 / (act.tendon_stiffness * act.offset)
    } else {
        0.0
    };
    let linear_slope = act.sign * (act.offset * rod.total_compliance() + stretch);
    let (mut t, mut r, mut slope) = match state.tension.filter(|t| *t > 0.0) {
        Some(t0) => (
            t0,
            resid(t0, evaluations),
            state.free_slope.unwrap_or(linear_slope),
        ),
        None => {
            let r0 = resid(0.0, evaluations);
            if act.sign * r0 >= 0.0 {
                state.tension = Some(0.0);
                return Ok(slack(evaluations));
            }
            (0.0, r0, linear_slope)
        }
    };
    let mut iterations = 0;
    while r.abs() > TOLERANCE || t <= 0.0 {
        iterations += 1;
        if iterations > MAX_ITERATIONS || !slope.is_finite() || slope.abs() < 1e-300 {
            return Err(SimError::NoConvergence {
                stage: "free bending",
                iterations,
                residual: r.abs(),
                travel_mm: act.travel * 1e3,
            });
        }
        let t_new = t - r / slope;
        if t_new <= 0.0 {
            // The tendon may have gone slack: test zero tension.
            let r0 = resid(0.0, evaluations);
            if act.sign * r0 >= 0.0 {
                state.tension = Some(0.0);
                return Ok(slack(evaluations));
            }
            (t, r, slope) = (0.0, r0, linear_slope);
            continue;
        }
        let r_new = resid(t_new, evaluations);
        if (t_new - t).abs() > 1e-12 * t_new.abs().max(1e-3) {
            slope = (r_new - r) / (t_new - t);
        }
        (t, r) = (t_new, r_new);
    }
    state.tension = Some(t);
    state.free_slope = Some(slope);
    let load = act.load(t, None);
    let mut shape = Shape::default();
    let end = rod.integrate(&load, visc, Some(&mut shape));
    *evaluations += 1;
    Ok(Equilibrium {
        tension_base: t,
        tension_tip: t * (-act.capstan * end.theta_l.abs()).exp(),
        theta_tip: end.theta_l,
        contact: None,
        slack: false,
        shape,
        evaluations: *evaluations,
        load: Some(load),
    })
}

fn fd_jacobian(
    p: &ContactProblem<'_>,
    u: &Vector4<f64>,
    r: &Vector4<f64>,
    ev: &mut usize,
) -> Matrix4<f64> {
    let steps = [
        1e-7 * u[0].abs().max(0.1),
        1e-8 + 1e-7 * u[1].abs(),
        1e-8,
        1e-8,
    ];
    let mut j = Matrix4::zeros();
    for (k, &hk) in steps.iter().enumerate() {
        let mut up = *u;
        up[k] += hk;
        let rp = p.residual(&up);
        *ev += 1;
        j.set_column(k, &((rp - r) / hk));
    }
    j
}

/// Continuation in travel: from the converged contact `from` = (travel, unknowns) to
/// `act.travel` in steps that halve on failure (each re-solved from the last converged state
/// with a fresh Jacobian) and grow again on success. Returns the solution at `act.travel`, or
/// that of the first step whose normal force is negative (the rod leaves the probe on the way).
#[allow(clippy::too_many_arguments)] // the solver's inputs and its warm-start memory
fn continue_contact(
    rod: &Rod,
    act: &Actuation,
    obstacle: &Obstacle,
    visc: &[f64],
    from: (f64, Vector4<f64>),
    friction: f64,
    jac: &mut Option<(Mode, Matrix4<f64>)>,
    evaluations: &mut usize,
) -> Result<(Vector4<f64>, f64), SimError> {
    const HALVINGS: i32 = 8;
    let (mut done, mut u) = from;
    let mut mu = friction;
    let total = act.travel - done;
    let smallest = total.abs() * 0.5_f64.powi(HALVINGS);
    let mut step = 0.5 * total;
    loop {
        let last = (act.travel - done).abs() <= step.abs();
        let next = if last { act.travel } else { done + step };
        let sub = Actuation {
            travel: next,
            ..*act
        };
        match solve_contact(rod, &sub, obstacle, visc, u, mu, jac, evaluations) {
            Ok((un, m)) if un[1] < 0.0 || last => return Ok((un, m)),
            Ok((un, m)) => {
                (done, u, mu) = (next, un, m);
                step *= 2.0;
            }
            Err(e @ SimError::ContactOffRod { .. }) => return Err(e),
            Err(e) => {
                *jac = None;
                step *= 0.5;
                if step.abs() < smallest || step == 0.0 {
                    return Err(e);
                }
            }
        }
    }
}

/// One contact solve from `u0` = (T_base, F_n, φ, σ); `friction` is the last effective friction
/// coefficient (the warm start of a sticking contact). Returns the unknowns (σ the surface
/// coordinate) and the effective friction coefficient.
///
/// With a slip reference ([`Actuation::slip`]) the friction is Coulomb's, a complementarity
/// solved by its modes: slide on (the direction the warm start moves in first), stick at the
/// previous σ, slide the other way. A sliding solution must move in its direction and a
/// sticking one must need no more than μ; the first mode that holds is the equilibrium.
#[allow(clippy::too_many_arguments)] // the solver's inputs and its warm-start memory
fn solve_contact(
    rod: &Rod,
    act: &Actuation,
    obstacle: &Obstacle,
    visc: &[f64],
    u0: Vector4<f64>,
    friction: f64,
    jac: &mut Option<(Mode, Matrix4<f64>)>,
    evaluations: &mut usize,
) -> Result<(Vector4<f64>, f64), SimError> {
    let problem = |friction| ContactProblem {
        rod,
        act,
        obstacle,
        visc,
        friction,
    };
    let mut attempt = |mode: Mode, friction: Friction, u0: Vector4<f64>| {
        let mut j = jac.filter(|(m, _)| *m == mode).map(|(_, j)| j);
        let out = newton(&problem(friction), u0, &mut j, evaluations);
        *jac = j.map(|j| (mode, j));
        out
    };
    let mu = act.contact_friction;
    let Some(slip) = act.slip.filter(|_| mu != 0.0) else {
        return attempt(Mode::Given, Friction::Coefficient(mu), u0).map(|u| (u, mu));
    };
    let reference = slip.previous_surface;
    let forward = u0[3] > reference || (u0[3] == reference && friction * mu >= 0.0);
    let mut last_error = None;
    let modes = [Mode::Slide(forward), Mode::Stick, Mode::Slide(!forward)];
    for mode in modes {
        match mode {
            Mode::Slide(fwd) => {
                let m = if fwd { mu } else { -mu };
                match attempt(mode, Friction::Coefficient(m), u0) {
                    // Slides the way its friction assumes (or not at all: the cone's edge).
                    Ok(u) if (u[3] - reference) * m.signum() * mu.signum() >= -1e-12 => {
                        return Ok((u, m));
                    }
                    Ok(_) => {}
                    Err(e @ SimError::ContactOffRod { .. }) => return Err(e),
                    Err(e) => last_error = Some(e),
                }
            }
            Mode::Stick | Mode::Given => {
                let start = Vector4::new(u0[0], u0[1], u0[2], friction.clamp(-mu.abs(), mu.abs()));
                match attempt(mode, Friction::Stick(reference), start) {
                    Ok(u) if u[3].abs() <= mu.abs() * (1.0 + 1e-9) => {
                        return Ok((Vector4::new(u[0], u[1], u[2], reference), u[3]));
                    }
                    Ok(_) => {}
                    Err(e) => last_error = Some(e),
                }
            }
        }
    }
    Err(last_error.unwrap_or(SimError::NoConvergence {
        stage: "contact (no consistent stick or slip)",
        iterations: 0,
        residual: f64::NAN,
        travel_mm: act.travel * 1e3,
    }))
}

/// Damped Newton on one contact problem, with a Broyden-updated Jacobian (`jac`, rebuilt by
/// finite differences when it stops making progress), a trust region on φ and σ and a
/// backtracking line search.
fn newton(
    p: &ContactProblem<'_>,
    u0: Vector4<f64>,
    jac: &mut Option<Matrix4<f64>>,
    evaluations: &mut usize,
) -> Result<Vector4<f64>, SimError> {
    let (rod, act) = (p.rod, p.act);
    let end = rod.surface_end();
    let h = rod.cell_length();
    let sliding = matches!(p.friction, Friction::Coefficient(_));
    let clamp = |mut u: Vector4<f64>| {
        if sliding {
            u[3] = u[3].clamp(0.5 * h, end - 1e-9);
        }
        u
    };
    // Trust region of the fourth unknown: 10 mm of σ, or 0.3 of friction coefficient.
    let fourth = if sliding { 0.01 } else { 0.3 };
    let mut u = clamp(u0);
    let mut r = p.residual(&u);
    *evaluations += 1;
    let mut fresh = false;
    for iteration in 0..MAX_ITERATIONS {
        let norm = max_norm(&r);
        if norm < TOLERANCE {
            let (surface, _) = p.surface_and_friction(&u);
            if surface >= end - 1e-6 {
                return Err(SimError::ContactOffRod {
                    s_c_mm: surface * 1e3,
                    length_mm: rod.length() * 1e3,
                    travel_mm: act.travel * 1e3,
                });
            }
            return Ok(u);
        }
        let j = match jac {
            Some(j) => *j,
            None => {
                let j = fd_jacobian(p, &u, &r, evaluations);
                fresh = true;
                *jac = Some(j);
                j
            }
        };
        let Some(mut du) = j.lu().solve(&(-r)) else {
            if fresh {
                return Err(SimError::NoConvergence {
                    stage: "contact (singular Jacobian)",
                    iterations: iteration,
                    residual: norm,
                    travel_mm: act.travel * 1e3,
                });
            }
            *jac = None;
            continue;
        };
        // Trust region on the geometric unknowns.
        let limit = (du[2].abs() / 0.3).max(du[3].abs() / fourth).max(1.0);
        du /= limit;
        let mut lambda = 1.0;
        let mut accepted = None;
        for _ in 0..8 {
            let un = clamp(u + du * lambda);
            let rn = p.residual(&un);
            *evaluations += 1;
            if max_norm(&rn) < norm * (1.0 - 1e-4 * lambda) {
                accepted = Some((un, rn));
                break;
            }
            if !fresh {
                break;
            }
            lambda *= 0.5;
        }
        match accepted {
            Some((un, rn)) => {
                let s = un - u;
                let ss = s.dot(&s);
                if ss > 0.0
                    && let Some(jm) = jac.as_mut()
                {
                    // Broyden rank-one update keeps the Jacobian current at no extra cost.
                    let y = rn - r - *jm * s;
                    *jm += y * s.transpose() / ss;
                }
                u = un;
                r = rn;
                fresh = false;
            }
            None if !fresh => {
                // A stale Jacobian failed to make progress: rebuild it and retry.
                *jac = None;
            }
            None => {
                return Err(SimError::NoConvergence {
                    stage: "contact (line search)",
                    iterations: iteration,
                    residual: norm,
                    travel_mm: act.travel * 1e3,
                });
            }
        }
    }
    Err(SimError::NoConvergence {
        stage: "contact",
        iterations: MAX_ITERATIONS,
        residual: max_norm(&r),
        travel_mm: act.travel * 1e3,
    })
}

/// Free (contact-free, frictionless, no viscoelastic memory) shape of the rod bent by
/// `|tip_angle|` in direction `sign`, used to place the obstacle.
pub fn free_shape_at_tip_angle(rod: &Rod, sign: f64, offset: f64, tip_angle: f64) -> Shape {
    let tension = tip_angle.abs() / (offset * rod.total_compliance());
    let load = Load {
        sign,
        offset,
        tension_base: tension,
        capstan: 0.0,
        contact: None,
    };
    let mut shape = Shape::default();
    rod.integrate(&load, &[], Some(&mut shape));
    shape
}
