"""The surface film's kernels (docs/film.md): element geometry and links, landing water, the lubrication flux on
the element graph, the per-element heat balance and the hand-over of its ice to layer growth's placement.

Every kernel takes the run's constants as one :class:`FilmConstants` struct. Masses and heats are float64 so that
every transfer is exact to round-off; the balance itself (``physics.element_balance``) is float32.
"""

from __future__ import annotations

import warp as wp

from glaze_core.gridfuncs import cell_in, cell_of
from glaze_core.particles import remove_particle
from glaze_core.physics import SUPERCOOLED, T_MELT, WATER, is_fixed, is_liquid

from ..freeze.layer import FULL, LayerConstants, heat_into_cell, hollow_site, lattice_site
from ..freeze.surface import exposed_cap, first_in_block, next_in_block
from .physics import element_balance, film_velocity

MAX_LINKS = 16
"""Neighbour elements an element keeps (``element_links``); more are ignored (and counted)."""

LINK = 1.2
"""Elements are neighbours when closer than this × 2r_d [1] (a lattice's face neighbours, not its diagonals)."""

MIN_NORMALS = -0.5
"""Two elements are linked only if their normals' dot product exceeds this [1]: a plate's top and bottom faces
are not neighbours, its top and its rim are."""

# ledger slots (float64): 0 water impinged [kg], 1 its heat [J], 2 heat into free cells [J], 3 heat into held cells
# [J], 4 water joined from particles [kg], 5 its heat [J], 6 ice frozen [kg], 7 heat the film gave up [J],
# 8 of it to the air [J], 9 to the substrate [J], 10 links over MAX_LINKS, 11 ice handed to particles [kg]
LEDGER = 12


@wp.struct
class FilmConstants:
    """The run's constants for the film kernels (SI units)."""

    origin: wp.vec3  # grid origin [m]
    box_hi: wp.vec3  # the grid's far corner [m]
    inv_h: float  # 1 / cell size [1/m]
    cell_size: float  # [m]
    rho: float  # the cap radius of the patches, 2 r_d [m]
    reach: int  # cells a patch walk reaches (2ρ)
    link_reach: int  # cells a link walk reaches
    link2: float  # squared link distance [m²]
    contact2: float  # squared contact distance of landing water [m²]
    rho_w: float  # water density [kg/m³]
    mu: float  # water viscosity [Pa·s]
    rho_i: float  # ice density [kg/m³]
    L_f: float  # latent heat of fusion [J/kg]
    c_w: float  # water specific heat [J/(kg·K)]
    gravity: wp.vec3  # [m/s²]
    shear: wp.vec3  # air shear on the film's surface [Pa]
    dt: float  # the step [s]
    dt_flow: float  # a flow substep [s]
    h_c: float  # convective coefficient, times the time-lapse [W/(m²·K)]
    q_e: float  # evaporative loss at T_m, times the time-lapse [W/m²]
    k_ice: float  # ice conductivity, times the time-lapse [W/(m·K)]
    b0: float  # the substrate's ice-equivalent resistance [m]
    flux: wp.vec3  # the impinging water's mass flux vector, times the time-lapse [kg/(m²·s)]
    T_rain: float  # the impinging water's temperature [K]
    C_cell: float  # a cell's heat capacity [J/K]
    m0: float  # an ICE particle's mass [kg]
    m_w: float  # a liquid particle's mass [kg]
    drip_mass: float  # a pendant drop's water [kg]
    drip_diameter: float  # its diameter [m]
    shed_h: float  # a film thicker than this sheds a particle [m]
    shed_offset: float  # where the shed particle goes, along the normal from the element's centre [m]


