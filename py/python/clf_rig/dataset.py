"""The training dataset: one row per 20 Hz sample, as built by the Rust dataset builder.

Columns (``n`` rows): ``strain`` ``[n, G]`` float32 µε (NaN where the interrogator sent null, not
yet filled), ``motor_mm`` float64, ``force_n`` float64, ``contact`` bool, ``location_mm`` float64
(NaN without contact), ``test_id`` str (``cv1..cv8``, ``cc1..cc8``), ``repetition`` int64,
``time_ns`` uint64. Stored as an ``.npz`` file; building it from recordings or from the virtual
rig goes through the native bindings (:mod:`clf_rig.sources`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from clf_rig.errors import DatasetError, ShapeError

TEST_ID_RE = re.compile(r"^(cv|cc)([1-9][0-9]*)$")
PAPER_TEST_IDS = tuple([f"cv{i}" for i in range(1, 9)] + [f"cc{i}" for i in range(1, 9)])
FORMAT = "clf-rig-dataset"
FORMAT_VERSION = 1


def id_order(test_id: str) -> tuple[int, int]:
    """Sort key: ``cv1..cv8`` then ``cc1..cc8`` (the paper's table order)."""
    m = TEST_ID_RE.match(test_id)
    if m is None:
        raise DatasetError(f"test id {test_id!r} is not cvN or ccN")
    return (0 if m.group(1) == "cv" else 1, int(m.group(2)))


@dataclass
class Dataset:
    strain: NDArray[np.float32]
    motor_mm: NDArray[np.float64]
    force_n: NDArray[np.float64]
    contact: NDArray[np.bool_]
    location_mm: NDArray[np.float64]
    test_id: NDArray[np.str_]
    repetition: NDArray[np.int64]
    time_ns: NDArray[np.uint64]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.strain = _as(self.strain, np.float32, "strain", 2)
        n = self.strain.shape[0]
        self.motor_mm = _as(self.motor_mm, np.float64, "motor_mm", 1, n)
        self.force_n = _as(self.force_n, np.float64, "force_n", 1, n)
        self.contact = _as(self.contact, np.bool_, "contact", 1, n)
        self.location_mm = _as(self.location_mm, np.float64, "location_mm", 1, n)
        self.test_id = _as(self.test_id, np.str_, "test_id", 1, n)
        self.repetition = _as(self.repetition, np.int64, "repetition", 1, n)
        self.time_ns = _as(self.time_ns, np.uint64, "time_ns", 1, n)
        for t in np.unique(self.test_id):
            id_order(str(t))
        if np.any(self.contact & ~np.isfinite(self.location_mm)):
            bad = int(np.sum(self.contact & ~np.isfinite(self.location_mm)))
            raise DatasetError(f"{bad} contact rows have no finite location_mm")
        if np.any(~np.isfinite(self.motor_mm)) or np.any(~np.isfinite(self.force_n)):
            raise DatasetError("motor_mm and force_n must be finite in every row")

    def __len__(self) -> int:
        return int(self.strain.shape[0])

    @property
    def gauge_count(self) -> int:
        return int(self.strain.shape[1])

    @property
    def test_ids(self) -> list[str]:
        """Test ids present, in the paper's order."""
        return sorted({str(t) for t in self.test_id}, key=id_order)

    def subset(self, mask: NDArray[np.bool_]) -> Dataset:
        m = np.asarray(mask, dtype=bool)
        if m.shape != (len(self),):
            raise ShapeError(f"mask must have shape ({len(self)},), got {m.shape}")
        return Dataset(
            self.strain[m],
            self.motor_mm[m],
            self.force_n[m],
            self.contact[m],
            self.location_mm[m],
            self.test_id[m],
            self.repetition[m],
            self.time_ns[m],
            dict(self.meta),
        )

    def save(self, path: str | Path) -> None:
        import json

        np.savez_compressed(
            path,
            strain=self.strain,
            motor_mm=self.motor_mm,
            force_n=self.force_n,
            contact=self.contact,
            location_mm=self.location_mm,
            test_id=self.test_id,
            repetition=self.repetition,
            time_ns=self.time_ns,
            meta=np.array(
                json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, **self.meta})
            ),
        )

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        import json

        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"])) if "meta" in z else {}
                if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
                    raise DatasetError(
                        f"{path}: not a {FORMAT} v{FORMAT_VERSION} file "
                        f"(format {meta.get('format')!r}, version {meta.get('format_version')!r})"
                    )
                cols = {
                    k: z[k]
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
        except KeyError as e:
            raise DatasetError(f"{path}: missing column {e}") from None
        except (OSError, ValueError, EOFError) as e:
            raise DatasetError(f"{path}: not a readable .npz dataset ({e})") from None
        meta = {k: v for k, v in meta.items() if k not in ("format", "format_version")}
        return cls(**cols, meta=meta)

    @classmethod
    def concat(cls, parts: list[Dataset]) -> Dataset:
        if not parts:
            raise DatasetError("no datasets to concatenate")
        g = {p.gauge_count for p in parts}
        if len(g) != 1:
            raise ShapeError(f"datasets differ in gauge count: {sorted(g)}")
        return cls(
            *(
                np.concatenate([getattr(p, k) for p in parts])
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
            ),
            meta=dict(parts[0].meta),
        )

    @classmethod
    def concat_runs(cls, parts: list[Dataset]) -> Dataset:
        """:meth:`concat` of data sets whose runs are apart (other robots, other sites): each
        part's repetitions are numbered after the previous part's, so that (test id,
        repetition) stays one run. ``meta["parts"]`` keeps each part's metadata."""
        shifted = []
        offset = 0
        for p in parts:
            shifted.append(replace(p, repetition=p.repetition + offset))
            offset += int(p.repetition.max()) + 1 if len(p) else 0
        out = cls.concat(shifted)
        out.meta["parts"] = [dict(p.meta) for p in parts]
        return out


def _as(a: Any, dtype: Any, name: str, ndim: int, n: int | None = None) -> NDArray:
    arr = np.asarray(a)
    if dtype is np.str_:
        if arr.dtype.kind not in "US":
            raise TypeError(f"{name}: expected strings, got dtype {arr.dtype}")
        arr = arr.astype(np.str_)
    else:
        if (
            dtype is np.bool_
            and arr.dtype != np.bool_
            and arr.size
            and not np.all(np.isin(arr, (0, 1)))
        ):
            raise DatasetError(f"{name}: expected 0/1 labels")
        if dtype is np.float32 and arr.dtype != np.float32:
            raise TypeError(
                f"{name}: expected dtype float32 (the interrogator's µε), got {arr.dtype}"
            )
        arr = arr.astype(dtype, copy=False)
    if arr.ndim != ndim or (n is not None and arr.shape[0] != n):
        want = f"({n},)" if ndim == 1 else "(n, gauges)"
        raise ShapeError(f"{name}: expected shape {want}, got {arr.shape}")
    return np.ascontiguousarray(arr)
