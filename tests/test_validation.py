"""One generated test of invalid values for every registered options object (issue #13/#15).

For each options object in :data:`torch_awft._validation.REGISTRY` and each constrained
parameter, every value that the parameter's constraints propose as invalid (and that none of
them accepts) must raise :class:`ConfigError` with the one message format
``<where>: '<name>' must be <allowed>, got <value>`` — through the Python API, the YAML file
and the CLI alike.
"""

from __future__ import annotations

import argparse
import importlib
import math
import re

import pytest

from torch_awft import _validation as V
from torch_awft.errors import ConfigError

# importing a module registers its options objects
MODULES = [
    "torch_awft.geometry.config", "torch_awft.geometry.precompute", "torch_awft.nn.transform",
    "torch_awft.nn.layer", "torch_awft.spectral.fmaps", "torch_awft.apps.saliency",
    "torch_awft.apps.segmentation", "torch_awft.training.triplet", "torch_awft.training.fmap",
]
for _m in MODULES:
    importlib.import_module(_m)

EXPECTED = {"PrecomputeConfig", "precompute YAML", "precompute", "total_weighted_power",
            "AWFTLayer", "FmapWeights", "FmapSettings", "SaliencyPipeline",
            "detect_salient_points", "detect_baseline", "saliency_function", "prepare_features",
            "KMeansEnsemble", "solve_consensus", "consensus_segmentation", "segment_mesh",
            "training config", "fmap training config"}


def _invalid_values(allowed):
    candidates = [v for c in allowed if c is not None for v in c.invalid_examples()]
    out = []
    for v in candidates:
        if v is None and None in allowed:
            continue
        if any(c is not None and c.is_satisfied_by(v) for c in allowed):
            continue
        if not any(_same(v, w) for w in out):
            out.append(v)
    return out


def _same(a, b):
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


CASES = [
    pytest.param(name, param, value, id=f"{name}-{param}-{value!r}")
    for name in sorted(V.REGISTRY)
    for param, allowed in V.REGISTRY[name].constraints.items()
    for value in _invalid_values(allowed)
]


def test_every_options_object_is_registered():
    assert EXPECTED <= set(V.REGISTRY)
    assert len(CASES) > 300


def _check_message(msg: str, param: str, value) -> None:
    assert "\n" not in msg
    m = re.fullmatch(r"(.+): '(.+)' must be (.+), got (.+)", msg)
    assert m, msg
    assert m.group(2) == param
    if not (isinstance(value, float) and math.isnan(value)):
        assert m.group(4) == repr(value) or m.group(4).startswith(repr(value)[:20]), msg


@pytest.mark.parametrize("name, param, value", CASES)
def test_invalid_value_gives_one_line_config_error(name, param, value):
    with pytest.raises(ConfigError) as info:
        V.REGISTRY[name].factory(param, value)
    _check_message(str(info.value), param, value)


def _cli_cases():
    from torch_awft.cli._common import cli_constraints

    return [(flag, v) for flag, allowed in cli_constraints().items()
            for v in _invalid_values(allowed) if not isinstance(v, str)]


@pytest.mark.parametrize("flag, value", _cli_cases())
def test_cli_options_share_the_library_constraints(flag, value):
    from torch_awft.cli._common import check_args

    args = argparse.Namespace(command="test", **{flag[2:].replace("-", "_"): value})
    with pytest.raises(ConfigError) as info:
        check_args(args)
    _check_message(str(info.value), flag, value)


def test_valid_values_pass():
    V.validate({"k": 3, "alphas": (0.0, 1e3), "include_isotropic": True, "sigma": -1e-5},
               {"k": [V.Interval(int, 1, None)], "alphas": [V.ListOf(V.Interval(float, 0, None))],
                "include_isotropic": [V.Boolean()],
                "sigma": [V.Interval(float, None, 0, closed="neither")]}, "x")


@pytest.mark.parametrize("value, ok", [
    (True, True), (False, True), ("no", False), ("yes", False), (1, False), (0, False),
    (None, False),
])
def test_boolean_is_strict(value, ok):
    assert V.Boolean().is_satisfied_by(value) is ok


@pytest.mark.parametrize("constraint, value, ok", [
    (V.Interval(int, 1, None), 2.5, False), (V.Interval(int, 1, None), True, False),
    (V.Interval(int, 1, None), 3, True), (V.Interval(float, 0, 1, "left"), 1.0, False),
    (V.Interval(float, 0, 1, "right"), 0.0, False), (V.Interval(float, None, None), math.inf,
                                                    False),
    (V.Interval(float, None, 0, "neither"), float("nan"), False),
    (V.ListOf(V.Interval(float, 0, None)), {"a": 1}, False),
    (V.ListOf(V.Interval(float, 0, None)), ["abc"], False),
    (V.ListOf(V.Interval(float, 0, None)), "abc", False),
    (V.Options(("a", "b")), "a", True), (V.Options((1, 2)), True, False),
])
def test_constraints(constraint, value, ok):
    assert constraint.is_satisfied_by(value) is ok
