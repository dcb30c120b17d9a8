"""Colder air, more wind: icicle growth rates of two runs each (issue 8, Maeno et al. 1994).

    python -m glaze_ice.icicle_trend [--scene examples/icicles/icicles_cold.toml] [--steps 4000] [--only NAME ...]
                                     [--measure-only] [--refine 2] [--seed N] [--film-shear] [--layer]
                                     [--spongy | --tube] [--adhere]

Runs an icicle scene (default ``examples/icicles/icicles_cold.toml``, particle-only, the OBJ twig;
``examples/icicles/icicles_flip.toml``: the FLIP film on a round branch) in seven variants,
each at a storm time-lapse that keeps Makkonen's freezing fraction n (docs/ice.md, Time-lapse), and prints
the icicles' growth (``glaze_ice.validation.icicle_growth``) per storm hour, with the strands' thickening
(``hanging_strands``: connected hanging ice, mass-equivalent diameter, no tracking) and the heat balance's
radial growth of a wet icicle side (``heat_limited_thickening``) to compare it with:

- temperature pair, still air (h_a = 5.69 W/(m²·K)), 5 mm/h, k = 300: air −2 °C (n = 0.21) and −4 °C (n = 0.29);
- wind pair, −2 °C, 15 mm/h, k = 60: the heat transfer of a 1 and a 2 m/s cross wind on the 10 mm twig
  (``cylinder_heat_transfer``: Churchill–Bernstein, h_v by Chilton–Colburn; n = 0.41 and 0.58). The rain
  itself falls vertically (water supply held fixed, as in Maeno et al.'s laboratory runs), so the wind acts
  through the heat transfer only;
- held-runoff pair (Maeno et al.'s set-up: the water fed to the icicles at a set rate), still air, k = 300: air
  −2 °C at 5 mm/h (n = 0.21) and −5 °C at 5.58 mm/h (n = 0.29), the rain rate for which the heat balance's runoff
  w − (−(Qs+Qi))/L_f is the same (``held_runoff_rain``); meant for ``examples/icicles/icicles_flip_feed.toml``
  (rain only onto the branch, drop sizes fixed), where the table's last column measures the water that reached
  the underside; with the control "-5 °C, still air, same rain" (5 mm/h, n = 0.33);
- held-runoff wind pair, the same for the wind, k = 60: −2 °C with the 1 m/s cross wind's heat transfer at
  15 mm/h (n = 0.41) and with the 2 m/s one's at 17.6 mm/h, the rain rate that gives the same runoff
  (``held_runoff_rain``; n = 0.50).

Each run writes glaze-out/<scene>_trend/<name>.h5. ``--refine 2`` halves the particles and the cells over the
same domain (8 times the particles; a GPU run: the scenes' device is "auto"), to resolve the icicles'
diameters, which at r_d = 0.5 mm are one or two particles. ``--seed N`` repeats the runs with another base seed
(outputs in glaze-out/<scene>_trend_seedN/). ``--film-shear`` gives the film the wall shear of the water's own
Nusselt film (``film_shear``; outputs in …_film/). ``--layer`` runs the surface heat balance with layer growth
(``glaze_ice.freeze.layer``: each wet patch freezes its own loss out of the water on it; outputs in …_layer/);
``--spongy`` adds the spongy tip to it (``tip = "spongy"``: an icicle's tip lengthens by dendrites that hold the
pendant drop's water, Maeno et al. 1994; outputs in …_layer_spongy/); ``--tube`` the tube tip instead (``tip = "tube"``:
the tip grows as a hollow tube of ice round the pendant drop, Makkonen 1988; outputs in …_layer_tube/). ``--adhere`` makes the water wet the ice at a
particle's scale (``sticking/smooth`` with the physical preset's κ_solid and no liquid–liquid force; outputs in
…_adhere/), an experiment docs/results/2026-12-24-branch-wind-icicles-cpu/ reports. The table's "D_eq" ratio uses each icicle's mass-equivalent
diameter (``icicle_growth``'s ``ratio_eq``)."""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

import numpy as np

