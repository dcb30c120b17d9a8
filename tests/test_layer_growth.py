"""Layer growth (``freeze/heat_balance`` with ``balance = "surface"``, ``growth = "layer"``; ``glaze_ice.freeze.layer``)
on the flat slab of ``test_surface_balance`` with an exact answer.

A still film of two liquid layers over a slab of SOLID particles: every patch the film covers freezes its own loss,
k·q·A_i·dt, out of the water on it into its deposit, at L_w = L_f + c_liq·(T_w − T_m) per kilogram (water at T_w
to ice at T_m), so the ice (ICE particles + deposits) is the heat-limited k·q·A·t/L_w at every substep, not in
steps of a whole particle; the water on the patch loses that mass, and a spent particle leaves the store. A full
deposit becomes an ICE particle in a hollow of the slab's surface beside its patch, touching the most ice, never
overlapping it. Mass is exact and the heat the surface lost is frozen or still held by its stores.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from glaze_core import SceneBuilderAPI
from glaze_core.errors import ConfigError
from glaze_core.phases import ICE, WATER
from glaze_ice.common import ice_mass

from .test_capture_contract import guarded_substep
from .test_surface_balance import DT, K, L_F, M, Q, R_D, SIDE, T_AIR, film_scene

C_LIQ = 4217.0  # the default liquid's specific heat [J/(kg K)]
L_W = L_F + C_LIQ * (T_AIR - 273.15)  # supercooled water at T_air to ice at T_m [J/kg]


def run_still(sim, steps):
    """Step the still film; per step: the ice (ICE + deposits) [kg], the liquid [kg], the stage's diagnostics."""
    ice, liquid, diags = [], [], []
    for _ in range(steps):
        sim.step()
        st = sim.state
        ph = st.live_particles("particle_phase")
        ice.append(ice_mass(st))
        liquid.append(float(st.live_particles("particle_mass").astype(np.float64)[ph <= WATER].sum()))
        diags.append(sim.stages[0].diagnostics(st))
    return np.array(ice), np.array(liquid), diags


def test_still_film_freezes_layer_by_layer_at_the_heat_limited_rate(device):
    sim = film_scene(device, "surface", growth="layer")
    n = SIDE * SIDE
    first = sim.state.particle_x.numpy()[n:2 * n].copy()  # the film's first layer, on the slab's top
    steps = int(math.ceil(1.3 * M * L_W / (K * Q * (2 * R_D) ** 2) / DT))  # an interior patch's particle, and more
    ice, liquid, diags = run_still(sim, steps)
    t = DT * np.arange(1, steps + 1)
    # mass is exact at every substep: the liquid lost what the ice gained
    assert np.allclose(ice + liquid, 2 * n * M, rtol=1e-6)
    # the surface's heat is frozen (at L_w a kilogram) or held by its stores; none is lost
    frozen = np.array([d["surface_heat_frozen_J"] for d in diags])
    lost = np.array([d["surface_heat_lost_J"] for d in diags])
    held = np.array([d["surface_heat_held_by_surface_J"] for d in diags])
    assert np.allclose(ice * L_W, frozen, rtol=1e-4)
    assert np.allclose(frozen + held, lost, rtol=1e-5)
    # until the first water on a patch is spent, every top patch is wet and freezes its whole loss as it goes: the
    # ice is the heat-limited k·q·A_top·t/L_w, continuously (a whole particle would be 1/36 of the layer a step)
    a_top = diags[0]["surface_heat_given_J"] / (K * Q * DT)  # the wet patches' area [m²] from the first substep
    assert n * (2 * R_D) ** 2 < a_top < 2 * n * (2 * R_D) ** 2  # the top face, and the rim the film's edge touches
    before = np.array([d["layer_spent_particles"] == 0 for d in diags])
    assert before.sum() > 10
    assert np.allclose(ice[before], K * Q * a_top * t[before] / L_W, rtol=1e-4)
    assert np.all(np.diff(ice[before]) > 0.0) and ice[before][-1] > 10 * M  # ten particles of ice, none whole yet
    # by the end the first layer's water is spent, and the deposits became ICE particles in the slab's hollow sites:
    # each touches the slab (four particles below it, over the interior; the rim's wrap its edge), none overlaps
    # another fixed particle, and each has an id of its own
    d = diags[-1]
    assert d["layer_spent_particles"] == n and d["layer_particles_made"] >= n / 2
    st = sim.state
    ph, x = st.live_particles("particle_phase"), st.live_particles("particle_x").astype(np.float64)
    fixed, made = x[ph >= ICE], x[ph == ICE]
    assert len(made) == d["layer_particles_made"]
    dist = np.linalg.norm(made[:, None, :] - fixed[None, :, :], axis=2)
    dist[dist == 0.0] = np.inf
    assert dist.min() > 2 * R_D * (1 - 1e-3)  # touching, not overlapping
    touching = (dist < 1.2 * 2 * R_D).sum(axis=1)
    assert np.all(touching >= 3)
    slab_top = first[0, 1] - 2 * R_D
    over = made[:, 1] > slab_top  # over the top face: in its hollows, √2·r_d above it (to the 128 directions' spacing)
    assert over.sum() >= 9 and np.allclose(made[over, 1], slab_top + math.sqrt(2) * R_D, atol=0.25 * R_D)
    ids = st.live_particles("particle_id")
    assert len(np.unique(ids)) == len(ids)
    # the new particles have patches of their own (they face the film now), recomputed as they came
    patch = st.live_particles("particle_surface_area")
    assert np.all(patch[ph == ICE] > 0.0)


