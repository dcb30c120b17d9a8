"""The kernels of the surface heat balance (``freeze/heat_balance`` with ``balance = "surface"``).

In wet growth the ice grows at the rate the wetted surface loses heat, q/L_f per unit area (Makkonen 2000,
Phil. Trans. R. Soc. A 358:2913), whichever water covers it. The surface is the one the water touches: the
boundary of the union of balls of radius ρ = 2·r_d around the fixed particles (ICE, SOLID), where the centre of a
liquid particle touching them lies (on a bare cylinder of radius R sampled at R − r_d, the cylinder of radius
R + r_d). Every fixed particle owns a **patch** of it (``particle_surface_area`` [m²]):

- its exposed cap: the directions u (``SAMPLES`` points of a Fibonacci sphere) whose point x_i + ρ·u lies inside
  no other fixed particle's ball and inside the grid's box (a closed wall is not a surface of the object);
- projected onto the cap's own normal n (the mean exposed direction, taken again over the directions on its
  side, so that the hidden inner face of a one-layer shell does not tilt it): A_i = (4πρ²/N)·Σ max(0, u·n).

Projected, the caps of a flat lattice tile the plane exactly (each covers its Voronoi cell: the union's top is a
height field whose highest ball over a point is the nearest one), so the patches sum to the true area, not to the
bumpy union's (8 % more on a square lattice); on a cylinder of radius R + r_d they sum to its area to −3 %
(the tangent-plane projection of a curved cap; tested). A thin feature (a one-particle icicle, a one-layer sheet
wet on both sides) counts one side only. A patch is recomputed only when a fixed particle within 2ρ of it
appears or goes (``mark_patches``: a freeze or a melt), so the cost follows the phase changes.

A wet patch gives its loss to the water on it (``surface_heat_to_liquid``). A **dry** patch — a film of rivulets
and drops leaves most of the surface bare at any instant — goes on losing heat: at T_m its skin cools, and the
next water that covers it freezes on that cold. The store ``particle_surface_heat`` [J] takes the loss, up to the
cold the skin can hold, m·c·(T_m − T_air) of the fixed particle (m, c its mass and specific heat: a skin one
particle deep), times the time-lapse k: the surface fluxes run k times faster while the skin's heat capacity is
the storm's, and the cap keeps the storm's ratio of the skin's buffer time m·c·(T_m − T_air)/(q·A) (≈ 110 s for an
ice particle at −5 °C) to the time the film takes to come back. Within that time a patch the film visits gives all
it lost; one that stays dry longer stops at the cap (it would cool towards T_air and lose less). With
``skin_conduction`` (the default) the stores also diffuse between touching skin particles, as the deposit's and the
branch's conduction carries a dry patch's cold to the water on its neighbours (``SkinConduction``).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from glaze_core.gridfuncs import cell_in
from glaze_core.neighbours import CUBE, first_neighbour, in_grid, next_neighbour

from .kernels import FreezeConstants
from .physics import PI, T_MELT, is_fixed, is_ice, is_liquid, surface_heat_flux

SAMPLES = 128
"""Directions of the cap sampling (two 64-bit masks)."""


def sample_directions(device) -> wp.array:
    """``SAMPLES`` unit vectors evenly spread over the sphere (Fibonacci), float32 vec3 (SAMPLES,)."""
    k = np.arange(SAMPLES) + 0.5
    z = 1.0 - 2.0 * k / SAMPLES
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    th = k * math.pi * (3.0 - math.sqrt(5.0))
    return wp.array(np.stack([r * np.cos(th), r * np.sin(th), z], axis=1).astype(np.float32), dtype=wp.vec3,
                    device=device)


@wp.func
def next_in_block(c: wp.vec3i, at: wp.vec2i, reach: int, head: wp.array3d(dtype=wp.int32),
                  nxt: wp.array(dtype=wp.int32)) -> wp.vec2i:
    """The walk over the particles listed in the block of cells within ``reach`` cells of cell c (per axis), one
    particle a call: from the cursor ``at`` = (block cell o, particle j) to the next one, (o, −1) at the end; cells
    beyond the grid are skipped (the core's ``next_neighbour`` over a wider block). The patch walks reach
    2ρ = 4r_d, more than the core's 3×3×3 cells when cells are smaller than 4r_d (FLIP's 1.25 mm cells at
    r_d = 0.5 mm). Start with :func:`first_in_block`."""
    w = 2 * reach + 1
    o = at[0]
    j = at[1]
    if j >= 0:
        j = nxt[j]
    while j < 0 and o < w * w * w - 1:
        o += 1
        cc = c + wp.vec3i(o % w - reach, (o / w) % w - reach, o / (w * w) - reach)
        if in_grid(cc, head.shape[0], head.shape[1], head.shape[2]):
            j = head[cc[0], cc[1], cc[2]]
    return wp.vec2i(o, j)


@wp.func
def first_in_block(c: wp.vec3i, reach: int, head: wp.array3d(dtype=wp.int32),
                   nxt: wp.array(dtype=wp.int32)) -> wp.vec2i:
    """The cursor at the first particle of :func:`next_in_block`'s walk."""
    return next_in_block(c, wp.vec2i(-1, -1), reach, head, nxt)