@wp.kernel
def element_geometry(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                     head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), dirs: wp.array(dtype=wp.vec3),
                     c: FilmConstants, dirty: wp.array(dtype=wp.int32), area: wp.array(dtype=wp.float32),
                     normal: wp.array(dtype=wp.vec3), base: wp.array(dtype=wp.vec4)):
    """Every marked (``dirty``) particle's element: its patch's area [m²] and unit normal
    (``freeze.surface.exposed_cap``; 0 for a buried one or a particle that is not fixed); the mark is cleared. An
    element without a base yet (a SOLID or ICE particle the film did not grow) takes its own position, with no ice
    under it."""
    i = wp.tid()
    if i >= count[0] or dirty[i] == 0:
        return
    dirty[i] = 0
    area[i] = 0.0
    normal[i] = wp.vec3(0.0)
    if not is_fixed(phase[i]):
        return
    cap = exposed_cap(i, x, phase, count, head, nxt, c.origin, c.inv_h, c.reach, c.rho, dirs, c.box_hi)
    area[i] = cap[3]
    normal[i] = wp.vec3(cap[0], cap[1], cap[2])
    if base[i] == wp.vec4(0.0):
        base[i] = wp.vec4(x[i][0], x[i][1], x[i][2], 0.0)


@wp.kernel
def element_links(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), c: FilmConstants,
                  normal: wp.array(dtype=wp.vec3), links: wp.array2d(dtype=wp.int32),
                  ledger: wp.array(dtype=wp.float64)):
    """The neighbours of every fixed particle's element: the fixed particles closer than √``link2`` whose normals
    are within :data:`MIN_NORMALS` of its own (a buried one, normal 0, links to all), into ``links`` (capacity,
    MAX_LINKS), −1 after the last."""
    i = wp.tid()
    if i >= count[0]:
        return
    n = int(0)
    if is_fixed(phase[i]):
        xi = x[i]
        ci = cell_in(head, xi, c.origin, c.inv_h)
        at = first_in_block(ci, c.link_reach, head, nxt)
        while at[1] >= 0:
            j = at[1]
            if j != i and j < count[0] and is_fixed(phase[j]):
                d = x[j] - xi
                dd = wp.dot(d, d)
                if dd < c.link2 and dd > 0.0 and wp.dot(normal[i], normal[j]) > MIN_NORMALS:
                    if n < MAX_LINKS:
                        links[i, n] = j
                        n += 1
                    else:
                        wp.atomic_add(ledger, 10, wp.float64(1.0))
            at = next_in_block(ci, at, c.link_reach, head, nxt)
    for k in range(n, MAX_LINKS):
        links[i, k] = -1


@wp.func
def shadowed(i: int, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
             head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), c: FilmConstants,
             up: wp.vec3) -> bool:
    """True when the rain coming from direction ``up`` (unit, towards where it comes from) meets another fixed
    particle's ball (radius ρ) before it reaches element i: a march from i's point x_i + ρ·up along ``up`` in
    steps of ρ/2 to the grid's box, ignoring the particles within 2ρ of x_i (the element's own stretch of surface,
    whose bumps a grazing ray would clip)."""
    xi = x[i]
    p = xi + up * c.rho
    step = 0.5 * c.rho
    while p[0] >= c.origin[0] and p[1] >= c.origin[1] and p[2] >= c.origin[2] and p[0] <= c.box_hi[0] \
            and p[1] <= c.box_hi[1] and p[2] <= c.box_hi[2]:
        cp = cell_in(head, p, c.origin, c.inv_h)
        at = first_in_block(cp, c.reach, head, nxt)
        while at[1] >= 0:
            j = at[1]
            if j != i and j < count[0] and is_fixed(phase[j]):
                dj = x[j] - p
                di = x[j] - xi
                if wp.dot(dj, dj) < c.rho * c.rho and wp.dot(di, di) > 4.0 * c.rho * c.rho:
                    return True
            at = next_in_block(cp, at, c.reach, head, nxt)
        p = p + up * step
    return False


@wp.kernel
def impinge(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
            head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), area: wp.array(dtype=wp.float32),
            normal: wp.array(dtype=wp.vec3), c: FilmConstants, film_m: wp.array(dtype=wp.float64),
            film_H: wp.array(dtype=wp.float64), ledger: wp.array(dtype=wp.float64)):
    """The rain lands on every element facing it that no other part of the object shadows (:func:`shadowed`):
    max(0, −F·n)·A·dt [kg] at T_rain (``flux`` F [kg/(m²·s)]: Jones' flux along the rain's direction, straight
    lines; collection efficiency 1), with its enthalpy m·c_w·(T_rain − T_m)."""
    i = wp.tid()
    if i >= count[0] or area[i] <= 0.0:
        return
    w = wp.max(0.0, -wp.dot(c.flux, normal[i]))
    if w <= 0.0:
        return
    if shadowed(i, x, phase, count, head, nxt, c, -wp.normalize(c.flux)):  # w > 0: the flux is not zero
        return
    dm = wp.float64(w * area[i] * c.dt)
    dH = dm * wp.float64(c.c_w * (c.T_rain - T_MELT))
    film_m[i] = film_m[i] + dm
    film_H[i] = film_H[i] + dH
    wp.atomic_add(ledger, 0, dm)
    wp.atomic_add(ledger, 1, dH)


