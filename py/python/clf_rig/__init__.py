"""clf_rig: bindings, training, cross-validation and export for the clf-rig contact cascade.

The native module (``clf_rig._native``) carries the Rust preprocessing, dataset builder, mocap
relabelling, virtual rig and bundle inference; the training code (``clf_rig.train``,
``clf_rig.cv``, ``clf_rig.report``, ``clf_rig.export``) needs the ``train`` extra.
"""

from clf_rig._native import __version__
from clf_rig.errors import (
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
    "__version__",
]
