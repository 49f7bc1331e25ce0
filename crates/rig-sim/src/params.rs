//! Every parameter of the rig model, with its default, unit and status.
//!
//! Status words: **paper** (stated in the paper), **literature** (a standard result, not re-read),
//! **derived** (computed from other values), **assumed** (an estimate to calibrate). Names carry
//! their unit (`_mm`, `_n`, `_nm2`, `_s`, `_ue` for microstrain, `_c` for °C). The crate-level
//! documentation has the same table in one place.

use serde::{Deserialize, Serialize};

use crate::error::SimError;

/// Geometry and stiffness of the continuum manipulator (CM) and its notch pattern.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RodParams {
    /// Length L, mm. Default 170 (paper).
    pub length_mm: f64,
    /// Body radius r, mm. Default 7.5 (paper: 15 mm outer diameter).
    pub radius_mm: f64,
    /// Homogenised (harmonic-mean) long-term bending stiffness EI_eff, N·m², including the NiTi
    /// ribbon. Default 1.0e-3 (assumed/derived, range 3e-4..5e-3; physics.md 2.5).
    pub ei_eff_nm2: f64,
    /// Notch pitch p, mm. Default 5 (assumed).
    pub notch_pitch_mm: f64,
    /// Notch width w, mm. Default 2 (assumed). 0 gives a uniform rod.
    pub notch_width_mm: f64,
    /// Offset of the first notch's proximal edge from the base, mm. Default 1.5 (assumed: the
    /// notch centred in each pitch).
    pub notch_offset_mm: f64,
    /// Body stiffness ratio EI_notch/EI_ligament (excluding the ribbon). Default 0.3 (assumed,
    /// range 0.05..1; 1 = uniform).
    pub notch_ratio: f64,
    /// Bending stiffness of the NiTi ribbon, N·m², added to both sections. Default 1.8e-5
    /// (derived: 75 GPa · 0.813 · 0.152³/12 mm⁴).
    pub ribbon_ei_nm2: f64,
    /// Number of integration cells along L. Default 340 (0.5 mm cells, aligned with the default
    /// notch edges; finer than the 0.65 mm gauges).
    pub cells: usize,
}

impl Default for RodParams {
    fn default() -> Self {
        Self {
            length_mm: 170.0,
            radius_mm: 7.5,
            ei_eff_nm2: 1.0e-3,
            notch_pitch_mm: 5.0,
            notch_width_mm: 2.0,
            notch_offset_mm: 1.5,
            notch_ratio: 0.3,
            ribbon_ei_nm2: 1.8e-5,
            cells: 340,
        }
    }
}

/// Tendon routing, ball screw and tendon nuisances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TendonParams {
    /// Tendon offset d from the neutral axis, mm. Default 5.5 (assumed, range 4.5..6.5).
    pub offset_mm: f64,
    /// Tendon axial stiffness k_t (tendon stretch = T/k_t), N/mm. Default 5 (assumed: a
    /// ~0.3 mm braided line of ~0.3 m). `f64::INFINITY` (or a huge value, for JSON) = inextensible.
    pub stiffness_n_per_mm: f64,
    /// Capstan friction coefficient of the tendon in its channel (tension ratio
    /// exp(μ·wrap angle)). Default 0.1 (assumed; calibrated). 0 = frictionless (Rucker–Webster).
    pub friction: f64,
    /// Tendon travel over which the friction direction reverses (Dahl-like hysteresis), mm.
    /// Default 0.15 (assumed).
    pub friction_reversal_mm: f64,
    /// Ball-screw lead, mm of tendon travel per motor revolution. Default 2.0 (assumed; the
    /// paper names a ball screw without its lead).
    pub screw_lead_mm_per_rev: f64,
    /// Motor ticks per revolution. Default 4096 (XM430 datasheet).
    pub ticks_per_rev: f64,
}

impl Default for TendonParams {
    fn default() -> Self {
        Self {
            offset_mm: 5.5,
            stiffness_n_per_mm: 5.0,
            friction: 0.1,
            friction_reversal_mm: 0.15,
            screw_lead_mm_per_rev: 2.0,
            ticks_per_rev: 4096.0,
        }
    }
}

