"""Export a trained cascade to a model bundle (docs/bundle-format.md).

Writes ``gb.json`` (checked against scikit-learn's ``predict_proba`` within 1e-9),
``cnn_film.onnx`` (fixed batch of 1, checked against PyTorch within 1e-5 with onnxruntime when it
is installed), ``golden.json`` (frames of the dataset, one with NaN gauges, and the outputs the
cascade must give, preprocessing done by the Rust code), ``bundle.json``, ``README.md`` and,
last, ``SHA256SUMS``: the SHA-256 of every file of the folder (``bundle.json`` included), which
``clf-infer`` checks at load (format version 2, docs/bundle-format.md).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig import __version__, gb, preprocess, targets
from clf_rig.dataset import Dataset
from clf_rig.errors import ModelError
from clf_rig.train import Cascade

ONNX_TOLERANCE = 1e-5
PROBABILITY_TOLERANCE = 1e-9
FORMAT_VERSION = 2
CHECKSUMS = "SHA256SUMS"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def export_onnx(model: Any, gauge_count: int, path: Path) -> None:
    """ONNX of the CNN-FiLM with fixed shapes ``strain [1,1,G]``, ``motor [1,1]`` -> ``tau``."""
    import onnx
    import torch

    model.eval()
    args = (torch.zeros(1, 1, gauge_count), torch.zeros(1, 1))
    tmp = path.with_suffix(".tmp.onnx")
    with warnings.catch_warnings():
        # The exporter reports its own progress and deprecations as warnings; none of them
        # changes the graph, which is verified numerically below.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            args,
            str(tmp),
            input_names=["strain", "motor"],
            output_names=["tau"],
            opset_version=18,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    m = onnx.load(str(tmp))
    # tract refuses exporter value_info that disagrees with the fixed input facts: drop it.
    del m.graph.value_info[:]
    onnx.checker.check_model(m)
    onnx.save(m, str(path))
    tmp.unlink()
    for extra in path.parent.glob(tmp.name + "*"):
        extra.unlink()


def onnx_max_abs_diff(
    model: Any, path: Path, xs: NDArray[np.float32], xm: NDArray[np.float32]
) -> float:
    """Largest |onnxruntime - PyTorch| over frames ``xs [n,1,G]``, ``xm [n,1]``."""
    import onnxruntime as ort
    import torch

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    worst = 0.0
    with torch.no_grad():
        for i in range(xs.shape[0]):
            a = xs[i : i + 1]
            b = xm[i : i + 1]
            ref = model(torch.from_numpy(a), torch.from_numpy(b)).numpy()
            got = sess.run(["tau"], {"strain": a, "motor": b})[0]
            worst = max(worst, float(np.max(np.abs(ref.astype(np.float64) - got))))
    return worst


def golden_rows(data: Dataset, count: int, seed: int) -> NDArray[np.int64]:
    """Half contact, half non-contact frames, spread over the test ids, seeded."""
    rng = np.random.default_rng(seed)
    c = np.flatnonzero(data.contact)
    n = np.flatnonzero(~data.contact)
    k = count // 2
    pick = [
        rng.choice(c, min(k, c.size), replace=False),
        rng.choice(n, min(count - k, n.size), replace=False),
    ]
    return np.sort(np.concatenate(pick)).astype(np.int64)


def _nanify(
    frame: NDArray[np.float32], fraction: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """A copy with a run of NaN gauges, an isolated one and the first gauge NaN (within the
    allowed fraction) so the golden case exercises interior and edge fill."""
    f = frame.copy()
    g = f.size
    budget = max(1, int(fraction * g) // 2)
    start = int(rng.integers(g // 4, g // 2))
    f[start : start + budget] = np.nan
    f[0] = np.nan
    f[g - 3] = np.nan
    return f


def build_golden(cascade: Cascade, data: Dataset, count: int = 8, seed: int = 0) -> dict[str, Any]:
    import torch

    cfg = cascade.config
    rng = np.random.default_rng(seed + 1)
    rows = golden_rows(data, count, seed)
    frames = data.strain[rows].copy()
    names = []
    for i, r in enumerate(rows):
        kind = "contact" if data.contact[r] else "free"
        names.append(f"{kind}-{data.test_id[r]}-rep{data.repetition[r]}-row{r}")
        if i == 0:
            frames[i] = _nanify(frames[i], cfg.max_nan_fraction, rng)
            names[i] += "-nan"
    filled, ok = preprocess.fill_nan(frames, cfg.max_nan_fraction)
    if not ok.all():
        raise ModelError("a golden frame could not be preprocessed")
    feats = preprocess.gb_features(filled, cascade.classifier.dim)
    prob = cascade.classifier.predict_proba(feats)
    motor = data.motor_mm[rows]
    xs, xm = preprocess.cnn_input(filled, np.ascontiguousarray(motor), cascade.stats)
    with torch.no_grad():
        tau = np.concatenate(
            [
                cascade.regressor(
                    torch.from_numpy(xs[i : i + 1]), torch.from_numpy(xm[i : i + 1])
                ).numpy()
                for i in range(len(rows))
            ]
        ).astype(np.float64)
    dec = targets.decode(tau, cfg.grid)
    cases = []
    for i in range(len(rows)):
        cases.append(
            {
                "name": names[i],
                "strain": [None if not np.isfinite(v) else float(v) for v in frames[i]],
                "motor_mm": float(motor[i]),
                "expected": {
                    "gb_features": [float(v) for v in feats[i]],
                    "contact_probability": float(prob[i]),
                    "contact": bool(prob[i] >= cfg.threshold),
                    "tau": [float(v) for v in tau[i]],
                    "force_n": float(dec.force_n[i]),
                    "location_mm": float(dec.location_mm[i]),
                    "refined_location_mm": float(dec.refined_location_mm[i]),
                },
            }
        )
    return {
        "format": "clf-rig-golden",
        "format_version": 1,
        "tolerance": {
            "probability": PROBABILITY_TOLERANCE,
            "tau": ONNX_TOLERANCE,
            "features": 1e-9,
        },
        "cases": cases,
    }


def export_bundle(
    cascade: Cascade,
    data: Dataset,
    out: str | Path,
    name: str,
    command: str,
    recordings: list[str] | None = None,
    cv_mean: dict[str, float] | None = None,
    report_dir: str | Path | None = None,
    golden_count: int = 8,
    check_onnx: bool = True,
) -> Path:
    """Write the bundle folder ``out``; returns the path of ``bundle.json``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = cascade.config
    g = cascade.regressor.gauge_count

    doc = gb.to_json(cascade.classifier)
    (out / "gb.json").write_text(json.dumps(doc), encoding="utf-8")
    golden = build_golden(cascade, data, golden_count, cfg.cnn.seed)
    feats = np.array([c["expected"]["gb_features"] for c in golden["cases"]])
    diff = np.max(
        np.abs(gb.TreeEnsemble(doc).predict_proba(feats) - cascade.classifier.predict_proba(feats))
    )
    if diff > PROBABILITY_TOLERANCE:
        raise ModelError(
            f"gb.json differs from predict_proba by {diff:.3g} > {PROBABILITY_TOLERANCE}"
        )
    (out / "golden.json").write_text(json.dumps(golden), encoding="utf-8")

    onnx_path = out / "cnn_film.onnx"
    export_onnx(cascade.regressor, g, onnx_path)
    onnx_diff = None
    if check_onnx:
        filled, _ = preprocess.fill_nan(
            np.array(
                [[np.nan if v is None else v for v in c["strain"]] for c in golden["cases"]],
                dtype=np.float32,
            ),
            cfg.max_nan_fraction,
        )
        motor = np.array([c["motor_mm"] for c in golden["cases"]])
        xs, xm = preprocess.cnn_input(filled, motor, cascade.stats)
        onnx_diff = onnx_max_abs_diff(cascade.regressor, onnx_path, xs, xm)
        if onnx_diff > ONNX_TOLERANCE:
            raise ModelError(f"ONNX differs from PyTorch by {onnx_diff:.3g} > {ONNX_TOLERANCE}")

    s = cascade.stats
    manifest = {
        "format": "clf-rig-bundle",
        "format_version": FORMAT_VERSION,
        "name": name,
        "software_version": __version__,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "preprocessing": {
            "gauge_count": g,
            "gauge_pitch_mm": float(data.meta.get("gauge_pitch_mm", 0.65)),
            "first_gauge": int(data.meta.get("first_gauge", 0)),
            "nan_fill": "linear",
            "max_nan_fraction": cfg.max_nan_fraction,
            "gb_downsample_dim": cascade.classifier.dim,
            "strain_mean": [float(v) for v in s.strain_mean],
            "strain_std": [float(v) for v in s.strain_std],
            "motor_mean_mm": s.motor_mean_mm,
            "motor_std_mm": s.motor_std_mm,
        },
        "regions": {"count": cfg.regions, "length_mm": cfg.length_mm},
        "target": {"sigma_mm": cfg.clf2.sigma_mm if cfg.recipe == "clf2" else cfg.sigma_mm},
        "classifier": {"file": "gb.json", "threshold": cfg.threshold},
        "regressor": {
            "file": "cnn_film.onnx",
            "strain_input": "strain",
            "motor_input": "motor",
            "output": "tau",
        },
        "golden": {"file": "golden.json"},
        "training": {
            "recordings": list(recordings or data.meta.get("recordings", [])),
            "test_ids": cascade.test_ids,
            "seed": cfg.cnn.seed,
            "command": command,
            "n_frames": cascade.n_train_frames,
            "n_contact_frames": cascade.n_train_contact,
            "inner_cv_auc": {str(k): v for k, v in cascade.classifier.inner_auc.items()},
            "config": cfg.to_json(),
            **({"cv_mean": cv_mean} if cv_mean else {}),
            **({"onnx_max_abs_diff": onnx_diff} if onnx_diff is not None else {}),
        },
    }
    (out / "bundle.json").write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    if report_dir is not None:
        dst = out / "report"
        if Path(report_dir).resolve() != dst.resolve():
            shutil.copytree(report_dir, dst, dirs_exist_ok=True)
    (out / "README.md").write_text(_readme(manifest, command, cv_mean), encoding="utf-8")
    write_checksums(out)
    return out / "bundle.json"


