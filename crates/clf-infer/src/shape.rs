//! Shape from strain: the planar backbone of the robot from one strain frame.
//!
//! The fiber sits at a small offset δ from the neutral axis of the ribbon it is bonded to, so
//! each gauge reads `ε = s_f·δ·κ·g + ε_ax` (docs/physics.md, "Shape from strain"), with
//! * `s_f` the sign of the strain for positive curvature (bending toward +y),
//! * `g` the pickup scale: 1 on the tensile side, [`ShapeParams::compression_pickup`] where
//!   the bending strain is compressive (the ribbon lifts in its channel),
//! * `ε_ax` the axial term, the ribbon's stretch under the tendon's compression,
//!   `−α·T/EA`: the tendon tension T is not measured, but at the tip, beyond any contact, the
//!   body carries the tendon's moment alone, `T·d = EI·κ_tip`, so `ε_ax = −k·|κ_tip|` with one
//!   coefficient `k` = [`ShapeParams::axial_ue_per_inv_m`] (`α·EI/(d·EA)`). The reconstruction
//!   solves for `κ_tip` and `ε_ax` together (a fixed point, a few iterations).
//!
//! Under a contact the probe presses the fiber: the strain there is not bending (a tensile peak
//! whatever the side). With a contact location, the curvature within
//! [`ShapeParams::contact_halfwidth_mm`] of it is replaced by a straight line between the
//! curvatures on either side. NaN gauges are filled the same way from their neighbours.
//!
//! Integration: gauge i covers `[s_i − p/2, s_i + p/2]` with its curvature; the angle is the
//! running sum, the position the exact arc of each piece, from the clamped base (origin,
//! pointing along +x) to [`ShapeParams::length_mm`].

use serde::{Deserialize, Serialize};

/// The sensor and body constants the reconstruction assumes. The defaults are the virtual
/// rig's nominal values (crates/rig-sim `FiberParams`, `RodParams`, `TendonParams`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShapeParams {
    /// Arc length of the centre of gauge 0, mm.
    pub first_gauge_mm: f64,
    /// Gauge pitch (and gauge length), mm.
    pub pitch_mm: f64,
    /// Length of the robot, mm: the shape ends there.
    pub length_mm: f64,
    /// Fiber offset δ from the neutral axis, mm.
    pub fiber_offset_mm: f64,
    /// Sign of the strain for positive curvature (+1: bending toward +y reads tensile).
    pub sign: f64,
    /// Fraction of a compressive bending strain the fiber reads (1 = symmetric).
    pub compression_pickup: f64,
    /// Axial term per unit tip curvature, µε per 1/m (`α·EI/(d·EA)`·1e6; 0 = no axial term).
    pub axial_ue_per_inv_m: f64,
    /// Length at the tip over which the tip curvature is averaged, mm.
    pub tip_window_mm: f64,
    /// Half-width of the strain imprint under a contact, mm (0 = keep the strain there).
    pub contact_halfwidth_mm: f64,
}

impl Default for ShapeParams {
    fn default() -> Self {
        // α = 0.5, EI = 1.0e-3 N·m², d = 5.5 mm, EA = 9300 N: k = 0.5·1e-3/(5.5e-3·9300) m.
        Self {
            first_gauge_mm: 0.325,
            pitch_mm: 0.65,
            length_mm: 170.0,
            fiber_offset_mm: 0.16,
            sign: 1.0,
            compression_pickup: 0.85,
            axial_ue_per_inv_m: 0.5 * 1.0e-3 / (5.5e-3 * 9300.0) * 1e6,
            tip_window_mm: 10.0,
            contact_halfwidth_mm: 5.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    #[error("shape parameter {name} must be {what}, got {value}")]
    Parameter {
        name: &'static str,
        what: &'static str,
        value: f64,
    },
    #[error(
        "the strain frame has no gauge on the robot (first gauge at {first_mm} mm, robot {length_mm} mm)"
    )]
    NoGauge { first_mm: f64, length_mm: f64 },
    #[error("every gauge on the robot is NaN")]
    AllNan,
}

