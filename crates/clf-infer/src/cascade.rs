//! The contact cascade: preprocess → tree-ensemble contact probability → threshold → CNN–FiLM
//! only on contact (or on every frame, for offline evaluation) → force and location.

use serde::Serialize;
use thiserror::Error;

use crate::bundle::{Bundle, BundleError, Manifest, StreamMismatch};
use crate::preprocess::{PreprocessError, Preprocessed, Preprocessing};
use crate::regressor::{CnnFilm, Regions, RegressorError};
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
            return Ok(est);
        }
        let Some(mm) = motor_mm else {
            est.flags.regressor_skipped = true;
            return Ok(est);
        };
        self.pre.cnn_input_into(&mut self.scratch)?;
        let m = self.pre.motor_input(mm);
        let mut tau = vec![0.0f32; self.regions.count];
        self.regressor
            .run_into(&self.scratch.cnn_strain, m, &mut tau)?;
        if let Some(r) = self.regions.readout(&tau) {
            est.force_n = Some(r.force_n);
            est.location_mm = Some(r.location_mm);
            est.refined_location_mm = Some(r.refined_location_mm);
            est.region = Some(r.region);
        }
        est.tau = Some(tau);
        Ok(est)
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
