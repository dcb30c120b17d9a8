"""Layer growth: the surface balance's ice forms where the surface loses its heat, in amounts below one particle
(``freeze/heat_balance`` with ``balance = "surface"`` and ``growth = "layer"``).

Why: with whole-particle freezing (``growth = "whole"``) the heat a patch loses goes to the liquid covering it, which
carries it on and freezes where it has collected its own m·L_f. On a wet surface that the film crosses quickly (an
icicle's side) the ice then forms downstream of where the heat was lost (at the icicle's tip), so the side does
not thicken; and within a run a deposit thinner than a particle (0.5 mm over a 40-minute storm on the wet-growth
cylinder) cannot form at all. In wet growth the film freezes where the heat leaves it (Makkonen 2000, Phil.
Trans. R. Soc. A 358:2913; an icicle's radial growth, Makkonen 1988, J. Glaciol. 34:64): layer growth does that.

Each substep (``LayerGrowth.grow`` before the freeze kernel, ``LayerGrowth.settle`` after the phase commit), for every fixed particle i (ICE, SOLID) with a patch A_i
(``freeze.surface``):

- **wet** (a liquid particle j within the contact distance; the nearest with mass): the patch's loss
  e = q·A_i·dt plus its store S_i freezes dm = (e + S_i)/L_j of j's water onto the patch, L_j =
  L_f + c_liq·(T_j − T_m) the heat that turns water at T_j into ice at T_m (Kirchhoff: the enthalpy is conserved
  exactly). dm is taken from ``particle_mass[j]`` (atomically; what j cannot give stays in S_i) and added to
  ``particle_deposit[i]`` [kg], the ice the patch holds that is not yet a particle. The heat dm·L_j is released
  where whole-particle freezing puts it (``latent_heat_to``: j's cell, or carried off by the surface flux).
- **dry**: its loss goes to its store, up to the skin's cap, as with whole-particle growth.
- a liquid particle on the surface (within the contact distance) left with less than ``SPENT`` of a full
  particle's mass m_0 is **spent**: its rest joins the deposit of its nearest fixed particle (paid from that patch's store, which may go below zero: a debt its next
  loss repays) and the particle is removed (mass 0; ``particles_removed`` counts it).
- a deposit that reaches m_0 becomes an **ICE particle** of mass m_0 at T_m at its patch's hollow site
  (:func:`hollow_site`): of the points x_i + ρ·u (ρ = 2r_d; u the ``SAMPLES`` directions on the cap's side)
  inside the grid's box and no closer than ρ to any other fixed particle, the one touching the most fixed
  particles, so a layer fills in compactly (on a flat square lattice: the hollow between four particles) instead of
  standing on its patches as bumps, which would roughen the deposit and its surface. Two new particles whose sites
  could overlap (patches within 3ρ) do not come in the same substep: the lower slot goes first. The new particles'
  patches and their neighbours' are recomputed. A full deposit that finds the particle store full stays where it is
  and the stage's ``check`` stops the run, naming the capacity.
- **melting**: an ICE particle melts with its deposit, at (m + deposit)·L_f (the freeze kernel's convective rule). A
  SOLID particle's deposit (ice on the branch) takes up the heat its patch gains, −q·A_i·dt with the q above
  (k times; ``convective_melting``; where the surface loses heat the stored heat flows back), and once it holds
  deposit·L_f becomes a WATER particle of the deposit's mass at its hollow site; first the gain empties the patch's
  store (the cold a dry skin kept: it warms to T_m before the ice on it melts; the store holds k times the skin's
  cold, ``freeze.surface``, so it empties at k times the gain, in the time-lapsed storm's time). A spent liquid
  particle in a cell
  where the surface gains heat (q ≤ 0) is not retired: melt water in warm air stays water. One sign decides both,
  so a deposit never melts where its melt water would be frozen back.
- **a spongy tip** (``tip = "spongy"``; Maeno et al. 1994, J. Glaciol. 40:319: an icicle lengthens by dendrites
  growing into the supercooled pendant drop at its tip, which is a hollow tube holding water, Makkonen 1988): where
  supercooled water hangs from a tip (:func:`pendant_water`, at T_w: a patch from which no other ice hangs), its
  deposit becomes an ICE particle of mass m_0 once it holds the dendrites' ice, φ·m_0 with φ = c_liq·(T_m − T_w)/L_f (the part of water supercooled by
  T_m − T_w that freezes as it nucleates, warming the rest to T_m; the patch freezes no more than that out of a
  drop, the rest of its loss and store waiting as a dry patch's), the rest of m_0 taken from the drop and held
  as water: its latent heat is the new particle's ``particle_cooling``, given up as partly melted ice refreezes
  (the freeze kernel's convective rule). The tip then lengthens 1/φ times as fast as a dense one. The new particle
  goes 2r_d straight below the tip, where the drop hangs plumb (:func:`hanging_site`; the lowest free site within
  45° of it if that one is taken), not into a hollow beside it. Water reaches a tip drained by the patches it
  crossed, in drops lighter than a particle: the tip takes such a drop into the **pendant drop it holds** below a
  particle's mass (``particle_pendant_mass`` [kg], ``particle_pendant_heat`` [J]: m·L_w; liquid in the mass
  ledger, heat in the energy ledger; :func:`hold_pendant`), so that water running past still feeds it; it freezes
  its dendrites' ice out of that water too, and the held water goes into the sponge first.
- **a tube tip** (``tip = "tube"``; Makkonen 1988, J. Glaciol. 34:64: an icicle elongates as a hollow tube of ice
  growing into the pendant drop, with the drop's water trapped inside; the tube's wall is about δ = 0.1 mm thick
  and W = 5 mm wide, the drop's width, the parameters ``tube_wall`` and ``tube_width``): as the spongy tip, but its
  ice before the next particle is the wall of 2r_d of that tube, ρ_i·π·W·δ·2r_d, grown from the loss of the
  drop's surface π·W²/2 (a hemisphere), in the share A_i/(π·W²/2) of it that the patch stands for:
  4·ρ_i·δ·r_d·A_i/W (:func:`glaze_ice.freeze.laws.tube_ice`; at most m_0). The tip then lengthens at q·W/(2·ρ_i·L_f·δ), whatever the
  patch's area and the particles' size, and whatever the water's temperature (water at T_m makes a tube too: the
  drop's loss freezes the wall), so colder air or more wind, a larger q, lengthens it faster; beside a side that
  thickens at the heat-limited 2q/(ρ_i·L_f), the tip's length grows W/(4δ) = 12.5 times as fast as the diameter.
  The tube grows from the drop's own loss, the patch's q·A_i·dt of the substep: the cold its skin stored (its own
  while it waited for water, or its neighbours' by ``skin_conduction``) is ice below T_m, on which water freezes
  dense, not a tube into the drop, so it waits, and the particle spends it on the film once it is a tip no more
  (with it, the branch's and the chain's stored cold ran the first tips down at up to 3 times the tube's rate).

The growth and the tip are laws (:mod:`glaze_ice.freeze.laws`: ``growth``'s ``freeze``, ``tip``'s ``ice``,
``takes``, ``waits``), fused into ``layer_growth``, ``hold_pendant`` and ``mark_ready`` by :func:`make_layer_kernels`
at assembly; the kernels take the stage's :class:`~glaze_ice.freeze.kernels.FreezeConstants` and this module's
:class:`LayerConstants`.

Ice = ICE particles + deposits (``common.ice_mass``): the mass ledger is exact, and the ice surfaces mesh the
deposits too (``glaze_surface.meshing``), and so do the phase previews (``observers.IcePreview``). Limits: the
point exports do not show them; a partly drained liquid particle still fills a particle's volume in
the FLIP grid; a SOLID particle's deposit takes up the air's heat only, not the branch's (a warm branch does not melt
it from below); a full or melted deposit with no site (a patch hemmed in, or facing the box's wall) stays where it
is.
"""

