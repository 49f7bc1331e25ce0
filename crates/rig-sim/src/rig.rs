//! The rig: mechanics with memory (viscoelasticity, tendon friction, stick-slip, drift), the
//! obstacle placed per test id, and every sensor read from the current equilibrium.
//!
//! A [`Rig`] is advanced by [`Rig::step`] with a time step and the motor's tendon travel; it
//! keeps every nuisance state between steps, so the same sequence of calls with the same seed
//! gives the same numbers, bit for bit. Randomness comes from separate ChaCha8 streams per
//! purpose (setup, run, strain noise, markers), each seeded from the rig seed, the test id and
//! the repetition, so changing the output rate or switching markers off does not change the
//! mechanics of a run.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::geometry::{Placement, Side, TestId};
use crate::params::RigParams;
use crate::rod::{Actuation, Equilibrium, Obstacle, Rod, Slip, SolverState, solve};
use crate::sensor::{
    ContactBending, ContactImprint, FiberScale, GaugeLayout, NoiseReport, apply_odisi_noise,
    bending_strain, smooth_pattern,
};

/// Random stream ids (mixed into the seed).
#[derive(Clone, Copy)]
enum Stream {
    Rig = 1,
    Setup = 2,
    Run = 3,
    Strain = 4,
    Markers = 5,
    Gauge = 6,
}

/// A deterministic generator for one purpose: SplitMix64 of the seed and the context.
pub(crate) fn stream_rng(seed: u64, stream: u64, a: u64, b: u64) -> ChaCha8Rng {
    let mut z = seed ^ 0x9E37_79B9_7F4A_7C15;
    for v in [stream, a, b] {
        z = z
            .wrapping_add(v.wrapping_mul(0xBF58_476D_1CE4_E5B9))
            .wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    ChaCha8Rng::seed_from_u64(z)
}

fn test_code(test: Option<TestId>) -> u64 {
    test.map_or(0, |t| {
        let side = match t.side() {
            Side::Convex => 0,
            Side::Concave => 1,
        };
        1 + side * 8 + u64::from(t.location())
    })
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// Ground truth of one step, for labels and logging (`/sim/truth`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The rod touches the probe (normal force > 0).
    pub in_contact: bool,
    /// True rolling contact point, mm (NaN without contact).
    pub s_c_mm: f64,
    /// Design contact location s_k of the current setup, mm (NaN without an obstacle).
    pub design_s_mm: f64,
    /// Normal contact force, N.
    pub normal_force_n: f64,
    /// Force along the gauge axis (compression positive), N: what an ideal gauge reads.
    pub axial_force_n: f64,
    /// Tendon tension at the motor, N.
    pub tension_n: f64,
    /// Tip angle, degrees.
    pub tip_angle_deg: f64,
    /// Tendon travel at the motor, mm.
    pub travel_mm: f64,
    /// Tip position in the base frame (x along the base's axis, y toward positive bending),
    /// mm: what a shape reconstructed from the strain is scored against.
    #[serde(default)]
    pub tip_x_mm: f64,
    #[serde(default)]
    pub tip_y_mm: f64,
}

/// One motion-capture marker in the world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MarkerSample {
    /// Name (`base_1..3`, `cm_1..9`, `mount_1..3`).
    pub name: String,
    /// Position, mm, world frame (NaN when occluded).
    pub position_mm: [f64; 3],
    /// Occluded in this frame.
    pub occluded: bool,
}

#[derive(Debug, Clone)]
struct Setup {
    test: TestId,
    placement: Placement,
    obstacle: Obstacle,
}

#[derive(Debug, Clone)]
struct RunState {
    repetition: u32,
    rod: Rod,
    offset_m: f64,
    delta_mm: f64,
    /// Motor travel before the tendon pulls this run, mm.
    takeup_mm: f64,
    retare_ue: Vec<f64>,
    wander_pattern: Vec<f64>,
    rng: ChaCha8Rng,
}

