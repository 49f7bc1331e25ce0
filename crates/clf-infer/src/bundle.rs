//! Model bundles (`models/<name>/`): manifest, validation and loading.
//!
//! [`Bundle::load`] checks the SHA-256 of every file of the folder against `SHA256SUMS`
//! (`bundle.json` included; a file that is not listed is refused too), reads `bundle.json`
//! (unknown keys refused), checks every rule of `docs/bundle-format.md`, parses the tree
//! ensemble and `golden.json` and prepares the CNN–FiLM. [`crate::Cascade::load`] then runs
//! the golden cases and refuses a bundle that fails one. Each refusal is a [`BundleError`]
//! naming the field (or file, or case) and both values.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

use crate::golden::{Golden, GoldenError};
use crate::preprocess::Preprocessing;
use crate::regressor::{CnnFilm, Regions, RegressorError, RegressorSpec};
use crate::trees::{TreeEnsemble, TreeError};

/// The `format` string of `bundle.json`.
pub const FORMAT: &str = "clf-rig-bundle";
/// The `format_version` this reader knows. Version 2 hashes every file in `SHA256SUMS`
/// (version 1 kept per-file hashes in `bundle.json`, which was itself unhashed).
pub const FORMAT_VERSION: u32 = 2;
/// The checksum list of a bundle: one `<sha256 hex>  <relative path>` line per file of the
/// folder except itself, as `sha256sum` writes and checks it.
pub const CHECKSUMS: &str = "SHA256SUMS";
/// Most files a bundle folder may hold (a bound on the walk).
pub const MAX_FILES: usize = 10_000;
/// Largest `SHA256SUMS`, bytes.
pub const MAX_CHECKSUMS_LEN: usize = 1 << 20;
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
    #[error("{CHECKSUMS} line {line}: {problem}")]
    Checksums { line: usize, problem: String },
    #[error("{file} is in the bundle folder but not in {CHECKSUMS} (every file is hashed)")]
    Unlisted { file: String },
    #[error("{file} is listed in {CHECKSUMS} but missing")]
    Missing { file: String },
    #[error("{file} is not a regular file (links and special files are refused)")]
    NotAFile { file: String },
    #[error("more than {MAX_FILES} files in the bundle folder")]
    TooManyFiles,
    #[error("{file}: {source}")]
    Golden {
        file: String,
        #[source]
        source: GoldenError,
    },
    #[error("golden case `{case}` fails: {what}")]
    GoldenCase { case: String, what: String },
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

/// `bundle.json`, as written. Unknown keys are refused (a misspelt key is not silently
/// ignored); `training` is free-form provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
#[serde(deny_unknown_fields)]
pub struct RegionsSpec {
    pub count: usize,
    pub length_mm: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetSpec {
    pub sigma_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassifierSpec {
    pub file: String,
    pub threshold: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegressorFile {
    pub file: String,
    pub strain_input: String,
    pub motor_input: String,
    pub output: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileSpec {
    pub file: String,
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
        Self::check_version(path, text)?;
        let head: serde_json::Value = serde_json::from_str(text).map_err(json)?;
        let m: Manifest = serde_json::from_value(head).map_err(json)?;
        m.validate()?;
        Ok(m)
    }

    /// `format` and `format_version` of `bundle.json` text, checked before anything else.
    pub fn check_version(path: &Path, text: &str) -> Result<(), BundleError> {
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
                format!(
                    "{FORMAT_VERSION} (a version 1 bundle is upgraded by `python -m clf_rig upgrade DIR`)"
                ),
                ver.map_or("<missing>".to_string(), |v| v.to_string()),
            ));
        }
        Ok(())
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
        // 0 would make every frame a contact, 1 none (a probability reaches 1 only by
        // rounding): both are refused.
        let t = self.classifier.threshold;
        if !(t > 0.0 && t < 1.0) {
            return Err(field("classifier.threshold", "a number in (0, 1)", t));
        }
        if let Some(target) = &self.target
            && !(target.sigma_mm.is_finite() && target.sigma_mm > 0.0)
        {
            return Err(field(
                "target.sigma_mm",
                "a finite number > 0",
                target.sigma_mm,
            ));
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

/// A relative path of the bundle (`/`-separated) that stays inside the folder.
fn plain_relative(file: &str) -> bool {
    let rel = Path::new(file);
    !file.is_empty()
        && !file.contains('\\')
        && !rel.is_absolute()
        && rel
            .components()
            .all(|c| matches!(c, std::path::Component::Normal(_)))
}

/// Parses `SHA256SUMS`: `<64 hex digits>  <path>` (or ` *<path>`, sha256sum's binary mark)
/// per line; paths plain, relative and unique.
fn parse_checksums(text: &str) -> Result<std::collections::BTreeMap<String, String>, BundleError> {
    let mut out = std::collections::BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let bad = |problem: String| BundleError::Checksums {
            line: line_no,
            problem,
        };
        if line.trim().is_empty() {
            continue;
        }
        let (hash, rest) = line
            .split_at_checked(64)
            .ok_or_else(|| bad("expected 64 hex digits, two spaces and a path".into()))?;
        if !hash.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad(format!("{hash:?} is not a SHA-256 in hex")));
        }
        let path = rest
            .strip_prefix("  ")
            .or_else(|| rest.strip_prefix(" *"))
            .ok_or_else(|| bad("expected two spaces between the hash and the path".into()))?;
        if !plain_relative(path) {
            return Err(BundleError::FileOutsideBundle {
                file: format!("{CHECKSUMS} entry `{path}`"),
            });
        }
        if path == CHECKSUMS {
            return Err(bad(format!("{CHECKSUMS} cannot list itself")));
        }
        if out
            .insert(path.to_string(), hash.to_ascii_lowercase())
            .is_some()
        {
            return Err(bad(format!("`{path}` is listed twice")));
        }
    }
    Ok(out)
}