from __future__ import annotations

import math

import warp as wp

from glaze_core.gridfuncs import cell_in
from glaze_core.neighbours import CUBE, first_neighbour, nearest_fixed_index, next_neighbour
from glaze_core.particles import NewSlots, ParticleCompactor, remove_particle
from glaze_core.phases import ICE, WATER

from .kernels import FreezeConstants
from .physics import (T_MELT, is_fixed, is_liquid, is_solid, latent_enthalpy, particle_mass, surface_heat_flux,
                      water_temperature)
from .surface import (SAMPLES, exposed_cap, first_in_block, mark_overlapping, next_in_block, sample_directions,
                      store_dry_loss)

SPENT = 0.05
"""A liquid particle with less than this fraction of a full particle's mass is spent [1]."""

FULL = 1.0e-4
"""A deposit within this fraction of a full particle's mass is full [1] (the float32 sum of one particle's mass)."""

TOUCH = 1.2
"""A new particle's site touches the fixed particles closer than this × 2r_d [1]."""

PENDANT = 0.7071067811865476
"""Water hangs from a patch (a pendant drop, ``tip = "spongy"``) when it lies within 45° of straight below the patch's
particle: d·(−ŷ) ≥ this × |d| (glaze's y axis is up, the scenes' gravity −y) [1]."""

LATTICE_REACH = 1.25
"""``lattice_site``: a new particle's lattice site lies within this × 2r_d of its patch's particle [1]."""

SQRT2 = 1.4142135623730951
"""√2: the cube edge of the close-packed (face-centred cubic) lattice of spacing ρ is √2·ρ [1]."""

READY_FULL = wp.constant(1)
"""``mark_ready``: the patch's deposit holds a full particle's mass and becomes an ICE particle."""

READY_MELTED = wp.constant(2)
"""``mark_ready``: a SOLID particle's deposit has taken up its latent heat and becomes a WATER particle."""

READY_TIP = wp.constant(3)
"""``mark_ready``: a tip's deposit holds the tip's ice and becomes a tip particle holding the drop's water."""


@wp.struct
class LayerConstants:
    """Layer growth's constants for a run (set once in ``LayerGrowth``): ``m0`` a full particle's mass [kg];
    ``spent_mass`` = SPENT·m0 [kg]; ``tip_c`` the tip law's constants; ``capacity`` the particle store's slots;
    ``reach``, ``reach_touch``, ``reach_turn`` the cell blocks of a patch's occluders (2ρ), a site's neighbours
    (TOUCH·ρ) and new particles that could overlap (3ρ) [cells]; ``rho`` = 2r_d [m]; ``box_hi`` the grid box's upper
    corner [m]; ``margin`` = r_d [m], a new particle's distance from the box's walls; ``lattice`` the site law of a
    new ICE particle: 0 its patch's hollow (:func:`hollow_site`, the freezing stage's), 1 a site of the
    close-packed lattice next to it (:func:`lattice_site`, the film's)."""

    m0: float
    spent_mass: float
    tip_c: wp.vec4
    capacity: int
    reach: int
    reach_touch: int
    reach_turn: int
    rho: float
    box_hi: wp.vec3
    margin: float
    lattice: int


@wp.func
def heat_into_cell(e: float, c: wp.vec3i, cell_T: wp.array3d(dtype=wp.float32),
                   fixed_cell: wp.array3d(dtype=wp.uint8), C_cell: float, ledger: wp.array(dtype=wp.float64)):
    """e [J] into cell c (negative: taken from it); a held cell is a reservoir that keeps its temperature (the freeze
    stage's ledger slots 3 held, 2 free)."""
    if fixed_cell[c[0], c[1], c[2]] != wp.uint8(0):
        wp.atomic_add(ledger, 3, wp.float64(e))
    else:
        wp.atomic_add(ledger, 2, wp.float64(e))
        wp.atomic_add(cell_T, c[0], c[1], c[2], e / C_cell)


@wp.func
def release_latent(e: float, c: wp.vec3i, cell_T: wp.array3d(dtype=wp.float32),
                   fixed_cell: wp.array3d(dtype=wp.uint8), fc: FreezeConstants, ledger: wp.array(dtype=wp.float64)):
    """Freezing's latent heat e [J] into cell c (:func:`heat_into_cell`) or to the surface flux (``latent_to_air``;
    the freeze stage's ledger slots 0, 2, 3, 8)."""
    wp.atomic_add(ledger, 0, wp.float64(e))
    if fc.latent_to_air != 0:
        heat_into_cell(e, c, cell_T, fixed_cell, fc.C_cell, ledger)
    else:
        wp.atomic_add(ledger, 8, wp.float64(e))


