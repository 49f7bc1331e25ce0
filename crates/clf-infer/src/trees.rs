//! Gradient-boosted tree ensembles exported from scikit-learn (`gb.json`).
//!
//! The evaluator reproduces scikit-learn's `predict_proba(X)[:, 1]` for a binary
//! `GradientBoostingClassifier` (trees traversed on the float32-rounded feature, compared in f64
//! with the f64 threshold, `raw += learning_rate * leaf` in stage order, as `predict_stages`
//! does) and for a binary `HistGradientBoostingClassifier` (float64 features, learned direction
//! for NaN, leaves already scaled, `raw = baseline + Σ leaf`). See `docs/bundle-format.md`.

use serde::Deserialize;
use thiserror::Error;

/// The only `format` string a tree file may carry.
pub const FORMAT: &str = "clf-rig-trees";
/// The `format_version` this reader knows.
pub const FORMAT_VERSION: u32 = 1;

/// Why a tree file was refused or a prediction could not be made.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TreeError {
    #[error("gb.json is not valid JSON for the tree format: {0}")]
    Json(String),
    #[error("gb.json field `{field}`: expected {expected}, found {found}")]
    Field {
        field: String,
        expected: String,
        found: String,
    },
    #[error("tree {tree}: {problem}")]
    Malformed { tree: usize, problem: String },
    #[error("feature vector has {got} values, the ensemble expects {expected}")]
    FeatureCount { got: usize, expected: usize },
    #[error("feature {feature} is NaN and tree {tree} has no direction for missing values")]
    NanFeature { feature: usize, tree: usize },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEnsemble {
    format: String,
    format_version: u32,
    source: String,
    #[serde(default)]
    sklearn_version: Option<String>,
    n_features: usize,
    feature_dtype: String,
    link: String,
    init_raw: f64,
    scale: f64,
    trees: Vec<RawTree>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTree {
    left: Vec<i64>,
    right: Vec<i64>,
    feature: Vec<i64>,
    threshold: Vec<Option<f64>>,
    value: Vec<f64>,
    #[serde(default)]
    missing_left: Option<Vec<bool>>,
}

/// Direction taken by a NaN feature at an internal node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Missing {
    Left,
    Right,
    Error,
}

/// One node, flattened: indices are global into [`TreeEnsemble::nodes`].
#[derive(Debug, Clone, Copy)]
struct Node {
    /// Split threshold, or the leaf value for a leaf.
    threshold_or_value: f64,
    /// Feature index; `u32::MAX` marks a leaf.
    feature: u32,
    left: u32,
    right: u32,
    missing: Missing,
}

const LEAF: u32 = u32::MAX;

/// A binary gradient-boosted classifier ready to evaluate.
#[derive(Debug, Clone)]
pub struct TreeEnsemble {
    nodes: Vec<Node>,
    roots: Vec<u32>,
    n_features: usize,
    round_to_f32: bool,
    init_raw: f64,
    scale: f64,
    source: String,
    sklearn_version: Option<String>,
}

fn field(field: &str, expected: impl Into<String>, found: impl ToString) -> TreeError {
    TreeError::Field {
        field: field.to_string(),
        expected: expected.into(),
        found: found.to_string(),
    }
}

impl TreeEnsemble {
    /// Parse and validate a `gb.json` document.
    pub fn from_json(text: &str) -> Result<Self, TreeError> {
        let head: serde_json::Value =
            serde_json::from_str(text).map_err(|e| TreeError::Json(e.to_string()))?;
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
        let raw: RawEnsemble =
            serde_json::from_value(head).map_err(|e| TreeError::Json(e.to_string()))?;
        Self::from_raw(raw)
    }