def test_layer_growth_needs_the_surface_balance():
    with pytest.raises((ConfigError, ValueError), match="growth"):
        (SceneBuilderAPI(dt=DT, steps=1, grid=(4, 4, 4), cell_size=0.004, device="cpu")
         .particles(4, R_D)
         .scene("placed", T_air=T_AIR, positions=[(0.008, 0.008, 0.008)], phases=["solid"], hold_air=True)
         .stage("freeze", "heat_balance", preset="physical", balance="particle", growth="layer")
         .build())


def test_layer_growth_rejects_an_h_f_it_would_ignore():
    with pytest.raises((ConfigError, ValueError), match="H_f"):
        (SceneBuilderAPI(dt=DT, steps=1, grid=(4, 4, 4), cell_size=0.004, device="cpu")
         .particles(4, R_D)
         .scene("placed", T_air=T_AIR, positions=[(0.008, 0.008, 0.008)], phases=["solid"], hold_air=True)
         .stage("freeze", "heat_balance", preset="physical", balance="surface", growth="layer", H_f=5.0e4)
         .build())


def test_layer_growth_step_is_capturable(monkeypatch):
    """Layer growth's step (growth, retirement, new particles, compaction, bins, patches) is launches only."""
    sim = film_scene("cpu", "surface", growth="layer")
    sim.step()
    guarded_substep(sim, monkeypatch)


@pytest.mark.parametrize("latent_heat_to, tip, tol", [("surface_flux", "dense", 2e-5), ("air", "dense", 5e-5),
                                                       ("air", "spongy", 5e-5), ("air", "tube", 5e-5)])
@pytest.mark.slow
def test_energy_ledger_closes_with_layer_growth(device, monkeypatch, latent_heat_to, tip, tol):
    """The energy tests' rain on a cylinder (free air, conduction, k = 2000) with layer growth: the ledger closes,
    mass is exact (deposits counted as ice) and ice formed. Measured on the CPU: residual 1–3e-6 with the latent
    heat carried off by the surface flux; 1.7–2.4e-5 with it put into the air (whole-particle growth: 0.8–1.2e-5),
    where every wet patch adds a little heat to its cell's float32 temperature each substep. With the spongy or the
    tube tip the water the new particles hold is in the ledger as their stored heat, and so is the cold a tube tip's
    store keeps waiting."""
    from . import test_energy

    stage = SceneBuilderAPI.stage

    def with_layer_growth(self, slot, impl, **params):
        if slot == "freeze":
            params.update(balance="surface", growth="layer", tip=tip)
        return stage(self, slot, impl, **params)

    monkeypatch.setattr(SceneBuilderAPI, "stage", with_layer_growth)
    rows = test_energy.rain_on_cylinder(device, hold_air=False, freeze="heat_balance", latent_heat_to=latent_heat_to,
                                        time_lapse=2000.0)
    assert rows[-1]["ice_kg"] > 0.0
    for r in rows:
        assert abs(r["energy_residual_rel"]) < tol, r
        assert abs(r["residual_kg"]) <= 1e-6 * max(r["emitted_kg"], 1e-12)


def test_ice_melts_with_its_deposit(device):
    """An ICE particle holding a deposit (ice below a particle's mass, at T_m) in held air at +5 °C melts when it has
    taken up the latent heat of both, (m + deposit)·L_f, through h_a·(T_air − T_m)·4πr_d² (k times), not at its own
    m·L_f, and becomes WATER of mass m + deposit."""
    T_warm, dep = 278.15, 0.5 * M
    sim = (SceneBuilderAPI(dt=DT, steps=1, grid=(4, 4, 4), cell_size=0.004, device=device)
           .particles(4, R_D)
           .scene("placed", T_air=T_warm, positions=[(0.008, 0.008, 0.008)], phases=["ice"],
                  temperatures=[273.15], hold_air=True, time_lapse=K)
           .stage("freeze", "heat_balance", preset="physical", balance="surface", growth="layer")
           .build())
    sim.state.particle_deposit.assign(np.array([dep, 0, 0, 0], dtype=np.float32))
    per_step = K * 5.69 * (T_warm - 273.15) * 4 * math.pi * R_D**2 * DT  # J a substep
    m_ice = float(sim.state.particle_mass.numpy()[0])
    own, both = m_ice * L_F / per_step, (m_ice + dep) * L_F / per_step  # substeps to melt
    assert both - own > 3
    phases = []
    for _ in range(int(both) + 2):
        sim.step()
        phases.append(int(sim.state.particle_phase.numpy()[0]))
    assert phases[int(own) + 1] == ICE  # its own m·L_f is not enough
    assert phases[-1] == WATER and phases.index(WATER) == pytest.approx(both - 1, abs=1.01)
    assert float(sim.state.particle_mass.numpy()[0]) == pytest.approx(m_ice + dep, rel=1e-6)
    assert float(sim.state.particle_deposit.numpy()[0]) == 0.0