@wp.kernel
def join_film(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
              head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), T: wp.array(dtype=wp.float32),
              mass: wp.array(dtype=wp.float32), area: wp.array(dtype=wp.float32), c: FilmConstants,
              film_m: wp.array(dtype=wp.float64), film_H: wp.array(dtype=wp.float64), keep: wp.array(dtype=wp.int32),
              ledger: wp.array(dtype=wp.float64)):
    """A liquid particle within the contact distance of an element (a fixed particle with an area) joins the film of
    the nearest one: its mass and its enthalpy m·c_w·(T − T_m) go there, its mass is set to 0 and it is marked for
    removal (so nothing counts as removed)."""
    i = wp.tid()
    if i >= count[0] or not is_liquid(phase[i]) or mass[i] <= 0.0:
        return
    xi = x[i]
    ci = cell_in(head, xi, c.origin, c.inv_h)
    best = c.contact2
    k = int(-1)
    at = first_in_block(ci, c.link_reach, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j < count[0] and is_fixed(phase[j]) and area[j] > 0.0:
            d = x[j] - xi
            dd = wp.dot(d, d)
            if dd < best:
                best = dd
                k = j
        at = next_in_block(ci, at, c.link_reach, head, nxt)
    if k < 0:
        return
    m = wp.float64(mass[i])
    H = m * wp.float64(c.c_w * (T[i] - T_MELT))
    wp.atomic_add(film_m, k, m)
    wp.atomic_add(film_H, k, H)
    wp.atomic_add(ledger, 4, m)
    wp.atomic_add(ledger, 5, H)
    mass[i] = 0.0
    remove_particle(keep, i)


@wp.kernel
def film_flow_velocity(count: wp.array(dtype=wp.int32), area: wp.array(dtype=wp.float32),
                       normal: wp.array(dtype=wp.vec3), film_m: wp.array(dtype=wp.float64), c: FilmConstants,
                       velocity: wp.array(dtype=wp.vec3)):
    """Every element's depth-averaged film velocity (``physics.film_velocity``) from its thickness h = m/(ρ_w·A) and
    the tangential parts of gravity and the air shear; 0 for a buried or dry element."""
    i = wp.tid()
    if i >= count[0]:
        return
    velocity[i] = wp.vec3(0.0)
    a = area[i]
    if a <= 0.0 or film_m[i] <= wp.float64(0.0):
        return
    n = normal[i]
    h = float(film_m[i]) / (c.rho_w * a)
    g_t = c.gravity - wp.dot(c.gravity, n) * n
    tau_t = c.shear - wp.dot(c.shear, n) * n
    velocity[i] = film_velocity(g_t, tau_t, h, c.rho_w, c.mu)


@wp.func
def outflow_weight(u: wp.vec3, d: wp.vec3, a: float) -> float:
    """The share of an element's outflow toward a linked element at offset ``d`` [m]: the film's velocity ``u``
    [m/s] along d (0 upstream); 1 for every link when the element has no area ``a`` (a buried element empties
    evenly)."""
    if a > 0.0:
        return wp.max(0.0, wp.dot(u, d)) / wp.length(d)
    return 1.0


@wp.kernel
def film_outflow(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), area: wp.array(dtype=wp.float32),
                 velocity: wp.array(dtype=wp.vec3), links: wp.array2d(dtype=wp.int32), c: FilmConstants,
                 src_m: wp.array(dtype=wp.float64), src_H: wp.array(dtype=wp.float64),
                 dst_m: wp.array(dtype=wp.float64), dst_H: wp.array(dtype=wp.float64)):
    """One upwind flow substep on the element graph (``dst`` holds a copy of ``src`` on entry): element i sends
    f·m_i, f = min(1, |ū_i|·dt_flow/√A_i), and the same share of its heat, to its downstream neighbours j (with an
    area), in proportion to max(0, ū_i·(x_j − x_i))/|x_j − x_i|; the last one takes the remainder, so the pieces sum
    to what left. A buried element (no area) sends all it holds to its neighbours with an area, equally. An element
    with no such neighbour keeps its water."""
    i = wp.tid()
    if i >= count[0]:
        return
    m = src_m[i]
    if m <= wp.float64(0.0):
        return
    a = area[i]
    u = velocity[i]
    frac = float(1.0)
    if a > 0.0:
        frac = wp.min(1.0, wp.length(u) * c.dt_flow / wp.sqrt(a))
        if frac <= 0.0:
            return
    total = float(0.0)
    last = int(-1)
    for k in range(MAX_LINKS):
        j = links[i, k]
        if j < 0:
            break
        if area[j] > 0.0:
            w = outflow_weight(u, x[j] - x[i], a)
            if w > 0.0:
                total += w
                last = j
    if last < 0:
        return
    out_m = m * wp.float64(frac)
    out_H = src_H[i] * wp.float64(frac)
    if frac >= 1.0:
        out_m = m
        out_H = src_H[i]
    left_m = out_m
    left_H = out_H
    for k in range(MAX_LINKS):
        j = links[i, k]
        if j < 0:
            break
        if area[j] > 0.0:
            w = outflow_weight(u, x[j] - x[i], a)
            if w > 0.0:
                pm = left_m
                pH = left_H
                if j != last:
                    share = wp.float64(w / total)
                    pm = out_m * share
                    pH = out_H * share
                left_m = left_m - pm
                left_H = left_H - pH
                wp.atomic_add(dst_m, j, pm)
                wp.atomic_add(dst_H, j, pH)
    wp.atomic_sub(dst_m, i, out_m)
    wp.atomic_sub(dst_H, i, out_H)


