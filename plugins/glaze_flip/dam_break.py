"""The dam break against Martin & Moyce (1952): the experiment's data and the front comparison.

Martin, J. C. & Moyce, W. J. (1952), "An experimental study of the collapse of liquid
columns on a rigid horizontal plane", Phil. Trans. R. Soc. A 244, 312-324, Fig. 3 (n² = 2):
the surge front Z = x_front/a against T = t·sqrt(2g/a) for columns of width a = 2.25 in and
1.125 in (``data/martin_moyce_1952.csv``). The shipped scene ``dam_break``
(``scenes/dam_break.toml``) is that experiment in 2-D; ``flip_monitor`` records the front.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from glaze_core.physics import G

DATA = Path(__file__).resolve().parent / "data"
SCENE = Path(__file__).resolve().parent / "scenes" / "dam_break.toml"


def load_experiment(a_inch: float = 2.25) -> tuple[np.ndarray, np.ndarray]:
    """(T, Z) of Martin & Moyce's Fig. 3 series for column width ``a_inch`` (n² = 2)."""
    lines = [ln for ln in (DATA / "martin_moyce_1952.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    data = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])  # lines[0]: a_inch,T,Z
    sel = data[:, 0] == a_inch
    return data[sel, 1], data[sel, 2]


def front_series(rows, a: float, half_spacing: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([r["time_s"] for r in rows])
    z = np.array([(r["front_m"] + half_spacing) / a for r in rows])
    return t * math.sqrt(2 * G / a), z


def deviation(T_sim, Z_sim, T_exp, Z_exp, z_max: float) -> dict:
    """Relative deviation (Z_sim − Z_exp)/Z_exp at the measured T inside the simulated range with Z_exp ≤ z_max."""
    sel = (T_exp <= T_sim.max()) & (Z_exp <= z_max)
    zs = np.interp(T_exp[sel], T_sim, Z_sim)
    rel = (zs - Z_exp[sel]) / Z_exp[sel]
    return {"points": int(sel.sum()), "T": T_exp[sel].tolist(), "Z_exp": Z_exp[sel].tolist(), "Z_sim": zs.tolist(),
            "mean_relative": float(rel.mean()) if len(rel) else math.nan,
            "mean_abs_relative": float(np.abs(rel).mean()) if len(rel) else math.nan,
            "max_abs_relative": float(np.abs(rel).max()) if len(rel) else math.nan}


def vary(doc: dict, cells_per_a: int | None, transfer: str | None, projection: str | None,
         flip_ratio: float | None) -> dict:
    """The scene with another resolution (same domain in units of a; dt scaled with h) or other stages."""
    liquid = doc["scene"]["params"]["liquid"][0]
    a = liquid[1][0] - liquid[0][0]
    if cells_per_a:
        h_old = doc["grid"]["cell_size"]
        h = a / cells_per_a
        scale = h / h_old
        doc["grid"]["shape"] = [max(1, round(n / scale)) if n > 1 else 1 for n in doc["grid"]["shape"]]
        doc["grid"]["cell_size"] = h
        liquid[1][2] = h  # one cell thick
        doc["simulation"]["dt"] *= scale
        doc["simulation"]["steps"] = round(doc["simulation"]["steps"] / scale)
        doc["particles"]["radius"] *= scale
        ppa = doc["scene"]["params"].get("particles_per_axis", 2)
        doc["particles"]["capacity"] = (cells_per_a * ppa) * (2 * cells_per_a * ppa)
    for st in doc["pipeline"]:
        if transfer and st["slot"] in ("p2g", "g2p"):
            st["impl"] = transfer
            if st["slot"] == "g2p":
                st["params"] = {}
        if projection and st["slot"] == "projection":
            st["impl"], st["params"] = projection, {}
        if flip_ratio is not None and st["slot"] == "g2p" and st["impl"] == "flip":
            st["params"]["flip_ratio"] = flip_ratio
    return doc
