"""The package is layered: each layer imports only from the layers below it.

The order is the data path (README "Architecture")::

    base (errors, _atomic, _pool, _compat) < geometry < spectral < eval < data < nn
        < training < apps < parallel < cli

Every ``import`` in every module is read with :mod:`ast` — function-level (lazy) imports
included — so a lazy import cannot hide an upward dependency.  The package ``__init__`` is the
public facade and may import from anywhere.  The numpy layers never import torch.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import torch_awft
from torch_awft._compat import MOVED

PACKAGE = Path(torch_awft.__file__).resolve().parent
LAYERS = ["base", "geometry", "spectral", "eval", "data", "nn", "training", "apps", "parallel",
          "cli"]
RANK = {name: i for i, name in enumerate(LAYERS)}
NO_TORCH = ["geometry", "spectral", "eval", "parallel"]


def layer_of(module: str) -> str:
    """``torch_awft.geometry.mesh`` → ``geometry``; private top-level modules are ``base``."""
    parts = module.split(".")
    if len(parts) == 1 or parts[1] not in RANK:
        return "base"
    return parts[1]


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every torch_awft import in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod == "torch_awft":  # `from torch_awft import data`: the submodule data
                out += [(node.lineno, f"{mod}.{a.name}") for a in node.names
                        if not a.name.startswith("__")]  # __version__ is the package's own
            else:
                out.append((node.lineno, mod))
    return [(line, m) for line, m in out if m == "torch_awft" or m.startswith("torch_awft.")]


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if p.name != "_compat.py")


def test_layers_exist():
    for name in LAYERS[1:]:
        assert (PACKAGE / name / "__init__.py").is_file(), name


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_only_from_below(path):
    here = module_name(path)
    if here == "torch_awft":
        return  # the public facade
    own = RANK[layer_of(here)]
    bad = []
    for line, mod in imported_modules(path):
        if mod in MOVED:
            bad.append(f"line {line}: {mod} is an old flat path; import {MOVED[mod]}")
        elif mod.count(".") == 1 and layer_of(mod) == "base" and not (
                PACKAGE / f"{mod.split('.')[1]}.py").exists():
            bad.append(f"line {line}: {mod} comes from the facade; import its module")
        elif RANK[layer_of(mod)] > own:
            bad.append(f"line {line}: {layer_of(here)} imports {mod} ({layer_of(mod)})")
    assert not bad, "\n".join(bad)


def test_layering_check_catches_an_upward_import(tmp_path):
    """The check above can fail: a geometry module importing nn is reported."""
    fake = PACKAGE / "geometry" / "_layering_probe.py"
    try:
        fake.write_text("def f():\n    from torch_awft.nn.layer import AWFTLayer\n")
        mods = imported_modules(fake)
        assert mods == [(2, "torch_awft.nn.layer")]
        assert RANK[layer_of(mods[0][1])] > RANK[layer_of(module_name(fake))]
    finally:
        fake.unlink()


def test_numpy_layers_import_without_torch():
    mods = ["torch_awft"] + [module_name(p) for p in MODULES
                             if layer_of(module_name(p)) in NO_TORCH]
    code = "import sys; sys.modules['torch'] = None\n" + "\n".join(f"import {m}" for m in mods)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_old_import_paths_are_the_new_modules():
    import importlib

    for old, new in MOVED.items():
        assert importlib.import_module(old) is importlib.import_module(new), old


def test_old_flat_modules_are_package_attributes():
    # a fresh interpreter: `import torch_awft.mesh` then attribute access, as old scripts do
    olds = [old for old in MOVED if old != "torch_awft.precompute"]
    code = "\n".join(f"import {old}" for old in olds) + "\n" + "\n".join(
        f"assert {old} is __import__('sys').modules[{MOVED[old]!r}], {old!r}" for old in olds)
    code += "\nassert callable(torch_awft.precompute)  # the function, not the module"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_moved_cli_bodies_keep_their_old_path():
    # the trainers' argparse bodies moved to torch_awft.cli; the old names still resolve
    import torch_awft.cli.train_fmap as cli_fmap
    import torch_awft.cli.train_triplet as cli_triplet
    from torch_awft.training import fmap, triplet

    assert triplet.main is cli_triplet.main and triplet.build_parser is cli_triplet.build_parser
    assert fmap.main is cli_fmap.main and fmap.build_parser is cli_fmap.build_parser
    with pytest.raises(AttributeError):
        triplet.no_such_name  # noqa: B018


def test_argparse_lives_in_the_cli():
    users = [str(p.relative_to(PACKAGE)) for p in MODULES
             if "argparse" in p.read_text() and module_name(p).split(".")[1:2] != ["cli"]]
    assert not users, users


def test_cli_help_runs():
    res = subprocess.run([sys.executable, "-m", "torch_awft.cli", "--help"],
                         capture_output=True, text=True)
    assert res.returncode == 0 and "precompute" in res.stdout