@wp.kernel
def freeze_elements(count: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.vec3), area: wp.array(dtype=wp.float32),
                    normal: wp.array(dtype=wp.vec3), cell_T: wp.array3d(dtype=wp.float32),
                    fixed_cell: wp.array3d(dtype=wp.uint8), c: FilmConstants, base: wp.array(dtype=wp.vec4),
                    film_m: wp.array(dtype=wp.float64), film_H: wp.array(dtype=wp.float64),
                    film_ice: wp.array(dtype=wp.float64), film_T: wp.array(dtype=wp.float32),
                    ledger: wp.array(dtype=wp.float64)):
    """Every wet element's heat balance over the step (``physics.element_balance``): the ice it freezes goes from
    its film to ``film_ice`` and thickens its ice by dm/(ρ_i·A) (``base.w``); the heat its film gave up,
    dm·L_f + H − H', into the air's cell (one cell out along its normal: convection and evaporation) and the
    substrate's (the cell of its base point: conduction through its ice, k_i/(B + b_0)), a held cell being a
    reservoir (``freeze.layer.heat_into_cell``). ``film_T`` [K]: the element's surface temperature."""
    i = wp.tid()
    if i >= count[0]:
        return
    a = area[i]
    m = film_m[i]
    if a <= 0.0 or m <= wp.float64(0.0):
        if a > 0.0:
            film_T[i] = T_MELT
        return
    nx, ny, nz = cell_T.shape[0], cell_T.shape[1], cell_T.shape[2]
    ca = cell_of(x[i] + normal[i] * c.cell_size, c.origin, c.inv_h, nx, ny, nz)
    b = base[i]
    cs = cell_of(wp.vec3(b[0], b[1], b[2]), c.origin, c.inv_h, nx, ny, nz)
    T_a = cell_T[ca[0], ca[1], ca[2]]
    T_s = cell_T[cs[0], cs[1], cs[2]]
    G_s = c.k_ice / wp.max(b[3] + c.b0, 1.0e-7)
    H = film_H[i]
    r = element_balance(float(m), float(H), a, c.dt, c.h_c, c.q_e, G_s, T_a, T_s, c.L_f, c.c_w)
    dm = wp.float64(r[0])
    H_new = wp.float64(r[1])
    if r[0] >= float(m):  # dry: all of it freezes (no float32 crumbs)
        dm = m
        H_new = wp.float64(0.0)
    film_T[i] = r[2]
    if dm > wp.float64(0.0):
        film_m[i] = m - dm
        film_ice[i] = film_ice[i] + dm
        base[i] = wp.vec4(b[0], b[1], b[2], b[3] + float(dm) / (c.rho_i * a))
        wp.atomic_add(ledger, 6, dm)
    film_H[i] = H_new
    released = dm * wp.float64(c.L_f) + H - H_new
    q_air = wp.float64(r[3])
    wp.atomic_add(ledger, 7, released)
    wp.atomic_add(ledger, 8, q_air)
    wp.atomic_add(ledger, 9, released - q_air)
    heat_into_cell(float(q_air), ca, cell_T, fixed_cell, c.C_cell, ledger)
    heat_into_cell(float(released - q_air), cs, cell_T, fixed_cell, c.C_cell, ledger)


