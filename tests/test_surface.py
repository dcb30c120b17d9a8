"""Surface reconstruction (glaze_surface): closed, manifold meshes that enclose the particles' volume."""

import numpy as np
import pytest
import trimesh

from glaze_surface.meshing import Frame, SurfaceParams, mesh_frame, solid_volumes
from glaze_surface.quality import smoothness
from glaze_surface.reconstruct import Reconstructor, Surface
from glaze_surface.smoothing import taubin
from scipy.spatial import cKDTree

from glaze_core import Materials
from glaze_core.phases import ICE, SOLID, SUPERCOOLED, WATER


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
    f = Frame(0, 0.0, P, np.full(n, ICE, np.int32), mass)
    s = mesh_frame(f, SurfaceParams(phases=["ice"]), r, Materials(), device)["ice"]
    check_closed(s)
    assert s.volume == pytest.approx(mass.sum() / 917.0, rel=0.05)
    assert s.level_set_volume == pytest.approx(mass.sum() / 917.0, rel=0.05)
    assert s.volume < 0.5 * 0.06 * 0.012 * 0.012


def test_phases_of_a_frame(device):
    """Ice round a solid rod, a few drops: three closed surfaces; ice and liquid hold m/ρ within 5 %."""
    rod = lattice_ball(0.006)
    rod = rod[np.abs(rod[:, 2]) < 0.004] * np.array([1, 1, 1])
    shell = lattice_ball(0.012)
    shell = shell[(np.linalg.norm(shell, axis=1) > 0.0075) & (shell[:, 1] > 0)]
    drops = np.array([[0.03, 0.0, 0.0], [0.04, 0.01, 0.0]])
    x = np.concatenate([rod, shell, drops])
    phase = np.concatenate([np.full(len(rod), SOLID), np.full(len(shell), ICE), [WATER, SUPERCOOLED]]).astype(np.int32)
    mats = Materials()
    m_ice = 0.6 * mats.ice.density * 0.002**3
    m_w = mats.liquid.density * 4 / 3 * np.pi * 0.001**3
    mass = np.where(phase == ICE, m_ice, np.where(phase == SOLID, 1e-6, m_w))
    out = mesh_frame(Frame(0, 0.0, x, phase, mass), SurfaceParams(), 0.001, mats, device)
    assert set(out) == {"ice", "liquid", "solid"}
    for name, s in out.items():
        check_closed(s)
    assert out["ice"].volume == pytest.approx(len(shell) * m_ice / mats.ice.density, rel=0.05)
    # smoothing gives the mesh its target volume back: the level set's own volume is the measurement
    assert out["ice"].level_set_volume == pytest.approx(len(shell) * m_ice / mats.ice.density, rel=0.05)
    assert out["liquid"].level_set_volume == pytest.approx(2 * m_w / mats.liquid.density, rel=0.05)
    assert out["liquid"].volume == pytest.approx(2 * m_w / mats.liquid.density, rel=0.05)
    assert out["solid"].volume == pytest.approx(solid_volumes(rod).sum(), rel=0.1)


def test_empty_phase_gives_an_empty_surface():
    s = Reconstructor(0.004, 0.001).surface(np.zeros((0, 3)), np.zeros(0))
    assert len(s.faces) == 0 and s.volume == 0.0


def test_porous_layer_sits_on_its_base(device):
    """A random ice cloud above a solid slab: the ice mesh holds m/ρ and rests on the slab (no gap)."""
    x, phase, m, mass = porous_layer_on_slab()  # 4 mm of ice spread over 12 mm
    mats = Materials()
    out = mesh_frame(Frame(0, 0.0, x, phase, m), SurfaceParams(phases=["ice", "solid"]), 0.001, mats, device)
    ice, solid = out["ice"], out["solid"]
    check_closed(ice)
    check_closed(solid)
    assert ice.volume == pytest.approx(mass.sum() / mats.ice.density, rel=0.05)
    top = solid.vertices[:, 1].max()
    low = ice.vertices[ice.vertices[:, 1] < top + 0.001]  # its inner face is the slab's top (within a voxel)
    assert np.ptp(low[:, 0]) > 0.03  # ... along most of the slab: the ice rests on it
    # compacted onto the slab: as thick as the 4 mm of solid ice its mass makes (+ 1.5 voxels), not the cloud
    assert ice.vertices[:, 1].max() < top + 0.004 + 0.0015
    inner = ice.vertices[ice.faces[ice.on_base]].reshape(-1, 3)  # the faces a renderer leaves to the bark
    gap, _ = cKDTree(solid.vertices).query(inner)
    assert len(inner) and np.all(gap < 0.001)  # ... lie on the slab's surface, within a voxel