def solid_slab_with_deposit(device, T_air, dep, spare=2, steps=1, preview=None):
    """A 3 × 3 × 2 slab of SOLID particles in held air at ``T_air`` [K] with layer growth, a store of ``spare``
    slots more; the middle particle of the top layer (slot 4) holds a deposit of ``dep`` [kg]. ``preview``: a
    folder for an ``ice_preview`` observer drawing every step."""
    s = 2 * R_D
    top = [(0.006 + i * s, 0.008, 0.006 + j * s) for i in range(3) for j in range(3)]
    pos = top + [(x, y - s, z) for x, y, z in top]
    b = (SceneBuilderAPI(dt=DT, steps=steps, grid=(4, 4, 4), cell_size=0.004, device=device)
         .particles(len(pos) + spare, R_D)
         .scene("placed", T_air=T_air, positions=pos, phases=["solid"] * len(pos), hold_air=True, time_lapse=K)
         .stage("freeze", "heat_balance", preset="physical", balance="surface", growth="layer",
                skin_conduction=False))  # each patch keeps its own store: the exact answers below
    if preview is not None:
        b = b.observer("ice_preview", every=1, directory=str(preview), prefix="slab", montage=0)
    sim = b.build()
    deposit = np.zeros(len(pos) + spare, dtype=np.float32)
    deposit[4] = dep
    sim.state.particle_deposit.assign(deposit)
    return sim, pos


def test_solid_deposit_melts_in_warm_air_and_refreezes_in_cold(device):
    """A deposit on the branch (a SOLID particle's) in held air at +5 °C takes up the heat its patch gains,
    k·(h_a·(T_air − T_m) − L_e·h_v·Δρ_v) over the patch it covers each substep (the surface balance's loss, negative),
    and melts when it holds deposit·L_f: it becomes a WATER particle of its mass in a hollow beside its patch, and
    stays water although lighter than a spent particle (the surface gains heat: nothing freezes it). Heat it stored
    and did not use flows back to colder air at the rate the surface loses heat there, and the deposit stays ice."""
    dep = 0.03 * M  # below SPENT: the melt water must not be retired into a deposit again
    sim, pos = solid_slab_with_deposit(device, 278.15, dep)
    sim.step()
    patch = float(sim.state.particle_surface_area.numpy()[4])
    assert 0.5 * (2 * R_D) ** 2 < patch < 2.0 * (2 * R_D) ** 2  # the top face's share
    per_step = K * (5.69 * 5.0 - (Q - 5.69 * 5.0)) * patch * DT  # J a substep into the deposit: convection less
    # evaporation (Q: the loss at -5 °C, convection 5.69 × 5 K plus evaporation)
    melt = dep * L_F / per_step  # substeps to melt
    assert melt > 5
    n = len(pos)
    counts = [int(sim.state.particle_count.numpy()[0])]
    for _ in range(int(melt) + 3):
        sim.step()
        counts.append(int(sim.state.particle_count.numpy()[0]))
    first = counts.index(n + 1)  # the substep (counting the first) whose settle made the water
    assert first == pytest.approx(melt, abs=1.01)
    st = sim.state
    ph, m = st.live_particles("particle_phase"), st.live_particles("particle_mass")
    assert ph[n] == WATER and m[n] == pytest.approx(dep, rel=1e-6)
    assert float(st.particle_deposit.numpy()[4]) == 0.0 and float(st.particle_cooling.numpy()[4]) == 0.0
    assert st.live_particles("particle_x")[n][1] > pos[4][1]  # above the slab's top layer
    d = sim.stages[0].diagnostics(st)
    assert d["layer_deposits_melted"] == 1 and d["melt_events"] == 1 and d["layer_spent_particles"] == 0
    assert d["latent_absorbed_J"] == pytest.approx(dep * L_F, rel=1e-6)
    # the heat came from the held air: what the deposit took up is its latent heat plus the water's warmth
    water_heat = dep * C_LIQ * (float(st.live_particles("particle_T")[n]) - 273.15)
    assert -d["heat_to_held_cells_J"] == pytest.approx(dep * L_F + water_heat, rel=1e-4)

    # half-way to melting, colder air takes the stored heat back at the same rate; the deposit stays
    sim, pos = solid_slab_with_deposit(device, 278.15, dep)
    warm = int(melt / 2)
    for _ in range(warm):
        sim.step()
    area = 4 * math.pi * R_D**2
    stored = float(sim.state.particle_cooling.numpy()[4]) * area
    assert stored == pytest.approx(warm * per_step, rel=1e-4)
    sim.state.cell_T.fill_(268.15)  # held cells: the run keeps this temperature
    back = K * Q * patch * DT  # J a substep: the surface's loss at -5 °C
    for _ in range(int(stored / back) + 2):
        sim.step()
    assert float(sim.state.particle_cooling.numpy()[4]) == 0.0
    assert float(sim.state.particle_deposit.numpy()[4]) == pytest.approx(dep, rel=1e-6)
    assert int(sim.state.particle_count.numpy()[0]) == len(pos)
    assert sim.stages[0].diagnostics(sim.state)["heat_to_held_cells_J"] == pytest.approx(0.0, abs=1e-6 * dep * L_F)

    # the cold the patch's skin stored (a dry patch's store, k times the skin's cold) is spent first, at k times
    # the gain: the deposit melts that much later
    sim, pos = solid_slab_with_deposit(device, 278.15, dep)
    skin = np.zeros(len(pos) + 2, dtype=np.float32)
    skin[4] = 10.0 * K * per_step
    sim.state.particle_surface_heat.assign(skin)
    counts = []
    for _ in range(int(melt) + 14):
        sim.step()
        counts.append(int(sim.state.particle_count.numpy()[0]))
    assert counts.index(len(pos) + 1) + 1 == pytest.approx(melt + 10, abs=1.01)
    assert float(sim.state.particle_surface_heat.numpy()[4]) == 0.0