@wp.kernel
def unbury_ice(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), phase: wp.array(dtype=wp.int32),
               area: wp.array(dtype=wp.float32), links: wp.array2d(dtype=wp.int32),
               film_ice: wp.array(dtype=wp.float64)):
    """A buried element (a fixed particle whose patch went to 0 under new ice) gives the film's ice it held below a
    particle's mass to its nearest linked element with an area, which places it as particles on the surface: ice
    below the outer surface that no particle will carry would leave a void in the deposit. Only buried elements
    give and only elements with an area take, so no element both gives and takes."""
    i = wp.tid()
    if i >= count[0] or area[i] > 0.0 or not is_fixed(phase[i]) or film_ice[i] <= wp.float64(0.0):
        return
    best = float(1.0e30)
    k = int(-1)
    for n in range(MAX_LINKS):
        j = links[i, n]
        if j < 0:
            break
        if area[j] > 0.0:
            d = x[j] - x[i]
            if wp.dot(d, d) < best:
                best = wp.dot(d, d)
                k = j
    if k >= 0:
        wp.atomic_add(film_ice, k, film_ice[i])
        film_ice[i] = wp.float64(0.0)


@wp.kernel
def hand_ice(count: wp.array(dtype=wp.int32), area: wp.array(dtype=wp.float32), c: FilmConstants,
             film_ice: wp.array(dtype=wp.float64), deposit: wp.array(dtype=wp.float32),
             ready: wp.array(dtype=wp.int32), ledger: wp.array(dtype=wp.float64)):
    """An element whose ice reached a full particle's mass m_0 moves exactly m_0 of it into its (empty)
    ``particle_deposit``; every element whose deposit is full is ``ready`` (1) for layer growth's placement
    (``freeze.layer.grow_particles``), which makes it an ICE particle at the patch's hollow site."""
    i = wp.tid()
    if i >= count[0]:
        return
    ready[i] = 0
    if area[i] <= 0.0:
        return
    m0 = wp.float64(c.m0)
    if deposit[i] == 0.0 and film_ice[i] >= m0:
        deposit[i] = c.m0
        film_ice[i] = film_ice[i] - m0
        wp.atomic_add(ledger, 11, m0)
    if deposit[i] >= c.m0 * (1.0 - FULL):
        ready[i] = 1