from glaze_core import simulate
from glaze_core.config import read_document
from glaze_core.output import read_snapshots
from glaze_core.phases import ICE, SOLID
from glaze_core.physics import T_MELT
from glaze_ice.freeze import PRESETS
from glaze_ice.rain import MM_PER_H, jones_flux
from glaze_ice.sticking import nusselt_film_thickness, nusselt_wall_friction
from glaze_ice.timelapse import freezing_fraction, surface_heat_flux
from glaze_ice.validation import cylinder_heat_transfer, icicle_growth
from .icicle_growth import fitted_snapshots, scene_numbers, strand_growth

PHYSICAL = PRESETS["physical"]  # the freeze stage's physical coefficients
L_E, DELTA_RHO_V, L_F = PHYSICAL["L_e"], PHYSICAL["delta_rho_v"], PHYSICAL["L_f"]  # [J/kg], [kg/m³], [J/kg]

def variants() -> dict[str, dict]:
    still = {"h_a": PHYSICAL["h_a"], "h_v": PHYSICAL["h_v"]}
    out = {"-2 °C, still air": dict(T=271.15, R=5.0, k=300.0, **still),
           "-4 °C, still air": dict(T=269.15, R=5.0, k=300.0, **still)}
    for V in (1.0, 2.0):
        h_a, h_v = cylinder_heat_transfer(V, 0.01)
        out[f"-2 °C, wind {V:g} m/s"] = dict(T=271.15, R=15.0, k=60.0, h_a=h_a, h_v=h_v)
    for T in (271.15, 268.15):  # Maeno et al.'s set-up: the same water supply to the icicles, colder air
        out[f"{T - T_MELT:g} °C, still air, held runoff"] = dict(
            T=T, R=held_runoff_rain(T, still, 271.15, 5.0, still), k=300.0, **still)
    breeze = out["-2 °C, wind 1 m/s"]
    for V in (1.0, 2.0):  # ... and more wind: the 1 m/s run's water supply
        h_a, h_v = cylinder_heat_transfer(V, 0.01)
        h = {"h_a": h_a, "h_v": h_v}
        out[f"-2 °C, wind {V:g} m/s, held runoff"] = dict(
            T=271.15, R=held_runoff_rain(271.15, h, 271.15, breeze["R"], {k: breeze[k] for k in h}), k=60.0, **h)
    out["-5 °C, still air, same rain"] = dict(T=268.15, R=5.0, k=300.0, **still)  # the control: rain held, not runoff
    return out


def held_runoff_rain(T: float, h: dict, T_ref: float, R_ref: float, h_ref: dict) -> float:
    """The storm's rain rate [mm/h] at air temperature T [K] and heat transfer ``h`` (``h_a`` [W/(m²·K)], ``h_v``
    [m/s]) whose heat-balance runoff w − (−(Qs+Qi))/L_f (eqs. 10–13 per projected area, the freeze stage's
    physical coefficients) equals that of R_ref [mm/h] at T_ref [K] and ``h_ref``: what reaches the underside is
    then the same, as in Maeno et al.'s (1994) runs with the water fed to the icicles at a set rate."""
    def cooling(T_air: float, c: dict) -> float:  # −(Qs + Qi) [W/m²]
        return -surface_heat_flux(T_air, c["h_a"], L_E, c["h_v"], DELTA_RHO_V)
    runoff = jones_flux(R_ref * MM_PER_H, 0.0) - cooling(T_ref, h_ref) / L_F  # kg/(m²·s)
    return (runoff + cooling(T, h) / L_F) / jones_flux(MM_PER_H, 0.0)


def heat_limited_thickening(T: float, h_a: float, h_v: float) -> float:
    """dD/dt [mm per storm hour] of an icicle whose whole side is wet and at T_m, its heat loss all going into
    ice there (Makkonen 1988, J. Glaciol. 34:64, radial growth): ρ_ice·L_f·dR/dt = q, q = −(Qs+Qi)/π per unit
    surface (eqs. 10–11, the freeze stage's physical coefficients, at the variant's h_a and h_v: the branch's,
    where a thinner icicle's would be larger), so dD/dt = 2q/(ρ_ice·L_f); ρ_ice = 917 kg/m³."""
    q = -surface_heat_flux(T, h_a, L_E, h_v, DELTA_RHO_V) / math.pi
    return 2.0 * q / (917.0 * L_F) * 1e3 * 3600.0


