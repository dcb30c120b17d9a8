"""The paper's Figs. 8, 9 and 10 as shipped 3-D scenes, at the paper's scale, each with a physical-storm twin.

Built from the bench's ``paper_branch`` scene (``lab.paper_branch_scene``: a branch along z in a 128³ box of
2.5 mm cells, ~20,000 particles, every stage on), with the paper's run: 10,000 steps and Table 2's rain,
R = 25 mm/h. A time-lapse k = 500 (``scene.params.time_lapse``, docs/ice.md *Time-lapse*) makes the 20 s
simulated (10,000 steps of 2 ms) stand for 10,000 s of the storm — the paper's 10,000 steps of 1 s.

- ``paper_fig8``: the glazed branch over time, air and branch at −5 °C;
- ``paper_fig9``: icicles in air above 0 °C: air +2 °C, branch −6 °C, rain −3 °C;
- ``paper_fig10``: a 5 m/s wind along +x, the rain tilted, more ice on the windward (−x) side.

Coefficients. ``paper_figN`` take Table 2 where it is physical: the ``paper`` presets of sticking and
freezing (κ = 0.5 / 2.0, h_a = 5.69, Δρ_v, L_f, and the printed H_f = 333.4 J/m² that freezes an attached
drop within a few steps: the paper's look), with the two entries that are misprints corrected: L_e =
2.498e6 J/kg (printed 2.498) and h_v by Chilton–Colburn, 4.9e-3 m/s (printed 0.05, ≈10× too large). Without
the evaporative term the air above 0 °C of Fig. 9 would only warm the water, and nothing would freeze. The rain
is Marshall–Palmer with Λ(R) and every drop's mass kept (the printed λ is wrong, and eq. 4 drops 60 % of the
mass). ``paper_figN_storm`` is the same scene with the ``physical`` freezing preset (H_f = m·L_f/(4π r_d²), an
attached drop needs minutes of the storm to freeze): under the time-lapse, which compresses rain and heat
together, it keeps the storm's freezing fraction (0.065 at −5 °C: most of the water runs off).

The TOML files in ``scenes/`` are written by :func:`write_scene_files` (``python -m glaze_ice.figure_scenes``);
``tests/test_figure_scenes.py`` checks that they are what this module builds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from glaze_core.physics import T_MELT

N_CELLS = 128  # cells per axis (the paper's grid)
PARTICLES = 20_000  # the paper's particle count
STEPS = 10_000
RAIN_RATE = 25.0 / 3.6e6  # [m/s] Table 2's R = 25 mm/h
TIME_LAPSE = 500.0  # 20 s simulated = 10,000 s of the storm
OUTPUT_EVERY = 1000  # snapshots at 0, 1000, ..., 10000: the figure's frames 1000, 4000, 7000, 10000 among them
WIND = 5.0  # [m/s] Fig. 10's wind along +x
CORRECTED = {"L_e": 2.498e6, "h_v": 4.9e-3}  # Table 2's misprints, corrected (module docs)

FIGURES = {
    "paper_fig8": {"title": "the glazed branch over time (paper Fig. 8)", "T_air": -5.0, "T_solid": -5.0,
                   "T_rain": None, "wind": 0.0},
    "paper_fig9": {"title": "icicles in air above 0 degC (paper Fig. 9)", "T_air": 2.0, "T_solid": -6.0,
                   "T_rain": -3.0, "wind": 0.0},
    "paper_fig10": {"title": "wind: more ice on the windward side (paper Fig. 10)", "T_air": -5.0, "T_solid": -5.0,
                    "T_rain": None, "wind": WIND},
}


def figure_document(name: str, storm: bool = False, device: str = "auto") -> dict:
    """The scene document of ``paper_fig8|9|10`` (or its ``_storm`` twin) (module docs)."""
    from .lab import glaze_scene
    from .rain import FluxDistribution, marshall_palmer_slope

    fig = FIGURES[name]
    doc, geom = glaze_scene(N_CELLS, device, dt=2.0e-3, steps=STEPS, T_air=T_MELT + fig["T_air"],
                            wind=fig["wind"], rain_rate=RAIN_RATE, particles=PARTICLES, time_lapse=TIME_LAPSE)
    L = N_CELLS * doc["grid"]["cell_size"]
    p = doc["scene"]["params"]
    p["T_solid"] = T_MELT + fig["T_solid"]
    if fig["T_rain"] is not None:
        p["T_rain"] = T_MELT + fig["T_rain"]
    preset = "physical" if storm else "paper"
    for st in doc["pipeline"]:
        if st["slot"] == "emit":
            # rain over the middle half of the box only (what falls beside the branch is not seen), shifted upwind
            # by the drift over the fall to the branch: wind × drop height / mean fall speed
            v_fall = FluxDistribution(marshall_palmer_slope(RAIN_RATE), 2.0e-4, 6.0e-3).mean_fall_speed_mass_weighted()
            top = st["params"]["emitter_max"][1]
            drift = fig["wind"] * (top - geom["centre"][1]) / v_fall
            x0, x1 = max(0.0, 0.25 * L - drift), max(0.25 * L, 0.75 * L - drift)
            st["params"]["emitter_min"][0], st["params"]["emitter_max"][0] = round(x0, 6), round(x1, 6)
        if st["slot"] == "sticking":
            st["params"] = {"preset": "paper"}
        if st["slot"] == "freeze":
            st["params"].update({"preset": preset, **({} if storm else CORRECTED)})
    doc["title"] = fig["title"] + (" - physical storm" if storm else "")
    doc["simulation"].update(check_every=100)
    doc["observers"] = [{"name": "ice_ledger", "params": {"every": 500, "csv": "ledger.csv"}}]
    out = f"{name}_storm" if storm else name
    doc["output"] = {"path": f"glaze-out/{out}/{out}.h5", "every": OUTPUT_EVERY,
                     "fields": ["particle_x", "particle_phase", "particle_T", "particle_mass", "rain_mass_emitted",
                                "particles_removed_mass"]}
    return doc


def scene_names() -> list[str]:
    return [n + s for n in FIGURES for s in ("", "_storm")]


def header(name: str) -> str:
    base = name.removesuffix("_storm")
    fig = FIGURES[base]
    lines = [f"{fig['title']}{' - physical storm twin' if name.endswith('_storm') else ''}; 3-D, the paper's set-up:",
             f"{N_CELLS}^3 cells of 2.5 mm, ~{PARTICLES} particles, {STEPS} steps of 2 ms, R = 25 mm/h time-lapsed "
             f"x{TIME_LAPSE:g} (= the paper's 10,000 s),",
             f"air {fig['T_air']:+g} degC, branch {fig['T_solid']:+g} degC" + (f", wind {fig['wind']:g} m/s along +x"
                                                                             if fig["wind"] else "") + ".",
             ("Freezing: the physical preset (the storm's freezing fraction kept by the time-lapse)."
              if name.endswith("_storm") else
              "Freezing: Table 2 where physical (the paper preset, L_e and h_v corrected)."),
             "GENERATED by plugins/glaze_ice/figure_scenes.py (python -m glaze_ice.figure_scenes): edit that, not this.",
             f"Run: glaze run {name} [--device cuda] [--refine 2]; then",
             f"     glaze render glaze-out/{name}/{name}.h5 --frames 1000,4000,7000,10000 --figure   (docs/figures.md)"]
    return "".join(f"# {x}\n" for x in lines)


# ----------------------------------------------------------------------------- TOML


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):  # 12 significant digits (0.144, not 0.14400000000000002), always a float in TOML
        if not math.isfinite(v):
            raise ValueError(f"{v} has no TOML form here")
        s = f"{v:.12g}"
        return s if any(c in s for c in ".e") else s + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"{type(v).__name__} has no TOML form")


def _table(prefix: str, table: dict) -> list[str]:
    """``[prefix]`` with its plain keys, then its sub-tables as ``[prefix.key]``."""
    lines = [f"[{prefix}]"] + [f"{k} = {_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    for k, v in table.items():
        if isinstance(v, dict):
            lines += ["", *_table(f"{prefix}.{k}", v)]
    return lines


def to_toml(doc: dict) -> str:
    """A scene document as TOML: top-level keys, ``[tables]``, ``[[arrays of tables]]`` (inline tables inside)."""
    lines = [f"{k} = {_value(v)}" for k, v in doc.items() if not isinstance(v, (dict, list))]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", *_table(k, v)]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for entry in v:
                lines += ["", f"[[{k}]]", *(f"{kk} = {_value(vv)}" for kk, vv in entry.items())]
        elif isinstance(v, list):
            lines.insert(0, f"{k} = {_value(v)}")
    return "\n".join(lines) + "\n"


def scene_text(name: str) -> str:
    base, storm = name.removesuffix("_storm"), name.endswith("_storm")
    return header(name) + to_toml(figure_document(base, storm))


def write_scene_files(folder: Path | None = None) -> list[Path]:
    """Write every figure scene's TOML into ``folder`` (default: this plugin's ``scenes/``)."""
    folder = folder or Path(__file__).parent / "scenes"
    paths = []
    for name in scene_names():
        path = folder / f"{name}.toml"
        path.write_text(scene_text(name), encoding="utf-8")
        paths.append(path)
    return paths


if __name__ == "__main__":
    for p in write_scene_files():
        print(f"wrote {p}")