/// Every regular file under `dir`, as `/`-separated relative paths, except `SHA256SUMS`.
fn walk(dir: &Path) -> Result<Vec<String>, BundleError> {
    let mut out = Vec::new();
    let mut stack = vec![(dir.to_path_buf(), String::new())];
    while let Some((abs, rel)) = stack.pop() {
        let entries = std::fs::read_dir(&abs).map_err(|source| BundleError::Io {
            path: abs.clone(),
            source,
        })?;
        for e in entries {
            let e = e.map_err(|source| BundleError::Io {
                path: abs.clone(),
                source,
            })?;
            let name = e.file_name().to_string_lossy().into_owned();
            let r = if rel.is_empty() {
                name
            } else {
                format!("{rel}/{name}")
            };
            let ty = e.file_type().map_err(|source| BundleError::Io {
                path: e.path(),
                source,
            })?;
            if ty.is_dir() {
                stack.push((e.path(), r));
            } else if ty.is_file() {
                if r != CHECKSUMS {
                    out.push(r);
                }
            } else {
                return Err(BundleError::NotAFile { file: r });
            }
            if out.len() + stack.len() > MAX_FILES {
                return Err(BundleError::TooManyFiles);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Checks every file of `dir` against `SHA256SUMS`; returns the bytes of the files the
/// loader parses (`keep`), read once.
fn verify_checksums(
    dir: &Path,
    keep: &[&str],
) -> Result<std::collections::BTreeMap<String, Vec<u8>>, BundleError> {
    let sums_path = dir.join(CHECKSUMS);
    let meta = std::fs::metadata(&sums_path).map_err(|source| BundleError::Io {
        path: sums_path.clone(),
        source,
    })?;
    if meta.len() > MAX_CHECKSUMS_LEN as u64 {
        return Err(BundleError::Checksums {
            line: 0,
            problem: format!("{} bytes, more than {MAX_CHECKSUMS_LEN}", meta.len()),
        });
    }
    let text = read(&sums_path)?;
    let text = String::from_utf8(text).map_err(|e| BundleError::Checksums {
        line: 0,
        problem: format!("not UTF-8: {e}"),
    })?;
    let listed = parse_checksums(&text)?;
    let present = walk(dir)?;
    if let Some(f) = present.iter().find(|f| !listed.contains_key(*f)) {
        return Err(BundleError::Unlisted { file: f.clone() });
    }
    if let Some(f) = listed.keys().find(|f| present.binary_search(f).is_err()) {
        return Err(BundleError::Missing { file: f.clone() });
    }
    let mut kept = std::collections::BTreeMap::new();
    for (file, expected) in &listed {
        let bytes = read(&dir.join(file))?;
        let computed = sha256_hex(&bytes);
        if computed != *expected {
            return Err(BundleError::HashMismatch {
                file: file.clone(),
                expected: expected.clone(),
                computed,
            });
        }
        if keep.contains(&file.as_str()) {
            kept.insert(file.clone(), bytes);
        }
    }
    Ok(kept)
}

/// The bytes of `file`, named in `bundle.json` as `what`, from the verified files.
fn listed(
    files: &std::collections::BTreeMap<String, Vec<u8>>,
    file: &str,
    what: &str,
) -> Result<Vec<u8>, BundleError> {
    if !plain_relative(file) {
        return Err(BundleError::FileOutsideBundle {
            file: format!("{what} `{file}`"),
        });
    }
    files
        .get(file)
        .cloned()
        .ok_or_else(|| BundleError::Missing {
            file: file.to_string(),
        })
}

/// A validated, loaded bundle.
#[derive(Debug)]
pub struct Bundle {
    pub dir: PathBuf,
    pub manifest: Manifest,
    pub classifier: TreeEnsemble,
    pub regressor: CnnFilm,
    /// `golden.json`, parsed and checked against the manifest's shapes.
    pub golden: Golden,
    /// The text of `golden.json` (hash-checked).
    pub golden_json: String,
}

impl Bundle {
    /// Load and validate the bundle in `dir` (the golden cases are run by
    /// [`crate::Cascade::load`] / [`crate::Cascade::from_bundle`]).
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, BundleError> {
        let dir = dir.as_ref().to_path_buf();
        let manifest_path = dir.join("bundle.json");
        // The manifest is read after its hash is checked, but its version first: a bundle of
        // another version is refused by its version, not by a missing SHA256SUMS.
        let head = read(&manifest_path)?;
        Manifest::check_version(&manifest_path, &String::from_utf8_lossy(&head))?;
        let files = {
            // Which files to keep is known only from the manifest; it names at most three.
            let m: serde_json::Value =
                serde_json::from_slice(&head).map_err(|e| BundleError::Json {
                    path: manifest_path.clone(),
                    message: e.to_string(),
                })?;
            let name = |k: &str| {
                m.get(k)
                    .and_then(|v| v.get("file"))
                    .and_then(|v| v.as_str())
                    .unwrap_or_default()
                    .to_string()
            };
            let (c, r, g) = (name("classifier"), name("regressor"), name("golden"));
            verify_checksums(&dir, &["bundle.json", &c, &r, &g])?
        };
        let text =
            String::from_utf8_lossy(&listed(&files, "bundle.json", "manifest")?).into_owned();
        let manifest = Manifest::from_json(&manifest_path, &text)?;

        let c = &manifest.classifier;
        let gb = listed(&files, &c.file, "classifier")?;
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
        let onnx = listed(&files, &r.file, "regressor")?;
        let spec = RegressorSpec {
            strain_input: r.strain_input.clone(),
            motor_input: r.motor_input.clone(),
            output: r.output.clone(),
            gauge_count: manifest.preprocessing.gauge_count,
            regions: manifest.regions.count,
        };
        let regressor = CnnFilm::from_bytes(&r.file, &onnx, &spec)?;

        let g = &manifest.golden;
        let golden_bytes = listed(&files, &g.file, "golden")?;
        let golden_err = |source| BundleError::Golden {
            file: g.file.clone(),
            source,
        };
        let golden_json = String::from_utf8(golden_bytes)
            .map_err(|e| golden_err(GoldenError::Json(e.to_string())))?;
        let golden = Golden::from_json(&golden_json).map_err(golden_err)?;
        golden
            .check_shapes(
                manifest.preprocessing.gauge_count,
                dim,
                manifest.regions.count,
            )
            .map_err(golden_err)?;
        Ok(Self {
            dir,
            manifest,
            classifier,
            regressor,
            golden,
            golden_json,
        })
    }
}

/// Runs every text parser and check of the bundle loader on arbitrary bytes (the manifest,
/// `gb.json`, `golden.json`, `SHA256SUMS`), without the ONNX model: for the bundle fuzz target
/// and its stable smoke test. Never panics on any input; returns how many of the four parsed.
#[doc(hidden)]
pub fn __fuzz_bundle_texts(
    manifest: &[u8],
    trees: &[u8],
    golden: &[u8],
    checksums: &[u8],
) -> usize {
    let m = Manifest::from_json(Path::new("bundle.json"), &String::from_utf8_lossy(manifest));
    let t = TreeEnsemble::from_json(&String::from_utf8_lossy(trees));
    let g = Golden::from_json(&String::from_utf8_lossy(golden));
    let c = parse_checksums(&String::from_utf8_lossy(checksums));
    if let (Ok(m), Ok(g)) = (&m, &g) {
        let _ = g.check_shapes(
            m.preprocessing.gauge_count,
            m.preprocessing.gb_downsample_dim,
            m.regions.count,
        );
    }
    if let Ok(t) = &t
        && t.n_features() <= 4096
    {
        let _ = t.predict_proba(&vec![0.5; t.n_features()]);
        let _ = t.predict_proba(&vec![f64::NAN; t.n_features()]);
    }
    usize::from(m.is_ok())
        + usize::from(t.is_ok())
        + usize::from(g.is_ok())
        + usize::from(c.is_ok())
}
