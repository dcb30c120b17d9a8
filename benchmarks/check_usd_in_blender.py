"""What Blender sees when it opens a glaze USD export (``glaze export RUN.h5 --to usd``).

    python benchmarks/check_usd_in_blender.py glaze-out/default.usdc [--bpy-python /work/venv/bpy/bin/python]

Blender is not a dependency of glaze (its Python module is a 374 MB wheel). It goes into a
virtualenv of its own, on the Python it was built for (bpy 5.0.1: CPython 3.11)::

    python3.11 -m venv /work/venv/bpy && /work/venv/bpy/bin/pip install bpy==5.0.1

Run with glaze's Python (it needs usd-core), the script reads the stage with pxr, then runs
itself under ``--bpy-python``, where ``bpy.ops.wm.usd_import`` opens the same file in an empty
Blender scene and reports, at every time code the stage samples, each object's type, parent,
vertex or point count, world bounding box and attributes, the materials (a ``UsdPreviewSurface``
becomes a Principled BSDF: its IOR, alpha and roughness), and the scene's frame range and unit
scale. It prints one table and checks, exiting 1 on any mismatch:

- every phase's mesh is one Blender mesh object whose vertex count follows the USD's at each
  time sample (a Mesh Sequence Cache plays the time-sampled topology);
- the particles are a point cloud whose count follows the USD's ``points``, with the primvars as
  point attributes (``phase``, ``temperature``, ``mass``; ``velocity`` where the run stored it);
- Blender's frame range is the stage's time codes;
- metersPerUnit = 1 gives a unit scale of 1 (a glaze metre is a Blender metre), and Y-up
  becomes Z-up: a point at USD (x, y, z) lands at Blender (x, −z, y), for the meshes as for the
  particles (compared through the world bounding boxes).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def usd_facts(path: Path) -> dict:
    """Time codes, per-time-code mesh vertex and point counts, extents [stage units] and stage metadata."""
    import numpy as np
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    times = [float(t) for t in pts.GetPointsAttr().GetTimeSamples()]
    meshes = {p.GetName(): UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)}
    out = {"times": times, "metersPerUnit": UsdGeom.GetStageMetersPerUnit(stage),
           "upAxis": str(UsdGeom.GetStageUpAxis(stage)), "timeCodesPerSecond": stage.GetTimeCodesPerSecond(),
           "primvars": sorted(p.GetPrimvarName() for p in UsdGeom.PrimvarsAPI(pts).GetPrimvars()
                              if p.GetAttr().HasAuthoredValue()),
           "frames": {}}
    for t in times:
        x = np.asarray(pts.GetPointsAttr().Get(t))
        fr = {"particles": {"count": len(x), "lo": x.min(axis=0).tolist(), "hi": x.max(axis=0).tolist()}}
        for name, m in meshes.items():
            v = np.asarray(m.GetPointsAttr().Get(t))
            fr[name] = {"count": len(v), "lo": v.min(axis=0).tolist() if len(v) else None,
                        "hi": v.max(axis=0).tolist() if len(v) else None}
        out["frames"][str(int(t))] = fr
    return out


def blender_facts(path: Path, times: list[float]) -> dict:
    """Run inside Blender (bpy): import the stage into an empty scene and describe what came in."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=str(path), import_points=True, set_frame_range=True, read_mesh_attributes=True,
                          import_visible_only=False)
    scene = bpy.context.scene
    out = {"version": bpy.app.version_string, "frame_start": scene.frame_start, "frame_end": scene.frame_end,
           "fps": scene.render.fps / scene.render.fps_base, "unit_scale": scene.unit_settings.scale_length,
           "objects": {}, "frames": {}}
    for o in bpy.data.objects:
        out["objects"][o.name] = {"type": o.type, "parent": o.parent.name if o.parent else None,
                                  "modifiers": [m.type for m in o.modifiers],
                                  "materials": [s.material.name for s in o.material_slots if s.material],
                                  "attributes": sorted(a.name for a in o.data.attributes
                                                       if not a.name.startswith("."))
                                  if o.type in ("MESH", "POINTCLOUD") else []}
    out["materials"] = {}
    for m in bpy.data.materials:  # UsdPreviewSurface comes in as a Principled BSDF
        bsdf = next((n for n in (m.node_tree.nodes if m.node_tree else []) if n.type == "BSDF_PRINCIPLED"), None)
        out["materials"][m.name] = {k: round(float(bsdf.inputs[k].default_value), 4) for k in
                                    ("IOR", "Alpha", "Roughness")} if bsdf else {}
    for t in times:
        scene.frame_set(int(t))
        dg = bpy.context.evaluated_depsgraph_get()
        fr = {}
        for o in bpy.data.objects:
            if o.type not in ("MESH", "POINTCLOUD"):
                continue
            e = o.evaluated_get(dg)
            co = [e.matrix_world @ p.co for p in (e.data.vertices if o.type == "MESH" else e.data.points)]
            lo = [min(c[k] for c in co) for k in range(3)] if co else None
            hi = [max(c[k] for c in co) for k in range(3)] if co else None
            fr[o.name] = {"count": len(co), "lo": lo, "hi": hi}
        out["frames"][str(int(t))] = fr
    return out