/// The probe (force-gauge tip) and the jig that places it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProbeParams {
    /// Probe radius r_p, mm. Default 2 (assumed; DFG55 tips vary).
    pub radius_mm: f64,
    /// Design contact arc lengths s_k of the 8 jig locations, base to tip, mm. Default
    /// 20, 40, .., 160 (assumed: the paper gives 8 locations, not their spacing).
    pub jig_locations_mm: [f64; 8],
    /// Free tip angle at which contact begins, degrees (the obstacle is placed on the free
    /// shape at this bend). Default 50 (assumed: gives ~4.8 mm of tendon travel to onset,
    /// physics.md 2.7).
    pub onset_tip_angle_deg: f64,
    /// Angle between the gauge axis and the contact normal at onset, degrees (the jig's
    /// adjustable contact angle). Default 0 (assumed).
    pub contact_angle_deg: f64,
    /// Coulomb friction coefficient μ at the probe. Default 0 (physics.md: frictionless).
    pub friction: f64,
    /// Probe and jig compliance along the gauge axis, mm/N. Default 0.2 (assumed: 0.02 mm at
    /// 0.1 N). 0 = rigid.
    pub compliance_mm_per_n: f64,
    /// Per-setup placement error of the probe along the rod (1σ), mm. Default 0.3 (assumed).
    pub placement_sigma_mm: f64,
    /// Per-setup spread of the onset bend (1σ), degrees: each jig position meets the rod at its
    /// own bend. Default 4 (assumed; calibrated, see the crate docs).
    pub onset_sigma_deg: f64,
}

impl Default for ProbeParams {
    fn default() -> Self {
        Self {
            radius_mm: 2.0,
            jig_locations_mm: [20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 160.0],
            onset_tip_angle_deg: 50.0,
            contact_angle_deg: 0.0,
            friction: 0.0,
            compliance_mm_per_n: 0.2,
            placement_sigma_mm: 0.3,
            onset_sigma_deg: 4.0,
        }
    }
}

/// Viscoelastic creep and relaxation of the elastomer: a standard linear solid on EI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViscoParams {
    /// Switch. Default on.
    pub enabled: bool,
    /// Fraction β of the instantaneous stiffness carried by the relaxing branch. The
    /// instantaneous stiffness is EI/(1−β), the long-term stiffness EI. Default 0.15 (assumed;
    /// TangoBlack is markedly viscoelastic).
    pub fraction: f64,
    /// Relaxation time τ, s. Default 3 (assumed).
    pub tau_s: f64,
}

impl Default for ViscoParams {
    fn default() -> Self {
        Self {
            enabled: true,
            fraction: 0.15,
            tau_s: 3.0,
        }
    }
}