def porous_layer_on_slab(seed=3, n=1500):
    """A solid slab 40 × 8 × 10 mm (samples 2 mm apart) and an ice cloud 12 mm thick above it holding
    4 mm of solid ice: ``(x, phase, mass, ice mass)``."""
    rng = np.random.default_rng(seed)
    g = np.arange(0.0, 0.04, 0.002)
    slab = np.stack(np.meshgrid(g, np.arange(0.0, 0.008, 0.002), g[:5], indexing="ij"), -1).reshape(-1, 3)
    cloud = np.column_stack([rng.uniform(0, 0.038, n), rng.uniform(0.007, 0.019, n), rng.uniform(0, 0.008, n)])
    mass = np.full(n, Materials().ice.density * 0.038 * 0.004 * 0.008 / n)
    x = np.concatenate([slab, cloud])
    phase = np.concatenate([np.full(len(slab), SOLID), np.full(n, ICE)]).astype(np.int32)
    return x, phase, np.concatenate([np.full(len(slab), 1e-6), mass]), mass


def test_compaction_and_smoothing_make_a_smoother_layer(device):
    """Pressed onto the slab and Taubin-smoothed, the porous layer is one piece with less area per volume
    and a lower mean |curvature| than its plain mass-conserving level set; the volume stays m/ρ."""
    x, phase, m, mass = porous_layer_on_slab()
    mats = Materials()
    q = {}
    for key, kw in (("plain", dict(compact=0.0, smooth=0)), ("smooth", {})):
        out = mesh_frame(Frame(0, 0.0, x, phase, m), SurfaceParams(phases=["ice", "solid"], **kw), 0.001, mats,
                         device)
        check_closed(out["ice"])
        assert out["ice"].volume == pytest.approx(mass.sum() / mats.ice.density, rel=0.05)
        q[key] = smoothness(out["ice"])
    assert q["smooth"]["components"] == 1
    assert q["smooth"]["area_per_volume"] < 0.8 * q["plain"]["area_per_volume"]
    assert q["smooth"]["mean_abs_curvature"] < 0.8 * q["plain"]["mean_abs_curvature"]


def test_smoothness_of_spheres():
    """Two separate spheres of radius R: two components, mean |H| = 1/R, area per volume 3/R."""
    a = trimesh.creation.icosphere(subdivisions=4, radius=0.002)
    b = a.copy()
    b.apply_translation([0.01, 0.0, 0.0])
    m = trimesh.util.concatenate([a, b])
    q = smoothness(Surface(m.vertices.astype(np.float32), m.faces.astype(np.int32), 0.0, m.volume, m.volume, 0,
                           0.001))
    assert q["components"] == 2 and q["largest_share"] == pytest.approx(0.5, rel=1e-6)
    assert q["mean_abs_curvature"] == pytest.approx(1 / 0.002, rel=0.02)
    assert q["area_per_volume"] == pytest.approx(3 / 0.002, rel=0.02)


def test_taubin_keeps_volume_and_closure():
    """A noisy sphere, Taubin-smoothed: still closed, the target volume kept, the ripples damped."""
    m = trimesh.creation.icosphere(subdivisions=4, radius=0.005)
    rng = np.random.default_rng(0)
    v = m.vertices * (1 + 0.05 * rng.standard_normal(len(m.vertices)))[:, None]
    target = 4 / 3 * np.pi * 0.005**3
    s = Surface(v.astype(np.float32), m.faces.astype(np.int32), 0.0, 0.0, target, 0, 0.001)
    t = taubin(s, 10)
    check_closed(t)
    assert t.level_set_volume == pytest.approx(s.volume)  # what the mesh held before smoothing
    assert t.volume == pytest.approx(target, rel=1e-3)
    assert trimesh.Trimesh(t.vertices, t.faces).volume == pytest.approx(target, rel=1e-3)
    assert smoothness(t)["mean_abs_curvature"] < 0.5 * smoothness(s)["mean_abs_curvature"]


def slab_with_icicle(chain=8):
    """A solid slab 20 × 4 × 8 mm (samples 1 mm apart), a compact ice sheet 2 mm thick on its underside and,
    from the sheet's middle, an icicle one particle thick: ``chain`` frozen drops of radius 0.5 mm, 1 mm apart,
    hanging straight down: ``(x, phase, mass, lowest drop's y [m])``."""
    rho = Materials().ice.density
    g = np.arange(0.0, 0.0205, 0.001)
    z = np.arange(0.0, 0.0085, 0.001)
    slab = np.stack(np.meshgrid(g, np.arange(0.0, 0.004, 0.001), z, indexing="ij"), -1).reshape(-1, 3)
    sheet = np.stack(np.meshgrid(g, [-0.001, -0.002], z, indexing="ij"), -1).reshape(-1, 3)
    drops = np.column_stack([np.full(chain, 0.010), -0.003 - 0.001 * np.arange(chain), np.full(chain, 0.004)])
    x = np.concatenate([slab, sheet, drops])
    phase = np.concatenate([np.full(len(slab), SOLID), np.full(len(sheet) + chain, ICE)]).astype(np.int32)
    mass = np.concatenate([np.full(len(slab), 1e-6), np.full(len(sheet), rho * 0.001**3),
                           np.full(chain, rho * 4 / 3 * np.pi * 0.0005**3)])
    return x, phase, mass, float(drops[-1, 1])