def slug(name: str) -> str:
    """File name of a variant: '-2 °C, wind 1 m/s' -> 'minus2C_wind_1_m_s'."""
    return name.replace("-", "minus").replace(" °", "").replace(",", "").replace("/", "_").replace(" ", "_")


def film_shear(doc: dict, rain_rate: float, k: float) -> float:
    """``wall_friction`` of the water's own film (``--film-shear``): Nusselt's film for the flux that reaches the
    branch's side, Γ = R·k·w (the rain on the upper half of a branch of radius R, each side taking half; w the
    storm's impinging flux, ``rain_rate`` [m/s], time-lapsed by k), through ``nusselt_wall_friction`` at the
    scene's dt, in place of the film one particle radius thick."""
    if "radius" not in doc["scene"]["params"]:
        raise ValueError(f"--film-shear: the scene (builder {doc['scene'].get('builder')!r}) has no branch radius "
                         "[scene.params.radius] to take the film's flux from; use a round-branch scene such as "
                         "examples/icicles/icicles_flip.toml")
    radius = float(doc["scene"]["params"]["radius"])
    delta = nusselt_film_thickness(radius * k * jones_flux(rain_rate, 0.0))
    return nusselt_wall_friction(doc["simulation"]["dt"], delta)


def document(scene: str, v: dict, steps: int, path: str, refine: int = 1, seed: int | None = None,
             shear: bool = False, layer: bool = False, tip: str = "dense", adhere: bool = False) -> dict:
    doc = copy.deepcopy(read_document(scene))
    doc["simulation"]["steps"] = steps
    if seed is not None:
        doc["simulation"]["seed"] = seed
    if refine > 1:  # particles and cells ``refine`` times smaller, the same domain (a GPU run)
        doc["grid"]["shape"] = [n * refine for n in doc["grid"]["shape"]]
        doc["grid"]["cell_size"] /= refine
        doc["particles"]["radius"] /= refine
        doc["particles"]["capacity"] *= refine**3
        for st in doc["pipeline"]:
            if st["slot"] == "sticking" and "wall_friction" in (st.get("params") or {}) and st["impl"] == "none":
                # Nusselt's wall shear of a film one particle thick, ν of water at 0 °C
                st["params"]["wall_friction"] = nusselt_wall_friction(doc["simulation"]["dt"],
                                                                      doc["particles"]["radius"])
    p = doc["scene"]["params"]
    p.update(T_air=v["T"], T_solid=v["T"], T_rain=v["T"], rain_rate=v["R"] * MM_PER_H, time_lapse=v["k"])
    if shear:
        sticking = next(s for s in doc["pipeline"] if s["slot"] == "sticking")
        sticking.setdefault("params", {})["wall_friction"] = film_shear(doc, v["R"] * MM_PER_H, v["k"])
    if adhere:  # the water wets the ice at a particle's scale: sticking/smooth, κ_solid of the physical preset
        sticking = next(s for s in doc["pipeline"] if s["slot"] == "sticking")
        sticking["impl"] = "smooth"
        sticking.setdefault("params", {}).update(preset="physical", kappa_liquid=0.0)
    freeze = next(s for s in doc["pipeline"] if s["slot"] == "freeze")
    freeze["params"].update(h_a=v["h_a"], h_v=v["h_v"])
    if layer:  # the surface balance's layer growth: the ice forms where the surface loses its heat (freeze.layer)
        freeze["params"].update(balance="surface", growth="layer", tip=tip)
        fields = doc["output"].get("fields")
        if fields and "particle_deposit" not in fields:
            fields.append("particle_deposit")
    else:  # whole-particle growth with the particle balance, whatever the scene chooses
        freeze["params"].update(balance="particle", growth="whole", tip="dense")
    doc["observers"] = []
    doc["output"]["path"] = path
    return doc