/// Fiber (shape-sensing assembly) strain model, physics.md 2.6.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FiberParams {
    /// Number of gauges. Default 263 (paper).
    pub gauges: usize,
    /// Gauge pitch and length, mm. Default 0.65 (paper).
    pub pitch_mm: f64,
    /// Nominal arc length of the centre of gauge 0, mm. Default 0.325 (gauge 0 starts at the
    /// base).
    pub first_centre_mm: f64,
    /// Registration offset between gauge index and arc length (1σ, fixed per rig seed), mm.
    /// Default 1.0 (physics.md 2.6).
    pub registration_sigma_mm: f64,
    /// Fiber offset δ from the ribbon's neutral axis, mm. Default 0.16 (assumed/derived, range
    /// 0.12..0.25).
    pub delta_mm: f64,
    /// Strain sign s_f for positive curvature (toward +y). +1: `cv` tests (bending toward +y)
    /// read tensile, as the paper labels them. Default +1.
    pub sign: f64,
    /// Fraction of the notch-periodic curvature ripple the fiber sees (0 = homogenised rod,
    /// 1 = the body's full notch ripple). Default 0.05 (assumed; the ribbon and the gauge
    /// averaging smooth it; unknown on the real rig).
    pub ripple: f64,
    /// Fraction of compressive bending strain the fiber picks up (the ribbon can lift and
    /// slide in its 1.3 × 0.6 mm channel when compressed; the paper reports weaker contrast on
    /// the compressive side). Default 0.85 (assumed). 1 = symmetric.
    pub compression_transfer: f64,
    /// Axial coupling α: ε_ax = −α·T/EA_ribbon. Default 0.5 (assumed, range 0..1).
    pub axial_coupling: f64,
    /// Ribbon axial stiffness EA, N. Default 9300 (derived: 75 GPa · 0.152 · 0.813 mm²).
    pub ribbon_ea_n: f64,
    /// Local bending of the ribbon under the probe (physics.md 2.6, beam on an elastic
    /// foundation): the share of the contact force that reaches the ribbon through the
    /// elastomer around the contact point. The ribbon then bends locally as an infinite beam on
    /// a Winkler foundation, `M(x) = share·P/(4β)·e^(−β|x|)(cos β|x| − sin β|x|)`, and the fiber
    /// reads `δ·M/EI_ribbon` on top of the global bending, a sharp peak at the contact point
    /// that grows with the force. Default 0.1 (assumed; calibrated, see the crate docs). 0 = off.
    pub contact_share: f64,
    /// Characteristic length 1/β of that local bending, mm: `(4·EI_ribbon/k)^(1/4)` for a
    /// foundation modulus k. Default 3.5 (derived: EI_ribbon 18 N·mm² on k ≈ 0.5 N/mm², a
    /// ~1 MPa elastomer of a few mm over a 1.3 mm wide ribbon).
    pub contact_length_mm: f64,
    /// Tensile imprint of the probe on the fiber, µε per N of normal contact force at the
    /// contact point. The probe presses the channel wall onto the fiber, which is pushed
    /// into its channel and stretched along the pressed length whatever the bending direction:
    /// a tensile peak under the contact point, the same on both sides. Phenomenological (not in
    /// physics.md); default 12000, i.e. 1200 µε at the protocol's 0.10 N stop (assumed;
    /// calibrated: without it no bending-only signature lets the paper's CNN place contact at a
    /// jig location it was not trained on, see the crate docs). 0 = off.
    pub imprint_ue_per_n: f64,
    /// Width (1σ, Gaussian along the fiber) of that imprint, mm. Default 1.5 (assumed: the
    /// ~2.65 mm probe footprint the paper names, spread through the channel wall).
    pub imprint_sigma_mm: f64,
}

impl Default for FiberParams {
    fn default() -> Self {
        Self {
            gauges: 263,
            pitch_mm: 0.65,
            first_centre_mm: 0.325,
            registration_sigma_mm: 1.0,
            delta_mm: 0.16,
            sign: 1.0,
            ripple: 0.05,
            compression_transfer: 0.85,
            axial_coupling: 0.5,
            ribbon_ea_n: 9300.0,
            contact_share: 0.1,
            contact_length_mm: 3.5,
            imprint_ue_per_n: 12000.0,
            imprint_sigma_mm: 1.5,
        }
    }
}

/// ODiSI-like measurement noise, physics.md 2.9 (all assumed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OdisiNoiseParams {
    /// Switch for all of the below. Default on.
    pub enabled: bool,
    /// White noise per gauge at 0.65 mm, µε (1σ; scales as 1/√(gauge length)). Default 4.
    pub white_ue: f64,
    /// Outlier probability per gauge per frame. Default 1e-3.
    pub outlier_prob: f64,
    /// Outlier magnitude range, µε (uniform, random sign). Default 50..500.
    pub outlier_min_ue: f64,
    /// See `outlier_min_ue`.
    pub outlier_max_ue: f64,
    /// Base NaN-dropout probability per gauge per frame. Default 2e-4.
    pub dropout_prob: f64,
    /// Strain gradient at which the dropout probability has grown e-fold, µε/mm. Default 200.
    pub dropout_gradient_ue_per_mm: f64,
    /// Nominal quality factor of a good gauge. Default 0.95 (assumed scale 0..1).
    pub quality_nominal: f64,
    /// Timestamp jitter (1σ) of the device clock, ms. Default 2.
    pub timestamp_jitter_ms: f64,
    /// Probability that a frame is missed (its sequence number is skipped). Default 2e-3.
    pub missed_frame_prob: f64,
}

