//! The contact cascade: preprocess → tree-ensemble contact probability → threshold → CNN–FiLM
//! only on contact (or on every frame, for offline evaluation) → force and location.

use serde::Serialize;
use thiserror::Error;

use crate::bundle::{Bundle, BundleError, Manifest, StreamMismatch};
use crate::preprocess::{PreprocessError, Preprocessed, Preprocessing};
use crate::regressor::{CnnFilm, CnnFilmBatch, Regions, RegressorError};
use crate::trees::{TreeEnsemble, TreeError};

/// The motor (tendon) position that goes with a strain frame.
///
/// The regressor is conditioned on the motor position, so it never runs on an invented one:
/// * `Measured` — a reading taken for this frame (the newest actuator state);
/// * `LastKnown` — an older reading and its age; used, and flagged, while the age is within
///   [`CascadeConfig::max_motor_age_ns`]; older than that it counts as missing;
/// * `Assumed` — a position the operator stated (a rig run without a motor, e.g.
///   `--motor-mm 0`); used and flagged;
/// * `Missing` — no reading: the classifier still runs, the regressor is skipped and the
///   estimate is flagged (contact probability and contact only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotorInput {
    Measured(f64),
    LastKnown { position_mm: f64, age_ns: u64 },
    Assumed(f64),
    Missing,
}

/// How the motor position of an estimate was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorStatus {
    Measured,
    LastKnown,
    Assumed,
    /// A last-known reading older than the configured limit: not used.
    Stale,
    /// No reading, or a non-finite one: not used.
    Missing,
}

/// When the regressor runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RegressorPolicy {
    /// The paper's cascade: only when the classifier says contact.
    #[default]
    OnContact,
    /// On every frame (offline evaluation, golden checks). `contact` is still the classifier's.
    Always,
}

/// Cascade settings that are not part of the bundle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CascadeConfig {
    /// Oldest last-known motor reading still used, ns. Default 100 ms (two frames at 20 Hz).
    pub max_motor_age_ns: u64,
    pub regressor: RegressorPolicy,
}

impl Default for CascadeConfig {
    fn default() -> Self {
        Self {
            max_motor_age_ns: 100_000_000,
            regressor: RegressorPolicy::OnContact,
        }
    }
}

/// What the estimate's inputs were like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Flags {
    /// Gauges of the window that were NaN and filled.
    pub nan_gauges: usize,
    pub motor: MotorStatus,
    /// The regressor was wanted (contact, policy `Always`, or `estimate_with(.., true)`) but
    /// could not run for want of a usable motor position.
    pub regressor_skipped: bool,
}

/// One cascade output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Estimate {
    pub contact_probability: f64,
    pub contact: bool,
    /// `max tau`, N; `None` when the regressor did not run.
    pub force_n: Option<f64>,
    /// Centre of the argmax region, mm from the base.
    pub location_mm: Option<f64>,
    /// Parabola-refined location, mm from the base.
    pub refined_location_mm: Option<f64>,
    /// Index of the argmax region.
    pub region: Option<usize>,
    /// The force distribution, N per region.
    pub tau: Option<Vec<f32>>,
    pub flags: Flags,
}