    fn from_raw(raw: RawEnsemble) -> Result<Self, TreeError> {
        debug_assert_eq!(raw.format, FORMAT);
        debug_assert_eq!(raw.format_version, FORMAT_VERSION);
        let round_to_f32 = match raw.feature_dtype.as_str() {
            "float32" => true,
            "float64" => false,
            other => return Err(field("feature_dtype", "float32 or float64", other)),
        };
        if raw.link != "logistic" {
            return Err(field("link", "logistic", &raw.link));
        }
        if raw.n_features == 0 {
            return Err(field("n_features", "at least 1", 0));
        }
        if !raw.init_raw.is_finite() {
            return Err(field("init_raw", "a finite number", raw.init_raw));
        }
        if !raw.scale.is_finite() {
            return Err(field("scale", "a finite number", raw.scale));
        }
        if raw.trees.is_empty() {
            return Err(field("trees", "at least one tree", 0));
        }
        let mut nodes = Vec::new();
        let mut roots = Vec::with_capacity(raw.trees.len());
        for (t, tree) in raw.trees.iter().enumerate() {
            let bad = |problem: String| TreeError::Malformed { tree: t, problem };
            let n = tree.left.len();
            if n == 0 {
                return Err(bad("has no nodes".into()));
            }
            for (name, len) in [
                ("right", tree.right.len()),
                ("feature", tree.feature.len()),
                ("threshold", tree.threshold.len()),
                ("value", tree.value.len()),
                (
                    "missing_left",
                    tree.missing_left.as_ref().map_or(n, Vec::len),
                ),
            ] {
                if len != n {
                    return Err(bad(format!("`{name}` has {len} entries, `left` has {n}")));
                }
            }
            let base = nodes.len();
            if base + n > (LEAF as usize) {
                return Err(bad("too many nodes".into()));
            }
            #[allow(clippy::cast_possible_truncation)]
            roots.push(base as u32);
            for i in 0..n {
                let (l, r) = (tree.left[i], tree.right[i]);
                if l == -1 {
                    let v = tree.value[i];
                    if !v.is_finite() {
                        return Err(bad(format!("leaf {i} has a non-finite value {v}")));
                    }
                    nodes.push(Node {
                        threshold_or_value: v,
                        feature: LEAF,
                        left: 0,
                        right: 0,
                        missing: Missing::Error,
                    });
                    continue;
                }
                // Children after their parent: every traversal ends at a leaf.
                let child_ok = |c: i64| usize::try_from(c).is_ok_and(|c| c > i && c < n);
                if !child_ok(l) || !child_ok(r) {
                    return Err(bad(format!(
                        "node {i} has children {l}, {r}; they must lie in {}..{n}",
                        i + 1
                    )));
                }
                let f = tree.feature[i];
                let feature = usize::try_from(f)
                    .ok()
                    .filter(|&f| f < raw.n_features)
                    .ok_or_else(|| {
                        bad(format!(
                            "node {i} splits on feature {f}, outside 0..{}",
                            raw.n_features
                        ))
                    })?;
                // `null` threshold: +infinity (every non-NaN value goes left).
                let threshold = tree.threshold[i].unwrap_or(f64::INFINITY);
                if threshold.is_nan() {
                    return Err(bad(format!("node {i} has a NaN threshold")));
                }
                let missing = match &tree.missing_left {
                    Some(m) if m[i] => Missing::Left,
                    Some(_) => Missing::Right,
                    None => Missing::Error,
                };
                #[allow(clippy::cast_possible_truncation)]
                nodes.push(Node {
                    threshold_or_value: threshold,
                    feature: feature as u32,
                    left: (base + l as usize) as u32,
                    right: (base + r as usize) as u32,
                    missing,
                });
            }
        }
        Ok(Self {
            nodes,
            roots,
            n_features: raw.n_features,
            round_to_f32,
            init_raw: raw.init_raw,
            scale: raw.scale,
            source: raw.source,
            sklearn_version: raw.sklearn_version,
        })
    }

    /// Number of input features.
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// Number of trees (stages).
    pub fn n_trees(&self) -> usize {
        self.roots.len()
    }

    /// The scikit-learn class the ensemble was exported from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The scikit-learn version recorded at export, if any.
    pub fn sklearn_version(&self) -> Option<&str> {
        self.sklearn_version.as_deref()
    }

    /// The raw score (log-odds of contact).
    pub fn raw_score(&self, x: &[f64]) -> Result<f64, TreeError> {
        if x.len() != self.n_features {
            return Err(TreeError::FeatureCount {
                got: x.len(),
                expected: self.n_features,
            });
        }
        let mut raw = self.init_raw;
        for (t, &root) in self.roots.iter().enumerate() {
            let mut node = self.node(root);
            while node.feature != LEAF {
                let f = node.feature as usize;
                let mut v = x.get(f).copied().unwrap_or(f64::NAN);
                if self.round_to_f32 {
                    #[allow(clippy::cast_possible_truncation)]
                    let r = f64::from(v as f32);
                    v = r;
                }
                let next = if v.is_nan() {
                    match node.missing {
                        Missing::Left => node.left,
                        Missing::Right => node.right,
                        Missing::Error => {
                            return Err(TreeError::NanFeature {
                                feature: f,
                                tree: t,
                            });
                        }
                    }
                } else if v <= node.threshold_or_value {
                    node.left
                } else {
                    node.right
                };
                node = self.node(next);
            }
            raw += self.scale * node.threshold_or_value;
        }
        Ok(raw)
    }

    /// Probability of contact, `1 / (1 + exp(-raw))`.
    pub fn predict_proba(&self, x: &[f64]) -> Result<f64, TreeError> {
        self.raw_score(x).map(logistic)
    }

