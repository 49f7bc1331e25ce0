"""The native module: exception hierarchy and the .pyi stub against the built module."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

import clf_rig
from clf_rig import _native

STUB = Path(clf_rig.__file__).with_name("_native.pyi")


def _stub_names() -> dict[str, ast.AST]:
    tree = ast.parse(STUB.read_text(encoding="utf-8"))
    out: dict[str, ast.AST] = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
    return out


def _module_names() -> set[str]:
    return {n for n in dir(_native) if not n.startswith("_")} | {"__version__"}


def test_stub_lists_exactly_the_module_contents() -> None:
    assert set(_stub_names()) == _module_names()


def test_stub_function_signatures_match_the_module() -> None:
    for name, node in _stub_names().items():
        if not isinstance(node, ast.FunctionDef):
            continue
        sig = inspect.signature(getattr(_native, name))
        stub_params = [a.arg for a in node.args.args + node.args.kwonlyargs]
        assert list(sig.parameters) == stub_params, name


def test_stub_class_bases_match_the_module() -> None:
    for name, node in _stub_names().items():
        if not isinstance(node, ast.ClassDef):
            continue
        cls = getattr(_native, name)
        bases = [b.id for b in node.bases if isinstance(b, ast.Name)] or ["object"]
        assert [b.__name__ for b in cls.__bases__] == bases, name
        stub_members = {n.name: n for n in node.body if isinstance(n, ast.FunctionDef)}
        own = {k for k in vars(cls) if not k.startswith("_")}
        assert own == {k for k in stub_members if not k.startswith("_")}, name
        for m, fn in stub_members.items():
            if m.startswith("_") or any(
                isinstance(d, ast.Name) and d.id == "property" for d in fn.decorator_list
            ):
                continue
            params = [a.arg for a in fn.args.args[1:]]
            assert list(inspect.signature(getattr(cls, m)).parameters)[1:] == params, (name, m)


@pytest.mark.parametrize(
    "name",
    [
        "ProtocolError",
        "DeviceTimeout",
        "ModelError",
        "ShapeError",
        "PreprocessError",
        "DatasetError",
        "RecordingError",
        "MocapError",
        "SimulationError",
    ],
)
def test_every_error_is_a_clf_error(name: str) -> None:
    cls = getattr(clf_rig, name)
    assert issubclass(cls, clf_rig.ClfError)
    assert cls.__module__ == "clf_rig"
    with pytest.raises(clf_rig.ClfError, match="boom"):
        raise cls("boom")


def test_version_matches_the_package() -> None:
    from importlib.metadata import version

    assert clf_rig.__version__ == version("clf-rig")
