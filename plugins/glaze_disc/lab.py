"""The disc plugin's study problem for ``glaze study`` (a ``glaze_lab`` hook).

``disc``: the paper's disc heat validation against the exact Bessel-series solution
(:func:`convergence.refined` scenes, RMSE at τ = 0.1). Knobs: grid resolution, conduction
scheme × dt, CG tolerance, held boundary, grid-only vs particles + grid. Error: RMSE [K] over
the disc's cells (grid method) or its particles.
"""

from __future__ import annotations

from .convergence import T_REFINE, documents, refined, run


def disc_trials(lab, device: str, quick: bool) -> list:
    """``lab``: the tools' case types (``glaze_lab.cases``, handed over by the hook)."""
    docs = documents()
    base_n = 25 if quick else 50
    plan: list[tuple[str, str, str, int, dict]] = []  # knob, setting, method, n, changes
    for n in ((12, 25) if quick else (25, 50, 100, 200)):
        plan.append(("resolution", f"{n}² cells", "grid", n, {}))
    for n in ((12, 25) if quick else (25, 50, 100)):
        plan.append(("particles+grid", f"{n}² cells", "particles", n, {}))
    for scheme in ("crank_nicolson", "backward_euler", "explicit_euler"):
        for f in ((1.0, 4.0) if quick else (0.25, 1.0, 4.0)):
            ch = {"impl": scheme, "dt_factor": f}
            label = f"{scheme}, dt×{f:g}"
            if scheme == "explicit_euler":  # it supports only the staircase (cell-centre) held boundary
                ch["held_boundary"] = "cell"
                label += " (cell boundary)"
            plan.append(("scheme×dt", label, "grid", base_n, ch))
    for tol in ((1e-2, 1e-6) if quick else (1e-2, 1e-3, 1e-4, 1e-6, 1e-8)):
        plan.append(("cg tolerance", f"{tol:g}", "grid", base_n, {"tolerance": tol, "absolute_tolerance": 0.0}))
    plan.append(("held boundary", "cell (staircase)", "grid", base_n, {"held_boundary": "cell"}))
    out = []
    for knob, setting, method, n, ch in plan:
        t = lab.Trial("disc", knob, setting, error_name="RMSE at τ = 0.1 [K]")
        try:
            doc = refined(docs[method], n)
            f = ch.get("dt_factor", 1.0)
            if f != 1.0:
                doc["simulation"]["dt"] *= f
                doc["simulation"]["steps"] = int(round(T_REFINE / doc["simulation"]["dt"]))
            for st in doc["pipeline"]:
                if st["slot"] == "conduction":
                    if "impl" in ch:
                        st["impl"] = ch["impl"]
                        if ch["impl"] == "explicit_euler":
                            st["params"] = {k: v for k, v in st["params"].items()
                                            if k in ("diffusivity", "walls", "wall_temperature", "held_boundary")}
                        if ch["impl"] == "backward_euler":
                            st["params"].pop("rannacher_steps", None)
                    for k in ("tolerance", "absolute_tolerance", "held_boundary"):
                        if k in ch:
                            st["params"][k] = ch[k]
            summary, table = run(doc, device)
            t.error = float(table[-1, 1 if method == "grid" else 2])
            t.timed(summary)
            t.metrics = {"cells": n * n, "dt_s": doc["simulation"]["dt"], "wall_s": summary["wall_s"],
                         **{k: v for k, v in summary.items() if k.startswith("conduction/")
                            and isinstance(v, (int, float))}}
        except Exception as exc:
            t.fail(exc)
        out.append(t)
    return out
