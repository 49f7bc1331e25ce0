//! `golden.json`: reference inputs and the outputs a bundle must reproduce.

use serde::Deserialize;
use thiserror::Error;

use crate::cascade::{Cascade, EstimateError, MotorInput, RegressorPolicy};

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Tolerance {
    pub probability: f64,
    pub tau: f64,
    pub features: f64,
    /// Location and refined location, mm (optional; default 1e-3 mm).
    #[serde(default = "default_location_tolerance")]
    pub location_mm: f64,
}

fn default_location_tolerance() -> f64 {
    1e-3
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Expected {
    pub gb_features: Vec<f64>,
    pub contact_probability: f64,
    pub contact: bool,
    pub tau: Vec<f64>,
    pub force_n: f64,
    pub location_mm: f64,
    pub refined_location_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Case {
    pub name: String,
    /// The windowed raw frame, `null` = NaN.
    pub strain: Vec<Option<f64>>,
    pub motor_mm: f64,
    pub expected: Expected,
}

impl Case {
    /// The frame as the interrogator would give it (f32, NaN for null).
    pub fn frame(&self) -> Vec<f32> {
        #[allow(clippy::cast_possible_truncation)]
        self.strain
            .iter()
            .map(|v| v.map_or(f32::NAN, |x| x as f32))
            .collect()
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Golden {
    pub format: String,
    pub format_version: u32,
    pub tolerance: Tolerance,
    pub cases: Vec<Case>,
}

#[derive(Debug, Error)]
pub enum GoldenError {
    #[error("golden.json: {0}")]
    Json(String),
    #[error("golden.json `{field}`: expected {expected}, found {found}")]
    Field {
        field: String,
        expected: String,
        found: String,
    },
    #[error("golden case `{case}`: {source}")]
    Estimate {
        case: String,
        #[source]
        source: Box<EstimateError>,
    },
}

/// Largest deviations over all cases, and the cases outside tolerance.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct GoldenReport {
    pub cases: usize,
    pub max_feature_error: f64,
    pub max_probability_error: f64,
    pub max_tau_error: f64,
    pub max_force_error: f64,
    pub max_location_error_mm: f64,
    /// `case: what` for every value outside tolerance (empty when the bundle reproduces).
    pub failures: Vec<String>,
}

impl GoldenReport {
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

impl Golden {
    pub fn from_json(text: &str) -> Result<Self, GoldenError> {
        let g: Golden = serde_json::from_str(text).map_err(|e| GoldenError::Json(e.to_string()))?;
        if g.format != "clf-rig-golden" {
            return Err(GoldenError::Field {
                field: "format".into(),
                expected: "clf-rig-golden".into(),
                found: g.format,
            });
        }
        if g.format_version != 1 {
            return Err(GoldenError::Field {
                field: "format_version".into(),
                expected: "1".into(),
                found: g.format_version.to_string(),
            });
        }
        Ok(g)
    }

    /// Run every case through `cascade` (regressor on every case) and compare.
    /// The golden strain is the windowed frame: it is placed at the bundle's `first_gauge`.
    pub fn verify(&self, cascade: &mut Cascade) -> Result<GoldenReport, GoldenError> {
        let saved = cascade.config();
        let mut cfg = saved;
        cfg.regressor = RegressorPolicy::Always;
        cascade.set_config(cfg);
        let result = self.verify_inner(cascade);
        cascade.set_config(saved);
        result
    }

    fn verify_inner(&self, cascade: &mut Cascade) -> Result<GoldenReport, GoldenError> {
        let tol = &self.tolerance;
        let first = cascade.manifest().preprocessing.first_gauge;
        let mut rep = GoldenReport {
            cases: self.cases.len(),
            ..GoldenReport::default()
        };
        for case in &self.cases {
            let mut frame = vec![0.0f32; first];
            frame.extend(case.frame());
            let est = cascade
                .estimate(&frame, MotorInput::Measured(case.motor_mm))
                .map_err(|source| GoldenError::Estimate {
                    case: case.name.clone(),
                    source: Box::new(source),
                })?;
            let e = &case.expected;
            let mut fail = |what: String| rep.failures.push(format!("{}: {what}", case.name));
            let feats = &cascade.last_preprocessed().features;
            if feats.len() != e.gb_features.len() {
                fail(format!(
                    "{} features, expected {}",
                    feats.len(),
                    e.gb_features.len()
                ));
            }
            let fe = max_abs(feats.iter().copied(), e.gb_features.iter().copied());
            let pe = (est.contact_probability - e.contact_probability).abs();
            if est.contact != e.contact {
                fail(format!("contact {} expected {}", est.contact, e.contact));
            }
            let tau = est.tau.clone().unwrap_or_default();
            if tau.len() != e.tau.len() {
                fail(format!(
                    "{} tau values, expected {}",
                    tau.len(),
                    e.tau.len()
                ));
            }
            let te = max_abs(tau.iter().map(|&v| f64::from(v)), e.tau.iter().copied());
            let force_e = (est.force_n.unwrap_or(f64::NAN) - e.force_n).abs();
            let loc_e = (est.location_mm.unwrap_or(f64::NAN) - e.location_mm)
                .abs()
                .max((est.refined_location_mm.unwrap_or(f64::NAN) - e.refined_location_mm).abs());
            if fe.is_nan() || fe > tol.features {
                fail(format!(
                    "features differ by {fe:e} (tolerance {:e})",
                    tol.features
                ));
            }
            if pe.is_nan() || pe > tol.probability {
                fail(format!(
                    "probability differs by {pe:e} (tolerance {:e})",
                    tol.probability
                ));
            }
            if te.is_nan() || te > tol.tau {
                fail(format!("tau differs by {te:e} (tolerance {:e})", tol.tau));
            }
            if force_e.is_nan() || force_e > tol.tau {
                fail(format!("force differs by {force_e:e} N"));
            }
            if loc_e.is_nan() || loc_e > tol.location_mm {
                fail(format!(
                    "location differs by {loc_e:e} mm (tolerance {:e})",
                    tol.location_mm
                ));
            }
            rep.max_feature_error = rep.max_feature_error.max(fe);
            rep.max_probability_error = rep.max_probability_error.max(pe);
            rep.max_tau_error = rep.max_tau_error.max(te);
            rep.max_force_error = rep.max_force_error.max(force_e);
            rep.max_location_error_mm = rep.max_location_error_mm.max(loc_e);
        }
        Ok(rep)
    }
}

fn max_abs(a: impl Iterator<Item = f64>, b: impl Iterator<Item = f64>) -> f64 {
    a.zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, |m, d| {
        if d.is_nan() || m.is_nan() {
            f64::NAN
        } else {
            m.max(d)
        }
    })
}
