"""The freeze kernel: contact, the heat balance, the criterion, melting and latent heat (``FreezeStage``), over one
constants struct (:class:`FreezeConstants`) instead of loose scalars.

:func:`make_freeze_kernel` builds it at assembly with the stage's criterion and its balance law fused in
(:mod:`glaze_ice.freeze.laws`), once per pair (cached); the formulas are :mod:`glaze_ice.freeze.physics`'.
"""

from __future__ import annotations

import warp as wp

from glaze_core.gridfuncs import cell_in
from glaze_core.neighbours import nearest_fixed, nearest_fixed_index
from glaze_core.phases import ICE, SUPERCOOLED, WATER

from .physics import T_MELT, is_liquid, is_solid, kirchhoff_latent, paper_heat_balance


@wp.struct
class FreezeConstants:
    """The freezing stage's constants for a run (float32 unless said; set once in the stage's setup).

    ``origin`` [m] and ``inv_h`` [1/m]: the grid's (cell of a position); ``contact2`` [m²]: the squared contact
    distance; ``dt`` [s]: the substep; ``Qi`` = −π·L_e·h_v·Δρ_v and ``q_vapour`` = L_e·h_v·Δρ_v [W/m²] and ``h_a``
    [W/(m²·K)] (k times: the time-lapse); ``area`` = 4πr_d² [m²]; ``L_f`` [J/kg]; ``c_ice``, ``c_liq`` [J/(kg·K)];
    ``C_cell`` = ρc_air·h³ [J/K]; ``convective`` (int32, 1: ice takes up the heat of a warm cell) and
    ``latent_to_air`` (int32, 1: freezing's latent heat goes into the cell); ``crit``: the criterion's constants;
    ``skin`` = k·(c_ice, c_solid) [J/(kg·K)]: the cold a dry patch's skin holds (``surface``); ``lapse``: k [1]."""

    origin: wp.vec3
    inv_h: float
    contact2: float
    dt: float
    Qi: float
    q_vapour: float
    h_a: float
    area: float
    L_f: float
    c_ice: float
    c_liq: float
    C_cell: float
    convective: int
    latent_to_air: int
    crit: wp.vec4
    skin: wp.vec2
    lapse: float


_FREEZE_KERNELS: dict = {}


