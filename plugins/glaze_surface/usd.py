"""One USD stage per run (usd-core): time-sampled particles and one time-sampled mesh per phase.

Stage ``RUN.usdc`` (``metersPerUnit = 1``, ``upAxis = Z`` where the run's gravity points along −z, else
``Y``: USD names only those two, so a run with tilted gravity keeps Y; time code = step number,
``timeCodesPerSecond`` = steps per simulated second, so a DCC tool plays simulated time):

- ``/World`` (the default prim, an Xform);
- ``/World/particles`` (``UsdGeomPoints``), time-sampled at every frame: ``points`` [m],
  ``ids`` (the persistent particle ids), ``velocities`` [m/s] where stored, ``widths``
  (the particle diameter [m]), primvars ``phase`` (int, glaze_core.phases codes),
  ``temperature`` [K], ``mass`` [kg], ``velocity`` [m/s] where the run stored them;
- ``/World/surfaces`` (an Xform) and ``/World/surfaces/<phase>`` (``UsdGeomMesh``): the phase's
  surface, its ``points`` [m], ``faceVertexCounts``, ``faceVertexIndices`` and ``extent``
  time-sampled at every frame (the topology changes from frame to frame; empty where the phase
  has no surface), bound to a ``UsdPreviewSurface`` material (ice and water: clear, ior 1.31 and
  1.33; branch: bark). One mesh with time samples, not a mesh prim per frame shown by
  time-sampled ``visibility``: Blender's USD import (checked with Blender 5.0.1,
  ``benchmarks/check_usd_in_blender.py``) ignores animated visibility, and would show every
  frame's surface at once, while it plays a time-sampled mesh through a Mesh Sequence Cache;
- ``/World/materials`` (a Scope).

Every prim between ``/World`` and a gprim is typed (Xform or Scope): an importer applies the
Y-up to Z-up rotation to the root's transform, and through untyped ``def`` prims that transform
does not reach the meshes (in Blender they were left Y-up while the particles were turned).

The stage is written by glaze's file rule (``glaze_core.safe_files.writing``): built and
validated under a temporary name beside the target, which it replaces only once complete and
valid; a file glaze did not write is never replaced (without ``--force``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from glaze_core.errors import GlazeError
from glaze_core.safe_files import writing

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


def usd_up_axis(up) -> str:
    """``"Z"`` when ``up`` (3,), the unit vector against the run's gravity (``meshing.up_of``), is +z, else ``"Y"``."""
    return "Z" if float(np.asarray(up, float)[2]) > 0.999 else "Y"


def write_usd(path: Path, frames, particle_radius: float, up=(0.0, 1.0, 0.0), **rule) -> Path:
    """Write the run's stage (module docs) and validate it (:func:`validation_errors`; a GlazeError
    lists the errors and leaves any earlier file in place); ``up`` (3,) [1]: against the run's
    gravity; ``rule``: ``safe_files.writing``'s owner, force, protect. Returns its path."""
    from pxr import Tf

    with writing(path, "usd", **rule) as tmp:
        try:
            _build_stage(tmp, frames, particle_radius, up)
        except Tf.ErrorException as exc:  # USD's own I/O errors (a full disk): the rule names the path
            raise OSError(" ".join(str(exc).split())[:300]) from None
        errors = validation_errors(tmp)
        if errors:
            raise GlazeError(f"{path}: USD validation failed: " + "; ".join(errors))
    return path


def _build_stage(path: Path, frames, particle_radius: float, up) -> None:
    from pxr import Sdf, Usd, UsdGeom, UsdShade, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if usd_up_axis(up) == "Z" else UsdGeom.Tokens.y)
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
    UsdGeom.Scope.Define(stage, "/World/materials")
    mats = {name: _material(stage, name) for name in PREVIEW}
    UsdGeom.Xform.Define(stage, "/World/surfaces")
    names = [n for n in PREVIEW if any(n in f.surfaces and len(f.surfaces[n].faces) for f in frames)]
    meshes = {}
    for name in names:
        m = meshes[name] = UsdGeom.Mesh.Define(stage, f"/World/surfaces/{name}")
        m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        m.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        UsdShade.MaterialBindingAPI.Apply(m.GetPrim()).Bind(mats[name])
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
        for name, m in meshes.items():
            s = f.surfaces.get(name)
            verts = np.ascontiguousarray(s.vertices if s is not None else np.zeros((0, 3)), dtype=np.float32)
            tri = np.ascontiguousarray(s.faces.reshape(-1) if s is not None else np.zeros(0), dtype=np.int32)
            m.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(verts), t)
            m.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(tri) // 3, 3, np.int32)), t)
            m.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(tri), t)
            lo, hi = (verts.min(axis=0), verts.max(axis=0)) if len(verts) else (np.zeros(3), np.zeros(3))
            m.GetExtentAttr().Set(_extent(lo, hi), t)
    if not stage.GetRootLayer().Save():
        raise OSError(f"USD could not save {path}")


def validation_errors(path: Path) -> list[str]:
    """USD's own validation (every registered validator) of a stage: one line per error (warnings left out)."""
    from pxr import Usd, UsdValidation

    stage = Usd.Stage.Open(str(path))
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [f"{e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage)
            if e.GetType() == UsdValidation.ValidationErrorType.Error]
