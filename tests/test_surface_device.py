"""The device mesher (``SurfaceParams.steps = "device"``: compaction, thin features, the solid's spacing and
Taubin's filter as Warp kernels, one host copy of each mesh) against the host mesher it replaced
(``steps = "host"``: scipy and numpy) on small clouds: the same closed meshes, the ice's volume m/ρ."""

import numpy as np
import pytest
import trimesh
from glaze_surface.meshing import SOLIDS, Frame, SurfaceParams, mesh_frame, solid_volumes
from glaze_surface.reconstruct import Reconstructor
from glaze_surface.smoothing import taubin
from glaze_surface.smoothing_device import taubin_device
from scipy.spatial import cKDTree
from .test_surface import porous_layer_on_slab, slab_with_icicle

from glaze_core import Materials
from glaze_core.phases import ICE


def closed(s):
    m = trimesh.Trimesh(s.vertices, s.faces, process=False)
    assert len(s.faces) and m.is_watertight and m.is_winding_consistent and m.volume > 0
    return m


def distances(a, b):
    """``(mean, max)`` over both meshes of each vertex's distance to the other mesh's nearest vertex [m]."""
    d = np.concatenate([cKDTree(b.vertices).query(a.vertices)[0], cKDTree(a.vertices).query(b.vertices)[0]])
    return float(d.mean()), float(d.max())


@pytest.mark.parametrize("scene", ["porous layer", "icicle"])
def test_device_and_host_meshers_agree(device, scene):
    """Both paths on a porous layer over a slab (compaction) and on a sheet with a one-drop icicle (thin
    features): ice and solid watertight both ways, volumes within 1 %, vertices within a fraction of the
    particle radius on average (a voxel at most), the ice's volume within 5 % of Σm/ρ_ice."""
    if scene == "porous layer":
        x, phase, mass, _ = porous_layer_on_slab()
        r = 0.001
    else:
        x, phase, mass, _ = slab_with_icicle()
        r = 0.0005
    mats = Materials()
    out = {}
    for steps in ("host", "device"):
        SOLIDS.clear()
        out[steps] = mesh_frame(Frame(0, 0.0, x, phase, mass), SurfaceParams(phases=["ice", "solid"], steps=steps),
                                r, mats, device)
    for name in ("ice", "solid"):
        h, d = out["host"][name], out["device"][name]
        closed(h), closed(d)
        assert d.volume == pytest.approx(h.volume, rel=0.01), name
        mean, worst = distances(h, d)
        assert mean < 0.25 * r, (name, mean)
        assert worst < 2.0 * d.voxel, (name, worst)
        assert d.on_base is None or d.on_base.shape == (len(d.faces),)
    target = mass[phase == ICE].sum() / mats.ice.density
    assert out["device"]["ice"].volume == pytest.approx(target, rel=0.05)
    assert out["device"]["ice"].level_set_volume == pytest.approx(target, rel=0.05)


def test_the_solid_is_meshed_once_per_run(device):
    """A second frame with the same branch and more ice takes the branch's level and mesh from the cache (the
    same object), and that mesh is the one the second frame's grid would give."""
    x, phase, mass, _ = porous_layer_on_slab()
    mats, params = Materials(), SurfaceParams(phases=["ice", "solid"])
    SOLIDS.clear()
    first = mesh_frame(Frame(0, 0.0, x, phase, mass), params, 0.001, mats, device)
    more = np.concatenate([x, x[phase == ICE][:200] + [0.0, 0.004, 0.0]])
    phase2, mass2 = np.concatenate([phase, np.full(200, ICE, np.int32)]), np.concatenate([mass, mass[-200:]])
    second = mesh_frame(Frame(1, 1.0, more, phase2, mass2), params, 0.001, mats, device)
    assert second["solid"] is first["solid"]
    SOLIDS.clear()
    fresh = mesh_frame(Frame(1, 1.0, more, phase2, mass2), params, 0.001, mats, device)["solid"]
    assert fresh.volume == pytest.approx(first["solid"].volume, rel=1e-4)
    assert distances(fresh, first["solid"])[1] < 1e-6


def test_device_taubin_matches_the_host_filter(device):
    """Taubin's filter on the device (CSR adjacency, cubic volume restoration) gives the host filter's mesh."""
    g = np.arange(-0.01, 0.0101, 0.002)
    P = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    P = P[np.linalg.norm(P, axis=1) < 0.008]
    rec = Reconstructor(0.006, 0.001, device=device)
    V = np.full(len(P), 0.002**3)
    h = taubin(rec.surface(P, V), 10)
    d = taubin_device(rec.surface(P, V, host=False), 10).host()
    np.testing.assert_array_equal(d.faces, h.faces)
    assert np.abs(d.vertices - h.vertices).max() < 1e-6
    assert d.volume == pytest.approx(h.volume, rel=1e-5)


def test_device_solid_spacing_is_the_host_one(device):
    rng = np.random.default_rng(0)
    g = np.arange(0.0, 0.02, 0.002)
    P = np.stack(np.meshgrid(g, g[:4], g, indexing="ij"), -1).reshape(-1, 3) + rng.normal(0, 1e-4, (400, 3))
    assert solid_volumes(P, device)[0] == pytest.approx(solid_volumes(P)[0], rel=1e-5)
