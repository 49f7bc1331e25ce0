//! Tree ensembles against scikit-learn's predict_proba on many inputs (fixtures/trees).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use clf_infer::TreeEnsemble;
use serde_json::Value;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/trees")
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn load(golden: &Value, key: &str) -> TreeEnsemble {
    let file = golden[key]["file"].as_str().unwrap();
    TreeEnsemble::from_json(&std::fs::read_to_string(fixtures().join(file)).unwrap()).unwrap()
}

fn check(model: &TreeEnsemble, xs: &[Vec<f64>], expected: &[f64], tol: f64) -> f64 {
    assert_eq!(xs.len(), expected.len());
    assert!(xs.len() >= 50, "too few test inputs");
    let mut worst = 0.0f64;
    for (i, (x, &p)) in xs.iter().zip(expected).enumerate() {
        let got = model.predict_proba(x).unwrap();
        let d = (got - p).abs();
        assert!(
            d <= tol,
            "input {i}: {got} vs scikit-learn {p} (diff {d:e})"
        );
        worst = worst.max(d);
    }
    worst
}

fn golden() -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixtures().join("golden.json")).unwrap()).unwrap()
}

#[test]
fn gradient_boosting_matches_sklearn() {
    let g = golden();
    let tol = g["tolerance"].as_f64().unwrap();
    let model = load(&g, "gb");
    assert_eq!(
        model.source(),
        "sklearn.ensemble.GradientBoostingClassifier"
    );
    let xs = rows(&g["x"]);
    let p = floats(&g["gb"]["proba"]);
    // the inputs must span both classes for the test to mean anything
    assert!(p.iter().any(|&v| v > 0.5) && p.iter().any(|&v| v < 0.5));
    let worst = check(&model, &xs, &p, tol);
    eprintln!(
        "GradientBoostingClassifier: {} inputs, max |diff| {worst:e}",
        xs.len()
    );
}

#[test]
fn hist_gradient_boosting_matches_sklearn_including_nan() {
    let g = golden();
    let tol = g["tolerance"].as_f64().unwrap();
    let model = load(&g, "hgb");
    assert_eq!(
        model.source(),
        "sklearn.ensemble.HistGradientBoostingClassifier"
    );
    let worst = check(&model, &rows(&g["x"]), &floats(&g["hgb"]["proba"]), tol);
    let xn = rows(&g["x_nan"]);
    assert!(xn.iter().flatten().any(|v| v.is_nan()));
    let worst_nan = check(&model, &xn, &floats(&g["hgb"]["proba_nan"]), tol);
    eprintln!("HistGradientBoostingClassifier: max |diff| {worst:e}, with NaN {worst_nan:e}");
}
