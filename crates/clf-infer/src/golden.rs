//! `golden.json`: reference inputs and the outputs a bundle must reproduce.

use serde::Deserialize;
use thiserror::Error;

use crate::cascade::{Cascade, EstimateError, MotorInput, RegressorPolicy};

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
pub struct Golden {
    pub format: String,
    pub format_version: u32,
    pub tolerance: Tolerance,
    pub cases: Vec<Case>,
}

/// The loosest tolerances a `golden.json` may state: looser ones would let a damaged model
/// pass its own check.
pub const MAX_TOLERANCE: Tolerance = Tolerance {
    probability: 1e-4,
    tau: 1e-3,
    features: 1e-6,
    location_mm: 0.5,
};

/// Most golden cases (a bound on the work at load).
pub const MAX_CASES: usize = 1000;

fn bad(field: &str, expected: impl Into<String>, found: impl ToString) -> GoldenError {
    GoldenError::Field {
        field: field.to_string(),
        expected: expected.into(),
        found: found.to_string(),
    }
}

#[derive(Debug, Error)]
pub enum GoldenError {
    #[error("invalid JSON: {0}")]
    Json(String),
    #[error("`{field}`: expected {expected}, found {found}")]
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
    /// The same, as case and what, in case order.
    #[serde(skip)]
    pub failed: Vec<Failure>,
}

/// One value of a golden case outside tolerance.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Failure {
    pub case: String,
    pub what: String,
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
        g.check_values()?;
        Ok(g)
    }

    /// Tolerances within their bounds (a loose tolerance would pass any model), at least one
    /// case, finite numbers everywhere.
    fn check_values(&self) -> Result<(), GoldenError> {
        let t = &self.tolerance;
        for (name, v, max) in [
            (
                "tolerance.probability",
                t.probability,
                MAX_TOLERANCE.probability,
            ),
            ("tolerance.tau", t.tau, MAX_TOLERANCE.tau),
            ("tolerance.features", t.features, MAX_TOLERANCE.features),
            (
                "tolerance.location_mm",
                t.location_mm,
                MAX_TOLERANCE.location_mm,
            ),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(bad(name, format!("a number in [0, {max:e}]"), v));
            }
        }
        if self.cases.is_empty() || self.cases.len() > MAX_CASES {
            return Err(bad(
                "cases",
                format!("1..={MAX_CASES} cases"),
                self.cases.len(),
            ));
        }
        for (i, c) in self.cases.iter().enumerate() {
            let e = &c.expected;
            let finite = [
                ("motor_mm", c.motor_mm),
                ("expected.contact_probability", e.contact_probability),
                ("expected.force_n", e.force_n),
                ("expected.location_mm", e.location_mm),
                ("expected.refined_location_mm", e.refined_location_mm),
            ];
            let arrays = e.gb_features.iter().chain(&e.tau);
            if let Some((name, v)) = finite.iter().find(|(_, v)| !v.is_finite()) {
                return Err(bad(&format!("cases[{i}].{name}"), "a finite number", v));
            }
            if let Some(v) = arrays.into_iter().find(|v| !v.is_finite()) {
                return Err(bad(
                    &format!("cases[{i}].expected (gb_features, tau)"),
                    "finite numbers",
                    v,
                ));
            }
        }
        Ok(())
    }

    /// Every case has the bundle's shapes: `gauges` strain values, `features` GB features and
    /// `regions` tau values.
    pub fn check_shapes(
        &self,
        gauges: usize,
        features: usize,
        regions: usize,
    ) -> Result<(), GoldenError> {
        for (i, c) in self.cases.iter().enumerate() {
            for (name, got, want, of) in [
                (
                    "strain",
                    c.strain.len(),
                    gauges,
                    "preprocessing.gauge_count",
                ),
                (
                    "expected.gb_features",
                    c.expected.gb_features.len(),
                    features,
                    "preprocessing.gb_downsample_dim",
                ),
                (
                    "expected.tau",
                    c.expected.tau.len(),
                    regions,
                    "regions.count",
                ),
            ] {
                if got != want {
                    return Err(bad(
                        &format!("cases[{i}].{name}"),
                        format!("{want} values ({of})"),
                        format!("{got} values"),
                    ));
                }
            }
        }
        Ok(())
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
            let mut fail = |what: String| {
                rep.failures.push(format!("{}: {what}", case.name));
                rep.failed.push(Failure {
                    case: case.name.clone(),
                    what,
                });
            };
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