/// One reconstructed shape. Points: the base (s = 0), the end of every gauge on the robot, and
/// the tip (s = length).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Shape {
    pub s_mm: Vec<f64>,
    pub x_mm: Vec<f64>,
    pub y_mm: Vec<f64>,
    /// Tangent angle at each point, rad.
    pub theta_rad: Vec<f64>,
    /// Curvature of the piece ending at each point (the first point: the first piece's), 1/m.
    pub curvature_per_m: Vec<f64>,
    /// The axial term found, µε.
    pub axial_ue: f64,
    /// Gauges that were NaN (filled from their neighbours).
    pub nan_gauges: usize,
}

impl Shape {
    pub fn tip(&self) -> (f64, f64) {
        (
            self.x_mm.last().copied().unwrap_or(0.0),
            self.y_mm.last().copied().unwrap_or(0.0),
        )
    }

    pub fn tip_angle_deg(&self) -> f64 {
        self.theta_rad.last().copied().unwrap_or(0.0).to_degrees()
    }

    /// Position at arc length `s_mm` (linear between points; clamped to the shape).
    pub fn point_at(&self, s_mm: f64) -> (f64, f64) {
        let i = self.s_mm.partition_point(|&s| s < s_mm);
        match (i.checked_sub(1), self.s_mm.get(i)) {
            (Some(a), Some(&sb)) => {
                let sa = self.s_mm.get(a).copied().unwrap_or(sb);
                let t = if sb > sa {
                    (s_mm - sa) / (sb - sa)
                } else {
                    0.0
                };
                let lerp = |v: &[f64]| {
                    let va = v.get(a).copied().unwrap_or(0.0);
                    let vb = v.get(i).copied().unwrap_or(va);
                    va + t * (vb - va)
                };
                (lerp(&self.x_mm), lerp(&self.y_mm))
            }
            (None, _) => (
                self.x_mm.first().copied().unwrap_or(0.0),
                self.y_mm.first().copied().unwrap_or(0.0),
            ),
            (Some(_), None) => self.tip(),
        }
    }
}

fn check(name: &'static str, v: f64, ok: bool, what: &'static str) -> Result<(), ShapeError> {
    if ok && v.is_finite() {
        Ok(())
    } else {
        Err(ShapeError::Parameter {
            name,
            what,
            value: v,
        })
    }
}

impl ShapeParams {
    pub fn validate(&self) -> Result<(), ShapeError> {
        check("pitch_mm", self.pitch_mm, self.pitch_mm > 0.0, "> 0")?;
        check("length_mm", self.length_mm, self.length_mm > 0.0, "> 0")?;
        check(
            "fiber_offset_mm",
            self.fiber_offset_mm,
            self.fiber_offset_mm > 0.0,
            "> 0",
        )?;
        check("sign", self.sign, self.sign.abs() == 1.0, "+1 or -1")?;
        check(
            "compression_pickup",
            self.compression_pickup,
            self.compression_pickup > 0.0,
            "> 0",
        )?;
        check(
            "axial_ue_per_inv_m",
            self.axial_ue_per_inv_m,
            self.axial_ue_per_inv_m >= 0.0,
            ">= 0",
        )?;
        check(
            "tip_window_mm",
            self.tip_window_mm,
            self.tip_window_mm > 0.0,
            "> 0",
        )?;
        check(
            "contact_halfwidth_mm",
            self.contact_halfwidth_mm,
            self.contact_halfwidth_mm >= 0.0,
            ">= 0",
        )?;
        check("first_gauge_mm", self.first_gauge_mm, true, "finite")
    }

