"""``glaze export`` read back by independent readers: pxr (and USD's validators), vtkHDFReader, plyfile, trimesh."""

from pathlib import Path

import numpy as np
import pytest

from glaze_core import simulate
from glaze_core.devices import NO_DRIVER
from glaze_core.phases import ICE, SOLID, SUPERCOOLED, WATER

from .conftest import run_glaze


def tiny_run_doc(path: Path) -> dict:
    """Hand-placed particles: an ice cap on a solid block, two drops; 3 steps, a snapshot every 2 (0, 2, 3)."""
    g = np.arange(0.0, 0.016, 0.002)
    block = np.stack(np.meshgrid(g, g[:4], g[:4], indexing="ij"), -1).reshape(-1, 3) + 0.002
    cap = block[block[:, 1] < 0.005] + np.array([0.0, 0.008, 0.0])
    drops = [[0.006, 0.018, 0.004], [0.012, 0.018, 0.004]]
    pos = [*block.tolist(), *cap.tolist(), *drops]
    phases = ["solid"] * len(block) + ["ice"] * len(cap) + ["water", "supercooled"]
    return {
        "simulation": {"device": "cpu", "dt": 0.01, "steps": 3},
        "grid": {"shape": [6, 6, 3], "cell_size": 0.004, "origin": [0.0, 0.0, 0.0]},
        "particles": {"capacity": len(pos), "radius": 0.001},
        "scene": {"builder": "placed", "params": {"T_air": 263.15, "positions": pos, "phases": phases}},
        "pipeline": [],
        "output": {"path": str(path), "every": 2},
    }


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "tiny.h5"
    simulate(tiny_run_doc(path)).run(progress=False)
    return path


def export(run, to, *extra):
    r = run_glaze("export", str(run), "--to", to, *extra)
    assert r.returncode == 0, r.stderr + r.stdout
    assert NO_DRIVER not in r.stderr  # Warp's start-up line on a CPU-only machine stays out
    return r


def test_glaze_mesh_prints_a_table_of_short_rows_and_no_driver_line(tmp_path):
    run = tmp_path / "m.h5"
    simulate(tiny_run_doc(run)).run(progress=False)
    r = run_glaze("mesh", str(run))
    assert r.returncode == 0, r.stderr + r.stdout
    assert NO_DRIVER not in r.stderr, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].split()[:3] == ["step", "surface", "triangles"] and lines[-1].startswith("wrote ")
    rows = lines[1:-1]
    assert rows and all(len(ln) <= 100 for ln in lines[:-1]), lines
    assert {ln.split()[1] for ln in rows if "(no particles)" not in ln} >= {"ice"}, rows


def test_usd_stage_opens_validates_and_holds_time_samples(tiny_run):
    from pxr import Usd, UsdGeom, UsdValidation

    export(tiny_run, "usd")
    path = tiny_run.with_name("tiny.usdc")
    stage = Usd.Stage.Open(str(path))
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    errors = [e for e in ctx.Validate(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert not errors, [e.GetMessage() for e in errors]
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    pts = UsdGeom.Points(stage.GetPrimAtPath("/World/particles"))
    assert pts.GetPointsAttr().GetTimeSamples() == [0.0, 2.0, 3.0]
    ids = np.asarray(pts.GetIdsAttr().Get(3.0))
    assert sorted(ids) == list(range(len(ids)))
    pv = UsdGeom.PrimvarsAPI(pts)
    for name in ("phase", "temperature", "mass"):
        assert len(pv.GetPrimvar(name).Get(3.0)) == len(ids)
    assert set(np.asarray(pv.GetPrimvar("phase").Get(0.0))) == {int(p) for p in (SUPERCOOLED, WATER, ICE, SOLID)}
    from glaze_surface.meshing import load_meshed

    _, frames = load_meshed(tiny_run)
    # every prim above a gprim typed, so that an importer's up-axis rotation of the root reaches the meshes
    assert stage.GetPrimAtPath("/World/surfaces").GetTypeName() == "Xform"
    for phase in ("ice", "liquid", "solid"):  # one mesh per phase, its topology time-sampled at every frame
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/surfaces/{phase}"))
        assert mesh.GetPointsAttr().GetTimeSamples() == [0.0, 2.0, 3.0]
        assert mesh.GetFaceVertexIndicesAttr().GetTimeSamples() == [0.0, 2.0, 3.0]
        for f in frames:
            s = f.surfaces[phase]
            np.testing.assert_array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get(f.step)),
                                          s.faces.reshape(-1))
            np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(f.step)), s.vertices, rtol=1e-6)
            lo, hi = np.asarray(mesh.GetExtentAttr().Get(f.step))
            np.testing.assert_allclose([lo, hi], [s.vertices.min(axis=0), s.vertices.max(axis=0)], rtol=1e-6)