/// The rig model (see the module docs).
#[derive(Debug, Clone)]
pub struct Rig {
    params: RigParams,
    seed: u64,
    layout: GaugeLayout,
    tare_ue: Vec<f64>,
    nominal_rod: Rod,
    setup: Option<Setup>,
    run: RunState,
    solver: SolverState,
    visc_fraction: f64,
    visc_kappa: Vec<f64>,
    visc_incr: Vec<f64>,
    friction_dir: f64,
    travel_mm: f64,
    /// Surface coordinate of the last step's contact, m (NaN out of contact): the reference
    /// of the probe friction's slip.
    last_surface_m: f64,
    stick_slip_ue: f64,
    temperature_c: f64,
    wander: f64,
    eq: Equilibrium,
    time_s: f64,
    strain_rng: ChaCha8Rng,
    marker_rng: ChaCha8Rng,
    occluded: Vec<bool>,
    scratch: Vec<f64>,
}

impl Rig {
    /// A rig with the given parameters and seed, no obstacle, run 1 started, at home.
    pub fn new(params: RigParams, seed: u64) -> Result<Self, SimError> {
        params.validate()?;
        let mut rng = stream_rng(seed, Stream::Rig as u64, 0, 0);
        let registration = params.fiber.registration_sigma_mm * normal(&mut rng);
        let layout = GaugeLayout::new(&params.fiber, registration);
        let tare_ue = if params.drift.tare_enabled {
            smooth_pattern(&mut rng, &layout.centres_mm, params.drift.tare_residual_ue)
        } else {
            vec![0.0; layout.centres_mm.len()]
        };
        let visc_fraction = if params.visco.enabled {
            params.visco.fraction
        } else {
            0.0
        };
        let nominal_rod = Rod::new(&params.rod, 1.0, 0.0)?;
        let cells = params.rod.cells;
        let run = RunState {
            repetition: 1,
            rod: Rod::new(&params.rod, 1.0, visc_fraction)?,
            offset_m: params.tendon.offset_mm * 1e-3,
            delta_mm: params.fiber.delta_mm,
            takeup_mm: 0.0,
            retare_ue: vec![0.0; layout.centres_mm.len()],
            wander_pattern: vec![0.0; layout.centres_mm.len()],
            rng: stream_rng(seed, Stream::Run as u64, 0, 1),
        };
        let mut rig = Self {
            strain_rng: stream_rng(seed, Stream::Strain as u64, 0, 1),
            marker_rng: stream_rng(seed, Stream::Markers as u64, 0, 1),
            params,
            seed,
            layout,
            tare_ue,
            nominal_rod,
            setup: None,
            run,
            solver: SolverState::default(),
            visc_fraction,
            visc_kappa: vec![0.0; cells],
            visc_incr: vec![0.0; cells],
            friction_dir: -1.0,
            travel_mm: 0.0,
            last_surface_m: f64::NAN,
            stick_slip_ue: 0.0,
            temperature_c: 0.0,
            wander: 0.0,
            eq: Equilibrium::default(),
            time_s: 0.0,
            occluded: vec![false; 15],
            scratch: Vec::new(),
        };
        rig.start_run(1)?;
        Ok(rig)
    }

    /// The parameters.
    pub fn params(&self) -> &RigParams {
        &self.params
    }
    /// The seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// Gauge layout (registration offset applied).
    pub fn layout(&self) -> &GaugeLayout {
        &self.layout
    }
    /// Current test id, if an obstacle is placed.
    pub fn test(&self) -> Option<TestId> {
        self.setup.as_ref().map(|s| s.test)
    }
    /// Current probe placement, if any.
    pub fn placement(&self) -> Option<&Placement> {
        self.setup.as_ref().map(|s| &s.placement)
    }
    /// Current repetition.
    pub fn repetition(&self) -> u32 {
        self.run.repetition
    }
    /// The current equilibrium.
    pub fn equilibrium(&self) -> &Equilibrium {
        &self.eq
    }
    /// The rod of the current run.
    pub fn rod(&self) -> &Rod {
        &self.run.rod
    }
    /// Tendon travel, mm.
    pub fn travel_mm(&self) -> f64 {
        self.travel_mm
    }
    /// Simulated time since the run started, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
    /// Motor position in ticks for a tendon travel (ball screw, 4096 ticks/rev by default).
    pub fn travel_to_ticks(&self, travel_mm: f64) -> f64 {
        travel_mm / self.params.tendon.screw_lead_mm_per_rev * self.params.tendon.ticks_per_rev
    }
    /// Tendon travel for a motor position in ticks.
    pub fn ticks_to_travel(&self, ticks: f64) -> f64 {
        ticks / self.params.tendon.ticks_per_rev * self.params.tendon.screw_lead_mm_per_rev
    }