def write_checksums(out: str | Path) -> Path:
    """Write ``SHA256SUMS``: one ``<sha256>  <path>`` line per file under ``out`` (sorted,
    ``/``-separated, itself excluded), the format ``sha256sum -c`` reads. Call it last: every
    file written after it makes the bundle fail to load."""
    out = Path(out)
    lines = []
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if p.is_symlink() or not (p.is_file() or p.is_dir()):
            raise ModelError(f"{rel}: a bundle holds regular files only")
        if p.is_file() and rel != CHECKSUMS:
            lines.append(f"{sha256(p)}  {rel}\n")
    path = out / CHECKSUMS
    path.write_text("".join(lines), encoding="utf-8")
    return path


def upgrade_bundle(folder: str | Path) -> Path:
    """Upgrade a version-1 bundle in place to version 2: check the per-file hashes version 1
    kept in ``bundle.json``, drop them, and hash every file in ``SHA256SUMS``. The models are
    not touched. Returns the path of ``bundle.json``."""
    folder = Path(folder)
    path = folder / "bundle.json"
    manifest = json.loads(path.read_text(encoding="utf-8"))
    version = manifest.get("format_version")
    if version == FORMAT_VERSION:
        raise ModelError(f"{path}: already format version {FORMAT_VERSION}")
    if version != 1:
        raise ModelError(f"{path}: format version {version!r}, only 1 can be upgraded")
    for key in ("classifier", "regressor", "golden"):
        entry = manifest[key]
        want = entry.pop("sha256")
        got = sha256(folder / entry["file"])
        if got != want:
            raise ModelError(f"{entry['file']}: SHA-256 is {got}, bundle.json says {want}")
    manifest["format_version"] = FORMAT_VERSION
    path.write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    readme = folder / "README.md"
    if readme.exists():
        text = readme.read_text(encoding="utf-8")
        readme.write_text(text.replace("(version 1)", f"(version {FORMAT_VERSION})"), "utf-8")
    write_checksums(folder)
    return path