def make_freeze_kernel(criterion, balance):
    """The freeze kernel with ``criterion(cooling, T_particle, T_air, c: vec4) -> int`` and the balance law
    ``balance`` (a :class:`~glaze_ice.freeze.laws.BalanceLaw`: its ``gather`` and its ``surface`` flag) fused in,
    and the phase commit.

    Built once per pair (cached), at pipeline assembly; a third-party criterion is any ``@wp.func`` with that
    signature."""
    key = (criterion, balance.gather, balance.surface)  # the functions themselves: two plugins' laws stay apart
    if key in _FREEZE_KERNELS:
        return _FREEZE_KERNELS[key]
    gather = balance.gather
    surface = bool(balance.surface)  # a constant of the kernel: the patches' gain and stores are used

    @wp.kernel(module="unique")
    def freeze_particles(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), T: wp.array(dtype=wp.float32),
                         phase: wp.array(dtype=wp.int32), mass: wp.array(dtype=wp.float32),
                         cooling: wp.array(dtype=wp.float32), count: wp.array(dtype=wp.int32),
                         head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32),
                         cell_T: wp.array3d(dtype=wp.float32), fixed_cell: wp.array3d(dtype=wp.uint8),
                         k: FreezeConstants, gain: wp.array(dtype=wp.float32),
                         surface_store: wp.array(dtype=wp.float32), deposit: wp.array(dtype=wp.float32),
                         new_phase: wp.array(dtype=wp.int32), ledger: wp.array(dtype=wp.float64)):
        i = wp.tid()
        if i >= count[0]:
            return
        ph = phase[i]
        g = float(0.0)
        if surface:
            g = gain[i]  # this substep's share of the wetted surface's heat loss [J/m²] (surface_heat_to_liquid)
            gain[i] = 0.0
            if is_liquid(ph):
                surface_store[i] = 0.0  # only fixed particles hold a store (a melted one's is dropped)
        new_phase[i] = ph
        if is_solid(ph):
            return
        xi = x[i]
        c = cell_in(head, xi, k.origin, k.inv_h)
        T_air = cell_T[c[0], c[1], c[2]]
        held = fixed_cell[c[0], c[1], c[2]] != wp.uint8(0)
        m = mass[i]
        area = k.area
        dt = k.dt
        if is_liquid(ph):
            attached = int(0)
            if nearest_fixed(xi, x, phase, head, nxt, k.origin, k.inv_h)[3] < k.contact2:
                attached = 1
            if attached != 0:
                # eq. 9-11 with the surface at T_m: Qs + Qi [W/m^2]
                q = paper_heat_balance(k.h_a, T_air, k.Qi)
                cool = gather(cooling[i], q, dt, g)
                cooling[i] = cool
                wp.atomic_add(ledger, 6, wp.float64(m) * wp.float64(dt))  # attached mass-time [kg s]
                wp.atomic_add(ledger, 7, wp.float64(m) * wp.float64(-q) * wp.float64(dt))
                crit = k.crit
                seen = cool
                if surface:
                    seen = cool * crit[1] / m  # the surface balance freezes m·L_f: H_f scaled to this particle's mass
                if criterion(seen, T[i], T_air, crit) != 0:
                    new_phase[i] = ICE
                    v[i] = wp.vec3(0.0)
                    cooling[i] = 0.0
                    if surface:
                        spent = crit[0] * m / crit[1]  # H_f·m/m_0 [J/m²]: m·L_f with the physical H_f
                        wp.atomic_add(ledger, 10, wp.float64(spent) * wp.float64(area))  # surface heat spent [J]
                        n = nearest_fixed_index(xi, x, phase, head, nxt, k.origin, k.inv_h)
                        if n >= 0:  # what exceeds it goes back to the surface
                            wp.atomic_add(surface_store, n, (cool - spent) * area)
                    # latent heat at the particle's temperature (Kirchhoff): L_f + (c_liq - c_ice)(T - T_m),
                    # so that the enthalpy m(c (T - T_m) + L_f [liquid]) is conserved exactly
                    e = wp.float64(m) * wp.float64(kirchhoff_latent(T[i], k.L_f, k.c_liq, k.c_ice))
                    wp.atomic_add(ledger, 0, e)  # latent heat released by freezing [J]
                    wp.atomic_add(ledger, 4, wp.float64(1.0))
                    if k.latent_to_air != 0:
                        if held:
                            wp.atomic_add(ledger, 3, e)  # into the held (reservoir) cells
                        else:
                            wp.atomic_add(ledger, 2, e)  # into free cells
                            wp.atomic_add(cell_T, c[0], c[1], c[2], float(e) / k.C_cell)
                    else:
                        wp.atomic_add(ledger, 8, e)  # carried away by the surface flux Qs + Qi
                    return
            elif surface:
                # left the surface: the heat goes back to the nearest fixed particle, which gives it to the next
                # liquid covering it (none within the 3x3x3 cells: the particle keeps it)
                cool = cooling[i] + g
                n = nearest_fixed_index(xi, x, phase, head, nxt, k.origin, k.inv_h)
                if n >= 0 and cool > 0.0:
                    wp.atomic_add(surface_store, n, cool * area)
                    cool = 0.0
                cooling[i] = cool
            else:
                cooling[i] = 0.0
            if T[i] < T_MELT:
                new_phase[i] = SUPERCOOLED
            else:
                new_phase[i] = WATER
            return
        # ICE: melting / refreezing of the partly melted ice
        c_ice = k.c_ice
        L_f = k.L_f
        store = cooling[i] * area  # heat taken up towards melting [J]
        if T[i] > T_MELT:
            store += m * c_ice * (T[i] - T_MELT)
            T[i] = T_MELT
        flux = float(0.0)
        if k.convective != 0:
            flux = k.h_a * (T_air - T_MELT) * area * dt  # > 0: from the cell into the ice
            if flux < 0.0:
                flux = -wp.min(-flux, store)  # refreezing gives back at most what was stored
            store += flux
            if flux != 0.0:
                if held:
                    wp.atomic_add(ledger, 3, wp.float64(-flux))
                else:
                    wp.atomic_add(ledger, 2, wp.float64(-flux))
                    wp.atomic_sub(cell_T, c[0], c[1], c[2], flux / k.C_cell)
        if T[i] < T_MELT and store > 0.0:
            # ice below T_m first warms to T_m with the heat it takes up, then melts
            warm = wp.min(store, m * c_ice * (T_MELT - T[i]))
            T[i] = T[i] + warm / (m * c_ice)
            store -= warm
        dep = deposit[i]  # layer growth: the ice the particle holds below a particle's mass, at T_m, melts with it
        if store >= (m + dep) * L_f:
            new_phase[i] = WATER
            store = store - (m + dep) * L_f
            if dep > 0.0:
                mass[i] = m + dep
                deposit[i] = 0.0
            T[i] = T_MELT + store / ((m + dep) * k.c_liq)
            store = 0.0
            wp.atomic_add(ledger, 1, wp.float64(m + dep) * wp.float64(L_f))  # latent heat taken up by melting
            wp.atomic_add(ledger, 5, wp.float64(1.0))
        cooling[i] = store / area

    _FREEZE_KERNELS[key] = freeze_particles
    return freeze_particles


@wp.kernel
def commit_phase(new_phase: wp.array(dtype=wp.int32), phase: wp.array(dtype=wp.int32),
                 count: wp.array(dtype=wp.int32)):
    """The phases the freeze kernel decided (``new_phase``) become the particles' (after the patches saw both)."""
    i = wp.tid()
    if i < count[0]:
        phase[i] = new_phase[i]