impl Default for OdisiNoiseParams {
    fn default() -> Self {
        Self {
            enabled: true,
            white_ue: 4.0,
            outlier_prob: 1e-3,
            outlier_min_ue: 50.0,
            outlier_max_ue: 500.0,
            dropout_prob: 2e-4,
            dropout_gradient_ue_per_mm: 200.0,
            quality_nominal: 0.95,
            timestamp_jitter_ms: 2.0,
            missed_frame_prob: 2e-3,
        }
    }
}

/// Slow drifts and offsets of the strain reading.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DriftParams {
    /// Switch for temperature drift. Default on.
    pub thermal_enabled: bool,
    /// Apparent strain per °C, µε/°C. Default 15 (literature/assumed, range 8..20).
    pub apparent_ue_per_c: f64,
    /// Random-walk size of the room temperature over one run (1σ over 60 s), °C. Default 0.4.
    pub thermal_walk_c: f64,
    /// Fraction of the temperature change that appears as a linear gradient along the
    /// fiber (end to end). Default 0.3 (assumed).
    pub thermal_gradient: f64,
    /// Switch for the tare residual pattern and re-tare error. Default on.
    pub tare_enabled: bool,
    /// RMS of the fixed smooth residual pattern (per rig seed), µε. Default 20.
    pub tare_residual_ue: f64,
    /// RMS of the per-run re-tare error (smooth), µε. Default 15 (assumed; calibrated).
    pub retare_ue: f64,
    /// Wander of the compressive reading (ribbon sliding in its channel): a smooth pattern
    /// along the fiber with a random-walk amplitude, µε per 1000 µε of compressive bending
    /// strain (1σ). Default 40 (assumed; calibrated). 0 = off.
    pub compression_wander_ue: f64,
    /// Correlation time of that wander, s. Default 2 (assumed).
    pub compression_wander_tau_s: f64,
    /// Switch for ribbon stick-slip. Default on.
    pub stick_slip_enabled: bool,
    /// Strain the ribbon can lag its slide target before it slips, µε. Default 12 (assumed).
    pub stick_slip_threshold_ue: f64,
}

impl Default for DriftParams {
    fn default() -> Self {
        Self {
            thermal_enabled: true,
            apparent_ue_per_c: 15.0,
            thermal_walk_c: 0.4,
            thermal_gradient: 0.3,
            tare_enabled: true,
            tare_residual_ue: 20.0,
            retare_ue: 15.0,
            compression_wander_ue: 40.0,
            compression_wander_tau_s: 2.0,
            stick_slip_enabled: true,
            stick_slip_threshold_ue: 12.0,
        }
    }
}

/// Run-to-run and setup-to-setup spread of the mechanics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpreadParams {
    /// Switch. Default on.
    pub enabled: bool,
    /// Relative spread of EI per run (1σ). Default 0.05 (assumed; calibrated).
    pub ei_rel: f64,
    /// Relative spread of the tendon offset d per run (1σ). Default 0.015 (assumed).
    pub d_rel: f64,
    /// Relative spread of δ per run (1σ). Default 0.05 (assumed; calibrated).
    pub delta_rel: f64,
    /// Tendon take-up per run, mm: the ball screw travels `|N(0, 1)|·takeup_mm` before the
    /// tendon starts to pull (the line reseats on its anchors and creeps between
    /// repetitions), so each repetition meets the probe at its own motor position. Default
    /// 0.5 (assumed; calibrated, see the crate docs). 0 = off.
    pub takeup_mm: f64,
}

impl Default for SpreadParams {
    fn default() -> Self {
        Self {
            enabled: true,
            ei_rel: 0.05,
            d_rel: 0.015,
            delta_rel: 0.05,
            takeup_mm: 0.5,
        }
    }
}

/// Force-gauge reading model (physics.md 2.10): the values of the `gauge` crate's simulated
/// DFG55 ([`gauge::sim::SimGauge`]) that the virtual rig sets, in real time and in batch mode
/// alike. The model itself (internal samples with noise, the `FLTP` moving average, tare,
/// quantisation) is the gauge crate's; the defaults are its power-on defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GaugeParams {
    /// Resolution (quantisation step), N. Default 0.001 (10 N model, assumed).
    pub resolution_n: f64,
    /// White noise per internal sample (1σ), N. Default 0.003 (assumed, 0.002..0.005;
    /// calibrated, see the crate docs).
    pub noise_n: f64,
    /// Moving-average filter exponent of the current reading, `FLTPn` (2ⁿ internal samples).
    /// Default 0 (the simulated gauge's power-on value; the recorder leaves it).
    pub filter_exponent: u32,
    /// Internal sampling rate, Hz. Default 7000 (Series 5, from memory).
    pub internal_rate_hz: f64,
}