def series(snaps, r_d: float, t_from: float = 2.0) -> dict[str, np.ndarray]:
    """Per snapshot from t_from [s] on: time t [s]; depth [m] of the deepest hanging ice below the branch's
    underside (the lowest SOLID particle − r_d; hanging = ICE more than 2·r_d below it); hang [kg], its mass;
    emitted [kg], the rain emitted so far; under [kg], the water that reached the underside so far — what left
    the domain plus the liquid and ice below the underside. With the rain falling only onto the branch
    (``icicles_flip_feed.toml``) whatever leaves the domain ran off the branch first."""
    out = {key: [] for key in ("t", "depth", "hang", "emitted", "under")}
    for s in snaps:
        if s["time"] < t_from:
            continue
        x, ph, m = s["particle_x"], s["particle_phase"], s["particle_mass"]
        if "particle_deposit" in s:  # layer growth's ice below a particle's mass
            m = m + s["particle_deposit"]
        y_b = x[ph == SOLID, 1].min() - r_d
        hang = (ph == ICE) & (x[:, 1] < y_b - 2 * r_d)
        below = (ph <= ICE) & (x[:, 1] < y_b)  # liquid (supercooled or not) and ice
        out["t"].append(s["time"])
        out["depth"].append(y_b - (x[hang, 1].min() - r_d) if hang.any() else 0.0)
        out["hang"].append(float(m[hang].sum()))
        out["emitted"].append(float(np.ravel(s["rain_mass_emitted"])[0]))
        out["under"].append(float(np.ravel(s["particles_removed_mass"])[0]) + float(m[below].sum()))
    return {key: np.asarray(v, dtype=float) for key, v in out.items()}


