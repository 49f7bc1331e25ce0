//! Preprocessing, gradient-boosted trees, CNN-FiLM on tract and the contact cascade.
pub mod bundle;
pub mod cascade;
pub mod golden;
pub mod metrics;
pub mod preprocess;
pub mod regressor;
pub mod trees;

pub use bundle::{Bundle, BundleError, Manifest, StreamMismatch};
pub use cascade::{
    Cascade, CascadeConfig, Estimate, EstimateError, Flags, MotorInput, MotorStatus,
    RegressorPolicy,
};
pub use golden::{Golden, GoldenError, GoldenReport};
pub use metrics::{ReplayAccumulator, ReplayMetrics, Truth};
pub use preprocess::{PreprocessError, Preprocessed, Preprocessing};
pub use regressor::{CnnFilm, Readout, Regions, RegressorError};
pub use trees::{TreeEnsemble, TreeError};
