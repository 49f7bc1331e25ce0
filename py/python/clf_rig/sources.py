"""Datasets from recordings (Rust dataset builder) and from the virtual rig (rig-sim batch mode).

Both go through the native module: this module only turns the columns the bindings return into a
:class:`clf_rig.dataset.Dataset`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from clf_rig import _native
from clf_rig.dataset import Dataset
from clf_rig.errors import ClfError, DatasetError, SimulationError
from clf_rig.executor import Executor


def _native_fn(name: str, crate: str) -> Any:
    fn = getattr(_native, name, None)
    if fn is None:
        raise ClfError(
            f"clf_rig._native has no {name!r}: this build lacks the {crate} binding (rebuild the "
            f"package from a tree that contains crates/{crate})"
        )
    return fn


def _dataset(cols: dict[str, Any], meta: dict[str, Any]) -> Dataset:
    return Dataset(
        strain=cols["strain"],
        motor_mm=cols["motor_mm"],
        force_n=cols["force_n"],
        contact=cols["contact"],
        location_mm=cols["location_mm"],
        test_id=cols["test_id"],
        repetition=cols["repetition"],
        time_ns=cols["time_ns"],
        meta=meta,
    )


LABELS = ("truth", "mocap")


def from_recordings(
    paths: Sequence[str | Path],
    rate_hz: float = 20.0,
    contact_threshold_n: float = 0.01,
    gauge_count: int = 263,
    first_gauge: int = 0,
    labels: str = "truth",
    mocap_config: dict[str, Any] | None = None,
    calibration: dict[str, Any] | None = None,
) -> Dataset:
    """Build the dataset from MCAP recordings with the Rust dataset builder (``recording``).

    Contact locations come from the recordings' ``/sim/truth`` topic (``labels="truth"``: the
    virtual rig) or from their ``/mocap/markers`` (``labels="mocap"``: the real rig), labelled by
    the mocap crate with ``mocap_config`` (a ``mocap::LabelConfig``: rig geometry, tolerances,
    fit options) and ``calibration`` (a ``mocap::ProbeCalibration``: ``mount_layout_mm``
    ``[[x, y, z]] * 3`` and ``probe_centre_mm`` ``[x, y, z]`` in the mount frame), both defaulting
    to the virtual rig's. A recording damaged part-way keeps its samples up to the damage, which
    is recorded in ``meta["damage"]``.
    """
    import json

    if labels not in LABELS:
        raise DatasetError(f"labels must be one of {', '.join(LABELS)}, got {labels!r}")
    if labels == "truth" and (mocap_config is not None or calibration is not None):
        raise DatasetError("a mocap configuration or probe calibration needs labels='mocap'")
    build = _native_fn("build_dataset", "recording")
    cols = build(
        [str(p) for p in paths],
        float(rate_hz),
        float(contact_threshold_n),
        int(gauge_count),
        int(first_gauge),
        labels=labels,
        mocap_config_json=None if mocap_config is None else json.dumps(mocap_config),
        calibration_json=None if calibration is None else json.dumps(calibration),
    )
    import numpy as np

    if len(cols["motor_mm"]) == 0:
        raise DatasetError(f"no samples in {', '.join(map(str, paths))}")
    meta = {
        "source": "recordings",
        "labels": labels,
        "recordings": list(cols["sources"]),
        "rate_hz": rate_hz,
        "first_gauge": first_gauge,
        "reports": cols["reports"],
        "damage": cols["damage"],
    }
    # the builder gives NaN locations for contact samples whose location was unknown (on the
    # virtual rig: the lagging gauge still reads contact after the rod has left the probe; with
    # markers also: a frame the mocap crate refused or flagged invalid);
    # such samples cannot be targets, so they are dropped here and counted
    bad = np.asarray(cols["contact"]) & ~np.isfinite(np.asarray(cols["location_mm"]))
    meta["contact_without_location_dropped"] = int(bad.sum())
    if bad.any():
        keep = ~bad
        cols = {
            k: np.asarray(cols[k])[keep]
            for k in (
                "strain",
                "motor_mm",
                "force_n",
                "contact",
                "location_mm",
                "test_id",
                "repetition",
                "time_ns",
            )
        }
        if not keep.any():
            raise DatasetError(f"no sample with a known location in {', '.join(map(str, paths))}")
    return _dataset(cols, meta)


def _check_names(given: Any, default: Any, where: str) -> None:
    """Every key of ``given`` must be a parameter of ``default`` (serde would ignore a typo)."""
    if not isinstance(given, dict):
        raise SimulationError(f"rig parameters{where}: expected a JSON object, got {given!r}")
    for k, v in given.items():
        if k not in default:
            known = ", ".join(sorted(default))
            full = f"{where.lstrip('.')}.{k}" if where else k
            raise SimulationError(f"unknown rig parameter {full!r} (known here: {known})")
        if isinstance(default[k], dict):
            _check_names(v, default[k], f"{where}.{k}")


def parse_override(text: str) -> tuple[str, Any]:
    """``group.field=value`` (value as JSON: a number, true/false, a list) -> (name, value)."""
    import json

    name, eq, value = text.partition("=")
    if not eq or not name.strip():
        raise SimulationError(f"a rig parameter override is group.field=value, got {text!r}")
    try:
        return name.strip(), json.loads(value)
    except ValueError:
        raise SimulationError(f"{name.strip()}: value {value!r} is not a JSON value") from None


def rig_params(overrides: dict[str, Any] | None = None, base_json: str | None = None) -> str | None:
    """The JSON of virtual-rig parameters: ``base_json`` (a parameter file's text, missing fields
    take their defaults) with dotted ``overrides`` (``{"fiber.imprint_ue_per_n": 0}``) applied.

    Every name must be a parameter of ``rig_sim::RigParams`` and every value passes its
    validation (the error names the parameter); ``None`` when both are empty (the defaults).
    """
    import json

    if not overrides and base_json is None:
        return None
    default = json.loads(_native_fn("rig_params_default_json", "rig-sim")())
    try:
        params = {} if base_json is None else json.loads(base_json)
    except ValueError as e:
        raise SimulationError(f"rig parameters are not valid JSON: {e}") from None
    _check_names(params, default, "")
    for name, value in (overrides or {}).items():
        parts = name.split(".")
        node, ref = params, default
        for i, key in enumerate(parts):
            if not isinstance(ref, dict) or key not in ref:
                raise SimulationError(f"unknown rig parameter {name!r}")
            if i == len(parts) - 1:
                if isinstance(ref[key], dict):
                    raise SimulationError(f"{name!r} is a group of parameters, not one")
                node[key] = value
            else:
                node = node.setdefault(key, {})
                ref = ref[key]
    text = json.dumps(params, sort_keys=True)
    _native_fn("rig_params_validate", "rig-sim")(text)
    return text


def _simulate_task(shared: tuple[int, int, float, str | None], test_id: str) -> Dataset:
    repetitions, seed, rate_hz, params_json = shared
    return simulate([test_id], repetitions, seed, rate_hz, params_json)


def simulate(
    test_ids: Sequence[str],
    repetitions: int = 3,
    seed: int = 0,
    rate_hz: float = 20.0,
    params_json: str | None = None,
    executor: Executor | None = None,
    progress: Callable[[Any], Any] | None = None,
) -> Dataset:
    """Whole protocol runs on the virtual rig without sockets (``rig-sim`` batch mode).

    With an ``executor`` (:mod:`clf_rig.executor`) each test id is one task; every random
    stream of the rig is seeded from the seed, the test id and the repetition, so the data set
    is the same as from one run of all ids.

    Labels as on the real rig: ``contact`` is the gauge reading >= 0.01 N and ``force_n`` the
    gauge reading. The location of a contact frame is the simulator's true rolling contact
    point (what the motion-capture relabelling estimates on the real rig); a frame labelled in
    contact by the lagging gauge while the rod has already left the probe takes the jig's design
    location. ``time_ns`` counts from the start of each repetition.
    """
    import numpy as np

    if params_json is not None:
        params_json = rig_params(None, params_json)
    if executor is not None:
        ids = list(dict.fromkeys(test_ids))
        parts = executor.run(
            _simulate_task,
            (int(repetitions), int(seed), float(rate_hz), params_json),
            [(t, t) for t in ids],
            "virtual-rig run",
            progress,
        )
        d = Dataset.concat([parts[t] for t in ids])
        for k in ("frames_with_true_contact", "contact_frames_without_true_contact"):
            d.meta[k] = sum(int(p.meta[k]) for p in parts.values())
        d.meta["test_ids"] = ids
        return d
    run = _native_fn("simulate_protocol", "rig-sim")
    cols = run(list(test_ids), int(repetitions), int(seed), float(rate_hz), params_json)
    contact = cols["contact"]
    loc = np.where(cols["truth_in_contact"], cols["truth_s_c_mm"], cols["design_s_mm"])
    loc = np.where(contact, loc, np.nan)
    return Dataset(
        strain=cols["strain"],
        motor_mm=cols["motor_mm"],
        force_n=cols["gauge_force_n"],
        contact=contact,
        location_mm=loc,
        test_id=np.array(cols["test_id"]),
        repetition=cols["repetition"],
        time_ns=np.round(cols["time_s"] * 1e9).astype(np.uint64),
        meta={
            "source": "rig-sim batch mode",
            "seed": seed,
            "repetitions": repetitions,
            "rate_hz": rate_hz,
            "test_ids": list(test_ids),
            "gauge_pitch_mm": float(cols["gauge_pitch_mm"]),
            "first_gauge": 0,
            "params_json": params_json,
            "frames_with_true_contact": int(np.sum(cols["truth_in_contact"])),
            "contact_frames_without_true_contact": int(np.sum(contact & ~cols["truth_in_contact"])),
        },
    )


def dense_sites(step_mm: float, first_mm: float = 10.0, last_mm: float = 160.0) -> list[float]:
    """Contact sites every ``step_mm`` from ``first_mm`` to ``last_mm`` along the robot (the
    virtual rig's contact solve does not converge for a probe beyond about 160 mm)."""
    import numpy as np

    if not (np.isfinite(step_mm) and step_mm > 0):
        raise SimulationError(f"the site spacing must be > 0 mm, got {step_mm}")
    sites = np.arange(first_mm, last_mm + 1e-9, step_mm)
    return [round(float(s), 6) for s in sites]


def simulate_dense(
    step_mm: float,
    repetitions: int = 1,
    seed: int = 0,
    rate_hz: float = 20.0,
    params_json: str | None = None,
    executor: Executor | None = None,
    progress: Callable[[Any], Any] | None = None,
) -> Dataset:
    """Contacts at dense, continuous sites along the robot, on both sides (a pretraining set).

    The robot's 8 jig sites leave a network to interpolate a site it has never seen; the virtual
    rig can put the probe anywhere. The sites of :func:`dense_sites` are run in groups of 8, each
    group as the jig locations of one protocol (``cv1..cv8`` and ``cc1..cc8``: both bending
    directions), rig seed ``seed + group``; a group's repetitions are numbered after the
    previous group's so that (test id, repetition) stays one run. ``meta["dense_sites_mm"]``
    lists the groups.
    """
    import json

    from clf_rig.dataset import PAPER_TEST_IDS

    sites = dense_sites(step_mm)
    groups = [sites[i : i + 8] for i in range(0, len(sites), 8)]
    if len(groups[-1]) < 8:  # fill the last group with sites of the first, half a step off
        extra = [s + step_mm / 2.0 for s in sites[: 8 - len(groups[-1])]]
        groups[-1] = groups[-1] + extra
    base = json.loads(rig_params(None, params_json) or "{}")
    parts = []
    for k, group in enumerate(groups):
        p = json.loads(json.dumps(base))
        p.setdefault("probe", {})["jig_locations_mm"] = group
        d = simulate(
            list(PAPER_TEST_IDS),
            repetitions,
            seed + k,
            rate_hz,
            json.dumps(p),
            executor=executor,
            progress=progress,
        )
        d.repetition = d.repetition + k * repetitions
        parts.append(d)
    out = Dataset.concat(parts)
    out.meta.update(
        {
            "source": "rig-sim batch mode, dense sites",
            "seed": seed,
            "repetitions": repetitions * len(groups),
            "dense_step_mm": step_mm,
            "dense_sites_mm": groups,
            "params_json": params_json,
            "frames_with_true_contact": int(sum(p.meta["frames_with_true_contact"] for p in parts)),
        }
    )
    out.meta["test_ids"] = list(PAPER_TEST_IDS)
    return out