@wp.func
def hidden(mask: wp.vec2ul, s: int) -> bool:
    bit = wp.uint64(1) << wp.uint64(s % 64)
    return (mask[s / 64] & bit) != wp.uint64(0)


@wp.func
def hide(mask: wp.vec2ul, s: int) -> wp.vec2ul:
    out = mask
    out[s / 64] = mask[s / 64] | (wp.uint64(1) << wp.uint64(s % 64))
    return out


@wp.func
def mark_overlapping(xi: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                     count: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                     origin: wp.vec3, inv_h: float, reach: int, overlap2: float, dirty: wp.array(dtype=wp.int32)):
    """Mark the fixed particles whose balls overlap one at ``xi`` (closer than 2ρ, ``overlap2`` = (2ρ)² [m²])."""
    c = cell_in(head, xi, origin, inv_h)
    at = first_in_block(c, reach, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j < count[0] and is_fixed(phase[j]):
            d = x[j] - xi
            if wp.dot(d, d) < overlap2:
                dirty[j] = 1
        at = next_in_block(c, at, reach, head, nxt)


@wp.kernel
def mark_patches(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), new_phase: wp.array(dtype=wp.int32),
                 count: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                 origin: wp.vec3, inv_h: float, reach: int, overlap2: float, dirty: wp.array(dtype=wp.int32)):
    """A particle that becomes fixed (freezes) or stops being fixed (melts) this substep marks itself and the fixed
    particles whose balls overlap its own: their patches change."""
    i = wp.tid()
    if i >= count[0]:
        return
    if is_fixed(phase[i]) == is_fixed(new_phase[i]):
        return
    dirty[i] = 1
    mark_overlapping(x[i], x, phase, count, head, nxt, origin, inv_h, reach, overlap2, dirty)