def z_up(lo, hi):
    """The world box of a Y-up box (lo, hi) after Y-up → Z-up, (x, y, z) → (x, −z, y)."""
    return [lo[0], -hi[2], lo[1]], [hi[0], -lo[2], hi[1]]


def compare(usd: dict, bl: dict) -> list[str]:
    """The mismatches between the stage and what Blender imported (module docs)."""
    bad = []
    if (bl["frame_start"], bl["frame_end"]) != (int(usd["times"][0]), int(usd["times"][-1])):
        bad.append(f"frame range {bl['frame_start']}–{bl['frame_end']} is not the stage's "
                   f"{usd['times'][0]:g}–{usd['times'][-1]:g}")
    if abs(bl["unit_scale"] * usd["metersPerUnit"] - 1.0) > 1e-6:
        bad.append(f"unit scale {bl['unit_scale']} for metersPerUnit {usd['metersPerUnit']}")
    pc = [n for n, o in bl["objects"].items() if o["type"] == "POINTCLOUD"]
    if pc != ["particles"]:
        bad.append(f"point clouds {pc}, expected the one 'particles'")
    else:
        missing = sorted(set(usd["primvars"]) - set(bl["objects"]["particles"]["attributes"]))
        if missing:
            bad.append(f"primvars not imported as point attributes: {', '.join(missing)}")
    for t, fr in usd["frames"].items():
        for name, u in fr.items():
            b = bl["frames"][t].get(name)
            if b is None:
                bad.append(f"time {t}: no Blender object {name!r}")
                continue
            if b["count"] != u["count"]:
                bad.append(f"time {t}: {name} has {b['count']} vertices in Blender, {u['count']} in the USD")
            if u["count"] and b["count"]:
                lo, hi = z_up(u["lo"], u["hi"]) if usd["upAxis"] == "Y" else (u["lo"], u["hi"])
                s = usd["metersPerUnit"]
                err = max(abs(a * s - c) for a, c in zip([*lo, *hi], [*b["lo"], *b["hi"]]))
                if err > 1e-6:
                    bad.append(f"time {t}: {name}'s world box differs by {err:.3g} m from the USD's, Z-up")
    return bad


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("usd", type=Path)
    ap.add_argument("--bpy-python", default="/work/venv/bpy/bin/python", help="a Python with bpy installed")
    ap.add_argument("--blender-side", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--times", default="", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.blender_side:
        facts = blender_facts(a.usd.resolve(), [float(t) for t in a.times.split(",")])
        print("BLENDER-FACTS " + json.dumps(facts))
        return
    usd = usd_facts(a.usd)
    r = subprocess.run([a.bpy_python, __file__, str(a.usd.resolve()), "--blender-side", "--times",
                        ",".join(f"{t:g}" for t in usd["times"])], capture_output=True, text=True)
    line = next((s for s in r.stdout.splitlines() if s.startswith("BLENDER-FACTS ")), None)
    if line is None:
        sys.exit(f"Blender side failed (exit {r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    bl = json.loads(line.split(" ", 1)[1])
    print(f"Blender {bl['version']}: frames {bl['frame_start']}–{bl['frame_end']} at {bl['fps']:g} fps "
          f"(stage: time codes {usd['times'][0]:g}–{usd['times'][-1]:g}, {usd['timeCodesPerSecond']:g} per s); "
          f"unit scale {bl['unit_scale']:g} (metersPerUnit {usd['metersPerUnit']:g}, upAxis {usd['upAxis']})")
    for name, o in bl["objects"].items():
        print(f"  {name}: {o['type']}, parent {o['parent']}, modifiers {o['modifiers'] or '-'}, "
              f"materials {o['materials'] or '-'}, attributes {', '.join(o['attributes']) or '-'}")
    for name, m in bl["materials"].items():
        print(f"  material {name}: Principled BSDF " + (", ".join(f"{k} {v:g}" for k, v in m.items()) or "none"))
    print("| time code | " + " | ".join(f"{n} (Blender / USD)" for n in usd["frames"][next(iter(usd['frames']))])
          + " |")
    for t, fr in usd["frames"].items():
        print(f"| {t} | " + " | ".join(f"{bl['frames'][t].get(n, {}).get('count', '–')} / {u['count']}"
                                        for n, u in fr.items()) + " |")
    bad = compare(usd, bl)
    for b in bad:
        print("MISMATCH:", b)
    print("OK: Blender imports what the stage holds" if not bad else f"{len(bad)} mismatch(es)")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
