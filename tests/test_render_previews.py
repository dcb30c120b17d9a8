"""The previews' temperature colour bar (glaze_ice.observers.temperature_scale): the data's range, ticks at both ends."""

import numpy as np
import pytest

from glaze_ice.observers import temperature_scale


def test_below_freezing_stays_blue_and_is_ticked_at_both_ends():
    cmap, norm, ticks = temperature_scale(np.array([-9.7, -4.0, -0.3]))
    assert (norm.vmin, norm.vmax) == (-10.0, 0.0)
    assert ticks[0] == -10.0 and ticks[-1] == 0.0 and ticks == sorted(ticks)
    top = cmap(norm(0.0))
    assert top[0] < 0.9 and top[2] > 0.8, "0 degC is the map's white-blue end, not red"
    r, g, b, _ = cmap(norm(-10.0))
    assert b > r, "the coldest is blue"


def test_across_freezing_uses_both_halves():
    cmap, norm, ticks = temperature_scale(np.array([-6.2, 3.4]))
    assert (norm.vmin, norm.vmax) == (-7.0, 4.0) and ticks[0] == -7.0 and ticks[-1] == 4.0
    assert norm(0.0) == pytest.approx(0.5)
    warm, cold = cmap(norm(4.0)), cmap(norm(-7.0))
    assert warm[0] > warm[2] and cold[2] > cold[0]


def test_ticks_never_crowd_the_ends_and_a_constant_field_gets_a_range():
    for lo, hi in ((-10.0, -0.1), (-3.3, 2.2), (0.5, 0.6), (-40.0, 10.0)):
        _, norm, ticks = temperature_scale(np.array([lo, hi]))
        span = norm.vmax - norm.vmin
        assert span >= 1.0
        assert all(b - a >= 0.12 * span - 1e-9 for a, b in zip(ticks, ticks[1:]))
        assert norm.vmin <= lo and norm.vmax >= hi
