//! Preprocessing, gradient-boosted trees, CNN-FiLM on tract and the contact cascade.
//!
//! `clf-infer` turns one strain frame of the ODiSI (µε, NaN where the interrogator sent `null`)
//! and the tendon (motor) position into a contact estimate, with the models of a bundle
//! (`models/<name>/`, format in `docs/bundle-format.md`):
//!
//! 1. [`preprocess`] — window to the robot's gauges, linear NaN fill, segment-mean downsample
//!    (the classifier's features), per-gauge normalisation (the regressor's input). Plain-slice
//!    functions, so the Python bindings call the same code and get the same bits.
//! 2. [`trees`] — the `gb.json` ensemble (scikit-learn `GradientBoostingClassifier` or
//!    `HistGradientBoostingClassifier`), equal to `predict_proba` (0 difference on the fixtures).
//! 3. [`regressor`] — the CNN–FiLM through tract-onnx, loaded, checked, optimised and planned
//!    once; `tau[64]`, read out by [`targets`]: force = max, location = centre of the argmax
//!    region, refined location = vertex of the parabola through the argmax and its neighbours.
//!    [`targets`] also holds the region grid and the Gaussian targets training encodes (the
//!    Python package calls it through the bindings).
//! 4. [`bundle`] — loading and validation with typed errors; [`Manifest::check_stream`] refuses
//!    a stream of another gauge count or pitch.
//! 5. [`cascade`] — preprocess → probability → threshold → regressor only on contact.
//! 6. [`metrics`] — the paper's ROC-AUC, precision, recall, force and localisation MAE, and
//!    latency percentiles, for `clf-rig replay`, summaries and the Python cross-validation
//!    (through the bindings).
//! 7. [`golden`] — checks a bundle against its `golden.json`.
//!
//! # Using it (what `clf-rig infer` / `replay` need)
//!
//! ```no_run
//! use clf_infer::{Cascade, CascadeConfig, MotorInput, ReplayAccumulator, Truth};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut cascade = Cascade::load("models/default", CascadeConfig::default())?;
//! cascade.check_stream(263, Some(0.65))?; // from the ODiSI metadata; refuse a mismatch
//! # let frame = vec![0.0f32; 263];
//! let est = cascade.estimate(&frame, MotorInput::Measured(4.2))?;
//! println!("{}", serde_json::to_string(&est)?);
//!
//! // replay: regress every true-contact frame too, so the paper's force/localisation MAE
//! // (over ground-truth contact frames) is defined
//! let mut acc = ReplayAccumulator::new();
//! let truth = Truth { contact: true, force_n: 0.05, location_mm: 120.0 };
//! match cascade.estimate_with(&frame, MotorInput::Measured(4.2), truth.contact) {
//!     Ok(e) => acc.push(&truth, &e),
//!     Err(_) => acc.push_refused(&truth),
//! }
//! let metrics = acc.finish(); // Serialize: one JSON object for `--json`
//! # Ok(()) }
//! ```
//!
//! # Motor position fallback
//!
//! The regressor is conditioned on the motor position and never runs on an invented one
//! ([`MotorInput`]): a `Measured` reading is used; a `LastKnown` one is used and flagged while
//! its age is within [`CascadeConfig::max_motor_age_ns`] (default 100 ms), and counts as
//! missing after that; an operator-stated `Assumed` position (a rig without a motor) is used and
//! flagged; with `Missing` the classifier still runs and the estimate carries contact
//! probability and contact only, with `flags.regressor_skipped`. A non-finite reading counts as
//! missing.
//!
//! # Bad input
//!
//! Too-short frames, NaN-only frames and frames with more than `max_nan_fraction` missing
//! gauges are [`EstimateError::Preprocess`] errors (no estimate); filled gauges are counted in
//! `flags.nan_gauges`. A non-finite regressor output is an error. Nothing on these paths panics.
pub mod bundle;
pub mod cascade;
pub mod golden;
pub mod metrics;
pub mod preprocess;
pub mod regressor;
pub mod shape;
pub mod targets;
pub mod trees;
mod tuning;

pub use bundle::{Bundle, BundleError, Manifest, StreamMismatch};
pub use cascade::{
    BatchFrame, Cascade, CascadeConfig, Estimate, EstimateError, EstimateLine, Flags, MotorInput,
    MotorStatus, RegressorPolicy,
};
pub use golden::{Golden, GoldenError, GoldenReport};
pub use metrics::{ReplayAccumulator, ReplayMetrics, Truth};
pub use preprocess::{PreprocessError, Preprocessed, Preprocessing};
pub use regressor::{CnnFilm, CnnFilmBatch, RegressorError};
pub use shape::{Shape, ShapeError, ShapeParams, ShapeTracker, TendonKinematics};
pub use targets::{Readout, Regions, TargetsError};
pub use trees::{TreeEnsemble, TreeError};