    /// Reconstruct the shape from one frame (µε per gauge, gauge 0 at
    /// [`ShapeParams::first_gauge_mm`]); `contact_mm` is the estimated contact location, if any.
    pub fn reconstruct(
        &self,
        strain_ue: &[f32],
        contact_mm: Option<f64>,
    ) -> Result<Shape, ShapeError> {
        self.validate()?;
        let p = self.pitch_mm;
        // Gauges whose centre lies on the robot.
        let on: Vec<(f64, f64)> = strain_ue
            .iter()
            .enumerate()
            .map(|(i, &e)| {
                #[allow(clippy::cast_precision_loss)]
                let s = self.first_gauge_mm + p * i as f64;
                (s, f64::from(e))
            })
            .filter(|&(s, _)| s > 0.0 && s - 0.5 * p < self.length_mm)
            .collect();
        if on.is_empty() {
            return Err(ShapeError::NoGauge {
                first_mm: self.first_gauge_mm,
                length_mm: self.length_mm,
            });
        }
        let nan_gauges = on.iter().filter(|(_, e)| !e.is_finite()).count();
        if nan_gauges == on.len() {
            return Err(ShapeError::AllNan);
        }
        let centres: Vec<f64> = on.iter().map(|&(s, _)| s).collect();
        let mut strain: Vec<f64> = on.iter().map(|&(_, e)| e).collect();
        fill_gaps(&mut strain, |_| false);

        let delta_m = self.fiber_offset_mm * 1e-3;
        let to_kappa = |bending_ue: f64| {
            let b = bending_ue * 1e-6 * self.sign;
            let g = if b < 0.0 {
                self.compression_pickup
            } else {
                1.0
            };
            b / (delta_m * g)
        };
        // Fixed point on the axial term: ε_ax = −k·|κ_tip|.
        let tip_from = self.length_mm - self.tip_window_mm;
        let tip_idx: Vec<usize> = (0..centres.len())
            .filter(|&i| centres.get(i).is_some_and(|&s| s >= tip_from))
            .collect();
        let mut axial_ue = 0.0;
        for _ in 0..6 {
            let n = tip_idx.len().max(1);
            #[allow(clippy::cast_precision_loss)]
            let k_tip = tip_idx
                .iter()
                .filter_map(|&i| strain.get(i))
                .map(|&e| to_kappa(e - axial_ue))
                .sum::<f64>()
                / n as f64;
            axial_ue = -self.axial_ue_per_inv_m * k_tip.abs();
        }
        let mut kappa: Vec<f64> = strain.iter().map(|&e| to_kappa(e - axial_ue)).collect();
        if let Some(c) = contact_mm.filter(|c| c.is_finite())
            && self.contact_halfwidth_mm > 0.0
        {
            let w = self.contact_halfwidth_mm;
            let masked: Vec<bool> = centres.iter().map(|&s| (s - c).abs() <= w).collect();
            fill_gaps(&mut kappa, |i| masked.get(i).copied().unwrap_or(false));
        }

        let n = centres.len() + 2;
        let mut out = Shape {
            s_mm: Vec::with_capacity(n),
            x_mm: Vec::with_capacity(n),
            y_mm: Vec::with_capacity(n),
            theta_rad: Vec::with_capacity(n),
            curvature_per_m: Vec::with_capacity(n),
            axial_ue,
            nan_gauges,
        };
        let (mut s, mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        out.s_mm.push(0.0);
        out.x_mm.push(0.0);
        out.y_mm.push(0.0);
        out.theta_rad.push(0.0);
        out.curvature_per_m
            .push(kappa.first().copied().unwrap_or(0.0));
        for (i, &k) in kappa.iter().enumerate() {
            let end = centres
                .get(i)
                .map_or(self.length_mm, |&c| (c + 0.5 * p).min(self.length_mm));
            // The last gauge on the robot also covers any stretch up to the tip.
            let end = if i + 1 == kappa.len() {
                self.length_mm
            } else {
                end
            };
            let ds = end - s;
            if ds <= 0.0 {
                continue;
            }
            let dth = k * ds * 1e-3;
            // Exact arc: chord length 2 sin(dθ/2)/κ along the mid angle.
            let chord = if dth.abs() < 1e-9 {
                ds
            } else {
                2.0 * (0.5 * dth).sin() / (k * 1e-3)
            };
            x += chord * (th + 0.5 * dth).cos();
            y += chord * (th + 0.5 * dth).sin();
            th += dth;
            s = end;
            out.s_mm.push(s);
            out.x_mm.push(x);
            out.y_mm.push(y);
            out.theta_rad.push(th);
            out.curvature_per_m.push(k);
        }
        Ok(out)
    }
}

/// Tendon kinematics (docs/physics.md 2.2): an inextensible tendon routed straight at offset
/// d fixes the tip angle, `Δl = d·θ(L)`, plus the tendon's stretch `T/k_t`. In free bending
/// `T = EI·θ(L)/(L·d)`, so past the take-up the travel grows as `θ(L)·(d + EI/(L·d·k_t))`:
/// [`TendonKinematics::mm_per_rad`]. The defaults are the rig's design values (rig-sim
/// `TendonParams`, `RodParams`: d = 5.5 mm, k_t = 5 N/mm, EI = 1e-3 N·m²).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TendonKinematics {
    /// Tendon offset d from the neutral axis, mm.
    pub offset_mm: f64,
    /// Tendon axial stiffness k_t, N/mm (`f64::INFINITY`: inextensible).
    pub stiffness_n_per_mm: f64,
    /// Bending stiffness EI of the body, N·m².
    pub ei_nm2: f64,
}

