//! Model bundles (`models/<name>/`): manifest, validation and loading.
//!
//! [`Bundle::load`] reads `bundle.json`, checks every rule of `docs/bundle-format.md`, verifies
//! the SHA-256 of every listed file, parses the tree ensemble and prepares the CNN–FiLM. Each
//! refusal is a [`BundleError`] naming the field and both values.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

use crate::preprocess::Preprocessing;
use crate::regressor::{CnnFilm, Regions, RegressorError, RegressorSpec};
use crate::trees::{TreeEnsemble, TreeError};

/// The `format` string of `bundle.json`.
pub const FORMAT: &str = "clf-rig-bundle";
/// The `format_version` this reader knows.
pub const FORMAT_VERSION: u32 = 1;
/// Upper bound on `first_gauge + gauge_count` (an ODiSI channel of 50 m at 0.65 mm has ~77 k
/// gauges); guards against absurd allocations from a corrupt manifest.
pub const MAX_GAUGES: usize = 1_000_000;
/// Tolerance on the stream's gauge pitch, mm.
pub const PITCH_TOLERANCE_MM: f64 = 1e-6;

/// Why a bundle was refused.
#[derive(Debug, Error)]
pub enum BundleError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: invalid JSON: {message}")]
    Json { path: PathBuf, message: String },
    #[error("bundle.json `{field}`: expected {expected}, found {found}")]
    Field {
        field: String,
        expected: String,
        found: String,
    },
    #[error("{file}: SHA-256 is {computed}, bundle.json says {expected}")]
    HashMismatch {
        file: String,
        expected: String,
        computed: String,
    },
    #[error("{file} refers outside the bundle folder")]
    FileOutsideBundle { file: String },
    #[error("{file}: {source}")]
    Trees {
        file: String,
        #[source]
        source: TreeError,
    },
    #[error(transparent)]
    Regressor(#[from] RegressorError),
}

/// Why a stream was refused by a bundle.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StreamMismatch {
    #[error(
        "stream has {stream_gauges} gauges; the bundle needs at least {needed} (first_gauge {first_gauge} + gauge_count {gauge_count})"
    )]
    TooFewGauges {
        stream_gauges: usize,
        needed: usize,
        first_gauge: usize,
        gauge_count: usize,
    },
    #[error("stream gauge pitch is {stream_mm} mm; the bundle was made for {bundle_mm} mm")]
    Pitch { stream_mm: f64, bundle_mm: f64 },
}

