"""The nonaffine_map plant variants: the cubic pendulum with only its input range changed."""

from __future__ import annotations

import difflib

import numpy as np
import pytest

from wncs_apps.training.nonaffine_plants import (BASE_XML, U_MAX_VALUES, variant_path, variant_tag,
                                                 variant_xml, write_variants)
from wncs_mj.errors import ConfigError
from wncs_mj.plants import load_plant


def test_committed_variants_are_what_the_generator_gives(tmp_path) -> None:
    written = write_variants(tmp_path)
    assert [p.name for p in written] == [f"double_pendulum_cubic_{t}.xml" for t in ("u1", "u1p5", "u2", "u3")]
    for u_max, path in zip(U_MAX_VALUES, written):
        committed = variant_path(u_max)
        assert committed.read_text() == path.read_text() == variant_xml(u_max), committed


@pytest.mark.parametrize("u_max", U_MAX_VALUES)
def test_only_the_control_limits_change(u_max: float) -> None:
    base = BASE_XML.read_text().splitlines()
    new = variant_xml(u_max).splitlines()
    changed = [line for line in difflib.unified_diff(base, new, lineterm="", n=0)
               if line[:1] in "+-" and not line.startswith(("+++", "---"))]
    if u_max == 2.0:  # the shipped range: the same bytes
        assert changed == []
    else:
        assert len(changed) == 4 and all("control_low" in c or "control_high" in c for c in changed)
    plant = load_plant(variant_path(u_max))
    shipped = load_plant("double_pendulum_cubic")
    np.testing.assert_array_equal(plant.control_low, [-u_max, -u_max])
    np.testing.assert_array_equal(plant.control_high, [u_max, u_max])
    np.testing.assert_array_equal(plant.control_weights, shipped.control_weights)
    np.testing.assert_array_equal(plant.initial_state_low, shipped.initial_state_low)
    assert plant.transmission.name == "cubic" and plant.name == f"double_pendulum_cubic_{variant_tag(u_max)}"


def test_bad_range_is_refused() -> None:
    for bad in (0, -1.0, float("nan"), True):
        with pytest.raises(ConfigError, match="u_max"):
            variant_xml(bad)
