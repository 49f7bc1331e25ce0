"""Shared fixtures: small synthetic arrays built here, never read from a model."""

from __future__ import annotations

import numpy as np
import pytest

from clf_rig.dataset import Dataset

GAUGES = 263


def synthetic_dataset(test_ids: list[str], frames_per_id: int = 60, seed: int = 0) -> Dataset:
    """Frames whose strain carries a bump at the contact location scaled by the force, plus a
    bending term scaled by the motor position; half the frames of each id are in contact."""
    rng = np.random.default_rng(seed)
    s = np.arange(GAUGES) * 0.65
    cols: dict[str, list] = {
        k: []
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
    for k, t in enumerate(test_ids):
        loc = 20.0 + 130.0 * ((k * 37) % 16) / 15.0
        for i in range(frames_per_id):
            motor = 2.0 + 4.0 * i / frames_per_id
            contact = i >= frames_per_id // 2
            force = 0.01 + 0.09 * (i - frames_per_id // 2) / frames_per_id * 2 if contact else 0.0
            strain = 50.0 * motor * (1 - s / 170.0)
            if contact:
                strain = strain + 4000.0 * force * np.exp(-((s - loc) ** 2) / 200.0)
            strain = strain + rng.normal(0, 2.0, GAUGES)
            cols["strain"].append(strain.astype(np.float32))
            cols["motor_mm"].append(motor)
            cols["force_n"].append(force)
            cols["contact"].append(contact)
            cols["location_mm"].append(loc if contact else np.nan)
            cols["test_id"].append(t)
            cols["repetition"].append(1 + i % 3)
            cols["time_ns"].append(i * 50_000_000)
    return Dataset(
        np.stack(cols["strain"]),
        np.array(cols["motor_mm"]),
        np.array(cols["force_n"]),
        np.array(cols["contact"]),
        np.array(cols["location_mm"]),
        np.array(cols["test_id"]),
        np.array(cols["repetition"]),
        np.array(cols["time_ns"], dtype=np.uint64),
    )


@pytest.fixture
def small_dataset() -> Dataset:
    return synthetic_dataset(["cv1", "cv2", "cc1", "cc2"], frames_per_id=40)