@wp.func
def warm_solid_deposit(i: int, c: wp.vec3i, flux: float, cell_T: wp.array3d(dtype=wp.float32),
                       fixed_cell: wp.array3d(dtype=wp.uint8), fc: FreezeConstants,
                       cooling: wp.array(dtype=wp.float32), ledger: wp.array(dtype=wp.float64)) -> int:
    """SOLID particle i's deposit (ice at T_m on the branch) takes up ``flux`` [J], the heat its patch gains this
    substep (−q·A_i·dt, q the surface balance's loss that layer growth freezes by: a deposit melts only where a wet
    patch would not freeze, and melt water is not retired as spent, one sign for both; what the skin's stored cold
    took is already off), into ``cooling[i]`` [J/m² of 4πr_d², as an ICE particle's]. Where the surface loses heat
    (``flux`` < 0) the stored heat flows back at that rate (partly melted ice refreezes), and that substep's loss is
    spent on it (returns 1: the patch neither freezes nor stores this substep). The heat comes from the cell (held:
    the reservoir; freeze-ledger slots 2, 3). ``mark_ready`` melts the deposit once it holds deposit·L_f."""
    area = fc.area
    stored = cooling[i] * area
    e = flux
    refreezing = int(0)
    if e < 0.0:
        e = -wp.min(-e, stored)
        if e < 0.0:
            refreezing = 1
    if e != 0.0:
        cooling[i] = (stored + e) / area
        heat_into_cell(-e, c, cell_T, fixed_cell, fc.C_cell, ledger)
    return refreezing


@wp.func
def pendant(d: wp.vec3) -> int:
    """1 when water at offset d [m] from a fixed particle hangs from it (:data:`PENDANT`)."""
    if -d[1] >= PENDANT * wp.length(d):
        return 1
    return 0


@wp.func
def pendant_water(i: int, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), live: int,
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                  contact2: float, T: wp.array(dtype=wp.float32), mass: wp.array(dtype=wp.float32), held_m: float,
                  held_H: float, L_f: float, c_liq: float) -> wp.vec3:
    """The water hanging from fixed particle i (:func:`pendant`, within the contact distance) with the pendant drop
    it holds below a particle's mass (``held_m`` [kg], ``held_H`` [J]; 0, 0 without): (its mass [kg], its
    mass-weighted temperature [K], 1). Only a tip holds a pendant drop: where another fixed particle hangs from i
    within the contact distance (the ice goes on down, as along a branch's flank or an icicle's side), the water
    is the film on its way to the tip below, and none hangs from i: (0, T_m, 0)."""
    xi = x[i]
    c = cell_in(head, xi, origin, inv_h)
    m = held_m
    mT = float(0.0)
    if held_m > 0.0:
        mT = held_m * water_temperature(held_m, held_H, L_f, c_liq)
    at = first_neighbour(c, CUBE, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j < live and j != i:
            d = x[j] - xi
            if wp.dot(d, d) < contact2 and pendant(d) != 0:
                if is_fixed(phase[j]):
                    return wp.vec3(0.0, T_MELT, 0.0)
                if is_liquid(phase[j]) and mass[j] > 0.0:
                    m += mass[j]
                    mT += mass[j] * T[j]
        at = next_neighbour(c, at, CUBE, head, nxt)
    if m > 0.0:
        return wp.vec3(m, mT / m, 1.0)
    return wp.vec3(0.0, T_MELT, 1.0)


@wp.func
def take_held(i: int, dm: float, held_m: wp.array(dtype=wp.float32), held_H: wp.array(dtype=wp.float32)) -> float:
    """Take dm [kg] (at most what it holds) of fixed particle i's pendant drop, at its mean heat per kilogram;
    returns that heat [J]. A drop taken whole leaves 0, 0 (no float32 crumbs)."""
    m = held_m[i]
    if m <= 0.0:
        return 0.0
    if dm >= m * (1.0 - FULL):
        H = held_H[i]
        held_m[i] = 0.0
        held_H[i] = 0.0
        return H
    H = held_H[i] * dm / m
    held_m[i] = m - dm
    held_H[i] = held_H[i] - H
    return H


@wp.func
def touched_fixed(i: int, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                  cell_T: wp.array3d(dtype=wp.float32), fc: FreezeConstants) -> int:
    """The fixed particle liquid particle i lies on: its nearest, if within the contact distance and i's cell is one
    where the surface loses heat (:func:`~glaze_ice.freeze.physics.surface_heat_flux` > 0, as in ``layer_growth``);
    −1 otherwise (in flight, near the ice but not touching it, or melt water in warm air)."""
    xi = x[i]
    ci = cell_in(head, xi, fc.origin, fc.inv_h)
    if surface_heat_flux(fc.h_a, cell_T[ci[0], ci[1], ci[2]], fc.q_vapour) <= 0.0:
        return -1
    k = nearest_fixed_index(xi, x, phase, head, nxt, fc.origin, fc.inv_h)
    if k < 0:
        return -1
    d = x[k] - xi
    if wp.dot(d, d) >= fc.contact2:
        return -1
    return k


@wp.kernel
def retire_spent(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                 head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), cell_T: wp.array3d(dtype=wp.float32),
                 fixed_cell: wp.array3d(dtype=wp.uint8), fc: FreezeConstants, lc: LayerConstants,
                 T: wp.array(dtype=wp.float32), mass: wp.array(dtype=wp.float32), store: wp.array(dtype=wp.float32),
                 deposit: wp.array(dtype=wp.float32), keep: wp.array(dtype=wp.int32),
                 tallies: wp.array(dtype=wp.float64), ledger: wp.array(dtype=wp.float64)):
    """A liquid particle lighter than ``lc.spent_mass`` [kg] and within the contact distance of a fixed particle
    gives its rest to the nearest one's deposit, at that patch's store's expense, and is marked for removal
    (tallies: 0 spent particles). A light rain particle still in flight, or near the ice but not touching it, is
    left alone: only water on the surface freezes; so is one in a cell where the surface gains heat
    (:func:`touched_fixed`): melt water in warm air."""
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_liquid(phase[i]) or mass[i] >= lc.spent_mass:
        return
    k = touched_fixed(i, x, phase, head, nxt, cell_T, fc)
    if k < 0:
        return
    ci = cell_in(head, x[i], fc.origin, fc.inv_h)
    m = mass[i]
    if m > 0.0:
        e = m * latent_enthalpy(T[i], fc.L_f, fc.c_liq)
        wp.atomic_add(deposit, k, m)
        wp.atomic_sub(store, k, e)
        wp.atomic_add(ledger, 10, wp.float64(e))
        release_latent(e, ci, cell_T, fixed_cell, fc, ledger)
    mass[i] = 0.0
    remove_particle(keep, i)
    wp.atomic_add(tallies, 0, wp.float64(1.0))


_LAYER_KERNELS: dict = {}