    /// Place the probe for `test` (or remove it with `None`), as the operator does between
    /// tests. The placement error is drawn from the setup stream of (seed, test id), so a
    /// given test id always lands in the same place for a seed.
    pub fn set_test(&mut self, test: Option<TestId>) -> Result<(), SimError> {
        self.setup = match test {
            None => None,
            Some(t) => {
                let mut rng = stream_rng(self.seed, Stream::Setup as u64, test_code(test), 0);
                let pp = &self.params.probe;
                let s_k = pp.jig_locations_mm[t.index()];
                let s = s_k + pp.placement_sigma_mm * normal(&mut rng);
                let onset =
                    (pp.onset_tip_angle_deg + pp.onset_sigma_deg * normal(&mut rng)).to_radians();
                let reach = (self.params.rod.radius_mm + pp.radius_mm) * 1e-3;
                let mut placement = Placement::on_free_shape(
                    &self.nominal_rod,
                    t.side(),
                    self.params.tendon.offset_mm * 1e-3,
                    s,
                    onset,
                    reach,
                    pp.contact_angle_deg.to_radians(),
                );
                placement.design_s_mm = s_k;
                let obstacle = placement.obstacle(reach, pp.compliance_mm_per_n * 1e-3);
                Some(Setup {
                    test: t,
                    placement,
                    obstacle,
                })
            }
        };
        self.solver.reset();
        Ok(())
    }

    /// Start repetition `repetition` of the current setup: draw this run's spread of EI, d and
    /// δ, the re-tare error and the starting temperature, and reset the mechanical memory
    /// (the rod is straight and relaxed at home).
    pub fn start_run(&mut self, repetition: u32) -> Result<(), SimError> {
        let code = test_code(self.test());
        let mut rng = stream_rng(self.seed, Stream::Run as u64, code, u64::from(repetition));
        let sp = &self.params.spread;
        let (ei, d, delta) = if sp.enabled {
            (
                (1.0 + sp.ei_rel * normal(&mut rng)).max(0.5),
                (1.0 + sp.d_rel * normal(&mut rng)).max(0.5),
                (1.0 + sp.delta_rel * normal(&mut rng)).max(0.5),
            )
        } else {
            (1.0, 1.0, 1.0)
        };
        let retare_ue = if self.params.drift.tare_enabled {
            smooth_pattern(
                &mut rng,
                &self.layout.centres_mm,
                self.params.drift.retare_ue,
            )
        } else {
            vec![0.0; self.layout.centres_mm.len()]
        };
        self.temperature_c = if self.params.drift.thermal_enabled {
            self.params.drift.thermal_walk_c * normal(&mut rng)
        } else {
            0.0
        };
        let wander_pattern = smooth_pattern(&mut rng, &self.layout.centres_mm, 1.0);
        self.wander = normal(&mut rng);
        let takeup_mm = if sp.enabled {
            sp.takeup_mm * normal(&mut rng).abs()
        } else {
            0.0
        };
        self.run = RunState {
            repetition,
            rod: Rod::new(&self.params.rod, ei, self.visc_fraction)?,
            offset_m: self.params.tendon.offset_mm * 1e-3 * d,
            delta_mm: self.params.fiber.delta_mm * delta,
            takeup_mm,
            retare_ue,
            wander_pattern,
            rng,
        };
        self.strain_rng = stream_rng(
            self.seed,
            Stream::Strain as u64,
            code,
            u64::from(repetition),
        );
        self.marker_rng = stream_rng(
            self.seed,
            Stream::Markers as u64,
            code,
            u64::from(repetition),
        );
        self.visc_kappa.iter_mut().for_each(|k| *k = 0.0);
        self.visc_incr.iter_mut().for_each(|k| *k = 0.0);
        self.friction_dir = -1.0;
        self.travel_mm = 0.0;
        self.last_surface_m = f64::NAN;
        self.stick_slip_ue = 0.0;
        self.time_s = 0.0;
        self.occluded.iter_mut().for_each(|o| *o = false);
        self.solver.reset();
        self.step(0.0, 0.0)?;
        Ok(())
    }