@wp.kernel
def mark_siteless(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), phase: wp.array(dtype=wp.int32),
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), dirs: wp.array(dtype=wp.vec3),
                  c: FilmConstants, lc: LayerConstants, film_ice: wp.array(dtype=wp.float64),
                  deposit: wp.array(dtype=wp.float32), ready: wp.array(dtype=wp.int32),
                  ledger: wp.array(dtype=wp.float64)):
    """A ready element with no site for its particle (the lattice's, or the hollow's, as ``grow_particles`` looks
    for them: hemmed in by the ice around it) takes its deposit back into its film ice and is marked −1, not ready:
    in layer growth's turn it would hold back every ready element within reach, which would wait for it for
    ever, and its ice would never become a particle. :func:`pass_siteless_ice` then hands its ice on."""
    i = wp.tid()
    if i >= count[0] or ready[i] != 1:
        return
    cap = exposed_cap(i, x, phase, count, head, nxt, c.origin, c.inv_h, lc.reach, lc.rho, dirs, lc.box_hi)
    lo = c.origin + wp.vec3(lc.margin)
    hi = lc.box_hi - wp.vec3(lc.margin)
    n = wp.vec3(cap[0], cap[1], cap[2])
    site = wp.vec4(0.0)
    if lc.lattice != 0:
        site = lattice_site(i, n, x, phase, count[0], head, nxt, c.origin, c.inv_h, lc.reach_touch, lc.rho, lo, hi)
    if site[3] == 0.0:
        site = hollow_site(i, n, x, phase, count[0], head, nxt, c.origin, c.inv_h, lc.reach_touch, lc.rho, dirs,
                           lo, hi)
    if cap[3] > 0.0 and site[3] != 0.0:
        return
    dep = wp.float64(deposit[i])
    deposit[i] = 0.0
    film_ice[i] = film_ice[i] + dep
    wp.atomic_add(ledger, 11, -dep)
    ready[i] = -1


@wp.kernel
def pass_siteless_ice(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32),
                      area: wp.array(dtype=wp.float32), links: wp.array2d(dtype=wp.int32),
                      ready: wp.array(dtype=wp.int32), film_ice: wp.array(dtype=wp.float64)):
    """An element with no site (``ready`` −1, :func:`mark_siteless`) gives its film ice to its nearest linked
    element with an area that has not been marked so, which places it where it can; only marked elements give and
    only unmarked ones take, so no element both gives and takes (the mass moves exactly); :func:`clear_siteless`
    unmarks them after."""
    i = wp.tid()
    if i >= count[0] or ready[i] != -1:
        return
    best = float(1.0e30)
    k = int(-1)
    for m in range(MAX_LINKS):
        j = links[i, m]
        if j < 0:
            break
        if area[j] > 0.0 and ready[j] != -1:
            d = x[j] - x[i]
            if wp.dot(d, d) < best:
                best = wp.dot(d, d)
                k = j
    if k >= 0:
        wp.atomic_add(film_ice, k, film_ice[i])
        film_ice[i] = wp.float64(0.0)


@wp.kernel
def clear_siteless(count: wp.array(dtype=wp.int32), ready: wp.array(dtype=wp.int32)):
    """The elements :func:`mark_siteless` marked are not ready (0) for layer growth's placement."""
    i = wp.tid()
    if i < count[0] and ready[i] == -1:
        ready[i] = 0