@wp.func
def exposed_cap(i: int, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                reach: int, rho: float, dirs: wp.array(dtype=wp.vec3), box_hi: wp.vec3) -> wp.vec4:
    """Fixed particle i's patch (module docstring): (its cap's normal n, unit, xyz; its area [m²], w); all zero for
    a ball that lies inside the others'."""
    xi = x[i]
    mask = wp.vec2ul(wp.uint64(0), wp.uint64(0))
    for s in range(SAMPLES):  # outside the grid's box: behind a wall, not a surface of the object
        p = xi + rho * dirs[s]
        if p[0] < origin[0] or p[1] < origin[1] or p[2] < origin[2] or p[0] > box_hi[0] or p[1] > box_hi[1] \
                or p[2] > box_hi[2]:
            mask = hide(mask, s)
    c = cell_in(head, xi, origin, inv_h)
    at = first_in_block(c, reach, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j != i and j < count[0] and is_fixed(phase[j]):
            d = x[j] - xi
            dd = wp.dot(d, d)
            if dd < 4.0 * rho * rho:
                lim = 0.5 * dd / rho  # |xi + ρu − x_j| < ρ  ⇔  u·d > |d|²/(2ρ)
                for s in range(SAMPLES):
                    if wp.dot(dirs[s], d) > lim:
                        mask = hide(mask, s)
        at = next_in_block(c, at, reach, head, nxt)
    n1 = wp.vec3(0.0)
    for s in range(SAMPLES):
        if not hidden(mask, s):
            n1 += dirs[s]
    n2 = wp.vec3(0.0)
    for s in range(SAMPLES):
        if not hidden(mask, s) and wp.dot(dirs[s], n1) > 0.0:
            n2 += dirs[s]
    if wp.length(n2) == 0.0:
        return wp.vec4(0.0)
    n = wp.normalize(n2)
    a = float(0.0)
    for s in range(SAMPLES):
        if not hidden(mask, s):
            a += wp.max(0.0, wp.dot(dirs[s], n))
    return wp.vec4(n[0], n[1], n[2], a * 4.0 * PI * rho * rho / float(SAMPLES))


@wp.kernel
def surface_patch_area(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                       head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3,
                       inv_h: float, reach: int, rho: float, dirs: wp.array(dtype=wp.vec3), box_hi: wp.vec3,
                       dirty: wp.array(dtype=wp.int32), area: wp.array(dtype=wp.float32)):
    """Recompute the patch area [m²] of every marked particle (module docstring): 0 for a particle that is not fixed
    or whose ball lies inside the others'."""
    i = wp.tid()
    if i >= count[0]:
        return
    if dirty[i] == 0:
        return
    dirty[i] = 0
    area[i] = 0.0
    if is_fixed(phase[i]):
        area[i] = exposed_cap(i, x, phase, count, head, nxt, origin, inv_h, reach, rho, dirs, box_hi)[3]


@wp.func
def store_dry_loss(i: int, T_air: float, phase: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32),
                   patch: wp.array(dtype=wp.float32), k: FreezeConstants, store: wp.array(dtype=wp.float32),
                   ledger: wp.array(dtype=wp.float64)):
    """A dry patch's loss in the substep, max(0, q)·patch·dt [J] (q: :func:`~glaze_ice.freeze.physics.
    surface_heat_flux`), into its store, up to the cold its skin holds, m·k·c·(T_m − T_air) (``k.skin`` =
    k·(c_ice, c_solid); module docstring)."""
    skin = k.skin
    c_skin = skin[1]
    if is_ice(phase[i]):
        c_skin = skin[0]
    room = mass[i] * c_skin * (T_MELT - T_air) - store[i]
    if room > 0.0:
        e_dry = wp.min(room, wp.max(0.0, surface_heat_flux(k.h_a, T_air, k.q_vapour)) * patch[i] * k.dt)
        store[i] = store[i] + e_dry
        wp.atomic_add(ledger, 11, wp.float64(e_dry))  # surface heat loss a dry patch stored [J]