    /// The seed of the simulated gauge's noise for the current test id (and `run`, when a
    /// batch run starts at a later repetition), from the rig seed.
    pub(crate) fn gauge_seed(&self, run: u32) -> u64 {
        stream_rng(
            self.seed,
            Stream::Gauge as u64,
            test_code(self.test()),
            u64::from(run),
        )
        .random()
    }

    /// +1 when the tendon bends the rod toward +y (the probe's side): cv tests, and no test.
    fn bend_sign(&self) -> f64 {
        self.test().map_or(1.0, |t| t.side().sign())
    }

    /// Advance time by `dt_s` and move the tendon to `travel_mm`; solve the new equilibrium.
    pub fn step(&mut self, dt_s: f64, travel_mm: f64) -> Result<&Equilibrium, SimError> {
        let tp = &self.params.tendon;
        let dl = travel_mm - self.travel_mm;
        self.friction_dir = (self.friction_dir + dl / tp.friction_reversal_mm).clamp(-1.0, 1.0);
        self.travel_mm = travel_mm;
        let sign = self.bend_sign();
        let mu_c = self.params.probe.friction;
        // Coulomb friction at the probe against the contact's slip over this step (stick or
        // slide, solved with the equilibrium); none at the step that makes contact.
        let (contact_friction, slip) = if mu_c > 0.0 && self.last_surface_m.is_finite() {
            let slip = Slip {
                previous_surface: self.last_surface_m,
            };
            (sign * mu_c, Some(slip))
        } else {
            (0.0, None)
        };
        let act = Actuation {
            sign,
            offset: self.run.offset_m,
            // Until the take-up is pulled in, the tendon does not pull.
            travel: (travel_mm - self.run.takeup_mm).max(0.0) * 1e-3,
            tendon_stiffness: tp.stiffness_n_per_mm * 1e3,
            capstan: self.friction_dir * tp.friction,
            contact_friction,
            slip,
        };
        let obstacle = self.setup.as_ref().map(|s| s.obstacle);
        let visc: &[f64] = if self.visc_fraction > 0.0 {
            &self.visc_incr
        } else {
            &[]
        };
        self.eq = solve(
            &self.run.rod,
            &act,
            obstacle.as_ref(),
            visc,
            &mut self.solver,
        )?;
        self.time_s += dt_s;
        // Memory updates after the solve.
        if self.visc_fraction > 0.0 && dt_s > 0.0 {
            let h = self.run.rod.cell_length();
            let a = 1.0 - (-dt_s / self.params.visco.tau_s).exp();
            for ((kv, inc), &dth) in self
                .visc_kappa
                .iter_mut()
                .zip(&mut self.visc_incr)
                .zip(&self.eq.shape.dtheta)
            {
                *kv += (dth / h - *kv) * a;
                *inc = self.visc_fraction * h * *kv;
            }
        }
        self.last_surface_m = self.eq.contact.map_or(f64::NAN, |c| c.surface);
        let fp = &self.params.fiber;
        let target = -fp.axial_coupling * self.eq.tension_base / fp.ribbon_ea_n * 1e6;
        let thr = self.params.drift.stick_slip_threshold_ue;
        if self.params.drift.stick_slip_enabled && thr > 0.0 {
            let lag = target - self.stick_slip_ue;
            if lag.abs() > thr {
                // Slip: the ribbon jumps most of the way to where it would slide freely.
                let frac = 0.75 + 0.2 * self.run.rng.random::<f64>();
                self.stick_slip_ue += lag * frac;
            }
        } else {
            self.stick_slip_ue = target;
        }
        if dt_s > 0.0 {
            let tau = self.params.drift.compression_wander_tau_s;
            let a = (-dt_s / tau).exp();
            self.wander = self.wander * a + (1.0 - a * a).sqrt() * normal(&mut self.run.rng);
        }
        if self.params.drift.thermal_enabled && dt_s > 0.0 {
            self.temperature_c +=
                self.params.drift.thermal_walk_c * (dt_s / 60.0).sqrt() * normal(&mut self.run.rng);
        }
        Ok(&self.eq)
    }

