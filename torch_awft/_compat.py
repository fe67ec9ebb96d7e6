"""Old import paths of moved modules keep working.

torch_awft was laid out flat until version 0.2; the modules now live in layer packages
(``geometry``, ``spectral``, ``nn``, ``apps``, ``parallel``, ``cli``).  Code written against the
flat layout (``import torch_awft.mesh``, ``from torch_awft.layer import AWFTLayer``) still works:
a meta-path finder serves each old name as an alias of the *same* module object, so the old and
the new path share state, ``isinstance`` checks and monkeypatches.  Library code itself always
imports the new paths (``tests/test_layering.py`` checks it).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from types import ModuleType

#: old dotted module path → new one.
MOVED: dict[str, str] = {
    **{f"torch_awft.{m}": f"torch_awft.geometry.{m}" for m in (
        "mesh", "normals", "curvature", "frames", "laplacian", "eigen", "bases", "cache",
        "precompute", "functions", "config")},
    "torch_awft.fmaps": "torch_awft.spectral.fmaps",
    **{f"torch_awft.{m}": f"torch_awft.nn.{m}" for m in (
        "transform", "layer", "heads", "fmap_net", "descriptors", "pyg")},
    "torch_awft.correspondence": "torch_awft.apps.correspondence",
    "torch_awft.collection": "torch_awft.parallel.collection",
}


#: (old module, name) → new module, for names that moved between layers (the command-line bodies
#: of the trainers now live in ``torch_awft.cli``; a lower layer must not import them, so the old
#: path is served from here, on demand).
MOVED_ATTRIBUTES: dict[tuple[str, str], str] = {
    ("torch_awft.training.triplet", "main"): "torch_awft.cli.train_triplet",
    ("torch_awft.training.triplet", "build_parser"): "torch_awft.cli.train_triplet",
    ("torch_awft.training.fmap", "main"): "torch_awft.cli.train_fmap",
    ("torch_awft.training.fmap", "build_parser"): "torch_awft.cli.train_fmap",
}


def moved_attribute(module: str, name: str):
    """``module.name`` from where it moved (a module ``__getattr__`` calls this), else the
    ``AttributeError`` Python would raise."""
    target = MOVED_ATTRIBUTES.get((module, name))
    if target is None:
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    return getattr(importlib.import_module(target), name)


class _AliasLoader(importlib.abc.Loader):
    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        return importlib.import_module(self.target)

    def exec_module(self, module: ModuleType) -> None:  # already executed under its new name
        return None


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Resolves the old flat module names of :data:`MOVED` to their new modules."""

    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _AliasLoader(new))


def install() -> None:
    """Put the finder on ``sys.meta_path`` once."""
    if not any(isinstance(f, MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
    # Register the aliases of modules already imported, so that a later ``import
    # torch_awft.precompute`` finds it in sys.modules and does not rebind the package attribute
    # ``torch_awft.precompute`` (the function) to the module.
    for old, new in MOVED.items():
        if new in sys.modules:
            sys.modules.setdefault(old, sys.modules[new])