@wp.kernel
def surface_heat_to_liquid(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                           count: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32),
                           nxt: wp.array(dtype=wp.int32), cell_T: wp.array3d(dtype=wp.float32), k: FreezeConstants,
                           patch: wp.array(dtype=wp.float32), cooling: wp.array(dtype=wp.float32),
                           store: wp.array(dtype=wp.float32), gain: wp.array(dtype=wp.float32),
                           mass: wp.array(dtype=wp.float32), ledger: wp.array(dtype=wp.float64)):
    """Every fixed particle that is wet — a liquid particle within the contact distance — gives the heat its patch
    (``patch`` [m²]) loses in the substep, max(0, q)·patch·dt [J] (q: :func:`~glaze_ice.freeze.physics.
    surface_heat_flux`, per unit *surface*: eqs. 10–11 over their π; T_air: the liquid's cell), and what liquid
    that left the surface gave back to it (``store`` [J]), to the liquid within reach furthest on towards freezing
    (largest ``cooling``; the nearest among equals): ``gain`` [J/m² of the liquid particle's area 4πr_d² =
    ``k.area``]. The heat goes to the water that is freezing, not spread over the whole film. A **dry** patch goes
    on losing heat (T_air: its own cell) into its store, the cold its skin holds for the next water, up to
    k·m·c·(T_m − T_air) (:func:`store_dry_loss`; module docstring)."""
    i = wp.tid()
    if i >= count[0]:
        return
    if not is_fixed(phase[i]):
        return
    xi = x[i]
    c = cell_in(head, xi, k.origin, k.inv_h)
    contact2 = k.contact2
    best = contact2
    lead = float(-1.0)
    wet = int(-1)
    at = first_neighbour(c, CUBE, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j < count[0] and is_liquid(phase[j]):
            d = x[j] - xi
            dd = wp.dot(d, d)
            if dd < contact2 and (cooling[j] > lead or (cooling[j] == lead and dd < best)):
                best = dd
                lead = cooling[j]
                wet = j
        at = next_neighbour(c, at, CUBE, head, nxt)
    if wet < 0:
        store_dry_loss(i, cell_T[c[0], c[1], c[2]], phase, mass, patch, k, store, ledger)
        return
    cw = cell_in(head, x[wet], k.origin, k.inv_h)
    q = wp.max(0.0, surface_heat_flux(k.h_a, cell_T[cw[0], cw[1], cw[2]], k.q_vapour))  # W/m² of surface
    e = q * patch[i] * k.dt
    wp.atomic_add(gain, wet, (e + store[i]) / k.area)
    store[i] = 0.0
    wp.atomic_add(ledger, 9, wp.float64(e))  # surface heat loss given to the covering liquid [J]


class SurfacePatches:
    """The patch areas of a run's fixed particles, kept up to date by two launches per substep (module docstring).

    ``dirty`` int32 (capacity,): 1 where a patch must be recomputed; all ones at the start (every patch is computed
    in the first substep) and emptied in the substep that set it, so compaction never sees a stale mark."""

    def __init__(self, state, ctx):
        g = ctx.grid
        self.device = ctx.device
        self.rho = 2.0 * ctx.particle_radius
        self.reach = max(1, int(math.ceil(2.0 * self.rho / g.cell_size)))
        self.dirs = sample_directions(ctx.device)
        self.dirty = wp.ones(max(1, state.capacity), dtype=wp.int32, device=ctx.device)
        self.origin = wp.vec3(*g.origin)
        self.box_hi = wp.vec3(*(o + n * g.cell_size for o, n in zip(g.origin, g.shape)))
        self.inv_h = 1.0 / g.cell_size

    def mark(self, state, bins, new_phase) -> None:
        """Before the phase commit: mark the patches a freeze or a melt of this substep changes."""
        wp.launch(mark_patches, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_phase, new_phase, state.particle_count, bins.head,
                          bins.next, self.origin, self.inv_h, self.reach, (2.0 * self.rho) ** 2, self.dirty],
                  device=self.device)

    def update(self, state, bins) -> None:
        """Recompute the marked patches into ``particle_surface_area`` (the phases as committed)."""
        wp.launch(surface_patch_area, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_phase, state.particle_count, bins.head, bins.next,
                          self.origin, self.inv_h, self.reach, self.rho, self.dirs, self.box_hi, self.dirty,
                          state.particle_surface_area], device=self.device)


MAX_LINKS = 16
"""Skin neighbours a particle keeps (``skin_links``); one with more conducts to none (``over``), so that every link
stays in both particles' lists."""