    /// Ground truth of the current step.
    pub fn truth(&self) -> Truth {
        let c = self.eq.contact;
        Truth {
            in_contact: c.is_some_and(|c| c.normal_force > 0.0),
            s_c_mm: c.map_or(f64::NAN, |c| c.s_c * 1e3),
            design_s_mm: self
                .setup
                .as_ref()
                .map_or(f64::NAN, |s| s.placement.design_s_mm),
            normal_force_n: c.map_or(0.0, |c| c.normal_force),
            axial_force_n: c.map_or(0.0, |c| c.axial_force),
            tension_n: self.eq.tension_base,
            tip_angle_deg: self.eq.theta_tip.to_degrees(),
            travel_mm: self.travel_mm,
            tip_x_mm: self.eq.shape.x.last().map_or(f64::NAN, |x| x * 1e3),
            tip_y_mm: self.eq.shape.y.last().map_or(f64::NAN, |y| y * 1e3),
        }
    }

    /// Noise-free strain at every gauge, µε: bending, axial (with stick-slip), temperature,
    /// tare residual and re-tare error.
    pub fn clean_strain(&mut self, out: &mut Vec<f64>) {
        let fp = &self.params.fiber;
        out.clear();
        out.resize(self.layout.centres_mm.len(), 0.0);
        let scale = FiberScale {
            delta_mm: self.run.delta_mm,
            sign: fp.sign,
            ripple: fp.ripple,
        };
        bending_strain(
            &self.run.rod,
            &self.eq,
            &self.layout,
            scale,
            &mut self.scratch,
            out,
        );
        if let Some(c) = self.eq.contact {
            ContactBending {
                s_c_mm: c.s_c * 1e3,
                force_n: fp.contact_share * c.normal_force,
                curvature_sign: self.bend_sign(),
                length_mm: fp.contact_length_mm,
                ribbon_ei_nm2: self.params.rod.ribbon_ei_nm2,
            }
            .add_to(&self.layout, scale, out);
        }
        let dp = &self.params.drift;
        let length = self.params.rod.length_mm;
        let transfer = fp.compression_transfer;
        let wander = dp.compression_wander_ue * 1e-3 * self.wander;
        for (i, e) in out.iter_mut().enumerate() {
            if *e < 0.0 {
                let w = self.run.wander_pattern.get(i).copied().unwrap_or(0.0);
                *e = *e * transfer + wander * w * e.abs();
            }
            let s = self.layout.centres_mm.get(i).copied().unwrap_or(0.0);
            let thermal = if dp.thermal_enabled {
                dp.apparent_ue_per_c
                    * self.temperature_c
                    * (1.0 + dp.thermal_gradient * (s / length - 0.5))
            } else {
                0.0
            };
            let tare = self.tare_ue.get(i).copied().unwrap_or(0.0)
                + self.run.retare_ue.get(i).copied().unwrap_or(0.0);
            *e += self.stick_slip_ue + thermal + tare;
        }
        if let Some(c) = self.eq.contact {
            ContactImprint {
                s_c_mm: c.s_c * 1e3,
                peak_ue: fp.imprint_ue_per_n * c.normal_force.max(0.0),
                sigma_mm: fp.imprint_sigma_mm,
            }
            .add_to(&self.layout, out);
        }
    }

    /// The strain frame as the interrogator reports it: clean strain plus ODiSI noise (white,
    /// outliers, NaN dropouts where the strain gradient is high) and the quality factor.
    pub fn measured_strain(&mut self, out: &mut Vec<f64>, quality: &mut Vec<f32>) -> NoiseReport {
        self.clean_strain(out);
        let g = self.layout.length_mm;
        apply_odisi_noise(&self.params.odisi, g, &mut self.strain_rng, out, quality)
    }

