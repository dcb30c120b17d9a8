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


def test_a_narrow_range_below_freezing_spans_the_blue_half():
    """Rain and branch at −10 °C, ice warmed to −9.2 °C: the two ends are clearly different blues (issue 29: the row
    was one flat colour), and neither is the melting point's white."""
    cmap, norm, _ = temperature_scale(np.array([-10.3, -10.0, -9.2]))
    assert (norm.vmin, norm.vmax) == (-11.0, -9.0)
    cold, warm = np.array(cmap(norm(-11.0))[:3]), np.array(cmap(norm(-9.0))[:3])
    assert np.abs(warm - cold).max() > 0.4 and warm[2] > warm[0], (cold, warm)
    assert np.abs(np.array(cmap(norm(-10.0))[:3]) - np.array(cmap(norm(-9.2))[:3])).max() > 0.15


def test_a_tall_view_gets_a_frame_no_taller_than_its_cap():
    from glaze_ice.observers import TALLEST_FRAME, frame_size

    w, h = frame_size(6.0, 2.5)  # the icicles' z-y view: 32 × 80 mm
    assert w == 6.0 and h / w == TALLEST_FRAME and h * 110 < 1000  # not 660 × 1650 px
    assert frame_size(6.0, 1.0) == (6.0, 6.0)
