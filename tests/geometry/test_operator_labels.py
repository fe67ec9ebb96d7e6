"""One operator-label format: :func:`operator_label` writes it, :func:`parse_operator_label`
reads it back, and every place that names an operator (configs, transform channels,
descriptor channel names, saliency maps) uses it."""

from __future__ import annotations

import math

import pytest

from torch_awft.geometry.bases import (
    OperatorConfig,
    find_operator,
    operator_label,
    parse_operator_label,
)

PAPER = [OperatorConfig(0.0, 0.0)] + [OperatorConfig(a, math.radians(t))
                                      for a in (100.0, 300.0) for t in (0, 45, 90, 135)]


def test_label_format_and_round_trip():
    assert [operator_label(*c) for c in PAPER[:3]] == ["iso", "a100_t0", "a100_t45"]
    assert operator_label(0.0, 1.2) == "iso" and operator_label(2.5, math.pi / 6) == "a2.5_t30"
    for c in PAPER:
        assert c.label == operator_label(c.alpha, c.theta)
        assert parse_operator_label(c.label) == c  # exact for the paper's angles
    # θ mod π: 180° is 0°; an angle %g shortens still finds its operator
    assert parse_operator_label("a100_t180") == OperatorConfig(100.0, 0.0)
    odd = OperatorConfig(300.0, 0.785)
    assert find_operator([odd], *parse_operator_label(odd.label)) == 0


@pytest.mark.parametrize("bad", ["", "isotropic", "a_t45", "a100", "t45", "a-1_t0", "A100_T45",
                                 "a100_t45x", "alpha=100, theta=45"])
def test_bad_labels_are_one_line_errors(bad):
    with pytest.raises(ValueError, match="expected 'iso' or 'a<alpha>_t<degrees>'") as exc:
        parse_operator_label(bad)
    assert "\n" not in str(exc.value)


def test_channel_names_and_saliency_maps_use_the_label():
    from torch_awft.apps.saliency.maps import MapSpec
    from torch_awft.nn.descriptors import PRESETS, _names
    from torch_awft.nn.transform import channel_labels

    labs = channel_labels([0.1], PAPER[:2], ["f"])
    assert [d["name"] for d in labs] == ["tau0.1/iso/f", "tau0.1/a100_t0/f"]
    assert all(parse_operator_label(d["name"].split("/")[1]) == c
               for d, c in zip(labs, PAPER[:2], strict=True))
    names = _names(PRESETS["paper-awft"], 1)
    ops = {n.split("|")[1] for n in names}
    assert "iso" in ops and "a100_t45" in ops
    assert all(parse_operator_label(o) in PAPER for o in ops)
    assert MapSpec(100.0, math.pi / 4, 2, 0.05).label == "tau0.05/a100_t45"