    /// Whether the interrogator misses this frame (its sequence number is skipped), and the
    /// device-clock jitter of the frame, ns. Drawn from the strain stream.
    pub fn frame_timing(&mut self) -> (bool, i64) {
        let p = &self.params.odisi;
        if !p.enabled {
            return (false, 0);
        }
        let missed = self.strain_rng.random::<f64>() < p.missed_frame_prob;
        #[allow(clippy::cast_possible_truncation)] // a few ms in ns
        let jitter = (p.timestamp_jitter_ms * 1e6 * normal(&mut self.strain_rng)) as i64;
        (missed, jitter)
    }

    /// Motion-capture markers for the current shape, world frame, with noise and occlusion.
    pub fn markers(&mut self) -> Vec<MarkerSample> {
        let mp = self.params.markers.clone();
        let (sy, cy) = mp.world_yaw_deg.to_radians().sin_cos();
        let o = mp.world_origin_mm;
        let to_world = |p: [f64; 3]| {
            [
                o[0] + cy * p[0] - sy * p[1],
                o[1] + sy * p[0] + cy * p[1],
                o[2] + p[2],
            ]
        };
        // The layout and names are the motion-capture crate's (what its labeller assumes):
        // the base triangle, `cm_1..cm_n` at the geometry's arc lengths (scaled to this rod's
        // length), and the mount triangle around the probe of the default calibration.
        let geometry = mocap::RigGeometry::default();
        let calibration = mocap::ProbeCalibration::default();
        let mut out = Vec::with_capacity(15);
        for (name, p) in mocap::BASE_MARKERS.iter().zip(&geometry.base_layout_mm) {
            out.push(((*name).to_string(), to_world(*p)));
        }
        let h = self.run.rod.cell_length();
        let length = self.run.rod.length();
        let scale = length * 1e3 / geometry.length_mm;
        for (i, arc_mm) in geometry.backbone_arc_mm.iter().enumerate() {
            let p = self.eq.shape.point_at(arc_mm * scale * 1e-3, h);
            out.push((
                mocap::backbone_marker_name(i + 1),
                to_world([p[0] * 1e3, p[1] * 1e3, mp.height_mm]),
            ));
        }
        if let Some(setup) = &self.setup {
            let a = setup.placement.axis;
            let c = setup.placement.centre_mm;
            // Mount frame: x along the gauge axis, y = z × x, z up; the probe centre sits at
            // `probe_centre_mm` in it.
            let in_plane = |m: &[f64; 3]| [a[0] * m[0] - a[1] * m[1], a[1] * m[0] + a[0] * m[1]];
            let pc = calibration.probe_centre_mm;
            let off = in_plane(&pc);
            let origin = [c[0] - off[0], c[1] - off[1], -pc[2]];
            for (name, m) in mocap::MOUNT_MARKERS
                .iter()
                .zip(&calibration.mount_layout_mm)
            {
                let d = in_plane(m);
                let p = [origin[0] + d[0], origin[1] + d[1], origin[2] + m[2]];
                out.push(((*name).to_string(), to_world(p)));
            }
        }
        let rng = &mut self.marker_rng;
        out.into_iter()
            .enumerate()
            .map(|(k, (name, mut p))| {
                let was = self.occluded.get(k).copied().unwrap_or(false);
                let occluded = if was {
                    rng.random::<f64>() < mp.occlusion_persist
                } else {
                    rng.random::<f64>() < mp.occlusion_prob
                };
                if let Some(slot) = self.occluded.get_mut(k) {
                    *slot = occluded;
                }
                for v in &mut p {
                    *v += mp.noise_mm * normal(rng);
                }
                if occluded {
                    p = [f64::NAN; 3];
                }
                MarkerSample {
                    name,
                    position_mm: p,
                    occluded,
                }
            })
            .collect()
    }
}

impl From<MarkerSample> for mocap::Marker {
    fn from(m: MarkerSample) -> Self {
        mocap::Marker {
            name: m.name,
            position_mm: m.position_mm,
            occluded: m.occluded,
        }
    }
}

impl Rig {
    /// The markers of the current shape as a motion-capture frame (mocap's types).
    pub fn marker_frame(&mut self, frame: u64, host_time_ns: u64) -> mocap::MarkerFrame {
        mocap::MarkerFrame {
            frame,
            host_time_ns,
            markers: self.markers().into_iter().map(Into::into).collect(),
        }
    }
}