def rates(snaps, r_d: float, k: float, t_from: float = 2.0) -> dict[str, float]:
    """Least-squares growth per storm hour (simulated rate × 3600/k) of ``series``: depth [mm], hang, emitted,
    under [g]; NaN with fewer than two snapshots."""
    sr = series(snaps, r_d, t_from)
    scale = {"depth": 1e3, "hang": 1e3, "emitted": 1e3, "under": 1e3}
    if len(sr["t"]) < 2:
        return {key: float("nan") for key in scale}
    return {key: float(np.polyfit(sr["t"], sr[key], 1)[0]) * f * 3600.0 / k for key, f in scale.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="examples/icicles/icicles_cold.toml")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--only", nargs="*", help="run only the variants named so, or whose name contains one of these")
    ap.add_argument("--measure-only", action="store_true", help="measure the existing outputs, do not run")
    ap.add_argument("--refine", type=int, default=1, help="particles and cells this many times smaller (GPU)")
    ap.add_argument("--seed", type=int, default=None, help="the runs' base seed (default: the scene's)")
    ap.add_argument("--film-shear", action="store_true",
                    help="the wall shear of the water's own Nusselt film (film_shear), not of one particle radius")
    ap.add_argument("--layer", action="store_true",
                    help="the surface balance with layer growth (freeze.layer): the side of an icicle freezes its own "
                         "heat loss")
    ap.add_argument("--spongy", action="store_true",
                    help="with --layer: the spongy tip (tip = \"spongy\"): the tip lengthens by dendrites holding the "
                         "pendant drop's water")
    ap.add_argument("--tube", action="store_true",
                    help="with --layer: the tube tip (tip = \"tube\"): the tip grows as a hollow tube of ice round the "
                         "pendant drop (Makkonen 1988)")
    ap.add_argument("--adhere", action="store_true",
                    help="the water wets the ice at a particle's scale (sticking/smooth with the physical preset's "
                         "κ_solid, no liquid–liquid force)")
    a = ap.parse_args()
    if (a.spongy or a.tube) and not a.layer:
        ap.error("--spongy and --tube are kinds of layer growth: give --layer too")
    if a.spongy and a.tube:
        ap.error("give one tip: --spongy or --tube")
    tip = "tube" if a.tube else "spongy" if a.spongy else "dense"
    print("| run | h_a W/(m²K) | n | k | icicles (with a resolved dD/dt) | mean dL/dt mm/storm h | mean dD/dt mm/storm h | ratio median "
          "(quartiles) | mean dD_eq/dt mm/storm h | ratio median, D_eq (quartiles) | deepest tip: dL/dt mm/storm h | hanging ice g/storm h | ice g | rain g/storm h | "
          "to the underside g/storm h | strands: mean D mm/storm h | heat-limited dD/dt mm/storm h |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    every = variants()
    for name, v in every.items():
        if a.only and not any(s == name or (s not in every and s in name) for s in a.only):
            continue
        tag = (("" if a.refine == 1 else f"_x{a.refine}") + ("" if a.seed is None else f"_seed{a.seed}")
               + ("_film" if a.film_shear else "") + ("_layer" if a.layer else "") + ("" if tip == "dense" else f"_{tip}") + ("_adhere" if a.adhere else ""))
        path = f"glaze-out/{Path(a.scene).stem}_trend{tag}/{slug(name)}.h5"
        if not a.measure_only:
            simulate(document(a.scene, v, a.steps, path, a.refine, a.seed, a.film_shear, a.layer, tip, a.adhere)).run(
                progress=False)
        config, snaps = read_snapshots(path)
        r_d, link, _ = scene_numbers(config)
        last = snaps[-1]  # the run's end, for its ice
        snaps = fitted_snapshots(config, snaps, r_d)  # the growth fits: up to the ice reaching the domain's floor
        ics = icicle_growth(snaps, r_d, link, t_from=2.0, time_lapse=v["k"])
        n = freezing_fraction(v["T"], v["R"] * MM_PER_H, 0.0, v["h_a"], L_E, v["h_v"], DELTA_RHO_V, L_F)
        ice = (float(np.sum(last["particle_mass"][last["particle_phase"] == ICE]))
               + float(np.sum(last.get("particle_deposit", 0.0)))) * 1e3
        g = rates(snaps, r_d, v["k"])
        deep, hang, rain, under = g["depth"], g["hang"], g["emitted"], g["under"]
        strands = strand_growth(snaps, r_d, link, 2.0, v["k"]).get("dD_mm_per_storm_h", float("nan"))
        tail = f" {strands:.2f} | {heat_limited_thickening(v['T'], v['h_a'], v['h_v']):.2f} |"
        if ics:
            r = np.array([c["ratio"] for c in ics])
            r = r[np.isfinite(r)]  # the icicles whose diameter growth the particles resolve
            q1, q2, q3 = np.percentile(r, [25, 50, 75]) if len(r) else [np.inf] * 3
            re = np.array([c["ratio_eq"] for c in ics])
            re = re[np.isfinite(re)]  # the icicles whose mass-equivalent diameter grew
            e1, e2, e3 = np.percentile(re, [25, 50, 75]) if len(re) else [np.inf] * 3
            print(f"| {name} | {v['h_a']:.1f} | {n:.2f} | {v['k']:g} | {len(ics)} ({len(r)}) | "
                  f"{np.mean([c['dL_dt_mm_per_storm_h'] for c in ics]):.2f} | "
                  f"{np.mean([c['dD_mid_dt_mm_per_storm_h'] for c in ics]):.2f} | {q2:.1f} ({q1:.1f}–{q3:.1f}) | "
                  f"{np.mean([c['dD_eq_dt_mm_per_storm_h'] for c in ics]):.2f} | {e2:.1f} ({e1:.1f}–{e3:.1f}) | "
                  f"{deep:.2f} | {hang:.3f} | {ice:.3f} | {rain:.2f} | {under:.2f} |" + tail, flush=True)
        else:
            print(f"| {name} | {v['h_a']:.1f} | {n:.2f} | {v['k']:g} | 0 | – | – | – | – | – | {deep:.2f} | {hang:.3f} | "
                  f"{ice:.3f} | {rain:.2f} | {under:.2f} |" + tail, flush=True)

if __name__ == "__main__":
    main()