impl Default for GaugeParams {
    fn default() -> Self {
        let g = gauge::sim::SimConfig::default();
        Self {
            resolution_n: g.capacity.resolution_n,
            noise_n: g.noise_sigma_n,
            filter_exponent: u32::from(g.filter_current),
            internal_rate_hz: g.sample_rate_hz,
        }
    }
}

impl GaugeParams {
    /// `base` with this reading model: noise, filter, sampling rate, resolution (the other
    /// settings, e.g. the serial-line timing, stay as given).
    pub fn sim_config(&self, base: gauge::sim::SimConfig) -> gauge::sim::SimConfig {
        gauge::sim::SimConfig {
            capacity: gauge::sim::Capacity {
                resolution_n: self.resolution_n,
                ..base.capacity
            },
            noise_sigma_n: self.noise_n,
            filter_current: u8::try_from(self.filter_exponent).unwrap_or(u8::MAX),
            sample_rate_hz: self.internal_rate_hz,
            ..base
        }
    }
}

/// Motion-capture marker model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MarkerParams {
    /// Marker height above the centreline (+z), mm. Default 12.2 (7.5 body + 4.7 marker radius).
    pub height_mm: f64,
    /// Position noise (1σ per axis), mm. Default 0.15 (assumed, Vicon Vero class).
    pub noise_mm: f64,
    /// Probability a marker is occluded in a frame. Default 0.01 (assumed).
    pub occlusion_prob: f64,
    /// Probability an occlusion persists to the next frame. Default 0.7 (assumed).
    pub occlusion_persist: f64,
    /// World-frame position of the manipulator base centre, mm. Default (250, 400, 100).
    pub world_origin_mm: [f64; 3],
    /// Rotation of the base frame about world z, degrees. Default 30.
    pub world_yaw_deg: f64,
}

impl Default for MarkerParams {
    fn default() -> Self {
        Self {
            height_mm: mocap::RigGeometry::default().marker_height_mm,
            noise_mm: 0.15,
            occlusion_prob: 0.01,
            occlusion_persist: 0.7,
            world_origin_mm: [250.0, 400.0, 100.0],
            world_yaw_deg: 30.0,
        }
    }
}

/// How the batch mode runs the protocol in simulated time: the rates at which `clf-rig record`
/// sees its devices and the servo's motion profile. The protocol itself is
/// [`experiment::ProtocolParams`] ([`RigParams::protocol`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BatchParams {
    /// Output frame rate, Hz. Default 20 (paper).
    pub rate_hz: f64,
    /// Mechanics step, s. Default 0.02 (one servo read period; 10 µm of travel at the
    /// 0.5 mm/s approach).
    pub mechanics_step_s: f64,
    /// Servo state reads, Hz. Default 50 (`clf-rig record` at 57 600 baud).
    pub servo_poll_hz: f64,
    /// Gauge readings, Hz. Default 400 (`clf-rig record` polls as fast as the gauge answers:
    /// about 350 readings/s from the virtual rig's gauge at 115 200 baud with its 1 ms reply
    /// latency).
    pub gauge_poll_hz: f64,
    /// Profile Acceleration(108) of the servo, raw units (214.577 rev/min²). Default 100
    /// (`motor.profile_acceleration`).
    pub profile_acceleration: u32,
    /// Time the gauge samples at rest before it is tared, s. Default 0.1.
    pub tare_after_s: f64,
}

impl Default for BatchParams {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            mechanics_step_s: 0.02,
            servo_poll_hz: 50.0,
            gauge_poll_hz: 400.0,
            profile_acceleration: 100,
            tare_after_s: 0.1,
        }
    }
}

