"""Icicles from the FLIP pipeline with layer growth and the tube tip (``tip = "tube"``, Makkonen 1988), at Maeno et
al.'s (1994) held water supply: ``examples/icicles/icicles_flip_feed.toml`` through ``glaze_ice.icicle_trend``'s
own variants and measurement (``python examples/icicles/trend.py``), shortened to 30 storm minutes."""

from __future__ import annotations

import pytest

from glaze_core import simulate
from glaze_core.output import read_snapshots

from .conftest import EXAMPLES

STEPS = 3000  # 6 s simulated = 30 storm minutes at k = 300


@pytest.mark.slow
def test_fed_icicles_lengthen_at_the_tube_rate_and_faster_in_colder_air(device, tmp_path):
    """At −2 and −5 °C with the same runoff (``trend.variants``' held-runoff pair, seed 0), the deepest tip — the
    icicle the film feeds best — lengthens at 0.8–1.6 times the tube's rate, q·W/(2·ρ_i·L_f·δ) = W/(4δ) = 12.5
    times the heat-limited dD/dt (``trend.heat_limited_thickening``), so 10–20 times that thickening, inside
    Maeno et al.'s 8–32; and faster in the colder air, as they measured. Measured on CPU (24 Dec, seeds 0–2 of
    the 8,000-step runs cut at 6 s): 10.4–13.3 mm per storm hour at −2 °C (tube 9.1), 18.8–19.6 at −5 °C
    (tube 14.1)."""
    from glaze_ice import icicle_trend as trend
    from glaze_ice.icicle_growth import fitted_snapshots, scene_numbers
    from glaze_ice.freeze import HeatBalanceParams

    p = HeatBalanceParams()
    ratio = p.tube_width / (4.0 * p.tube_wall)  # the tube's lengthening over the heat-limited thickening [1]

    every = trend.variants()
    deepest = {}
    for name in ("-2 °C, still air, held runoff", "-5 °C, still air, held runoff"):
        v = every[name]
        path = tmp_path / f"{trend.slug(name)}.h5"
        doc = trend.document(str(EXAMPLES / "icicles" / "icicles_flip_feed.toml"), v, STEPS, str(path), 1, 0,
                             layer=True, tip="tube")
        doc["simulation"]["device"] = device
        simulate(doc).run(progress=False)
        config, snaps = read_snapshots(path)
        r_d, _, _ = scene_numbers(config)
        depth = trend.rates(fitted_snapshots(config, snaps, r_d), r_d, v["k"])["depth"]  # mm per storm hour
        tube = ratio * trend.heat_limited_thickening(v["T"], v["h_a"], v["h_v"])
        assert 0.8 * tube < depth < 1.6 * tube, (name, depth, tube)
        deepest[name] = depth
    assert deepest["-5 °C, still air, held runoff"] > 1.2 * deepest["-2 °C, still air, held runoff"]