def make_layer_kernels(growth, tip):
    """``(layer_growth, hold_pendant, mark_ready)`` with the growth law's ``freeze`` and the tip law's ``ice``,
    ``takes`` and ``waits`` fused in and its ``pendant`` flag a constant of the kernels
    (:mod:`glaze_ice.freeze.laws`); built once per pair of laws (cached), at assembly."""
    key = (growth.freeze, tip.ice, tip.takes, tip.waits, bool(tip.pendant))
    if key in _LAYER_KERNELS:
        return _LAYER_KERNELS[key]
    freeze, tip_ice, tip_takes, tip_waits = growth.freeze, tip.ice, tip.takes, tip.waits
    hangs = bool(tip.pendant)  # the tip holds a pendant drop (held_m, held_H are the particles' own)

    @wp.kernel(module="unique")
    def layer_growth(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                     cell_T: wp.array3d(dtype=wp.float32), fixed_cell: wp.array3d(dtype=wp.uint8),
                     fc: FreezeConstants, lc: LayerConstants, patch: wp.array(dtype=wp.float32),
                     T: wp.array(dtype=wp.float32), mass: wp.array(dtype=wp.float32),
                     store: wp.array(dtype=wp.float32), deposit: wp.array(dtype=wp.float32),
                     cooling: wp.array(dtype=wp.float32), held_m: wp.array(dtype=wp.float32),
                     held_H: wp.array(dtype=wp.float32), ledger: wp.array(dtype=wp.float64)):
        """A wet patch freezes its loss and store out of the liquid covering it into its deposit, ``freeze`` (the
        growth law) of it (with a pendant tip, where the liquid hangs from the patch, a tip (:func:`pendant_water`):
        no more than the tip law's ice of the same drop as ``mark_ready``'s; the rest of its loss and store wait,
        as a dry patch's, for the drop's water to make the tip particle, and so does the tip law's ``waits`` part
        of the store; the pendant drop the tip holds, ``held_m`` [kg] and ``held_H`` [J], is that water first, and
        a patch that holds one but is no tip freezes all of it); a dry one stores its loss; where the surface gains
        heat the skin's stored cold is spent first (the store holds k = ``fc.lapse`` times the skin's cold, so it
        empties at k times the gain: the skin warms to T_m on the time-lapsed storm's time), and then a SOLID
        particle's deposit takes up the heat (``fc.convective``: the stage's ``convective_melting``;
        :func:`warm_solid_deposit`) (module docstring). Freeze-ledger slots: 9 the loss of wet patches [J], 10 the
        heat spent freezing [J]."""
        i = wp.tid()
        if i >= count[0]:
            return
        if not is_fixed(phase[i]) or patch[i] <= 0.0:
            return
        xi = x[i]
        c = cell_in(head, xi, fc.origin, fc.inv_h)
        lapse = fc.lapse
        gain = -surface_heat_flux(fc.h_a, cell_T[c[0], c[1], c[2]], fc.q_vapour) * patch[i] * fc.dt  # > 0: gains
        if gain > 0.0 and store[i] > 0.0:  # the cold the skin stored goes first: it warms to T_m before ice melts
            spend = wp.min(store[i], lapse * gain)  # the store is k times the skin's cold (freeze.surface): k·gain
            store[i] = store[i] - spend
            gain -= spend / lapse
        if fc.convective != 0 and is_solid(phase[i]) and deposit[i] > 0.0:
            if warm_solid_deposit(i, c, gain, cell_T, fixed_cell, fc, cooling, ledger) != 0:
                return
        contact2 = fc.contact2
        best = contact2
        wet = int(-1)
        at = first_neighbour(c, CUBE, head, nxt)
        while at[1] >= 0:
            j = at[1]
            if j < count[0] and is_liquid(phase[j]) and mass[j] > 0.0:
                d = x[j] - xi
                dd = wp.dot(d, d)
                if dd < best:
                    best = dd
                    wet = j
            at = next_neighbour(c, at, CUBE, head, nxt)
        L_f = fc.L_f
        c_liq = fc.c_liq
        held = int(0)  # 1: the patch freezes the pendant drop it holds (a tip's, below a particle's mass)
        if hangs and held_m[i] > 0.0:
            held = 1
        elif wet < 0:
            store_dry_loss(i, cell_T[c[0], c[1], c[2]], phase, mass, patch, fc, store, ledger)
            return
        room = float(1.0e30)  # the ice the patch may freeze into its deposit this substep [kg]
        kept = float(0.0)  # the part of the store that waits this substep [J]
        if hangs and (held != 0 or pendant(x[wet] - xi) != 0):  # a drop hangs from it: the tip's ice ...
            drop = pendant_water(i, x, phase, count[0], head, nxt, fc.origin, fc.inv_h, contact2, T, mass, held_m[i],
                                 held_H[i], L_f, c_liq)
            ice = float(0.0)
            if drop[2] != 0.0:
                ice = tip_ice(drop[1], patch[i], lc.m0, L_f, c_liq, lc.tip_c)
            if ice > 0.0:
                room = ice - deposit[i]
                if room <= 0.0:  # ... and waits for the drop's water (mark_ready), storing as a dry patch
                    store_dry_loss(i, cell_T[c[0], c[1], c[2]], phase, mass, patch, fc, store, ledger)
                    return
                kept = tip_waits(store[i], lc.tip_c)  # a tube grows from the drop's own loss (module docstring)
        cw = c
        L_w = float(0.0)  # water at T_w to ice at T_m [J/kg]
        if held != 0:
            room = wp.min(room, held_m[i])
            L_w = held_H[i] / held_m[i]
        else:
            cw = cell_in(head, x[wet], fc.origin, fc.inv_h)
            L_w = latent_enthalpy(T[wet], L_f, c_liq)
        e = wp.max(0.0, surface_heat_flux(fc.h_a, cell_T[cw[0], cw[1], cw[2]], fc.q_vapour)) * patch[i] * fc.dt
        wp.atomic_add(ledger, 9, wp.float64(e))
        avail = e + store[i] - kept
        if avail <= 0.0:
            store[i] = kept + avail
            return
        want = freeze(avail, L_w, room)
        got = want
        if held != 0:  # only this patch changes its own drop in this launch
            take_held(i, got, held_m, held_H)
        else:
            old = wp.atomic_sub(mass, wet, want)
            got = wp.clamp(old, 0.0, want)
            if got < want:
                wp.atomic_add(mass, wet, want - got)  # j had less: it gives what it had
        spent = got * L_w
        store[i] = kept + avail - spent
        deposit[i] = deposit[i] + got
        wp.atomic_add(ledger, 10, wp.float64(spent))
        release_latent(spent, cw, cell_T, fixed_cell, fc, ledger)

    @wp.kernel(module="unique")
    def hold_pendant(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                     cell_T: wp.array3d(dtype=wp.float32), fc: FreezeConstants, lc: LayerConstants,
                     patch: wp.array(dtype=wp.float32), T: wp.array(dtype=wp.float32),
                     mass: wp.array(dtype=wp.float32), deposit: wp.array(dtype=wp.float32),
                     held_m: wp.array(dtype=wp.float32), held_H: wp.array(dtype=wp.float32),
                     keep: wp.array(dtype=wp.int32), tallies: wp.array(dtype=wp.float64)):
        """With a pendant tip: a liquid particle the tip law ``takes`` (the spongy tip: supercooled water only)
        lighter than a full particle ``lc.m0`` [kg] (drained on its way by the patches it crossed) that hangs from
        a tip (:func:`pendant`, :func:`pendant_water`; its nearest fixed particle, within the contact distance, in a
        cell where the surface loses heat) joins the pendant drop the tip holds below a particle's mass
        (``held_m`` [kg], ``held_H`` [J]: the heat that turns it into ice at T_m, m·(L_f + c_liq·(T − T_m))), if it
        fits beside the deposit's ice (held + deposit ≤ m0), and is marked for removal (tallies: 6 drops taken
        in). So a tip fed drop by drop makes its particle once the water it gathered and its ice (the tip law's)
        come to m0, as a real icicle's pendant drop gathers the film (Maeno et al. 1994). A liquid particle that
        holds such water itself (a tip that melted) takes it back into its mass, its temperature from the
        enthalpy."""
        j = wp.tid()
        if j >= count[0] or not is_liquid(phase[j]):
            return
        L_f = fc.L_f
        c_liq = fc.c_liq
        m0 = lc.m0
        mj = mass[j]
        if held_m[j] > 0.0:  # a melted tip: its drop rejoins it
            H = held_H[j] + mj * (L_f + c_liq * (T[j] - T_MELT))
            mass[j] = mj + held_m[j]
            T[j] = water_temperature(mj + held_m[j], H, L_f, c_liq)
            held_m[j] = 0.0
            held_H[j] = 0.0
            return
        if mj <= 0.0 or mj >= m0 * (1.0 - FULL) or tip_takes(T[j], lc.tip_c) == 0:
            return
        k = touched_fixed(j, x, phase, head, nxt, cell_T, fc)
        if k < 0 or patch[k] <= 0.0 or pendant(x[j] - x[k]) == 0:
            return
        if pendant_water(k, x, phase, count[0], head, nxt, fc.origin, fc.inv_h, fc.contact2, T, mass, 0.0, 0.0, L_f,
                         c_liq)[2] == 0.0:
            return  # ice hangs on below k: the drop is film on its way to a tip
        limit = m0 - deposit[k]
        old = wp.atomic_add(held_m, k, mj)
        if old + mj > limit:
            wp.atomic_sub(held_m, k, mj)  # it does not fit (or another drop filled the tip first): it stays a particle
            return
        wp.atomic_add(held_H, k, mj * latent_enthalpy(T[j], L_f, c_liq))
        mass[j] = 0.0
        remove_particle(keep, j)
        wp.atomic_add(tallies, 6, wp.float64(1.0))

    @wp.kernel(module="unique")
    def mark_ready(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                   head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), fc: FreezeConstants,
                   lc: LayerConstants, patch: wp.array(dtype=wp.float32), T: wp.array(dtype=wp.float32),
                   mass: wp.array(dtype=wp.float32), deposit: wp.array(dtype=wp.float32),
                   cooling: wp.array(dtype=wp.float32), held_m: wp.array(dtype=wp.float32),
                   held_H: wp.array(dtype=wp.float32), ready: wp.array(dtype=wp.int32)):
        """Before any new particle is placed this substep: READY_FULL where a fixed particle with a patch holds a
        full deposit, ``lc.m0`` [kg] to a relative ``FULL`` (the float32 sum of a particle's mass); READY_MELTED
        where a SOLID particle's deposit has taken up its latent heat, deposit·L_f (its ``cooling`` [J/m² of
        4πr_d²]: :func:`warm_solid_deposit`), and melts; READY_TIP (a pendant tip) where water hangs from the patch,
        a tip (:func:`pendant_water`, with the pendant drop the tip holds, ``held_m`` [kg] and ``held_H`` [J]; at
        T_w, its mass at least m0 − deposit) and the deposit holds the tip law's ice (the dendrites' φ·m0, or the
        tube's wall): an icicle's tip lengthens by a particle that holds the drop's water. 0 elsewhere."""
        i = wp.tid()
        r = int(0)
        m0 = lc.m0
        if i < count[0]:
            if is_fixed(phase[i]) and patch[i] > 0.0:
                dep = deposit[i]
                if is_solid(phase[i]) and dep > 0.0 and cooling[i] * fc.area >= dep * fc.L_f:
                    r = READY_MELTED
                elif dep >= m0 * (1.0 - FULL):
                    r = READY_FULL
                elif hangs and dep > 0.0:
                    drop = pendant_water(i, x, phase, count[0], head, nxt, fc.origin, fc.inv_h, fc.contact2, T, mass,
                                         held_m[i], held_H[i], fc.L_f, fc.c_liq)
                    ice = float(0.0)  # the tip's ice before its next particle [kg]
                    if drop[2] != 0.0:
                        ice = tip_ice(drop[1], patch[i], m0, fc.L_f, fc.c_liq, lc.tip_c)
                    if ice > 0.0 and dep >= ice * (1.0 - FULL) and drop[0] >= (m0 - dep) * (1.0 - FULL):
                        r = READY_TIP
        ready[i] = r

    _LAYER_KERNELS[key] = (layer_growth, hold_pendant, mark_ready)
    return _LAYER_KERNELS[key]


