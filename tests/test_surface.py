"""Surface reconstruction (glaze_surface): closed, manifold meshes that enclose the particles' volume."""

import numpy as np
import pytest
import trimesh

from glaze_surface.meshing import Frame, SurfaceParams, mesh_frame, solid_volumes
from glaze_surface.reconstruct import Reconstructor

from glaze_core import Materials


def lattice_ball(radius=0.008, spacing=0.002):
    g = np.arange(-radius - spacing, radius + 1.5 * spacing, spacing)
    P = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return P[np.linalg.norm(P, axis=1) < radius]


def check_closed(s):
    m = trimesh.Trimesh(s.vertices, s.faces, process=False)
    assert len(s.faces) > 0
    assert m.is_watertight, "every edge is shared by exactly two triangles"
    assert m.is_winding_consistent
    assert m.volume > 0, "normals point outwards"
    return m


@pytest.mark.parametrize("fill", [1.0, 0.35])
def test_ball_encloses_its_volume(device, fill):
    """A lattice ball whose particles fill ``fill`` of their cells (0.35: a porous cloud): volume = Σ V_j."""
    P = lattice_ball()
    V = np.full(len(P), fill * 0.002**3)
    s = Reconstructor(0.006, 0.001, device=device).surface(P, V)
    m = check_closed(s)
    assert s.volume == pytest.approx(V.sum(), rel=0.02)
    assert m.volume == pytest.approx(s.volume, rel=1e-4)  # trimesh agrees with the device's volume
    if fill == 1.0:  # a full ball: vertex radii within 20 % of the volume's equivalent radius
        r_eq = (3 * V.sum() / (4 * np.pi)) ** (1 / 3)
        radii = np.linalg.norm(s.vertices, axis=1)
        assert np.all(np.abs(radii - r_eq) < 0.2 * r_eq)


def test_porous_layer_on_a_slab_is_thinner_than_the_cloud(device):
    """Ice particles spread 3× thicker than their mass makes: the mesh holds the mass, not the cloud."""
    rng = np.random.default_rng(1)
    r = 0.001
    n = 3000
    P = np.column_stack([rng.uniform(0, 0.06, n), rng.uniform(0, 0.012, n), rng.uniform(0, 0.012, n)])
    mass = np.full(n, 917.0 * (0.06 * 0.004 * 0.012) / n)  # solid ice 4 mm thick in a 12 mm cloud
    f = Frame(0, 0.0, P, np.full(n, 2, np.int32), mass)
    s = mesh_frame(f, SurfaceParams(phases=["ice"]), r, Materials(), device)["ice"]
    check_closed(s)
    assert s.volume == pytest.approx(mass.sum() / 917.0, rel=0.05)
    assert s.volume < 0.5 * 0.06 * 0.012 * 0.012


def test_phases_of_a_frame(device):
    """Ice round a solid rod, a few drops: three closed surfaces; ice and liquid hold m/ρ within 5 %."""
    rod = lattice_ball(0.006)
    rod = rod[np.abs(rod[:, 2]) < 0.004] * np.array([1, 1, 1])
    shell = lattice_ball(0.012)
    shell = shell[(np.linalg.norm(shell, axis=1) > 0.0075) & (shell[:, 1] > 0)]
    drops = np.array([[0.03, 0.0, 0.0], [0.04, 0.01, 0.0]])
    x = np.concatenate([rod, shell, drops])
    phase = np.concatenate([np.full(len(rod), 3), np.full(len(shell), 2), [1, 0]]).astype(np.int32)
    mats = Materials()
    m_ice = 0.6 * mats.ice.density * 0.002**3
    m_w = mats.liquid.density * 4 / 3 * np.pi * 0.001**3
    mass = np.where(phase == 2, m_ice, np.where(phase == 3, 1e-6, m_w))
    out = mesh_frame(Frame(0, 0.0, x, phase, mass), SurfaceParams(), 0.001, mats, device)
    assert set(out) == {"ice", "liquid", "solid"}
    for name, s in out.items():
        check_closed(s)
    assert out["ice"].volume == pytest.approx(len(shell) * m_ice / mats.ice.density, rel=0.05)
    assert out["liquid"].volume == pytest.approx(2 * m_w / mats.liquid.density, rel=0.05)
    assert out["solid"].volume == pytest.approx(solid_volumes(rod).sum(), rel=0.1)


def test_empty_phase_gives_an_empty_surface():
    s = Reconstructor(0.004, 0.001).surface(np.zeros((0, 3)), np.zeros(0))
    assert len(s.faces) == 0 and s.volume == 0.0


def test_porous_layer_sits_on_its_base(device):
    """A random ice cloud above a solid slab: the ice mesh holds m/ρ and rests on the slab (no gap)."""
    rng = np.random.default_rng(3)
    g = np.arange(0.0, 0.04, 0.002)
    slab = np.stack(np.meshgrid(g, np.arange(0.0, 0.008, 0.002), g[:5], indexing="ij"), -1).reshape(-1, 3)
    n = 1500
    cloud = np.column_stack([rng.uniform(0, 0.038, n), rng.uniform(0.007, 0.019, n), rng.uniform(0, 0.008, n)])
    mats = Materials()
    mass = np.full(n, mats.ice.density * 0.038 * 0.004 * 0.008 / n)  # 4 mm of ice spread over 12 mm
    x = np.concatenate([slab, cloud])
    phase = np.concatenate([np.full(len(slab), 3), np.full(n, 2)]).astype(np.int32)
    m = np.concatenate([np.full(len(slab), 1e-6), mass])
    out = mesh_frame(Frame(0, 0.0, x, phase, m), SurfaceParams(phases=["ice", "solid"]), 0.001, mats, device)
    ice, solid = out["ice"], out["solid"]
    check_closed(ice)
    check_closed(solid)
    assert ice.volume == pytest.approx(mass.sum() / mats.ice.density, rel=0.05)
    top = solid.vertices[:, 1].max()
    low = ice.vertices[ice.vertices[:, 1] < top + 0.001]  # its inner face is the slab's top (within a voxel)
    assert np.ptp(low[:, 0]) > 0.03  # ... along most of the slab: the ice rests on it
    assert ice.vertices[:, 1].max() < 0.02 + 0.006  # thinner than the cloud plus a kernel
    inner = ice.vertices[ice.faces[ice.on_base]].reshape(-1, 3)  # the faces a renderer leaves to the bark
    assert len(inner) and np.all(np.abs(inner[:, 1] - top) < 0.001)