/// Why a frame gave no estimate.
#[derive(Debug, Error)]
pub enum EstimateError {
    #[error("frame refused: {0}")]
    Preprocess(#[from] PreprocessError),
    #[error("classifier: {0}")]
    Classifier(#[from] TreeError),
    #[error("regressor: {0}")]
    Regressor(#[from] RegressorError),
}

/// A ready-to-run cascade built from a [`Bundle`].
#[derive(Debug)]
pub struct Cascade {
    manifest: Manifest,
    pre: Preprocessing,
    classifier: TreeEnsemble,
    regressor: CnnFilm,
    regions: Regions,
    threshold: f64,
    config: CascadeConfig,
    scratch: Preprocessed,
    /// The regressor planned for batches of frames ([`Cascade::enable_batches`]).
    batched: Option<Batched>,
    /// The bundle's golden cases (the batch plan is checked on them).
    golden: crate::Golden,
    /// A force-distribution buffer kept by [`Cascade::estimate_into`] while a frame did not
    /// need one.
    spare_tau: Vec<f32>,
}

/// The batch plan and its buffers.
#[derive(Debug)]
struct Batched {
    plan: CnnFilmBatch,
    strain: Vec<f32>,
    motor: Vec<f32>,
    tau: Vec<f32>,
    /// For each frame in the batch, its index among the frames given.
    owner: Vec<usize>,
}

/// One frame of [`Cascade::estimate_batch`]: the channel's measurement, its motor position,
/// and whether to regress it even without classifier contact (as in
/// [`Cascade::estimate_with`]).
#[derive(Debug, Clone, Copy)]
pub struct BatchFrame<'a> {
    pub data: &'a [f32],
    pub motor: MotorInput,
    pub regress_anyway: bool,
}

impl Cascade {
    /// Build from a loaded bundle and run its golden cases: a bundle that does not reproduce
    /// them is refused, naming the first failing case. What `infer`, `replay` and the Python
    /// bindings use.
    pub fn from_bundle(bundle: Bundle, config: CascadeConfig) -> Result<Self, BundleError> {
        let golden = bundle.golden.clone();
        let file = bundle.manifest.golden.file.clone();
        let mut cascade = Self::new(bundle, config);
        let report = golden.verify(&mut cascade).map_err(|e| match e {
            crate::golden::GoldenError::Estimate { case, source } => BundleError::GoldenCase {
                case,
                what: source.to_string(),
            },
            source => BundleError::Golden { file, source },
        })?;
        if let Some(first) = report.failed.first() {
            return Err(BundleError::GoldenCase {
                case: first.case.clone(),
                what: first.what.clone(),
            });
        }
        Ok(cascade)
    }

    /// Build from a loaded bundle without running its golden cases (tests and benches that
    /// check them themselves).
    pub fn new(bundle: Bundle, config: CascadeConfig) -> Self {
        let Bundle {
            manifest,
            classifier,
            regressor,
            golden,
            ..
        } = bundle;
        Self {
            pre: manifest.preprocessing.clone(),
            regions: manifest.regions(),
            threshold: manifest.classifier.threshold,
            manifest,
            classifier,
            regressor,
            config,
            scratch: Preprocessed::default(),
            batched: None,
            golden,
            spare_tau: Vec::new(),
        }
    }

    /// Load the bundle in `dir`, build the cascade and run the golden cases
    /// ([`Cascade::from_bundle`]).
    pub fn load(
        dir: impl AsRef<std::path::Path>,
        config: CascadeConfig,
    ) -> Result<Self, BundleError> {
        Self::from_bundle(Bundle::load(dir)?, config)
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    pub fn config(&self) -> CascadeConfig {
        self.config
    }

    pub fn set_config(&mut self, config: CascadeConfig) {
        self.config = config;
    }

    /// Refuse a stream the bundle was not made for (see [`Manifest::check_stream`]).
    pub fn check_stream(
        &self,
        stream_gauges: usize,
        pitch_mm: Option<f64>,
    ) -> Result<(), StreamMismatch> {
        self.manifest.check_stream(stream_gauges, pitch_mm)
    }

    /// The preprocessed form of the last frame (filled window, features, CNN input).
    pub fn last_preprocessed(&self) -> &Preprocessed {
        &self.scratch
    }

    fn motor(&self, motor: MotorInput) -> (MotorStatus, Option<f64>) {
        let (status, mm) = match motor {
            MotorInput::Measured(mm) => (MotorStatus::Measured, Some(mm)),
            MotorInput::Assumed(mm) => (MotorStatus::Assumed, Some(mm)),
            MotorInput::LastKnown {
                position_mm,
                age_ns,
            } if age_ns <= self.config.max_motor_age_ns => {
                (MotorStatus::LastKnown, Some(position_mm))
            }
            MotorInput::LastKnown { .. } => (MotorStatus::Stale, None),
            MotorInput::Missing => (MotorStatus::Missing, None),
        };
        match mm {
            Some(v) if v.is_finite() => (status, Some(v)),
            Some(_) => (MotorStatus::Missing, None),
            None => (status, None),
        }
    }

    /// Run the cascade on one frame: `data` is the channel's whole measurement (µε, NaN for
    /// null); the bundle's window is taken from it.
    pub fn estimate(&mut self, data: &[f32], motor: MotorInput) -> Result<Estimate, EstimateError> {
        self.estimate_with(data, motor, false)
    }

    /// Plan the regressor for `batch` frames at once and use it in
    /// [`Cascade::estimate_batch`], after checking it against the single-frame plan on the
    /// bundle's golden cases (every case regressed both ways, in one batch; the force
    /// distributions must agree within 1e-5 N). On an error the cascade is unchanged and
    /// `estimate_batch` runs frame by frame.
    pub fn enable_batches(&mut self, batch: usize) -> Result<(), BundleError> {
        let golden = self.golden.clone();
        let golden = &golden;
        let plan = self.regressor.batched(batch)?;
        let saved = self.batched.replace(Batched {
            strain: Vec::with_capacity(plan.batch() * self.pre.gauge_count),
            motor: Vec::with_capacity(plan.batch()),
            tau: vec![0.0; plan.batch() * self.regions.count],
            owner: Vec::with_capacity(plan.batch()),
            plan,
        });
        let first = self.pre.first_gauge;
        let frames: Vec<Vec<f32>> = golden
            .cases
            .iter()
            .map(|c| {
                let mut f = vec![0.0f32; first];
                f.extend(c.frame());
                f
            })
            .collect();
        let mut check = || -> Result<(), String> {
            for (chunk, frames) in golden
                .cases
                .chunks(batch.max(1))
                .zip(frames.chunks(batch.max(1)))
            {
                let input: Vec<BatchFrame<'_>> = chunk
                    .iter()
                    .zip(frames)
                    .map(|(c, f)| BatchFrame {
                        data: f,
                        motor: MotorInput::Measured(c.motor_mm),
                        regress_anyway: true,
                    })
                    .collect();
                let mut out = Vec::new();
                self.estimate_batch(&input, &mut out);
                for ((c, f), got) in chunk.iter().zip(frames).zip(out) {
                    let got = got.map_err(|e| format!("{}: {e}", c.name))?;
                    let want = self
                        .estimate_with(f, MotorInput::Measured(c.motor_mm), true)
                        .map_err(|e| format!("{}: {e}", c.name))?;
                    let (Some(a), Some(b)) = (&got.tau, &want.tau) else {
                        return Err(format!("{}: no force distribution", c.name));
                    };
                    let worst = a
                        .iter()
                        .zip(b)
                        .map(|(x, y)| (x - y).abs())
                        .fold(0.0f32, f32::max);
                    if a.len() != b.len() || worst.is_nan() || worst > 1e-5 {
                        return Err(format!(
                            "{}: batched force distribution differs by {worst:e} N",
                            c.name
                        ));
                    }
                    if got.contact != want.contact
                        || got.contact_probability != want.contact_probability
                    {
                        return Err(format!("{}: batched classification differs", c.name));
                    }
                }
            }
            Ok(())
        };
        match check() {
            Ok(()) => Ok(()),
            Err(what) => {
                self.batched = saved;
                Err(BundleError::GoldenCase {
                    case: "batched regressor".to_string(),
                    what,
                })
            }
        }
    }

    /// Frames per batch of the regressor, if [`Cascade::enable_batches`] made a batch plan.
    pub fn batch_size(&self) -> Option<usize> {
        self.batched.as_ref().map(|b| b.plan.batch())
    }

    /// [`Cascade::estimate_with`] on each of `frames`, results in order into `out` (cleared
    /// first). With a batch plan ([`Cascade::enable_batches`]) the frames to regress go
    /// through the CNN–FiLM together, a batch at a time; the results are those of
    /// `estimate_with` within the check's 1e-5 N. Without one, frame by frame.
    pub fn estimate_batch(
        &mut self,
        frames: &[BatchFrame<'_>],
        out: &mut Vec<Result<Estimate, EstimateError>>,
    ) {
        out.clear();
        let Some(mut b) = self.batched.take() else {
            out.extend(
                frames
                    .iter()
                    .map(|f| self.estimate_with(f.data, f.motor, f.regress_anyway)),
            );
            return;
        };
        let cap = b.plan.batch();
        for (start, chunk) in (0..frames.len()).step_by(cap).zip(frames.chunks(cap)) {
            b.strain.clear();
            b.motor.clear();
            b.owner.clear();
            for (k, f) in chunk.iter().enumerate() {
                let r = self.classify(f.data, f.motor, f.regress_anyway);
                if let Ok((_, Some(m))) = &r {
                    if let Err(e) = self.pre.cnn_input_into(&mut self.scratch) {
                        out.push(Err(e.into()));
                        continue;
                    }
                    b.strain.extend_from_slice(&self.scratch.cnn_strain);
                    b.motor.push(*m);
                    b.owner.push(start + k);
                }
                out.push(r.map(|(e, _)| e));
            }
            if b.owner.is_empty() {
                continue;
            }
            let n = b.owner.len();
            let tau = &mut b.tau[..n * self.regions.count];
            if let Err(e) = b.plan.run_into(&b.strain, &b.motor, tau) {
                let msg = e.to_string();
                for &i in &b.owner {
                    if let Some(slot) = out.get_mut(i) {
                        *slot = Err(EstimateError::Regressor(RegressorError::Run(msg.clone())));
                    }
                }
                continue;
            }
            for (&i, t) in b.owner.iter().zip(tau.chunks(self.regions.count)) {
                if let Some(Ok(est)) = out.get_mut(i) {
                    self.finish(est, t.to_vec());
                }
            }
        }
        self.batched = Some(b);
    }

    /// Preprocess and classify one frame; the estimate without regression, and the
    /// normalised motor input when the regressor is to run (the CNN input is then still to
    /// be computed from `self.scratch`).
    fn classify(
        &mut self,
        data: &[f32],
        motor: MotorInput,
        regress_anyway: bool,
    ) -> Result<(Estimate, Option<f32>), EstimateError> {
        let (motor_status, motor_mm) = self.motor(motor);
        self.pre.run_into(data, false, &mut self.scratch)?;
        let p = self.classifier.predict_proba(&self.scratch.features)?;
        let contact = p >= self.threshold;
        let want_regression =
            contact || regress_anyway || self.config.regressor == RegressorPolicy::Always;
        let mut est = Estimate {
            contact_probability: p,
            contact,
            force_n: None,
            location_mm: None,
            refined_location_mm: None,
            region: None,
            tau: None,
            flags: Flags {
                nan_gauges: self.scratch.nan_filled,
                motor: motor_status,
                regressor_skipped: false,
            },
        };
        if !want_regression {
            return Ok((est, None));
        }
        let Some(mm) = motor_mm else {
            est.flags.regressor_skipped = true;
            return Ok((est, None));
        };
        Ok((est, Some(self.pre.motor_input(mm))))
    }

    /// Fill the regressor's part of `est` from its force distribution.
    fn finish(&self, est: &mut Estimate, tau: Vec<f32>) {
        if let Some(r) = self.regions.readout(&tau) {
            est.force_n = Some(r.force_n);
            est.location_mm = Some(r.location_mm);
            est.refined_location_mm = Some(r.refined_location_mm);
            est.region = Some(r.region);
        }
        est.tau = Some(tau);
    }

    /// As [`Cascade::estimate`], and run the regressor also when `regress_anyway` is set even if
    /// the classifier says no contact (`contact` stays the classifier's decision). Replay passes
    /// the ground-truth label here: every true-contact frame gets a regressor output for the
    /// paper's force and localisation MAE, at the cost of regressing only those frames.
    pub fn estimate_with(
        &mut self,
        data: &[f32],
        motor: MotorInput,
        regress_anyway: bool,
    ) -> Result<Estimate, EstimateError> {
        let (mut est, motor_in) = self.classify(data, motor, regress_anyway)?;
        if let Some(m) = motor_in {
            self.regress(&mut est, m, Vec::new())?;
        }
        Ok(est)
    }

    /// [`Cascade::estimate_with`] into `out`, reusing the force distribution's buffer `out`
    /// already holds (or one kept from an earlier call): with the same `out` from frame to
    /// frame, the cascade allocates nothing of its own (tract still makes its intermediate
    /// tensors). On an error `out` keeps its fields, without its force distribution if the
    /// regressor failed.
    pub fn estimate_into(
        &mut self,
        data: &[f32],
        motor: MotorInput,
        regress_anyway: bool,
        out: &mut Estimate,
    ) -> Result<(), EstimateError> {
        let (mut est, motor_in) = self.classify(data, motor, regress_anyway)?;
        let buffer = out
            .tau
            .take()
            .unwrap_or_else(|| std::mem::take(&mut self.spare_tau));
        match motor_in {
            Some(m) => self.regress(&mut est, m, buffer)?,
            None => self.spare_tau = buffer,
        }
        *out = est;
        Ok(())
    }

    /// Run the regressor on the CNN input of `self.scratch` and `m` (the normalised motor
    /// position) into `tau` (resized to the region count) and fill `est` from it.
    fn regress(
        &mut self,
        est: &mut Estimate,
        m: f32,
        mut tau: Vec<f32>,
    ) -> Result<(), EstimateError> {
        self.pre.cnn_input_into(&mut self.scratch)?;
        tau.clear();
        tau.resize(self.regions.count, 0.0);
        self.regressor
            .run_into(&self.scratch.cnn_strain, m, &mut tau)?;
        self.finish(est, tau);
        Ok(())
    }
}

/// One line of `clf-rig infer` output: an estimate with its frame's time, sequence and the
/// cascade latency. `serde_json::to_string` gives the JSON object (no `tau`: it goes to MCAP).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimateLine {
    /// Host receive time of the strain frame, ns since the Unix epoch.
    pub time_ns: u64,
    /// OMSP sequence number of the frame.
    pub sequence: u32,
    pub contact_probability: f64,
    pub contact: bool,
    pub location_mm: Option<f64>,
    pub refined_location_mm: Option<f64>,
    pub force_n: Option<f64>,
    /// Cascade time for this frame, µs.
    pub latency_us: f64,
    pub nan_gauges: usize,
    pub motor: MotorStatus,
    pub regressor_skipped: bool,
}

impl EstimateLine {
    pub fn new(time_ns: u64, sequence: u32, latency_ns: u64, est: &Estimate) -> Self {
        #[allow(clippy::cast_precision_loss)]
        let latency_us = latency_ns as f64 / 1000.0;
        Self {
            time_ns,
            sequence,
            contact_probability: est.contact_probability,
            contact: est.contact,
            location_mm: est.location_mm,
            refined_location_mm: est.refined_location_mm,
            force_n: est.force_n,
            latency_us,
            nan_gauges: est.flags.nan_gauges,
            motor: est.flags.motor,
            regressor_skipped: est.flags.regressor_skipped,
        }
    }
}