def test_a_thin_icicle_hangs_from_the_ice(device):
    """An icicle one frozen drop thick below a compact sheet: the ice mesh (default: compacted, smoothed) has a
    piece that runs from the sheet down to the lowest drop (its field lies far below the sheet's level, and
    compaction must not lift it onto the sheet); the whole mesh still holds the ice's m/ρ within 5 %."""
    x, phase, mass, bottom = slab_with_icicle()
    mats = Materials()
    ice = mesh_frame(Frame(0, 0.0, x, phase, mass), SurfaceParams(phases=["ice", "solid"]), 0.0005, mats,
                     device)["ice"]
    m = check_closed(ice)
    assert ice.volume == pytest.approx(mass[phase == ICE].sum() / mats.ice.density, rel=0.05)
    assert ice.level_set_volume == pytest.approx(mass[phase == ICE].sum() / mats.ice.density, rel=0.05)
    piece = max(m.split(only_watertight=False), key=lambda p: -p.vertices[:, 1].min())
    assert piece.vertices[:, 1].min() < bottom, "the mesh reaches the lowest drop's centre"
    assert piece.vertices[:, 1].max() > -0.0015, "... in one piece with the sheet"


def test_up_is_against_the_runs_gravity():
    """Compaction's "up" (``up_of``): −g/|g| of the stage that sets gravity, +y when none does."""
    from glaze_surface.meshing import up_of

    np.testing.assert_allclose(up_of([{"slot": "forces", "impl": "gravity_wind",
                                       "params": {"gravity": [0.0, 0.0, -9.81]}}]), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(up_of([{"slot": "emit", "impl": "marshall_palmer", "params": {}}]), [0.0, 1.0, 0.0])


@pytest.mark.parametrize("share", [0.002, 0.01])
def test_a_coat_thinner_than_a_voxel_is_not_blown_up(device, share):
    """Deposits of ``share`` of a particle's mass on every sample of a slab's top (no ICE particles: a coat of a few
    µm) are below the level set's resolution, which keeps only fragments. The smoothing's volume restoration moves
    vertices at most a voxel a pass and never past the target volume, so the mesh stays on the slab (before, the
    fragments were offset by (V_target − V)/A and enclosed 1.7e9 times the deposits' volume at 0.2 %)."""
    g = np.arange(0.0, 0.04, 0.002)
    slab = np.stack(np.meshgrid(g, np.arange(0.0, 0.008, 0.002), g[:5], indexing="ij"), -1).reshape(-1, 3)
    phase = np.full(len(slab), SOLID, dtype=np.int32)
    mats = Materials()
    deposit = np.zeros(len(slab))
    deposit[slab[:, 1] == slab[:, 1].max()] = share * mats.liquid.density * 4 / 3 * np.pi * 0.001**3
    ice = mesh_frame(Frame(0, 0.0, slab, phase, np.full(len(slab), 1e-6), deposit=deposit),
                     SurfaceParams(phases=["ice", "solid"]), 0.001, mats, device)["ice"]
    target = deposit.sum() / mats.ice.density
    assert ice.level_set_volume < 0.2 * target  # the level set misses most of a coat this thin
    assert 0.0 < ice.volume <= target * (1 + 1e-6)
    reach = 2 * ice.voxel + 0.002  # a sample's reach above the top, and the two restoring passes
    assert np.all(ice.vertices.min(axis=0) >= slab.min(axis=0) - reach)
    assert np.all(ice.vertices.max(axis=0) <= slab.max(axis=0) + reach)


def test_ice_mesh_holds_the_layer_deposits(device):
    """Layer growth's deposits (``particle_deposit``, ice held below a particle's mass) are meshed with the ice: on
    ICE particles they add to their mass, on the slab's samples they are ice of their own; the mesh holds both."""
    x, phase, m, mass = porous_layer_on_slab()
    mats = Materials()
    deposit = np.zeros(len(x))
    deposit[phase == ICE] = 0.25 * mass  # a quarter more on every ice particle
    top = (phase == SOLID) & (x[:, 1] == x[phase == SOLID, 1].max())
    deposit[top] = 0.5 * mass[0]  # and half a particle's on every sample of the slab's top
    ice = mesh_frame(Frame(0, 0.0, x, phase, m, deposit=deposit), SurfaceParams(phases=["ice", "solid"]), 0.001,
                     mats, device)["ice"]
    check_closed(ice)
    assert ice.volume == pytest.approx((mass.sum() + deposit.sum()) / mats.ice.density, rel=0.05)
    assert deposit.sum() > 0.25 * mass.sum()  # over a fifth of the ice: without them the volume is off by that