@wp.kernel
def skin_links(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
               head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
               reach: int, link2: float, patch: wp.array(dtype=wp.float32), links: wp.array2d(dtype=wp.int32),
               over: wp.array(dtype=wp.int32), overflows: wp.array(dtype=wp.int32)):
    """The skin neighbours of every skin particle (a fixed particle with a patch): the skin particles closer than
    √``link2`` [m], into ``links`` (capacity, MAX_LINKS) int32, −1 after the last. A particle with more than
    MAX_LINKS is marked in ``over`` and counted in ``overflows[0]`` (particle-substeps; a diagnostic)."""
    i = wp.tid()
    if i >= count[0]:
        return
    over[i] = 0
    n = int(0)
    if is_fixed(phase[i]) and patch[i] > 0.0:
        xi = x[i]
        c = cell_in(head, xi, origin, inv_h)
        at = first_in_block(c, reach, head, nxt)
        while at[1] >= 0:
            j = at[1]
            if j != i and j < count[0] and is_fixed(phase[j]) and patch[j] > 0.0:
                d = x[j] - xi
                dd = wp.dot(d, d)
                if dd < link2 and dd > 0.0:
                    if n < MAX_LINKS:
                        links[i, n] = j
                    n += 1
            at = next_in_block(c, at, reach, head, nxt)
    if n > MAX_LINKS:
        over[i] = 1
        wp.atomic_add(overflows, 0, 1)
        n = MAX_LINKS
    for k in range(n, MAX_LINKS):
        links[i, k] = -1


@wp.kernel
def skin_conduction(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                    links: wp.array2d(dtype=wp.int32), over: wp.array(dtype=wp.int32),
                    mass: wp.array(dtype=wp.float32), skin: wp.vec2, kappa: wp.vec2, g0: float,
                    src: wp.array(dtype=wp.float32), dst: wp.array(dtype=wp.float32)):
    """One explicit step of the skin's lateral conduction (``SkinConduction``): ``dst`` = ``src`` [J] plus the heat
    the skin particle i gets from every linked neighbour j (``skin_links``; none when either is ``over``),
    G_ij·(θ_j − θ_i) with θ = S/(m·c_skin) the skin's deficit below T_m [K] (``skin`` = k·(c_ice, c_solid)
    [J/(kg·K)]) and G_ij·dt = ``g0``·κ_ij/d_ij² (``g0`` = k²·V_0·dt_sub [m³·s], κ_ij the harmonic mean of the two
    conductivities ``kappa`` = (κ_ice, κ_solid) [W/(m·K)]). Each pair's exchange is limited to 1/12 of what
    would equalise the two (a light ice particle's small capacity cannot make the step unstable); the pair
    computes the same number from both sides, so the heat is conserved exactly."""
    i = wp.tid()
    if i >= count[0]:
        return
    s_i = src[i]
    dst[i] = s_i
    if over[i] != 0 or links[i, 0] < 0:
        return
    c_i = mass[i] * skin[1]
    k_i = kappa[1]
    if is_ice(phase[i]):
        c_i = mass[i] * skin[0]
        k_i = kappa[0]
    if c_i <= 0.0:
        return
    th_i = s_i / c_i
    xi = x[i]
    flow = float(0.0)
    for k in range(MAX_LINKS):
        j = links[i, k]
        if j < 0:
            break
        if over[j] == 0:
            c_j = mass[j] * skin[1]
            k_j = kappa[1]
            if is_ice(phase[j]):
                c_j = mass[j] * skin[0]
                k_j = kappa[0]
            if c_j > 0.0:
                d = x[j] - xi
                dth = src[j] / c_j - th_i
                e = g0 * (2.0 * k_i * k_j / (k_i + k_j)) / wp.dot(d, d) * dth
                lim = wp.abs(dth) * c_i * c_j / (c_i + c_j) / 12.0
                flow += wp.clamp(e, -lim, lim)
    dst[i] = s_i + flow


