"""The clf-rig exception hierarchy.

The classes are created by the native module (``py/src/error.rs``), where every Rust error is
mapped onto one of them variant by variant; the pure-Python code raises the same classes, so a
caller handles ``clf_rig.ShapeError`` the same way whichever side found the problem::

    ClfError
    ├── ProtocolError     device protocol frame refused
    ├── DeviceTimeout     device did not answer in time
    ├── ModelError        bundle / tree ensemble / ONNX invalid or failed
    ├── ShapeError        array of the wrong shape or length
    ├── PreprocessError   strain frame cannot be preprocessed (too many NaN gauges, ...)
    ├── DatasetError      dataset cannot be built or is inconsistent
    ├── RecordingError    MCAP recording cannot be read or written
    ├── MocapError        motion-capture frame unusable
    └── SimulationError   virtual rig configuration or solver failure

A wrong numpy dtype raises the builtin ``TypeError`` (naming both dtypes).
"""

from clf_rig._native import (
    ClfError,
    DatasetError,
    DeviceTimeout,
    MocapError,
    ModelError,
    PreprocessError,
    ProtocolError,
    RecordingError,
    ShapeError,
    SimulationError,
)

__all__ = [
    "ClfError",
    "DatasetError",
    "DeviceTimeout",
    "MocapError",
    "ModelError",
    "PreprocessError",
    "ProtocolError",
    "RecordingError",
    "ShapeError",
    "SimulationError",
]