@wp.func
def site_contacts(i: int, p: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), live: int,
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                  reach: int, rho: float, lo: wp.vec3, hi: wp.vec3) -> int:
    """The fixed particles a new particle of patch i at p [m] would touch (closer than ``TOUCH``·ρ; i counted), or
    −1 where p is outside the box [lo, hi] or closer than ρ to a fixed particle other than i."""
    if p[0] < lo[0] or p[1] < lo[1] or p[2] < lo[2] or p[0] > hi[0] or p[1] > hi[1] or p[2] > hi[2]:
        return -1
    touching = int(1)
    c = cell_in(head, p, origin, inv_h)
    at = first_in_block(c, reach, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j != i and j < live and is_fixed(phase[j]):
            d = x[j] - p
            dd = wp.dot(d, d)
            if dd < rho * rho * (1.0 - 1.0e-4):
                return -1
            if dd < TOUCH * TOUCH * rho * rho:
                touching += 1
        at = next_in_block(c, at, reach, head, nxt)
    return touching


@wp.func
def hollow_site(i: int, n: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), live: int,
                head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                reach: int, rho: float, dirs: wp.array(dtype=wp.vec3), lo: wp.vec3, hi: wp.vec3) -> wp.vec4:
    """The place of patch i's new particle (module docstring): of the points x_i + ρ·u (u: the ``dirs`` on the
    cap's side, u·n > 0) inside the box [lo, hi] and no closer than ρ to any other fixed particle, the one touching
    the most fixed particles (closer than ``TOUCH``·ρ), the nearest to the normal n among equals. (xyz; w = 1, or
    0 when there is none)."""
    best = float(-1.0)
    site = wp.vec4(0.0)
    for s in range(SAMPLES):
        u = dirs[s]
        up = wp.dot(u, n)
        if up > 0.0:
            p = x[i] + rho * u
            touching = site_contacts(i, p, x, phase, live, head, nxt, origin, inv_h, reach, rho, lo, hi)
            score = float(touching) + 0.5 * up
            if touching >= 0 and score > best:
                best = score
                site = wp.vec4(p[0], p[1], p[2], 1.0)
    return site