/// All parameters of the rig model.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct RigParams {
    /// Rod geometry and stiffness.
    pub rod: RodParams,
    /// Tendon, ball screw and tendon friction.
    pub tendon: TendonParams,
    /// Probe and jig.
    pub probe: ProbeParams,
    /// Viscoelasticity.
    pub visco: ViscoParams,
    /// Fiber strain model.
    pub fiber: FiberParams,
    /// ODiSI noise.
    pub odisi: OdisiNoiseParams,
    /// Drifts and offsets.
    pub drift: DriftParams,
    /// Run-to-run spread.
    pub spread: SpreadParams,
    /// Force-gauge reading model.
    pub gauge: GaugeParams,
    /// Markers.
    pub markers: MarkerParams,
    /// The experiment protocol (the `experiment` crate's, the values `clf-rig record` runs).
    pub protocol: experiment::ProtocolParams,
    /// How the batch mode runs it in simulated time.
    pub batch: BatchParams,
}

fn positive(name: &'static str, value: f64) -> Result<(), SimError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SimError::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}

fn non_negative(name: &'static str, value: f64) -> Result<(), SimError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SimError::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

fn probability(name: &'static str, value: f64) -> Result<(), SimError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(SimError::InvalidParameter {
            name,
            value,
            reason: "must be a probability in [0, 1]",
        })
    }
}

impl RigParams {
    /// The ideal rig: no nuisances, no noise, no spread, frictionless, rigid probe, uniform
    /// inextensible tendon. The mechanics checks use it.
    pub fn ideal() -> Self {
        let mut p = Self::default();
        p.tendon.friction = 0.0;
        // Effectively inextensible, and representable in JSON (infinity is not).
        p.tendon.stiffness_n_per_mm = 1e12;
        p.probe.compliance_mm_per_n = 0.0;
        p.probe.placement_sigma_mm = 0.0;
        p.probe.onset_sigma_deg = 0.0;
        p.visco.enabled = false;
        p.fiber.registration_sigma_mm = 0.0;
        p.fiber.axial_coupling = 0.0;
        p.fiber.ripple = 0.0;
        p.fiber.compression_transfer = 1.0;
        p.fiber.contact_share = 0.0;
        p.fiber.imprint_ue_per_n = 0.0;
        p.drift.compression_wander_ue = 0.0;
        p.odisi.enabled = false;
        p.drift.thermal_enabled = false;
        p.drift.tare_enabled = false;
        p.drift.stick_slip_enabled = false;
        p.spread.enabled = false;
        p.gauge.noise_n = 0.0;
        p.gauge.resolution_n = 0.0;
        p.gauge.filter_exponent = 0;
        p.markers.noise_mm = 0.0;
        p.markers.occlusion_prob = 0.0;
        p
    }