impl Default for TendonKinematics {
    fn default() -> Self {
        Self {
            offset_mm: 5.5,
            stiffness_n_per_mm: 5.0,
            ei_nm2: 1.0e-3,
        }
    }
}

impl TendonKinematics {
    /// Tendon travel per radian of tip angle in free bending, mm.
    pub fn mm_per_rad(&self, length_mm: f64) -> f64 {
        let stretch = if self.stiffness_n_per_mm.is_finite() {
            // EI in N·mm² over L·d·k_t in mm·mm·N/mm.
            self.ei_nm2 * 1e6 / (length_mm * self.offset_mm * self.stiffness_n_per_mm)
        } else {
            0.0
        };
        self.offset_mm + stretch
    }

    pub fn validate(&self) -> Result<(), ShapeError> {
        check("offset_mm", self.offset_mm, self.offset_mm > 0.0, "> 0")?;
        check("ei_nm2", self.ei_nm2, self.ei_nm2 > 0.0, "> 0")?;
        if self.stiffness_n_per_mm.is_infinite() && self.stiffness_n_per_mm > 0.0 {
            return Ok(());
        }
        check(
            "stiffness_n_per_mm",
            self.stiffness_n_per_mm,
            self.stiffness_n_per_mm > 0.0,
            "> 0",
        )
    }
}

/// Frames of one approach that the scale fit needs before it is used.
const SCALE_MIN_FRAMES: u32 = 8;
/// Tendon travel the fitted frames must span, mm.
const SCALE_MIN_SPAN_MM: f64 = 1.0;
/// Tip angle below which a frame is not fitted (the take-up, where the tendon is slack), rad.
const SCALE_MIN_ANGLE_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;
/// Motor positions within this of home end an approach: the next one starts a new fit, mm.
const SCALE_HOME_MM: f64 = 0.05;
/// Range of the fitted scale that is believed (δ·pickup within a factor of 2 of nominal).
const SCALE_RANGE: (f64, f64) = (0.5, 2.0);

/// Shape from a stream of frames: [`ShapeParams::reconstruct`] with the fiber's strain scale
/// (δ·pickup, which spreads a few % from run to run as the ribbon reseats in its channel)
/// measured against the tendon's travel.
///
/// With the motor position of each frame, the tip angle from strain is fitted, frame by frame,
/// as a straight line of the tendon travel over the frames of the current approach without
/// contact and past the take-up (|θ| ≥ 5°). Its slope times
/// [`TendonKinematics::mm_per_rad`] is the ratio of the strain's scale to the nominal one;
/// once 8 frames over at least 1 mm of travel give a ratio within 0.5..2, the curvature is
/// divided by it. The motor back home ends the approach (the next starts a new fit; the last
/// scale stays until then). Without motor positions the tracker is the nominal reconstruction.
#[derive(Debug, Clone)]
pub struct ShapeTracker {
    params: ShapeParams,
    kinematics: Option<TendonKinematics>,
    fit: LineFit,
    scale: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct LineFit {
    n: u32,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    min_x: f64,
    max_x: f64,
}

impl LineFit {
    fn add(&mut self, x: f64, y: f64) {
        if self.n == 0 {
            self.min_x = x;
            self.max_x = x;
        }
        self.n += 1;
        self.sx += x;
        self.sy += y;
        self.sxx += x * x;
        self.sxy += x * y;
        self.min_x = self.min_x.min(x);
        self.max_x = self.max_x.max(x);
    }

