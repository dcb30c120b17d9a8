"""One USD stage per run (usd-core): time-sampled particles and one mesh per phase per frame.

Stage ``RUN.usdc`` (``metersPerUnit = 1``, ``upAxis = Y``; time code = step number,
``timeCodesPerSecond`` = steps per simulated second, so a DCC tool plays simulated time):

- ``/World`` (the default prim, an Xform);
- ``/World/particles`` (``UsdGeomPoints``), time-sampled at every frame: ``points`` [m],
  ``ids`` (the persistent particle ids), ``velocities`` [m/s] where stored, ``widths``
  (the particle diameter [m]), primvars ``phase`` (int, glaze_core.phases codes),
  ``temperature`` [K], ``mass`` [kg], ``velocity`` [m/s] where the run stored them;
- ``/World/surfaces/<phase>/step_NNNNNN`` (``UsdGeomMesh``): the phase's surface at that
  step, visible from its step until the next frame (time-sampled ``visibility``), bound to
  a ``UsdPreviewSurface`` material (ice and water: clear, ior 1.31 and 1.33; branch: bark);
- ``/World/materials``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .render import BARK, IOR

PREVIEW = {"ice": {"diffuseColor": (0.9, 0.95, 1.0), "opacity": 0.25, "ior": IOR["ice"], "roughness": 0.02},
           "liquid": {"diffuseColor": (0.8, 0.9, 1.0), "opacity": 0.2, "ior": IOR["liquid"], "roughness": 0.0},
           "solid": {"diffuseColor": BARK, "opacity": 1.0, "ior": 1.5, "roughness": 0.9}}


def _material(stage, name: str):
    from pxr import Gf, Sdf, UsdShade

    mat = UsdShade.Material.Define(stage, f"/World/materials/{name}")
    sh = UsdShade.Shader.Define(stage, f"/World/materials/{name}/preview")
    sh.CreateIdAttr("UsdPreviewSurface")
    p = PREVIEW[name]
    sh.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*p["diffuseColor"]))
    for k in ("opacity", "ior", "roughness"):
        sh.CreateInput(k, Sdf.ValueTypeNames.Float).Set(float(p[k]))
    mat.CreateSurfaceOutput().ConnectToSource(sh.ConnectableAPI(), "surface")
    return mat


def _extent(lo, hi):
    from pxr import Gf, Vt

    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def write_usd(path: Path, frames, particle_radius: float) -> Path:
    """Write the run's stage (module docs); returns its path."""
    from pxr import Sdf, Usd, UsdGeom, UsdShade, Vt

    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        path.unlink()
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    steps = [f.step for f in frames]
    stage.SetStartTimeCode(steps[0])
    stage.SetEndTimeCode(steps[-1])
    rate = next((f.step / f.time for f in frames if f.time > 0), 1.0)
    stage.SetTimeCodesPerSecond(rate)
    stage.SetFramesPerSecond(rate)

    pts = UsdGeom.Points.Define(stage, "/World/particles")
    pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    pts.CreateWidthsAttr().Set(Vt.FloatArray([2.0 * particle_radius]))
    pv = UsdGeom.PrimvarsAPI(pts)
    prim = {
        "phase": pv.CreatePrimvar("phase", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex),
        "temperature": pv.CreatePrimvar("temperature", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex),
        "mass": pv.CreatePrimvar("mass", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex),
        "velocity": pv.CreatePrimvar("velocity", Sdf.ValueTypeNames.Vector3fArray, UsdGeom.Tokens.vertex),
    }
    docs = {"phase": "glaze_core.phases code: 0 supercooled, 1 water, 2 ice, 3 solid", "temperature": "K",
            "mass": "kg", "velocity": "m/s"}
    for k, p in prim.items():
        p.GetAttr().SetDocumentation(docs[k])
    mats = {name: _material(stage, name) for name in PREVIEW}
    meshes: dict[str, list] = {}
    for f in frames:
        t = Usd.TimeCode(f.step)
        x = np.ascontiguousarray(f.x, dtype=np.float32)
        pts.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(x), t)
        lo = x.min(axis=0) - particle_radius if len(x) else np.zeros(3)
        hi = x.max(axis=0) + particle_radius if len(x) else np.zeros(3)
        pts.GetExtentAttr().Set(_extent(lo, hi), t)
        if f.ids is not None:
            pts.GetIdsAttr().Set(Vt.Int64Array.FromNumpy(f.ids.astype(np.int64)), t)
        prim["phase"].Set(Vt.IntArray.FromNumpy(f.phase.astype(np.int32)), t)
        if f.T is not None:
            prim["temperature"].Set(Vt.FloatArray.FromNumpy(f.T.astype(np.float32)), t)
        if f.mass is not None:
            prim["mass"].Set(Vt.FloatArray.FromNumpy(f.mass.astype(np.float32)), t)
        if f.v is not None:
            v = Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(f.v, dtype=np.float32))
            prim["velocity"].Set(v, t)
            pts.GetVelocitiesAttr().Set(v, t)
        for name, s in f.surfaces.items():
            if len(s.faces) == 0:
                continue
            m = UsdGeom.Mesh.Define(stage, f"/World/surfaces/{name}/step_{f.step:06d}")
            m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            m.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
            m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(s.vertices, dtype=np.float32)))
            m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(s.faces), 3, np.int32)))
            m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(s.faces.reshape(-1), np.int32)))
            m.CreateExtentAttr(_extent(s.vertices.min(axis=0), s.vertices.max(axis=0)))
            UsdShade.MaterialBindingAPI.Apply(m.GetPrim()).Bind(mats[name])
            meshes.setdefault(name, []).append((f.step, m))
    for name, lst in meshes.items():
        for k, (step, m) in enumerate(lst):
            vis = m.CreateVisibilityAttr()
            for s in steps:
                vis.Set(UsdGeom.Tokens.inherited if step <= s < (lst[k + 1][0] if k + 1 < len(lst) else 1 << 62)
                        else UsdGeom.Tokens.invisible, Usd.TimeCode(s))
    stage.GetRootLayer().Save()
    return path


def validation_errors(path: Path) -> list[str]:
    """USD's own validation (every registered validator) of a stage: one line per error (warnings left out)."""
    from pxr import Usd, UsdValidation

    stage = Usd.Stage.Open(str(path))
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage)
            if e.GetType() == UsdValidation.ValidationErrorType.Error]