    /// Check every parameter; the error names the first bad one.
    pub fn validate(&self) -> Result<(), SimError> {
        let r = &self.rod;
        positive("rod.length_mm", r.length_mm)?;
        positive("rod.radius_mm", r.radius_mm)?;
        positive("rod.ei_eff_nm2", r.ei_eff_nm2)?;
        positive("rod.notch_pitch_mm", r.notch_pitch_mm)?;
        non_negative("rod.notch_width_mm", r.notch_width_mm)?;
        if r.notch_width_mm >= r.notch_pitch_mm {
            return Err(SimError::InvalidParameter {
                name: "rod.notch_width_mm",
                value: r.notch_width_mm,
                reason: "must be smaller than the notch pitch",
            });
        }
        non_negative("rod.notch_offset_mm", r.notch_offset_mm)?;
        positive("rod.notch_ratio", r.notch_ratio)?;
        if r.notch_ratio > 1.0 {
            return Err(SimError::InvalidParameter {
                name: "rod.notch_ratio",
                value: r.notch_ratio,
                reason: "a notch cannot be stiffer than the ligament (must be <= 1)",
            });
        }
        non_negative("rod.ribbon_ei_nm2", r.ribbon_ei_nm2)?;
        if r.ribbon_ei_nm2 >= r.ei_eff_nm2 {
            return Err(SimError::InvalidParameter {
                name: "rod.ribbon_ei_nm2",
                value: r.ribbon_ei_nm2,
                reason: "the ribbon alone cannot be stiffer than the whole rod",
            });
        }
        #[allow(clippy::cast_precision_loss)] // cell counts are small
        if r.cells < 16 || r.cells > 100_000 {
            return Err(SimError::InvalidParameter {
                name: "rod.cells",
                value: r.cells as f64,
                reason: "must be in 16..=100000",
            });
        }
        let t = &self.tendon;
        positive("tendon.offset_mm", t.offset_mm)?;
        if t.stiffness_n_per_mm.is_nan() || t.stiffness_n_per_mm <= 0.0 {
            return Err(SimError::InvalidParameter {
                name: "tendon.stiffness_n_per_mm",
                value: t.stiffness_n_per_mm,
                reason: "must be > 0 (infinity = inextensible)",
            });
        }
        non_negative("tendon.friction", t.friction)?;
        positive("tendon.friction_reversal_mm", t.friction_reversal_mm)?;
        positive("tendon.screw_lead_mm_per_rev", t.screw_lead_mm_per_rev)?;
        positive("tendon.ticks_per_rev", t.ticks_per_rev)?;
        let p = &self.probe;
        positive("probe.radius_mm", p.radius_mm)?;
        for &s in &p.jig_locations_mm {
            if !(s > 0.0 && s < r.length_mm) {
                return Err(SimError::InvalidParameter {
                    name: "probe.jig_locations_mm",
                    value: s,
                    reason: "every jig location must lie strictly inside the rod",
                });
            }
        }
        if !(p.onset_tip_angle_deg > 0.0 && p.onset_tip_angle_deg < 160.0) {
            return Err(SimError::InvalidParameter {
                name: "probe.onset_tip_angle_deg",
                value: p.onset_tip_angle_deg,
                reason: "must be in (0, 160) degrees",
            });
        }
        if p.contact_angle_deg.is_nan() || p.contact_angle_deg.abs() >= 80.0 {
            return Err(SimError::InvalidParameter {
                name: "probe.contact_angle_deg",
                value: p.contact_angle_deg,
                reason: "must be within ±80 degrees of the contact normal",
            });
        }
        non_negative("probe.friction", p.friction)?;
        non_negative("probe.compliance_mm_per_n", p.compliance_mm_per_n)?;
        non_negative("probe.placement_sigma_mm", p.placement_sigma_mm)?;
        non_negative("probe.onset_sigma_deg", p.onset_sigma_deg)?;
        if self.visco.enabled {
            if !(0.0..0.9).contains(&self.visco.fraction) {
                return Err(SimError::InvalidParameter {
                    name: "visco.fraction",
                    value: self.visco.fraction,
                    reason: "must be in [0, 0.9)",
                });
            }
            positive("visco.tau_s", self.visco.tau_s)?;
        }
        let f = &self.fiber;
        #[allow(clippy::cast_precision_loss)]
        if f.gauges == 0 || f.gauges > 100_000 {
            return Err(SimError::InvalidParameter {
                name: "fiber.gauges",
                value: f.gauges as f64,
                reason: "must be in 1..=100000",
            });
        }
        positive("fiber.pitch_mm", f.pitch_mm)?;
        non_negative("fiber.registration_sigma_mm", f.registration_sigma_mm)?;
        positive("fiber.delta_mm", f.delta_mm)?;
        if f.sign != 1.0 && f.sign != -1.0 {
            return Err(SimError::InvalidParameter {
                name: "fiber.sign",
                value: f.sign,
                reason: "must be +1 or -1",
            });
        }
        non_negative("fiber.ripple", f.ripple)?;
        non_negative("fiber.axial_coupling", f.axial_coupling)?;
        if !(f.compression_transfer > 0.0 && f.compression_transfer <= 1.0) {
            return Err(SimError::InvalidParameter {
                name: "fiber.compression_transfer",
                value: f.compression_transfer,
                reason: "must be in (0, 1]",
            });
        }
        positive("fiber.ribbon_ea_n", f.ribbon_ea_n)?;
        non_negative("fiber.contact_share", f.contact_share)?;
        positive("fiber.contact_length_mm", f.contact_length_mm)?;
        non_negative("fiber.imprint_ue_per_n", f.imprint_ue_per_n)?;
        positive("fiber.imprint_sigma_mm", f.imprint_sigma_mm)?;
        let o = &self.odisi;
        non_negative("odisi.white_ue", o.white_ue)?;
        probability("odisi.outlier_prob", o.outlier_prob)?;
        non_negative("odisi.outlier_min_ue", o.outlier_min_ue)?;
        if o.outlier_max_ue < o.outlier_min_ue {
            return Err(SimError::InvalidParameter {
                name: "odisi.outlier_max_ue",
                value: o.outlier_max_ue,
                reason: "must be >= outlier_min_ue",
            });
        }
        probability("odisi.dropout_prob", o.dropout_prob)?;
        positive(
            "odisi.dropout_gradient_ue_per_mm",
            o.dropout_gradient_ue_per_mm,
        )?;
        probability("odisi.quality_nominal", o.quality_nominal)?;
        non_negative("odisi.timestamp_jitter_ms", o.timestamp_jitter_ms)?;
        probability("odisi.missed_frame_prob", o.missed_frame_prob)?;
        let d = &self.drift;
        non_negative("drift.apparent_ue_per_c", d.apparent_ue_per_c)?;
        non_negative("drift.thermal_walk_c", d.thermal_walk_c)?;
        non_negative("drift.thermal_gradient", d.thermal_gradient)?;
        non_negative("drift.tare_residual_ue", d.tare_residual_ue)?;
        non_negative("drift.retare_ue", d.retare_ue)?;
        non_negative("drift.stick_slip_threshold_ue", d.stick_slip_threshold_ue)?;
        non_negative("drift.compression_wander_ue", d.compression_wander_ue)?;
        positive("drift.compression_wander_tau_s", d.compression_wander_tau_s)?;
        let s = &self.spread;
        for (name, v) in [
            ("spread.ei_rel", s.ei_rel),
            ("spread.d_rel", s.d_rel),
            ("spread.delta_rel", s.delta_rel),
        ] {
            if !(0.0..0.3).contains(&v) {
                return Err(SimError::InvalidParameter {
                    name,
                    value: v,
                    reason: "must be in [0, 0.3)",
                });
            }
        }
        non_negative("spread.takeup_mm", s.takeup_mm)?;
        let g = &self.gauge;
        non_negative("gauge.resolution_n", g.resolution_n)?;
        non_negative("gauge.noise_n", g.noise_n)?;
        if g.filter_exponent > 10 {
            return Err(SimError::InvalidParameter {
                name: "gauge.filter_exponent",
                value: f64::from(g.filter_exponent),
                reason: "must be 0..=10 (FLTPn)",
            });
        }
        positive("gauge.internal_rate_hz", g.internal_rate_hz)?;
        let m = &self.markers;
        non_negative("markers.height_mm", m.height_mm)?;
        non_negative("markers.noise_mm", m.noise_mm)?;
        probability("markers.occlusion_prob", m.occlusion_prob)?;
        probability("markers.occlusion_persist", m.occlusion_persist)?;
        let pr = &self.protocol.procedure;
        positive(
            "protocol.procedure.approach_speed_mm_s",
            pr.approach_speed_mm_s,
        )?;
        positive("protocol.procedure.return_speed_mm_s", pr.return_speed_mm_s)?;
        positive("protocol.procedure.stop_force_n", pr.stop_force_n)?;
        positive(
            "protocol.procedure.contact_threshold_n",
            pr.contact_threshold_n,
        )?;
        non_negative("protocol.procedure.settle_s", pr.settle_s)?;
        positive("protocol.procedure.max_approach_mm", pr.max_approach_mm)?;
        positive(
            "protocol.procedure.return_tolerance_mm",
            pr.return_tolerance_mm,
        )?;
        if pr.repetitions == 0 {
            return Err(SimError::InvalidParameter {
                name: "protocol.procedure.repetitions",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        positive(
            "protocol.hard_force_limit_n",
            self.protocol.hard_force_limit_n,
        )?;
        positive("protocol.approach_lead_s", self.protocol.approach_lead_s)?;
        let b = &self.batch;
        positive("batch.rate_hz", b.rate_hz)?;
        positive("batch.mechanics_step_s", b.mechanics_step_s)?;
        positive("batch.servo_poll_hz", b.servo_poll_hz)?;
        positive("batch.gauge_poll_hz", b.gauge_poll_hz)?;
        positive(
            "batch.profile_acceleration",
            f64::from(b.profile_acceleration),
        )?;
        non_negative("batch.tare_after_s", b.tare_after_s)?;
        Ok(())
    }
}