@wp.func
def lattice_site(i: int, n: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), live: int,
                 head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                 reach: int, rho: float, lo: wp.vec3, hi: wp.vec3) -> wp.vec4:
    """The place of patch i's new particle on the close-packed lattice of spacing ρ: the face-centred cubic lattice
    of cube edge √2·ρ anchored at the grid's ``origin``, whose sites each stand for ρ³/√2 of space (74 % of it the
    particle's ball), so that ICE particles of mass ρ_i·ρ³/√2 placed on it fill the deposit with ice of density
    ρ_i. Of the lattice points on the cap's side ((p − x_i)·n > 0) within ρ to ``LATTICE_REACH``·ρ of x_i, inside
    the box [lo, hi] and no closer than ρ to any fixed particle, the one touching the most fixed particles (closer
    than ``TOUCH``·ρ), the nearest to the normal n among equals, as :func:`hollow_site` chooses. (xyz; w = 1, or 0
    when there is none.)"""
    a = SQRT2 * rho
    q = (x[i] - origin) / a
    c0 = wp.vec3i(int(wp.floor(q[0])), int(wp.floor(q[1])), int(wp.floor(q[2])))
    best = float(-1.0)
    site = wp.vec4(0.0)
    for k in range(500):  # the 5³ cubes around x_i's, 4 points each (one loop: not unrolled)
        b = k % 4
        cz = (k // 4) % 5 - 2
        cy = (k // 20) % 5 - 2
        cx = k // 100 - 2
        f = wp.vec3(0.0)
        if b == 1:
            f = wp.vec3(0.5, 0.5, 0.0)
        if b == 2:
            f = wp.vec3(0.5, 0.0, 0.5)
        if b == 3:
            f = wp.vec3(0.0, 0.5, 0.5)
        corner = wp.vec3(float(c0[0] + cx), float(c0[1] + cy), float(c0[2] + cz))
        p = origin + (corner + f) * a
        d = p - x[i]
        dist = wp.length(d)
        up = wp.dot(d, n)
        if dist >= rho * (1.0 - 1.0e-4) and dist <= LATTICE_REACH * rho and up > 0.0:
            touching = site_contacts(i, p, x, phase, live, head, nxt, origin, inv_h, reach, rho, lo, hi)
            score = float(touching) + 0.5 * up / dist
            if touching >= 0 and score > best:
                best = score
                site = wp.vec4(p[0], p[1], p[2], 1.0)
    return site


@wp.func
def hanging_site(i: int, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), live: int,
                 head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                 reach: int, rho: float, dirs: wp.array(dtype=wp.vec3), lo: wp.vec3, hi: wp.vec3) -> wp.vec4:
    """The place of a tip's spongy particle: x_i − ρ·ŷ, straight below, where the pendant drop hangs plumb, if it is
    inside the box [lo, hi] and no closer than ρ to any other fixed particle; else, of the points x_i + ρ·u within
    45° of straight below (u·(−ŷ) ≥ :data:`PENDANT`; u the ``dirs``) that are, the lowest: the tip grows down into
    its drop (Maeno et al. 1994), where :func:`hollow_site` would fill a hollow beside it. (xyz; w = 1, or 0 when
    there is none.)"""
    p = x[i] - wp.vec3(0.0, rho, 0.0)
    if site_contacts(i, p, x, phase, live, head, nxt, origin, inv_h, reach, rho, lo, hi) >= 0:
        return wp.vec4(p[0], p[1], p[2], 1.0)
    best = float(-1.0)
    site = wp.vec4(0.0)
    for s in range(SAMPLES):
        u = dirs[s]
        if -u[1] >= PENDANT and -u[1] > best:
            p = x[i] + rho * u
            if site_contacts(i, p, x, phase, live, head, nxt, origin, inv_h, reach, rho, lo, hi) >= 0:
                best = -u[1]
                site = wp.vec4(p[0], p[1], p[2], 1.0)
    return site


@wp.kernel
def grow_particles(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
                   phase: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32),
                   deposit: wp.array(dtype=wp.float32), ready: wp.array(dtype=wp.int32),
                   count: wp.array(dtype=wp.int32), old: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32),
                   nxt: wp.array(dtype=wp.int32), dirs: wp.array(dtype=wp.vec3), fc: FreezeConstants,
                   lc: LayerConstants, cooling: wp.array(dtype=wp.float32), held_m: wp.array(dtype=wp.float32),
                   held_H: wp.array(dtype=wp.float32), tallies: wp.array(dtype=wp.float64),
                   ledger: wp.array(dtype=wp.float64)):
    """A full deposit (``ready`` READY_FULL) becomes an ICE particle of mass ``lc.m0`` [kg] at its patch's hollow
    site (:func:`hollow_site`); a melted one (READY_MELTED, on a SOLID particle) a WATER particle of the deposit's
    mass there, at T_m + (stored − deposit·L_f)/(deposit·c_liq) (freeze-ledger slots 1, 5: latent heat taken up by
    melting, melt events); a tip's (READY_TIP) an ICE particle of mass ``m0`` at T_m of the deposit and m0 −
    deposit of the water hanging from the patch (the pendant drop the tip holds, ``held_m`` [kg] and ``held_H``
    [J], first, then the liquid particles hanging from it: :func:`pendant_water`), which it holds: its ``cooling``
    keeps that water's latent heat, Σ m_j·(L_f + c_liq·(T_j − T_m)) (the enthalpy is conserved exactly; it freezes
    as partly melted ice refreezes, the freeze kernel's convective rule). Two new particles must not overlap, so
    within 3ρ (where their sites could be closer than 2r_d) only the ready particle of the lowest slot places its
    particle this substep; the others wait (so no two take the same water). With ``lc.lattice`` the site is a
    close-packed lattice point next to the patch (:func:`lattice_site`; the hollow site where it finds none), and
    the turn reaches (2·``LATTICE_REACH`` + 1)ρ. Only particles live before the launch
    (``old``) take part. Tallies: 1 ICE particles made, 2 ready deposits with no site (particle-substeps), 3
    particles the store had no room for, 4 deposits melted, 5 tip particles made, spongy or tube (also counted in
    1)."""
    i = wp.tid()
    if i >= old[0]:
        return
    if ready[i] == 0:
        return
    origin = fc.origin
    inv_h = fc.inv_h
    rho = lc.rho
    area = fc.area
    L_f = fc.L_f
    c_liq = fc.c_liq
    m0 = lc.m0
    xi = x[i]
    c = cell_in(head, xi, origin, inv_h)
    turn = 3.0 * rho  # sites ρ from their patches overlap only for patches closer than this
    if lc.lattice != 0:
        turn = (2.0 * LATTICE_REACH + 1.0) * rho
    at = first_in_block(c, lc.reach_turn, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j < i and ready[j] != 0:
            d = x[j] - xi
            if wp.dot(d, d) < turn * turn:
                return  # j goes first
        at = next_in_block(c, at, lc.reach_turn, head, nxt)
    cap = exposed_cap(i, x, phase, old, head, nxt, origin, inv_h, lc.reach, rho, dirs, lc.box_hi)
    lo = origin + wp.vec3(lc.margin)
    hi = lc.box_hi - wp.vec3(lc.margin)
    site = wp.vec4(0.0)
    if ready[i] == READY_TIP:  # a tip grows down into its pendant drop
        site = hanging_site(i, x, phase, old[0], head, nxt, origin, inv_h, lc.reach_touch, rho, dirs, lo, hi)
    if site[3] == 0.0 and lc.lattice != 0:
        site = lattice_site(i, wp.vec3(cap[0], cap[1], cap[2]), x, phase, old[0], head, nxt, origin, inv_h,
                            lc.reach_touch, rho, lo, hi)
    if site[3] == 0.0:
        site = hollow_site(i, wp.vec3(cap[0], cap[1], cap[2]), x, phase, old[0], head, nxt, origin, inv_h,
                           lc.reach_touch, rho, dirs, lo, hi)
    if cap[3] <= 0.0 or site[3] == 0.0:
        wp.atomic_add(tallies, 2, wp.float64(1.0))
        return
    s = wp.atomic_add(count, 0, 1)
    if s >= lc.capacity:
        wp.atomic_add(tallies, 3, wp.float64(1.0))
        return
    x[s] = wp.vec3(site[0], site[1], site[2])
    v[s] = wp.vec3(0.0)
    cooling[s] = 0.0
    if ready[i] == READY_MELTED:
        dep = deposit[i]
        deposit[i] = 0.0
        excess = cooling[i] * area - dep * L_f
        cooling[i] = 0.0
        T[s] = T_MELT + excess / (dep * c_liq)
        phase[s] = WATER
        mass[s] = dep
        wp.atomic_add(ledger, 1, wp.float64(dep) * wp.float64(L_f))
        wp.atomic_add(ledger, 5, wp.float64(1.0))
        wp.atomic_add(tallies, 4, wp.float64(1.0))
        return
    m_new = wp.min(deposit[i], m0)
    if ready[i] == READY_TIP:  # the pendant drop's water, up to m0 − deposit, goes into the sponge
        need = m0 - deposit[i]
        got_held = wp.min(held_m[i], need)  # the drop the tip holds goes first
        heat = take_held(i, got_held, held_m, held_H)
        need -= got_held
        at = first_neighbour(c, CUBE, head, nxt)
        while at[1] >= 0 and need > 0.0:
            j = at[1]
            if j < old[0] and is_liquid(phase[j]) and mass[j] > 0.0:
                d = x[j] - xi
                if wp.dot(d, d) < fc.contact2 and pendant(d) != 0:
                    was = wp.atomic_sub(mass, j, need)
                    got = wp.clamp(was, 0.0, need)
                    if got < need:
                        wp.atomic_add(mass, j, need - got)  # j had less: it gives what it had
                    need -= got
                    heat += got * latent_enthalpy(T[j], L_f, c_liq)
            at = next_neighbour(c, at, CUBE, head, nxt)
        m_new = m0 - need  # m0 unless another tip took some of the water first (a contact distance above 1.5)
        cooling[s] = heat / area
        deposit[i] = 0.0
        wp.atomic_add(tallies, 5, wp.float64(1.0))
    else:
        deposit[i] = deposit[i] - m_new
    T[s] = T_MELT
    phase[s] = ICE
    mass[s] = m_new
    wp.atomic_add(tallies, 1, wp.float64(1.0))


@wp.kernel
def finish_growth(count: wp.array(dtype=wp.int32), old: wp.array(dtype=wp.int32), capacity: int,
                  made: wp.array(dtype=wp.int32)):
    """Clamp the count to the store and remember how many particles were made (the last ``made[0]`` slots)."""
    if count[0] > capacity:
        count[0] = capacity
    made[0] = count[0] - old[0]


@wp.kernel
def mark_made(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
              made: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
              origin: wp.vec3, inv_h: float, reach: int, overlap2: float, dirty: wp.array(dtype=wp.int32)):
    """Mark the patches of the particles just made (the last ``made[0]`` slots) and of those they overlap for
    recomputation."""
    i = wp.tid()
    if i >= count[0] or i < count[0] - made[0]:
        return
    dirty[i] = 1
    mark_overlapping(x[i], x, phase, count, head, nxt, origin, inv_h, reach, overlap2, dirty)


class LayerGrowth:
    """The launches of layer growth for a freeze stage (module docstring), built in the stage's ``setup``.

    ``ctx``: the stage's context; ``fc``: its :class:`~glaze_ice.freeze.kernels.FreezeConstants`; ``growth``,
    ``tip``: its growth and tip laws (:mod:`glaze_ice.freeze.laws`), ``tip_c`` the tip law's constants; ``ledger``:
    the stage's energy ledger (float64 (12,), the slots of ``FreezeStage.setup``); ``holder``: the stage (the
    owner of the particle compactor's scratch)."""

    def __init__(self, ctx, state, fc, growth, tip, tip_c, ledger, holder):
        g = ctx.grid
        r = ctx.particle_radius
        self.fc = fc
        self.ledger = ledger
        self.L_f = fc.L_f
        self.area = fc.area
        self.device = ctx.device
        self.rho = 2.0 * r
        self.m0 = particle_mass(ctx.materials.liquid.density, r)  # a full particle [kg]
        self.reach = max(1, int(math.ceil(2.0 * self.rho / g.cell_size)))  # the patch's occluders, within 2ρ
        self.pendant = bool(tip.pendant)
        self.kernels = make_layer_kernels(growth, tip)
        lc = self.lc = LayerConstants()
        lc.m0 = self.m0
        lc.spent_mass = SPENT * self.m0
        lc.tip_c = wp.vec4(*tip_c)
        lc.capacity = state.capacity
        lc.reach = self.reach
        lc.reach_touch = max(1, int(math.ceil(TOUCH * self.rho / g.cell_size)))  # a site's neighbours
        lc.reach_turn = max(1, int(math.ceil(3.0 * self.rho / g.cell_size)))  # new particles that could overlap
        lc.rho = self.rho
        lc.box_hi = wp.vec3(*(o + n * g.cell_size for o, n in zip(g.origin, g.shape)))
        lc.margin = r
        lc.lattice = 0  # the hollow site
        self.ready = wp.zeros(max(1, state.capacity), dtype=wp.int32, device=ctx.device)  # mark_ready, per substep
        self.dirs = sample_directions(ctx.device)
        self.compactor = ParticleCompactor(state, holder=holder)
        self.slots = NewSlots(state, ("particle_x", "particle_v", "particle_T", "particle_phase", "particle_mass",
                                      "particle_cooling"))
        # a tip's pendant drop below a particle's mass [kg], [J] (float32 (capacity,)); with a dense tip a zero array
        # of one element stands in (the kernels read it only with a pendant tip)
        one = wp.zeros(1, dtype=wp.float32, device=ctx.device)
        self.held_m = state.particle_pendant_mass if self.pendant else one
        self.held_H = state.particle_pendant_heat if self.pendant else one
        self.made = wp.zeros(1, dtype=wp.int32, device=ctx.device)
        # 0 spent liquid particles removed, 1 ICE particles made from deposits, 2 full deposits with no site
        # (particle-substeps), 3 particles the store had no room for (their deposits stay), 4 SOLID particles'
        # deposits melted into WATER particles, 5 spongy or tube tip particles made (also in 1), 6 drops a tip took into the
        # pendant drop it holds
        self.tallies = wp.zeros(7, dtype=wp.float64, device=ctx.device)

    def grow(self, state, bins) -> None:
        """Before the freeze kernel: the wet patches freeze their loss into their deposits (``layer_growth``)."""
        st = state
        wp.launch(self.kernels[0], dim=st.capacity,
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, bins.head, bins.next, st.cell_T,
                          st.cell_T_fixed, self.fc, self.lc, st.particle_surface_area, st.particle_T, st.particle_mass,
                          st.particle_surface_heat, st.particle_deposit, st.particle_cooling, self.held_m,
                          self.held_H, self.ledger], device=self.device)

    def settle(self, state, bins, patches) -> None:
        """After the phase commit: retire the spent liquid and compact the store (freeing its slots), turn full
        deposits into particles, rebuild the neighbour bins around both and recompute the patches the new particles
        change."""
        st, fc, lc = state, self.fc, self.lc
        _, hold_pendant, mark_ready = self.kernels
        wp.launch(retire_spent, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, bins.head, bins.next, st.cell_T,
                          st.cell_T_fixed, fc, lc, st.particle_T, st.particle_mass, st.particle_surface_heat,
                          st.particle_deposit, self.compactor.keep, self.tallies, self.ledger], device=self.device)
        if self.pendant:
            wp.launch(hold_pendant, dim=st.capacity,
                      inputs=[st.particle_x, st.particle_phase, st.particle_count, bins.head, bins.next, st.cell_T,
                              fc, lc, st.particle_surface_area, st.particle_T, st.particle_mass, st.particle_deposit,
                              self.held_m, self.held_H, self.compactor.keep, self.tallies], device=self.device)
        self.compactor.compact()
        bins.build(st)
        self.slots.begin()
        wp.launch(mark_ready, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, bins.head, bins.next, fc, lc,
                          st.particle_surface_area, st.particle_T, st.particle_mass, st.particle_deposit,
                          st.particle_cooling, self.held_m, self.held_H, self.ready], device=self.device)
        wp.launch(grow_particles, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_v, st.particle_T, st.particle_phase, st.particle_mass,
                          st.particle_deposit, self.ready, st.particle_count, self.slots.old, bins.head, bins.next,
                          self.dirs, fc, lc, st.particle_cooling, self.held_m, self.held_H, self.tallies,
                          self.ledger], device=self.device)
        wp.launch(finish_growth, dim=1, inputs=[st.particle_count, self.slots.old, st.capacity, self.made],
                  device=self.device)
        self.slots.finish()
        bins.build(st)
        wp.launch(mark_made, dim=st.capacity,
                  inputs=[st.particle_x, st.particle_phase, st.particle_count, self.made, bins.head, bins.next,
                          fc.origin, fc.inv_h, self.reach, (2.0 * self.rho) ** 2, patches.dirty],
                  device=self.device)
        patches.update(st, bins)

    def diagnostics(self, state) -> dict[str, float]:
        t = self.tallies.numpy()
        dep = state.live_particles("particle_deposit")
        return {"layer_deposit_kg": float(dep.astype("float64").sum()), "layer_spent_particles": float(t[0]),
                "layer_particles_made": float(t[1]), "layer_deposits_without_site": float(t[2]),
                "layer_store_full": float(t[3]), "layer_deposits_melted": float(t[4]),
                "layer_spongy_tips": float(t[5]), "water_held_in_ice_kg": self.held_water(state),
                **({"layer_drops_held_at_tips": float(t[6]),
                    "water_held_at_tips_kg": float(state.live_particles("particle_pendant_mass").astype("float64")
                                                   .sum())} if self.pendant else {})}

    def held_water(self, state) -> float:
        """The water ICE particles hold [kg]: a spongy tip's, or partly melted ice's, stored heat over L_f (host)."""
        ph = state.live_particles("particle_phase")
        stored = state.live_particles("particle_cooling").astype("float64")[ph == int(ICE)]
        return float(stored.sum() * self.area / self.L_f)