class SkinConduction:
    """Lateral conduction in the skin that holds a dry patch's cold (``particle_surface_heat``), so the cold a dry
    patch stores reaches the water on its neighbours as conduction in the deposit and the branch carries it.

    Why: in a storm a glaze deposit's temperature evens out across the surface (over the rivulet spacing s ≈ 5 mm,
    s²/α_ice ≈ 20 s, a small part of a storm of hours), so the whole surface's heat loss freezes the water, where
    it runs: Makkonen's (2000) heat-limited wet growth. The skin is the fixed particles that own a patch, its heat
    capacity k·m·c (the store's, module docstring), its conductance between touching neighbours G_ij =
    k²·κ_ij·V_0/d_ij² (V_0 = 4πr_d³/3), so that on a square or cubic lattice of touching particles (d = 2r_d) of
    mass ρV_0 the deficit θ = S/(k·m·c) diffuses with k·α (α = κ/(ρc)): the conduction of the storm at its
    time-lapse k, as ``conduction/crank_nicolson`` scales the air's and the branch's diffusivity (docs/ice.md,
    Time-lapse). A closer packing links more neighbours (up to 12 in 3-D, 6 on a sheet): up to 2× (1.5× on a
    sheet) the lattice's diffusivity. Neighbours are the fixed particles closer than 1.2·2r_d.

    Explicit, ``steps`` substeps of dt/steps per freeze substep, an even number (the store → ``tmp`` → the store),
    chosen at assembly so that dt_sub·12·k·α_max/(2r_d)² ≤ 1/2 (stable for particles of full mass; the pair limit
    keeps lighter ones stable). The neighbours are found once per freeze substep (``skin_links``: the positions and
    phases do not change between the sub-steps), at most ``MAX_LINKS`` each; a particle with more (overlapping
    particles) conducts to none that substep, and ``overflows`` counts it."""

    LINK = 1.2
    """Skin neighbours are closer than this × 2·r_d [1]."""

    def __init__(self, ctx, time_lapse: float, skin: wp.vec2, dt: float):
        mats = ctx.materials
        r = ctx.particle_radius
        d0 = 2.0 * r
        self.device = ctx.device
        self.skin = skin
        self.kappa = wp.vec2(mats.ice.conductivity, mats.solid.conductivity)
        alpha = max(mats.ice.diffusivity, mats.solid.diffusivity)
        self.diffusivity = time_lapse * alpha  # the skin's fastest (lattice) diffusivity [m²/s]
        n = max(1, int(math.ceil(2.0 * 12.0 * dt * self.diffusivity / d0**2)))
        self.steps = n + (n % 2)
        self.g0 = time_lapse**2 * (4.0 / 3.0 * math.pi * r**3) * dt / self.steps
        self.link2 = (self.LINK * d0) ** 2
        g = ctx.grid
        self.reach = max(1, int(math.ceil(self.LINK * d0 / g.cell_size)))
        self.origin = wp.vec3(*g.origin)
        self.inv_h = 1.0 / g.cell_size
        self.overflows = wp.zeros(1, dtype=wp.int32, device=ctx.device)  # particle-substeps over MAX_LINKS [1]

    def borrow(self, state, holder) -> None:
        """In setup: the ping-pong store (float32 (capacity,)), the links (int32 (capacity, MAX_LINKS)) and the
        overflow marks (int32 (capacity,)) from the scratch pool: their contents live only within a step."""
        n = max(1, state.capacity)
        self.tmp = state.scratch.borrow(holder, (n,), wp.float32, name="skin.store")
        self.links = state.scratch.borrow(holder, (n, MAX_LINKS), wp.int32, name="skin.links")
        self.over = state.scratch.borrow(holder, (n,), wp.int32, name="skin.over")

    def step(self, state, bins) -> None:
        """The links, then ``steps`` explicit conduction steps of the store, ping-ponging through ``tmp``."""
        wp.launch(skin_links, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_phase, state.particle_count, bins.head, bins.next,
                          self.origin, self.inv_h, self.reach, self.link2, state.particle_surface_area, self.links,
                          self.over, self.overflows], device=self.device)
        a, b = state.particle_surface_heat, self.tmp
        for _ in range(self.steps):
            wp.launch(skin_conduction, dim=state.capacity,
                      inputs=[state.particle_x, state.particle_phase, state.particle_count, self.links, self.over,
                              state.particle_mass, self.skin, self.kappa, self.g0, a, b], device=self.device)
            a, b = b, a