/// `bundle.json`, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    pub name: String,
    #[serde(default)]
    pub software_version: Option<String>,
    #[serde(default)]
    pub created_utc: Option<String>,
    pub preprocessing: Preprocessing,
    pub regions: RegionsSpec,
    #[serde(default)]
    pub target: Option<TargetSpec>,
    pub classifier: ClassifierSpec,
    pub regressor: RegressorFile,
    pub golden: FileSpec,
    #[serde(default)]
    pub training: Option<serde_json::Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RegionsSpec {
    pub count: usize,
    pub length_mm: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TargetSpec {
    pub sigma_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierSpec {
    pub file: String,
    pub sha256: String,
    pub threshold: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegressorFile {
    pub file: String,
    pub sha256: String,
    pub strain_input: String,
    pub motor_input: String,
    pub output: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileSpec {
    pub file: String,
    pub sha256: String,
}

fn field(name: &str, expected: impl Into<String>, found: impl ToString) -> BundleError {
    BundleError::Field {
        field: name.to_string(),
        expected: expected.into(),
        found: found.to_string(),
    }
}

fn read(path: &Path) -> Result<Vec<u8>, BundleError> {
    std::fs::read(path).map_err(|source| BundleError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

impl Manifest {
    /// Parse `bundle.json` text, checking `format` and `format_version` first so that a bundle
    /// of another version is refused by name rather than by a missing field.
    pub fn from_json(path: &Path, text: &str) -> Result<Self, BundleError> {
        let json = |e: serde_json::Error| BundleError::Json {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let head: serde_json::Value = serde_json::from_str(text).map_err(json)?;
        let fmt = head
            .get("format")
            .and_then(|v| v.as_str())
            .unwrap_or("<missing>");
        if fmt != FORMAT {
            return Err(field("format", FORMAT, fmt));
        }
        let ver = head
            .get("format_version")
            .and_then(serde_json::Value::as_u64);
        if ver != Some(u64::from(FORMAT_VERSION)) {
            return Err(field(
                "format_version",
                FORMAT_VERSION.to_string(),
                ver.map_or("<missing>".to_string(), |v| v.to_string()),
            ));
        }
        let m: Manifest = serde_json::from_value(head).map_err(json)?;
        m.validate()?;
        Ok(m)
    }

    /// The rules of the format that need no other file.
    pub fn validate(&self) -> Result<(), BundleError> {
        let p = &self.preprocessing;
        let n = p.gauge_count;
        if n == 0 {
            return Err(field("preprocessing.gauge_count", "at least 1", 0));
        }
        let end = p.first_gauge.saturating_add(n);
        if end > MAX_GAUGES {
            return Err(field(
                "preprocessing.first_gauge + gauge_count",
                format!("at most {MAX_GAUGES}"),
                end,
            ));
        }
        if !(p.gauge_pitch_mm.is_finite() && p.gauge_pitch_mm > 0.0) {
            return Err(field(
                "preprocessing.gauge_pitch_mm",
                "a finite number > 0",
                p.gauge_pitch_mm,
            ));
        }
        if p.nan_fill != "linear" {
            return Err(field(
                "preprocessing.nan_fill",
                "\"linear\"",
                format!("{:?}", p.nan_fill),
            ));
        }
        if !(0.0..=1.0).contains(&p.max_nan_fraction) {
            return Err(field(
                "preprocessing.max_nan_fraction",
                "a number in [0, 1]",
                p.max_nan_fraction,
            ));
        }
        if !(1..=n).contains(&p.gb_downsample_dim) {
            return Err(field(
                "preprocessing.gb_downsample_dim",
                format!("1..={n} (gauge_count)"),
                p.gb_downsample_dim,
            ));
        }
        for (name, v) in [
            ("strain_mean", &p.strain_mean),
            ("strain_std", &p.strain_std),
        ] {
            if v.len() != n {
                return Err(field(
                    &format!("preprocessing.{name}"),
                    format!("{n} entries (gauge_count)"),
                    format!("{} entries", v.len()),
                ));
            }
        }
        if let Some((i, m)) = p
            .strain_mean
            .iter()
            .enumerate()
            .find(|(_, m)| !m.is_finite())
        {
            return Err(field(
                &format!("preprocessing.strain_mean[{i}]"),
                "a finite number",
                m,
            ));
        }
        if let Some((i, s)) = p
            .strain_std
            .iter()
            .enumerate()
            .find(|(_, s)| !(s.is_finite() && **s > 0.0))
        {
            return Err(field(
                &format!("preprocessing.strain_std[{i}]"),
                "a finite number > 0",
                s,
            ));
        }
        if !p.motor_mean_mm.is_finite() {
            return Err(field(
                "preprocessing.motor_mean_mm",
                "a finite number",
                p.motor_mean_mm,
            ));
        }
        if !(p.motor_std_mm.is_finite() && p.motor_std_mm > 0.0) {
            return Err(field(
                "preprocessing.motor_std_mm",
                "a finite number > 0",
                p.motor_std_mm,
            ));
        }
        if self.regions.count == 0 {
            return Err(field("regions.count", "at least 1", 0));
        }
        if !(self.regions.length_mm.is_finite() && self.regions.length_mm > 0.0) {
            return Err(field(
                "regions.length_mm",
                "a finite number > 0",
                self.regions.length_mm,
            ));
        }
        let t = self.classifier.threshold;
        if !(0.0..=1.0).contains(&t) {
            return Err(field("classifier.threshold", "a number in [0, 1]", t));
        }
        Ok(())
    }

    /// The region grid.
    pub fn regions(&self) -> Regions {
        Regions {
            count: self.regions.count,
            length_mm: self.regions.length_mm,
        }
    }

    /// Refuse a stream this bundle was not made for. `stream_gauges` is the number of gauges in
    /// the channel's frames, `pitch_mm` the gauge pitch from the interrogator's metadata.
    pub fn check_stream(
        &self,
        stream_gauges: usize,
        pitch_mm: Option<f64>,
    ) -> Result<(), StreamMismatch> {
        let p = &self.preprocessing;
        let needed = p.first_gauge.saturating_add(p.gauge_count);
        if stream_gauges < needed {
            return Err(StreamMismatch::TooFewGauges {
                stream_gauges,
                needed,
                first_gauge: p.first_gauge,
                gauge_count: p.gauge_count,
            });
        }
        if let Some(pitch) = pitch_mm
            && (pitch.is_nan() || (pitch - p.gauge_pitch_mm).abs() > PITCH_TOLERANCE_MM)
        {
            return Err(StreamMismatch::Pitch {
                stream_mm: pitch,
                bundle_mm: p.gauge_pitch_mm,
            });
        }
        Ok(())
    }
}

/// Resolve a file named in `bundle.json` inside the bundle folder and check its hash.
fn read_listed(dir: &Path, file: &str, sha256: &str, what: &str) -> Result<Vec<u8>, BundleError> {
    let rel = Path::new(file);
    if file.is_empty()
        || rel.is_absolute()
        || rel
            .components()
            .any(|c| !matches!(c, std::path::Component::Normal(_)))
    {
        return Err(BundleError::FileOutsideBundle {
            file: format!("{what} `{file}`"),
        });
    }
    let bytes = read(&dir.join(rel))?;
    let computed = sha256_hex(&bytes);
    if !computed.eq_ignore_ascii_case(sha256.trim()) {
        return Err(BundleError::HashMismatch {
            file: file.to_string(),
            expected: sha256.to_string(),
            computed,
        });
    }
    Ok(bytes)
}

/// A validated, loaded bundle.
#[derive(Debug)]
pub struct Bundle {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub classifier: TreeEnsemble,
    pub regressor: CnnFilm,
    /// The bytes of `golden.json` (hash-checked), for [`crate::golden::Golden::from_json`].
    pub golden_json: String,
}

impl Bundle {
    /// Load and validate the bundle in `dir`.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, BundleError> {
        let dir = dir.as_ref().to_path_buf();
        let manifest_path = dir.join("bundle.json");
        let text = String::from_utf8_lossy(&read(&manifest_path)?).into_owned();
        let manifest = Manifest::from_json(&manifest_path, &text)?;

        let c = &manifest.classifier;
        let gb = read_listed(&dir, &c.file, &c.sha256, "classifier")?;
        let classifier =
            TreeEnsemble::from_json(&String::from_utf8_lossy(&gb)).map_err(|source| {
                BundleError::Trees {
                    file: c.file.clone(),
                    source,
                }
            })?;
        let dim = manifest.preprocessing.gb_downsample_dim;
        if classifier.n_features() != dim {
            return Err(field(
                "preprocessing.gb_downsample_dim",
                format!("{} (n_features of {})", classifier.n_features(), c.file),
                dim,
            ));
        }

        let r = &manifest.regressor;
        let onnx = read_listed(&dir, &r.file, &r.sha256, "regressor")?;
        let spec = RegressorSpec {
            strain_input: r.strain_input.clone(),
            motor_input: r.motor_input.clone(),
            output: r.output.clone(),
            gauge_count: manifest.preprocessing.gauge_count,
            regions: manifest.regions.count,
        };
        let regressor = CnnFilm::from_bytes(&r.file, &onnx, &spec)?;

        let g = &manifest.golden;
        let golden = read_listed(&dir, &g.file, &g.sha256, "golden")?;
        let golden_json = String::from_utf8(golden).map_err(|e| BundleError::Json {
            path: dir.join(&g.file),
            message: e.to_string(),
        })?;
        Ok(Self {
            dir,
            manifest,
            classifier,
            regressor,
            golden_json,
        })
    }
}