    fn slope(&self) -> Option<f64> {
        if self.n < SCALE_MIN_FRAMES || self.max_x - self.min_x < SCALE_MIN_SPAN_MM {
            return None;
        }
        let n = f64::from(self.n);
        let den = n * self.sxx - self.sx * self.sx;
        (den > 0.0).then(|| (n * self.sxy - self.sx * self.sy) / den)
    }
}

impl ShapeTracker {
    /// `kinematics: None` keeps the nominal scale whatever the motor does.
    pub fn new(
        params: ShapeParams,
        kinematics: Option<TendonKinematics>,
    ) -> Result<Self, ShapeError> {
        params.validate()?;
        if let Some(k) = &kinematics {
            k.validate()?;
        }
        Ok(Self {
            params,
            kinematics,
            fit: LineFit::default(),
            scale: 1.0,
        })
    }

    pub fn params(&self) -> &ShapeParams {
        &self.params
    }

    /// The strain scale in use relative to the nominal δ·pickup (1 until a fit holds).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The shape of one frame. `motor_mm` is the tendon travel from home of the same moment,
    /// `contact_mm` the estimated contact location (frames with one are not fitted).
    pub fn update(
        &mut self,
        strain_ue: &[f32],
        motor_mm: Option<f64>,
        contact_mm: Option<f64>,
    ) -> Result<Shape, ShapeError> {
        let nominal = self.params.reconstruct(strain_ue, contact_mm)?;
        if let (Some(k), Some(m)) = (self.kinematics, motor_mm.filter(|m| m.is_finite())) {
            let theta = nominal.theta_rad.last().copied().unwrap_or(0.0);
            if m.abs() <= SCALE_HOME_MM {
                self.fit = LineFit::default();
            } else if contact_mm.is_none() && theta.abs() >= SCALE_MIN_ANGLE_RAD {
                self.fit.add(m, theta);
                if let Some(a) = self.fit.slope() {
                    let ratio = a.abs() * k.mm_per_rad(self.params.length_mm);
                    if (SCALE_RANGE.0..=SCALE_RANGE.1).contains(&ratio) {
                        self.scale = ratio;
                    }
                }
            }
        }
        if (self.scale - 1.0).abs() < 1e-12 {
            return Ok(nominal);
        }
        ShapeParams {
            fiber_offset_mm: self.params.fiber_offset_mm * self.scale,
            ..self.params
        }
        .reconstruct(strain_ue, contact_mm)
    }
}

/// Replace the values that are NaN or `masked` by a straight line between the nearest kept
/// neighbours (the nearest one at either end).
fn fill_gaps(v: &mut [f64], masked: impl Fn(usize) -> bool) {
    let keep: Vec<bool> = (0..v.len())
        .map(|i| v.get(i).is_some_and(|x| x.is_finite()) && !masked(i))
        .collect();
    let kept: Vec<usize> = (0..v.len())
        .filter(|&i| keep.get(i) == Some(&true))
        .collect();
    if kept.is_empty() {
        return;
    }
    for i in 0..v.len() {
        if keep.get(i) == Some(&true) {
            continue;
        }
        let j = kept.partition_point(|&k| k < i);
        let value = match (j.checked_sub(1).and_then(|a| kept.get(a)), kept.get(j)) {
            (Some(&a), Some(&b)) => {
                let (va, vb) = (v.get(a).copied(), v.get(b).copied());
                match (va, vb) {
                    #[allow(clippy::cast_precision_loss)]
                    (Some(va), Some(vb)) => va + (vb - va) * (i - a) as f64 / (b - a) as f64,
                    _ => continue,
                }
            }
            (Some(&a), None) => v.get(a).copied().unwrap_or(0.0),
            (None, Some(&b)) => v.get(b).copied().unwrap_or(0.0),
            (None, None) => continue,
        };
        if let Some(x) = v.get_mut(i) {
            *x = value;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(p: &ShapeParams, kappa: impl Fn(f64) -> f64) -> Vec<f32> {
        (0..263)
            .map(|i| {
                let s = p.first_gauge_mm + p.pitch_mm * f64::from(i);
                let b = p.sign * p.fiber_offset_mm * 1e-3 * kappa(s);
                let b = if b < 0.0 { b * p.compression_pickup } else { b };
                let k_tip = kappa(p.length_mm - 1.0).abs();
                #[allow(clippy::cast_possible_truncation)]
                let e = ((b * 1e6) - p.axial_ue_per_inv_m * k_tip) as f32;
                e
            })
            .collect()
    }

    #[test]
    fn a_constant_curvature_gives_the_arc() {
        let p = ShapeParams::default();
        for k in [5.0, -5.0] {
            let shape = p.reconstruct(&frame(&p, |_| k), None).unwrap();
            let l = p.length_mm * 1e-3;
            let (tx, ty) = shape.tip();
            let (ex, ey) = ((k * l).sin() / k * 1e3, (1.0 - (k * l).cos()) / k * 1e3);
            assert!(
                (tx - ex).abs() < 0.05 && (ty - ey).abs() < 0.05,
                "{k}: {tx},{ty} vs {ex},{ey}"
            );
            assert!((shape.axial_ue + p.axial_ue_per_inv_m * 5.0).abs() < 0.01);
            assert!((shape.tip_angle_deg() - (k * l).to_degrees()).abs() < 1e-3);
            assert_eq!(*shape.s_mm.last().unwrap(), p.length_mm);
        }
    }

    #[test]
    fn the_axial_term_matters_and_is_removed() {
        let p = ShapeParams::default();
        let strain = frame(&p, |_| 8.0);
        let with = p.reconstruct(&strain, None).unwrap();
        let without = ShapeParams {
            axial_ue_per_inv_m: 0.0,
            ..p
        }
        .reconstruct(&strain, None)
        .unwrap();
        let l = p.length_mm * 1e-3;
        let ey = (1.0 - (8.0 * l).cos()) / 8.0 * 1e3;
        assert!((with.tip().1 - ey).abs() < 0.05);
        assert!((without.tip().1 - ey).abs() > 1.0, "{}", without.tip().1);
    }

    #[test]
    fn nan_gauges_and_the_contact_imprint_are_bridged() {
        let p = ShapeParams::default();
        let clean = frame(&p, |_| 6.0);
        let mut dirty = clean.clone();
        for (i, e) in dirty.iter_mut().enumerate() {
            let s = p.first_gauge_mm + p.pitch_mm * f64::from(u16::try_from(i).unwrap());
            *e += (1000.0 * (-(s - 100.0).powi(2) / (2.0 * 1.5f64.powi(2))).exp()) as f32;
            if i % 17 == 3 {
                *e = f32::NAN;
            }
        }
        let a = p.reconstruct(&clean, None).unwrap().tip();
        let b = p.reconstruct(&dirty, Some(100.0)).unwrap();
        assert_eq!(b.nan_gauges, 16);
        assert!((a.0 - b.tip().0).abs() < 0.05 && (a.1 - b.tip().1).abs() < 0.05);
        let c = p.reconstruct(&dirty, None).unwrap().tip();
        assert!(
            (a.1 - c.1).abs() > 1.0,
            "the imprint bends a shape that ignores it"
        );
    }

    /// Frames of one approach: free bending past a take-up of 0.4 mm, the tip angle fixed by
    /// the tendon's travel, read by a fiber whose scale is `ratio` times the nominal one.
    fn approach(p: &ShapeParams, k: &TendonKinematics, ratio: f64) -> Vec<(f64, Vec<f32>, f64)> {
        (0..60)
            .map(|i| {
                let travel = 0.15 * f64::from(i);
                let theta = (travel - 0.4).max(0.0) / k.mm_per_rad(p.length_mm);
                let kappa = theta / (p.length_mm * 1e-3);
                let scaled = ShapeParams {
                    fiber_offset_mm: p.fiber_offset_mm * ratio,
                    ..*p
                };
                let l = p.length_mm * 1e-3;
                let tip_y = (1.0 - (kappa * l).cos()) / kappa.max(1e-12) * 1e3;
                (travel, frame(&scaled, |_| kappa), tip_y)
            })
            .collect()
    }

    #[test]
    fn the_tracker_measures_the_strain_scale_against_the_tendon_travel() {
        let p = ShapeParams::default();
        let k = TendonKinematics::default();
        let frames = approach(&p, &k, 1.06);
        let mut tracked = ShapeTracker::new(p, Some(k)).unwrap();
        let mut blind = ShapeTracker::new(p, None).unwrap();
        let (mut err_tracked, mut err_blind) = (0.0f64, 0.0f64);
        for (travel, strain, tip_y) in &frames {
            let a = tracked.update(strain, Some(*travel), None).unwrap();
            let b = blind.update(strain, Some(*travel), None).unwrap();
            err_tracked = (a.tip().1 - tip_y).abs();
            err_blind = (b.tip().1 - tip_y).abs();
        }
        assert!((tracked.scale() - 1.06).abs() < 0.01, "{}", tracked.scale());
        assert!((blind.scale() - 1.0).abs() < 1e-12);
        assert!(err_tracked < 0.3, "tracked tip off by {err_tracked} mm");
        assert!(
            err_blind > 2.0,
            "a 6 % scale error moves the tip: {err_blind} mm"
        );
        // Home ends the approach; a contact frame is not fitted; the scale stays.
        tracked.update(&frames[0].1, Some(0.0), None).unwrap();
        let (t, strain, _) = &frames[40];
        tracked.update(strain, Some(*t + 3.0), Some(100.0)).unwrap();
        assert!((tracked.scale() - 1.06).abs() < 0.01);
        // The next approach, with another scale, is fitted afresh.
        for (travel, strain, _) in &approach(&p, &k, 0.95) {
            tracked.update(strain, Some(*travel), None).unwrap();
        }
        assert!((tracked.scale() - 0.95).abs() < 0.01, "{}", tracked.scale());
    }

    #[test]
    fn bad_kinematics_are_refused_by_name() {
        let k = TendonKinematics {
            offset_mm: -1.0,
            ..TendonKinematics::default()
        };
        assert!(matches!(
            ShapeTracker::new(ShapeParams::default(), Some(k)),
            Err(ShapeError::Parameter {
                name: "offset_mm",
                ..
            })
        ));
        let inextensible = TendonKinematics {
            stiffness_n_per_mm: f64::INFINITY,
            ..TendonKinematics::default()
        };
        assert!(inextensible.validate().is_ok());
        assert!((inextensible.mm_per_rad(170.0) - 5.5).abs() < 1e-12);
    }

    #[test]
    fn bad_input_is_a_typed_error() {
        let p = ShapeParams::default();
        assert_eq!(
            p.reconstruct(&[f32::NAN; 10], None).unwrap_err(),
            ShapeError::AllNan
        );
        let bad = ShapeParams {
            fiber_offset_mm: 0.0,
            ..p
        };
        assert!(matches!(
            bad.reconstruct(&[1.0], None),
            Err(ShapeError::Parameter {
                name: "fiber_offset_mm",
                ..
            })
        ));
        let far = ShapeParams {
            first_gauge_mm: 500.0,
            ..p
        };
        assert!(matches!(
            far.reconstruct(&[1.0], None),
            Err(ShapeError::NoGauge { .. })
        ));
    }
}