def test_full_store_stops_layer_growth_with_a_clear_error(device):
    """A full deposit with no free slot for its ICE particle stops the run at the next check, naming the capacity;
    the deposit stays counted as ice."""
    from glaze_core.errors import SimulationError

    sim, pos = solid_slab_with_deposit(device, T_AIR, M, spare=0, steps=3)
    with pytest.raises(SimulationError, match="capacity"):
        sim.run(progress=False)
    assert int(sim.state.particle_count.numpy()[0]) == len(pos)
    assert ice_mass(sim.state) == pytest.approx(M, rel=1e-6)


def test_previews_show_a_deposit_below_a_particles_mass(tmp_path):
    """The phase previews draw a branch particle's deposit as an ice dot of the deposit's mass (area ∝ mass^(2/3))
    over the branch, so a coat thinner than a particle shows; a branch particle without one has no dot; an ICE
    particle's marker holds its deposit's mass with its own."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim, pos = solid_slab_with_deposit("cpu", T_AIR, 0.5 * M, steps=1, preview=tmp_path)
    sim.run(progress=False)
    preview = sim.observers[0]
    snap = preview.frames[-1][1]
    assert snap["held"][4] == pytest.approx(0.5, rel=1e-3) and np.count_nonzero(snap["held"]) == 1
    fig, ax = plt.subplots()
    preview._draw(ax, snap, "slab")
    coat = [c for c in ax.collections if c.get_label() == "ice on the branch (deposit)"]
    assert len(coat) == 1
    assert np.allclose(coat[0].get_offsets(), [[pos[4][0], pos[4][1]]])
    assert coat[0].get_sizes() == pytest.approx([preview.params.point_size * 0.5 ** (2 / 3)], rel=1e-3)
    plt.close(fig)
    # an ICE particle holding half its own mass again as deposit: its marker holds both
    fig, ax = plt.subplots()
    preview._draw(ax, {"x": np.zeros((1, 2)), "phase": np.array([ICE]), "T": None, "held": np.array([0.5]),
                       "grown": np.array([1.5])}, "ice")
    ice = [c for c in ax.collections if c.get_label() == "ice"]
    assert ice[0].get_sizes() == pytest.approx([preview.params.point_size * 1.5 ** (2 / 3)], rel=1e-6)
    plt.close(fig)
    assert (tmp_path / "slab_000001.png").stat().st_size > 5000


def hanging_drop(device, tip, T_drop=T_AIR, at=13, offset=(0.0, -1.0, 0.0), drop_mass=1.2, extra=None, later=None):
    """The 3 × 3 × 2 SOLID slab of ``solid_slab_with_deposit`` in held air at T_AIR with layer growth and the given
    ``tip``, and one liquid particle (slot 18) of ``drop_mass`` × M at ``T_drop`` [K] touching slab particle ``at``
    (default: the middle of the bottom layer) from the direction ``offset`` (unit; default: hanging straight below
    it); with ``extra`` (unit), one more SOLID particle (slot 19) touching ``at`` from that direction; with ``later``
    (× M), one more liquid particle at T_drop in the last slot, far from the slab (a drop still to come)."""
    s = 2 * R_D
    top = [(0.006 + i * s, 0.008, 0.006 + j * s) for i in range(3) for j in range(3)]
    pos = top + [(x, y - s, z) for x, y, z in top]
    x, y, z = pos[at]
    pos.append((x + s * offset[0], y + s * offset[1], z + s * offset[2]))
    if extra is not None:
        pos.append((x + s * extra[0], y + s * extra[1], z + s * extra[2]))
    if later is not None:
        pos.append((0.013, 0.002, 0.013))  # 8 mm from the slab
    sim = (SceneBuilderAPI(dt=DT, steps=1, grid=(4, 4, 4), cell_size=0.004, device=device)
           .particles(len(pos) + 2, R_D)
           .scene("placed", T_air=T_AIR, positions=pos,
                  phases=["solid"] * 18 + ["supercooled"] + ["solid"] * (extra is not None)
                  + ["supercooled"] * (later is not None), hold_air=True, time_lapse=K)
           .stage("freeze", "heat_balance", preset="physical", balance="surface", growth="layer", tip=tip,
                  skin_conduction=False)
           .build())
    mass = sim.state.particle_mass.numpy()
    mass[18] = drop_mass * M
    if later is not None:
        mass[len(pos) - 1] = later * M
    sim.state.particle_mass.assign(mass)
    T = sim.state.particle_T.numpy()
    T[18] = T_drop
    sim.state.particle_T.assign(T)
    return sim, pos


def steps_to_new_particle(sim, n, most):
    """Substeps (counting the first) until the store holds more than ``n`` particles; None within ``most``."""
    for k in range(1, most + 1):
        sim.step()
        if int(sim.state.particle_count.numpy()[0]) > n:
            return k
    return None


def test_a_spongy_tip_lengthens_by_the_ice_of_the_dendrites_and_holds_the_drop(device):
    """A supercooled drop hanging from the ice (tip = "spongy", Maeno et al. 1994): the patch freezes its loss
    k·q·A·dt out of the drop at L_w a kilogram, and once that deposit is the ice of dendrites grown through water
    at T_w, φ·M with φ = c_liq·(T_m − T_w)/L_f, the tip lengthens by a particle of mass M below the patch that
    holds the rest of M from the drop as water: its stored heat is that water's (M − deposit)·L_w (enthalpy
    exact), and it freezes at the convective rate k·h_a·(T_m − T_air)·4πr_d² (partly melted ice's rule). A dense tip
    (tip = "dense") needs a whole M of deposit, 1/φ times as long; water beside the ice, or at T_m, makes no
    sponge."""
    phi = C_LIQ * (273.15 - T_AIR) / L_F
    sim, pos = hanging_drop(device, "spongy")
    sim.step()
    patch = float(sim.state.particle_surface_area.numpy()[13])
    assert 0.5 * (2 * R_D) ** 2 < patch < 2.0 * (2 * R_D) ** 2  # the bottom face's share
    per_step = K * Q * patch * DT / L_W  # kg of deposit a substep
    first = steps_to_new_particle(sim, 19, 200)
    assert first is not None and first + 1 == pytest.approx(phi * M / per_step, abs=1.01)
    st = sim.state
    ph, m, x = st.live_particles("particle_phase"), st.live_particles("particle_mass"), st.live_particles("particle_x")
    dep = (first + 1) * per_step  # the deposit that made it
    assert ph[19] == ICE and m[19] == pytest.approx(M, rel=1e-6) and x[19][1] < pos[13][1]
    assert float(st.particle_deposit.numpy()[13]) == 0.0
    assert m[18] == pytest.approx(1.2 * M - M, rel=1e-4)  # the drop gave the deposit and the held water
    area = 4 * math.pi * R_D**2
    held = float(st.particle_cooling.numpy()[19]) * area
    assert held == pytest.approx((M - dep) * L_W, rel=1e-3)
    d = sim.stages[0].diagnostics(st)
    assert d["layer_spongy_tips"] == 1 and d["layer_particles_made"] == 1
    assert d["water_held_in_ice_kg"] == pytest.approx(held / L_F, rel=1e-6)
    assert ice_mass(st) + float(m[ph <= WATER].sum()) == pytest.approx(1.2 * M, rel=1e-5)  # mass is exact
    sim.step()
    back = K * 5.69 * (273.15 - T_AIR) * area * DT  # J a substep: the held water freezes
    assert float(st.particle_cooling.numpy()[19]) * area == pytest.approx(held - back, rel=1e-4)

    dense, _ = hanging_drop(device, "dense")
    assert steps_to_new_particle(dense, 19, int(1.5 * first) + 2) is None
    beside, _ = hanging_drop(device, "spongy", at=10, offset=(-1.0, 0.0, 0.0))  # on the slab's -x side
    assert steps_to_new_particle(beside, 19, int(1.5 * first) + 2) is None
    assert float(beside.state.particle_deposit.numpy()[10]) > 1.2 * phi * M  # it froze, but no sponge
    at_melting, _ = hanging_drop(device, "spongy", T_drop=273.15)
    assert steps_to_new_particle(at_melting, 19, int(1.5 * first) + 2) is None
    assert float(at_melting.state.particle_deposit.numpy()[13]) > 1.2 * phi * M


def test_only_a_tip_holds_a_pendant_drop(device):
    """A drop hanging 40° off straight below the slab's bottom corner makes a sponge there (the corner is a tip).
    With another fixed particle hanging 40° below the corner on the other side (the ice goes on down, as along an
    icicle's side) the corner is no tip and the drop, beside that particle, hangs from neither: no sponge in 1.5
    times as long, though the corner still freezes the water on it into its deposit."""
    phi = C_LIQ * (273.15 - T_AIR) / L_F
    down = (-0.45, -0.77, -0.45) / np.linalg.norm((0.45, 0.77, 0.45))  # 39.4° off straight below, outward
    lone, _ = hanging_drop(device, "spongy", at=9, offset=down)
    first = steps_to_new_particle(lone, 19, 200)
    assert first is not None and lone.state.live_particles("particle_phase")[19] == ICE
    side, _ = hanging_drop(device, "spongy", at=9, offset=down, extra=down * np.array([-1.0, 1.0, -1.0]))
    assert steps_to_new_particle(side, 20, int(1.5 * first) + 2) is None
    assert float(side.state.particle_deposit.numpy()[9]) > 1.2 * phi * M  # it froze, but no sponge


def test_a_spongy_tip_gathers_drops_lighter_than_a_particle(device):
    """Water reaches a tip drained by the patches it crossed, in drops lighter than a particle. A tip takes such a
    drop into the pendant drop it holds (``particle_pendant_mass``, ``particle_pendant_heat``: m·L_w), so a drop that
    only passes by still feeds it; the tip freezes its dendrites' ice out of that water, and when the next drop
    comes the two make the spongy particle of mass M (held water first), 2r_d straight below the tip, where the
    drop hangs plumb (a dense particle would fill a hollow beside it). Mass is exact with the held drop counted
    as liquid, and the sponge holds the water's heat, (M − φ·M)·L_w. (The old rule needed drops of M − deposit
    hanging from the tip at once: one that had passed on left it nothing.) A drop at a patch from which ice hangs on
    down is film on its way to the tip: not held. A liquid particle holding such water (a tip that melted) takes it
    back, its temperature from the enthalpy."""
    from glaze_ice.common import liquid_mass

    phi = C_LIQ * (273.15 - T_AIR) / L_F
    area = 4 * math.pi * R_D**2
    sim, pos = hanging_drop(device, "spongy", drop_mass=0.5, later=0.6)
    total = 1.1 * M
    sim.step()
    st = sim.state
    held = st.particle_pendant_mass.numpy()
    assert held[13] == pytest.approx(0.5 * M - float(st.particle_deposit.numpy()[13]), rel=1e-4)
    assert int(st.particle_count.numpy()[0]) == 19  # the drop left the store for the tip's pendant drop
    assert sim.stages[0].diagnostics(st)["layer_drops_held_at_tips"] == 1
    assert ice_mass(st) + liquid_mass(st) == pytest.approx(total, rel=1e-5)
    per_step = K * Q * float(st.particle_surface_area.numpy()[13]) * DT / L_W  # kg of deposit a substep
    for _ in range(int(math.ceil(phi * M / per_step)) + 3):  # the held water is all the tip has: it freezes the
        sim.step()  # dendrites' ice out of it and no more
    dep = float(st.particle_deposit.numpy()[13])
    assert dep == pytest.approx(phi * M, rel=1e-3)
    assert float(st.particle_pendant_heat.numpy()[13]) == pytest.approx((0.5 * M - dep) * L_W, rel=1e-3)
    assert int(st.particle_count.numpy()[0]) == 19
    x = st.particle_x.numpy()  # the next drop comes to where the first one hung
    x[18] = (pos[13][0], pos[13][1] - 2 * R_D, pos[13][2])
    st.particle_x.assign(x)
    sim.step()
    ph, m = st.live_particles("particle_phase"), st.live_particles("particle_mass")
    assert int(st.particle_count.numpy()[0]) == 20 and ph[19] == ICE and m[19] == pytest.approx(M, rel=1e-5)
    below = st.live_particles("particle_x")[19] - np.array(pos[13])  # down into the drop, not into a hollow beside
    assert below == pytest.approx([0.0, -2 * R_D, 0.0], abs=1e-7)
    assert float(st.particle_pendant_mass.numpy()[13]) == 0.0 and float(st.particle_deposit.numpy()[13]) == 0.0
    assert m[18] == pytest.approx(total - M, rel=1e-3)  # the second drop gave the rest
    assert float(st.particle_cooling.numpy()[19]) * area == pytest.approx((M - dep) * L_W, rel=1e-3)
    assert ice_mass(st) + liquid_mass(st) == pytest.approx(total, rel=1e-5)

    side, _ = hanging_drop(device, "spongy", drop_mass=0.5, extra=(1.0, -1.0, 0.0) / np.sqrt(2.0))
    side.step()  # ice hangs on below the patch, 45° off: the drop is film, not held
    assert float(side.state.particle_pendant_mass.numpy().sum()) == 0.0

    melted, pos = hanging_drop(device, "spongy", later=1.0)
    st = melted.state
    far = len(pos) - 1
    held_m, held_H = np.zeros(st.capacity, np.float32), np.zeros(st.capacity, np.float32)
    held_m[far], held_H[far] = 0.3 * M, 0.3 * M * L_F  # water at T_m
    st.particle_pendant_mass.assign(held_m)
    st.particle_pendant_heat.assign(held_H)
    melted.step()
    i = int(np.argmin(np.abs(st.live_particles("particle_mass") - 1.3 * M)))
    assert st.live_particles("particle_mass")[i] == pytest.approx(1.3 * M, rel=1e-6)
    assert st.live_particles("particle_T")[i] == pytest.approx((T_AIR - 273.15) / 1.3 + 273.15, abs=1e-3)
    assert float(st.particle_pendant_mass.numpy().sum()) == 0.0


def test_a_spongy_particle_beside_a_taken_plumb_site_goes_to_the_lowest_free_one(device):
    """Where another fixed particle sits closer than 2r_d to the site straight below the tip (0.98·2r_d from it,
    1.66·2r_d from the tip: beyond the contact distance, so the patch is still a tip), the spongy particle goes
    to the lowest free site within 45° of straight below (here the lowest of the sampled directions, which leans
    away from the blocker; the hollow site a dense particle would take is higher), overlapping no fixed
    particle."""
    sim, pos = hanging_drop(device, "spongy", extra=(0.9, -1.4, 0.0), drop_mass=3.0)  # more than the patches drain
    assert steps_to_new_particle(sim, 20, 200) is not None
    st = sim.state
    assert sim.stages[0].diagnostics(st)["layer_spongy_tips"] == 1
    x, ph = st.live_particles("particle_x"), st.live_particles("particle_phase")
    new = x[20]
    assert ph[20] == ICE
    d = new - np.array(pos[13])
    assert -d[1] >= 0.7071 * np.linalg.norm(d) - 1e-6 and np.linalg.norm(d) == pytest.approx(2 * R_D, rel=1e-4)
    assert math.hypot(d[0], d[2]) > 1e-4  # not the plumb site, which is taken
    from glaze_ice.freeze.surface import sample_directions
    lowest = float(np.max(-sample_directions("cpu").numpy()[:, 1]))  # free here: it leans away from the blocker
    assert -d[1] / np.linalg.norm(d) == pytest.approx(lowest, abs=1e-4)  # a hollow site beside the tip is higher
    fixed = x[:20][ph[:20] >= ICE]
    assert np.min(np.linalg.norm(fixed - new, axis=1)) >= 2 * R_D * (1 - 1e-3)


def test_a_cold_spongy_tip_freezes_only_the_dendrites_out_of_a_drop(device):
    """A tip whose dry skin stored far more cold than a particle's latent heat (the patch's store) freezes no more
    than the dendrites' ice, φ·M, out of a drop that reaches it, and holds the rest of M as water; the rest of the
    store waits for the next drop. A dense tip freezes the drop solid with the same store."""
    phi = C_LIQ * (273.15 - T_AIR) / L_F
    stored = 3.0 * M * L_W  # three particles' latent heat
    area = 4 * math.pi * R_D**2
    for tip in ("spongy", "dense"):
        sim, _ = hanging_drop(device, tip)
        store = np.zeros(21, dtype=np.float32)
        store[13] = stored
        sim.state.particle_surface_heat.assign(store)
        sim.step()
        st = sim.state
        ph, m = st.live_particles("particle_phase"), st.live_particles("particle_mass")
        if tip == "spongy":
            assert int(st.particle_count.numpy()[0]) == 20 and ph[19] == ICE
            held = float(st.particle_cooling.numpy()[19]) * area
            assert m[19] == pytest.approx(M, rel=1e-5) and m[18] == pytest.approx(0.2 * M, rel=1e-3)
            assert held == pytest.approx((1.0 - phi) * M * L_W, rel=1e-3)
            twin, _ = hanging_drop(device, tip)  # no store: no particle yet after a substep, the patch as it was
            twin.step()
            e = K * Q * float(twin.state.particle_surface_area.numpy()[13]) * DT  # the substep's loss
            assert float(st.particle_surface_heat.numpy()[13]) == pytest.approx(stored + e - phi * M * L_W, rel=1e-5)
        else:  # all 1.2·M of the drop froze into the deposit at once (the spent drop left the store): a particle
            # of ice in its slot, holding no water, and 0.2·M left over in the deposit
            assert int(st.particle_count.numpy()[0]) == 19 and ph[18] == ICE and m[18] == pytest.approx(M, rel=1e-5)
            assert float(st.particle_cooling.numpy()[18]) == 0.0
            assert float(st.particle_deposit.numpy()[13]) == pytest.approx(0.2 * M, rel=1e-3)


def test_a_tube_tip_lengthens_at_makkonens_rate_whatever_the_waters_temperature(device):
    """tip = "tube" (Makkonen 1988: the tip grows as a hollow tube of ice, wall δ and width W, round the pendant
    drop, out of the drop's loss): the patch freezes its loss k·q·A·dt out of the hanging drop, and once the deposit
    is the wall of 2r_d of tube that its part A of the drop's surface π·W²/2 grows, 4·ρ_i·δ·r_d·A/W, the tip
    lengthens by a particle of mass M below it holding the rest of M as water. So the tip lengthens at
    k·q·W/(2·ρ_i·L_f·δ), the patch's area gone, the same for a drop at T_m (not supercooled: a spongy tip makes no
    sponge from it) as for one at T_air, whose cold freezes a little more a joule. The tube grows from the drop's own
    loss: a tip whose skin stored three particles' latent heat makes its particle at the same substep, and the store
    waits, less none of it (to 1e-5). Mass is exact; a wall as thick as half the width is a config error naming it."""
    from glaze_ice.freeze import HeatBalanceParams

    rho_i, wall, width = 917.0, 1.0e-4, 5.0e-3
    steps = {}
    stored = 3.0 * M * L_F  # three particles' latent heat in the tip's store [J]
    for T_drop, L_w, cold in ((273.15, L_F, 0.0), (T_AIR, L_W, 0.0), (273.15, L_F, stored)):
        sim, pos = hanging_drop(device, "tube", T_drop=T_drop)
        store = np.zeros(21, dtype=np.float32)
        store[13] = cold
        sim.state.particle_surface_heat.assign(store)
        sim.step()
        patch = float(sim.state.particle_surface_area.numpy()[13])
        tube = 4.0 * rho_i * wall * R_D * patch / width  # the tube's ice before the next particle [kg]
        assert 0.02 * M < tube < 0.5 * M
        per_step = K * Q * patch * DT / L_w  # kg of deposit a substep
        first = steps_to_new_particle(sim, 19, 400)
        assert first is not None and first + 1 == pytest.approx(tube / per_step, abs=1.01)
        st = sim.state
        ph, m, x = st.live_particles("particle_phase"), st.live_particles("particle_mass"), st.live_particles("particle_x")
        assert ph[19] == ICE and m[19] == pytest.approx(M, rel=1e-6)
        assert x[19] == pytest.approx(np.asarray(pos[13]) - np.array([0.0, 2 * R_D, 0.0]), abs=1e-7)  # plumb below
        held = float(st.particle_cooling.numpy()[19]) * 4 * math.pi * R_D**2
        assert held == pytest.approx((M - tube) * L_w, rel=1e-3)  # the deposit froze no more than the tube's ice
        assert ice_mass(st) + float(m[ph <= WATER].sum()) == pytest.approx(1.2 * M, rel=1e-5)
        if cold:
            assert first + 1 == steps[273.15]  # the stored cold did not hasten the tube
            kept = float(st.particle_surface_heat.numpy()[13])
            assert kept == pytest.approx(stored + (first + 1) * per_step * L_w - tube * L_w, rel=1e-5)
        else:
            steps[T_drop] = first + 1
    rate = 2 * R_D / (steps[273.15] * DT)  # m/s of length, from the drop at T_m
    assert rate == pytest.approx(K * Q * width / (2.0 * rho_i * L_F * wall), rel=1.5 / steps[273.15])
    assert steps[T_AIR] <= steps[273.15]  # supercooled water freezes a little more a joule
    with pytest.raises(ValueError, match="tube_wall"):
        HeatBalanceParams(balance="surface", growth="layer", tip="tube", tube_wall=2.5e-3, tube_width=5e-3)


@pytest.mark.parametrize("tip", ["spongy", "tube"])
def test_a_spongy_tip_step_is_capturable(monkeypatch, tip):
    """The spongy and the tube tip's step (the pendant drop, the new particle holding its water) is launches only."""
    sim, _ = hanging_drop("cpu", tip)
    sim.step()
    guarded_substep(sim, monkeypatch)


def test_a_spongy_tip_needs_layer_growth():
    """tip = "spongy" is a way of layer growth; without it the config error names both. Without convective_melting
    (the rule its held water freezes by) it is a config error too."""
    from glaze_ice.freeze import HeatBalanceParams

    with pytest.raises(ValueError, match="tip.*growth"):
        HeatBalanceParams(balance="surface", tip="spongy")
    with pytest.raises(ValueError, match="convective_melting"):  # its held water would never freeze
        HeatBalanceParams(balance="surface", growth="layer", tip="spongy", convective_melting=False)