@pytest.mark.slow
def test_vtkhdf_time_series_reads_back_with_vtk(tiny_run):
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    from glaze_surface.meshing import load_meshed

    export(tiny_run, "vtkhdf")
    _, frames = load_meshed(tiny_run)
    r = vtk.vtkHDFReader()
    r.SetFileName(str(tiny_run.with_name("tiny.vtkhdf")))
    r.UpdateInformation()
    assert r.GetNumberOfSteps() == len(frames) == 3
    for k, f in enumerate(frames):
        r.SetStep(k)
        r.Update()
        out = r.GetOutput()
        n = len(f.x)
        tris = np.concatenate([s.faces + off for s, off in zip(
            f.surfaces.values(), np.cumsum([n, *[len(s.vertices) for s in f.surfaces.values()]])[:-1])])
        assert out.GetNumberOfVerts() == n
        assert out.GetNumberOfPolys() == len(tris)
        conn = vtk_to_numpy(out.GetPolys().GetConnectivityArray()).reshape(-1, 3)
        np.testing.assert_array_equal(conn, tris)
        pd = out.GetPointData()
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("phase"))[:n], f.phase)
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("id"))[:n], f.ids)
        np.testing.assert_allclose(vtk_to_numpy(pd.GetArray("mass"))[:n], f.mass, rtol=1e-6)
        np.testing.assert_allclose(vtk_to_numpy(out.GetPoints().GetData())[:n], f.x, rtol=1e-6)


@pytest.mark.slow
def test_ply_and_obj_one_file_per_frame(tiny_run):
    import trimesh
    from plyfile import PlyData

    export(tiny_run, "ply")
    export(tiny_run, "obj")
    for step in (0, 2, 3):
        ply = PlyData.read(str(tiny_run.with_name("tiny_ply") / f"surfaces_{step:06d}.ply"))
        faces = ply["face"]
        assert set(np.unique(faces["phase"])) == {0, 1, 2}
        ice = np.vstack(faces["vertex_indices"][faces["phase"] == 0])
        v = np.column_stack([ply["vertex"][c] for c in "xyz"])
        assert trimesh.Trimesh(v, ice, process=False).is_watertight
        parts = PlyData.read(str(tiny_run.with_name("tiny_ply") / f"particles_{step:06d}.ply"))["vertex"]
        assert {"x", "phase", "temperature", "mass", "id"} <= set(parts.data.dtype.names)
        obj_path = tiny_run.with_name("tiny_obj") / f"surfaces_{step:06d}.obj"
        obj = trimesh.load(obj_path, force="mesh", process=False)
        assert len(obj.faces) == len(faces) and len(obj.vertices) == len(v)
        assert [ln[2:] for ln in obj_path.read_text().splitlines() if ln.startswith("o ")] == ["ice", "liquid", "solid"]


@pytest.mark.slow
def test_export_errors_name_the_thing_at_fault(tmp_path, tiny_run):
    r = run_glaze("export", str(tmp_path / "none.h5"), "--to", "usd")
    assert r.returncode == 2 and "none.h5" in r.stderr
    r = run_glaze("export", str(tiny_run), "--to", "fbx")
    assert r.returncode == 2 and "fbx" in r.stderr
    r = run_glaze("export", str(tiny_run), "--to", "ply", "--frames", "1")
    assert r.returncode == 2 and "step(s) 1" in r.stderr


def test_usd_up_axis_follows_the_runs_gravity(tiny_run, tmp_path):
    """+y up (the default gravity) gives upAxis Y, gravity along −z gives Z; tilted gravity keeps Y (USD has no
    other axis to name)."""
    from pxr import Usd, UsdGeom

    from glaze_surface.meshing import load_meshed, up_of
    from glaze_surface.usd import usd_up_axis, write_usd

    assert usd_up_axis(up_of([{"params": {"gravity": (0.0, 0.0, -9.81)}}])) == "Z"
    assert usd_up_axis(up_of([])) == "Y"
    assert usd_up_axis(up_of([{"params": {"gravity": (4.9, -8.5, 0.0)}}])) == "Y"
    _, frames = load_meshed(tiny_run, None, device="cpu", log=lambda *a: None)
    path = write_usd(tmp_path / "z.usdc", frames, 0.001, up=(0.0, 0.0, 1.0))
    assert UsdGeom.GetStageUpAxis(Usd.Stage.Open(str(path))) == UsdGeom.Tokens.z
