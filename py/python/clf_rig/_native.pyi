# Type stub of the native module built from py/src (checked against it by tests/test_native.py).

import os

import numpy as np
from numpy.typing import NDArray

__version__: str

class ClfError(Exception): ...
class ProtocolError(ClfError): ...
class DeviceTimeout(ClfError): ...
class ModelError(ClfError): ...
class ShapeError(ClfError): ...
class PreprocessError(ClfError): ...
class DatasetError(ClfError): ...
class RecordingError(ClfError): ...
class MocapError(ClfError): ...
class SimulationError(ClfError): ...

# --- clf-infer: preprocessing (docs/bundle-format.md) and the Rust cascade --------------------

def fill_nan(frame: NDArray[np.float32], max_nan_fraction: float) -> NDArray[np.float32]: ...
def fill_nan_batch(
    strain: NDArray[np.float32], max_nan_fraction: float
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]: ...
def gb_features(filled: NDArray[np.float32], dim: int) -> NDArray[np.float64]: ...
def gb_features_batch(filled: NDArray[np.float32], dim: int) -> NDArray[np.float64]: ...
def cnn_input_batch(
    filled: NDArray[np.float32],
    motor_mm: NDArray[np.float64],
    strain_mean: NDArray[np.float64],
    strain_std: NDArray[np.float64],
    motor_mean_mm: float,
    motor_std_mm: float,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]: ...

# --- clf-infer: the force-distribution contract (region grid, targets, readout) and metrics --

def region_centres(count: int, length_mm: float) -> NDArray[np.float64]: ...
def gaussian_targets(
    force_n: NDArray[np.float64],
    location_mm: NDArray[np.float64],
    count: int,
    length_mm: float,
    sigma_mm: float,
) -> NDArray[np.float64]: ...
def readout_batch(
    tau: NDArray[np.float64], count: int, length_mm: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]: ...
def roc_curve(
    labels: NDArray[np.bool_], scores: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None: ...
def roc_auc(labels: NDArray[np.bool_], scores: NDArray[np.float64]) -> float | None: ...
def precision_recall(
    truth: NDArray[np.bool_], predicted: NDArray[np.bool_]
) -> tuple[float | None, float | None]: ...
def mae(truth: NDArray[np.float64], predicted: NDArray[np.float64]) -> float | None: ...
def mean_of_finite(values: NDArray[np.float64]) -> float | None: ...

class Cascade:
    def __init__(self, path: str | os.PathLike[str], always_regress: bool = False) -> None: ...
    @property
    def gauge_count(self) -> int: ...
    def estimate(
        self, strain: NDArray[np.float32], motor_mm: NDArray[np.float64]
    ) -> dict[str, NDArray]: ...
    def verify_golden(self) -> dict[str, object]: ...

def shape_batch(
    strain: NDArray[np.float32],
    motor_mm: NDArray[np.float64] | None = None,
    contact_mm: NDArray[np.float64] | None = None,
    params_json: str | None = None,
    track_scale: bool = True,
) -> dict[str, NDArray[np.float64]]: ...

# --- rig-sim: batch mode of the virtual rig ----------------------------------------------------

def rig_params_default_json() -> str: ...
def rig_params_validate(params_json: str) -> None: ...
def simulate_protocol(
    test_ids: list[str],
    repetitions: int = 3,
    seed: int = 0,
    rate_hz: float = 20.0,
    params_json: str | None = None,
) -> dict[str, object]: ...

# --- recording: the dataset builder -------------------------------------------------------------

def build_dataset(
    paths: list[str | os.PathLike[str]],
    rate_hz: float = 20.0,
    contact_threshold_n: float = 0.01,
    gauge_count: int = 263,
    first_gauge: int = 0,
    max_age_ns: int = 250_000_000,
    strain_channel: int | None = None,
    labels: str = "truth",
    mocap_config_json: str | None = None,
    calibration_json: str | None = None,
) -> dict[str, object]: ...

# --- mocap: relabelling marker frames -----------------------------------------------------------

def relabel(
    names: list[str],
    positions_mm: NDArray[np.float64],
    frame: list[int] | NDArray[np.uint64],
    host_time_ns: list[int] | NDArray[np.uint64],
    mount_layout_mm: NDArray[np.float64],
    probe_centre_mm: NDArray[np.float64],
    config_json: str | None = None,
) -> dict[str, object]: ...