    fn node(&self, id: u32) -> Node {
        // Ids were validated at load; a leaf stands in should that ever fail.
        self.nodes.get(id as usize).copied().unwrap_or(Node {
            threshold_or_value: f64::NAN,
            feature: LEAF,
            left: 0,
            right: 0,
            missing: Missing::Error,
        })
    }
}

/// The logistic link used by scikit-learn's binomial loss.
pub fn logistic(raw: f64) -> f64 {
    1.0 / (1.0 + (-raw).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc(trees: &str, dtype: &str) -> String {
        format!(
            r#"{{"format":"clf-rig-trees","format_version":1,"source":"test","n_features":2,
            "feature_dtype":"{dtype}","link":"logistic","init_raw":0.5,"scale":0.1,"trees":[{trees}]}}"#
        )
    }

    const STUMP: &str = r#"{"left":[1,-1,-1],"right":[2,-1,-1],"feature":[1,-1,-1],
        "threshold":[0.1,0,0],"value":[0,-2.0,3.0]}"#;

    #[test]
    fn stump_goes_left_on_equal() {
        let e = TreeEnsemble::from_json(&doc(STUMP, "float64")).unwrap();
        assert_eq!(e.raw_score(&[9.0, 0.1]).unwrap(), 0.5 + 0.1 * -2.0);
        assert_eq!(e.raw_score(&[9.0, 0.11]).unwrap(), 0.5 + 0.1 * 3.0);
        assert!((e.predict_proba(&[0.0, 0.0]).unwrap() - logistic(0.3)).abs() < 1e-15);
    }

    #[test]
    fn float32_rounding_changes_the_branch() {
        // 0.1 rounded to f32 is 0.10000000149..., above the f64 threshold 0.1.
        let e = TreeEnsemble::from_json(&doc(STUMP, "float32")).unwrap();
        assert_eq!(e.raw_score(&[0.0, 0.1]).unwrap(), 0.5 + 0.1 * 3.0);
    }

    #[test]
    fn nan_without_direction_is_an_error() {
        let e = TreeEnsemble::from_json(&doc(STUMP, "float64")).unwrap();
        assert_eq!(
            e.raw_score(&[0.0, f64::NAN]),
            Err(TreeError::NanFeature {
                feature: 1,
                tree: 0
            })
        );
        assert_eq!(
            e.raw_score(&[0.0]),
            Err(TreeError::FeatureCount {
                got: 1,
                expected: 2
            })
        );
    }

    #[test]
    fn null_threshold_is_infinity_and_missing_direction_is_used() {
        let t = r#"{"left":[1,-1,-1],"right":[2,-1,-1],"feature":[0,-1,-1],
            "threshold":[null,0,0],"value":[0,-1.0,1.0],"missing_left":[false,false,false]}"#;
        let e = TreeEnsemble::from_json(&doc(t, "float64")).unwrap();
        assert_eq!(e.raw_score(&[1e300, 0.0]).unwrap(), 0.5 - 0.1);
        assert_eq!(e.raw_score(&[f64::NAN, 0.0]).unwrap(), 0.5 + 0.1);
    }

    #[test]
    fn malformed_trees_are_refused() {
        let cyc =
            r#"{"left":[0,-1],"right":[1,-1],"feature":[0,-1],"threshold":[0,0],"value":[0,1]}"#;
        assert!(matches!(
            TreeEnsemble::from_json(&doc(cyc, "float64")),
            Err(TreeError::Malformed { tree: 0, .. })
        ));
        let feat = r#"{"left":[1,-1,-1],"right":[2,-1,-1],"feature":[7,-1,-1],"threshold":[0,0,0],"value":[0,1,1]}"#;
        assert!(matches!(
            TreeEnsemble::from_json(&doc(feat, "float64")),
            Err(TreeError::Malformed { .. })
        ));
        let short = r#"{"left":[1,-1,-1],"right":[2,-1],"feature":[0,-1,-1],"threshold":[0,0,0],"value":[0,1,1]}"#;
        assert!(TreeEnsemble::from_json(&doc(short, "float64")).is_err());
        assert!(matches!(
            TreeEnsemble::from_json(&doc(STUMP, "float16")),
            Err(TreeError::Field { .. })
        ));
        let v2 = doc(STUMP, "float64").replace("\"format_version\":1", "\"format_version\":2");
        assert_eq!(
            TreeEnsemble::from_json(&v2).unwrap_err(),
            TreeError::Field {
                field: "format_version".into(),
                expected: "1".into(),
                found: "2".into()
            }
        );
    }
}