@wp.kernel
def inherit_base(x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                 made: wp.array(dtype=wp.int32), head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                 ready: wp.array(dtype=wp.int32), area: wp.array(dtype=wp.float32), c: FilmConstants,
                 base: wp.array(dtype=wp.vec4)):
    """A particle just made from a film's ice (the last ``made[0]`` slots) takes a base: the substrate point of its
    parent (the nearest ``ready`` element: layer growth places one particle within 3ρ at a time, at most ρ from its
    parent; else the nearest older fixed particle) and, as the thickness of the ice under it, the largest of the
    thicknesses of its parent and the surface elements it rests on (older fixed particles with an area closer than
    :data:`LINK` × 2r_d): it sits in a hollow above them all, on the ice of the thickest."""
    i = wp.tid()
    first = count[0] - made[0]
    if i >= count[0] or i < first:
        return
    xi = x[i]
    ci = cell_in(head, xi, c.origin, c.inv_h)
    best = float(1.0e30)
    k = int(-1)
    parent = int(0)
    under = float(0.0)
    at = first_in_block(ci, c.reach, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if j < first and is_fixed(phase[j]):
            d = x[j] - xi
            dd = wp.dot(d, d)
            r = int(0)
            if ready[j] != 0:
                r = 1
            if r > parent or (r == parent and dd < best):
                best = dd
                k = j
                parent = r
            if area[j] > 0.0 and dd < c.link2:
                under = wp.max(under, base[j][3])
        at = next_in_block(ci, at, c.reach, head, nxt)
    if k < 0:
        base[i] = wp.vec4(xi[0], xi[1], xi[2], 0.0)
        return
    b = base[k]
    base[i] = wp.vec4(b[0], b[1], b[2], wp.max(b[3], under))


@wp.kernel
def drip(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
         phase: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
         capacity: int, area: wp.array(dtype=wp.float32), normal: wp.array(dtype=wp.vec3),
         velocity: wp.array(dtype=wp.vec3), offsets: wp.array(dtype=wp.vec3), c: FilmConstants,
         film_m: wp.array(dtype=wp.float64), film_H: wp.array(dtype=wp.float64),
         tallies: wp.array(dtype=wp.float64)):
    """An element that faces down (its normal within 45° of gravity) and holds a pendant drop's water,
    ``drip_mass`` [kg], sheds it as ``len(offsets)`` liquid particles of a liquid particle's mass ``m_w`` (the
    ``offsets`` [m]: a packing of them in a ball of the drop's diameter, hung below the element's surface), at the
    film's temperature and velocity; the film keeps the rest. Mass is exact: the film gives n·m_w, in float64, of
    the float32 m_w the particles carry. Tallies: 0 drops shed, 1 drops the store had no room for."""
    i = wp.tid()
    if i >= count[0] or area[i] <= 0.0:
        return
    m = film_m[i]
    if m < wp.float64(c.drip_mass):
        return
    n = normal[i]
    down = wp.normalize(c.gravity)
    if wp.dot(n, down) < 0.7071067811865476:
        return
    k = offsets.shape[0]
    s = wp.atomic_add(count, 0, k)
    if s + k > capacity:
        wp.atomic_sub(count, 0, k)
        wp.atomic_add(tallies, 1, wp.float64(1.0))
        return
    out = wp.float64(k) * wp.float64(c.m_w)
    H = film_H[i]
    T_f = T_MELT + float(H / m) / c.c_w
    ph = WATER
    if T_f < T_MELT:
        ph = SUPERCOOLED
    centre = x[i] + down * (c.rho + 0.5 * c.drip_diameter)
    for j in range(k):
        x[s + j] = centre + offsets[j]
        v[s + j] = velocity[i]
        T[s + j] = T_f
        phase[s + j] = ph
        mass[s + j] = c.m_w
    film_m[i] = m - out
    film_H[i] = H - H * (out / m)
    wp.atomic_add(tallies, 0, wp.float64(1.0))


@wp.kernel
def shed_thick(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
               phase: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
               capacity: int, area: wp.array(dtype=wp.float32), normal: wp.array(dtype=wp.vec3),
               velocity: wp.array(dtype=wp.vec3), c: FilmConstants, film_m: wp.array(dtype=wp.float64),
               film_H: wp.array(dtype=wp.float64), tallies: wp.array(dtype=wp.float64)):
    """A film thicker than ``shed_h`` (h = m/(ρ_w·A)) that holds a liquid particle's mass, on an element that does
    not face down (those drip, :func:`drip`), sheds one liquid particle
    of mass m_w a step, along its element's normal just beyond the contact distance (so it does not join the film
    again where it is made), at the film's temperature and velocity: the water the film cannot hold becomes FLIP
    water again. The film gives exactly m_w. Tallies: 2 particles shed, 1 the store had no room for."""
    i = wp.tid()
    if i >= count[0] or area[i] <= 0.0:
        return
    m = film_m[i]
    if m < wp.float64(c.m_w) or float(m) < c.shed_h * c.rho_w * area[i]:
        return
    if wp.dot(normal[i], wp.normalize(c.gravity)) >= 0.7071067811865476:
        return  # a downward-facing element holds a pendant drop instead (drip)
    s = wp.atomic_add(count, 0, 1)
    if s >= capacity:
        wp.atomic_sub(count, 0, 1)
        wp.atomic_add(tallies, 1, wp.float64(1.0))
        return
    out = wp.float64(c.m_w)
    H = film_H[i]
    T_f = T_MELT + float(H / m) / c.c_w
    ph = WATER
    if T_f < T_MELT:
        ph = SUPERCOOLED
    x[s] = x[i] + normal[i] * c.shed_offset
    v[s] = velocity[i]
    T[s] = T_f
    phase[s] = ph
    mass[s] = c.m_w
    film_m[i] = m - out
    film_H[i] = H - H * (out / m)
    wp.atomic_add(tallies, 2, wp.float64(1.0))