def _readme(m: dict[str, Any], command: str, cv_mean: dict[str, float] | None) -> str:
    p = m["preprocessing"]
    recipe = m["training"]["config"].get("recipe", "paper")
    net = (
        "the paper's CNN-FiLM"
        if recipe == "paper"
        else "the clf2 LocalNet (clf_rig.recipes: convolutions only, location and force heads)"
    )
    lines = [
        f"# Model bundle `{m['name']}`",
        "",
        "Contact cascade of clf-rig: a gradient-boosted tree classifier on segment-mean "
        f"downsampled strain (D = {p['gb_downsample_dim']}) and a force-distribution regressor, "
        f"recipe `{recipe}`: {net} ({m['regions']['count']} regions over "
        f"{m['regions']['length_mm']} mm, sigma {m['target']['sigma_mm']} mm). "
        f"Format: docs/bundle-format.md (version {m['format_version']}).",
        "",
        "Made with:",
        "",
        "```sh",
        command,
        "```",
        "",
        f"Trained on test ids {', '.join(m['training']['test_ids'])} "
        f"({m['training']['n_frames']} frames, {m['training']['n_contact_frames']} in contact), "
        f"clf-rig {m['software_version']}, {m['created_utc']}.",
    ]
    if cv_mean:
        lines += ["", "Leave-one-test-id cross-validated means (see `report/`):", ""]
        lines += [f"- {k}: {v:.4g}" for k, v in cv_mean.items()]
    return "\n".join(lines) + "\n"
