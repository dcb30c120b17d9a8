"""The freezing stage's laws: the surface balance, layer growth and the icicle's tip, each chosen by name.

``freeze/heat_balance`` takes three names from its config (``balance``, ``growth``, ``tip``, docs/freeze-laws.md)
and looks each up here among the laws every plugin registers through the hook ``glaze_freeze_laws``
(:mod:`glaze_ice.freeze.hookspecs`); glaze_ice registers its built-in laws the same way (:func:`builtin_laws`).
A law is a small record of ``@wp.func``\\ s with a documented signature; the kernel factories
(:mod:`glaze_ice.freeze.kernels`, :mod:`glaze_ice.freeze.layer`) fuse the chosen ones into the kernels at assembly,
once per combination, so a law costs nothing per step and a third-party law needs no kernel edit. No kernel
branches on a law's name or code: what differs between laws is in their functions and in their host flags
(``surface``, ``layer``, ``pendant``), which decide which launches a step makes and which fields are written.

The freezing *criterion* (when an attached liquid particle freezes whole) stays the stage's own ``criterion``
(``FreezeStage``): a stage implementation, ``heat_balance`` or ``threshold``, chosen by ``impl``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import warp as wp

from .physics import T_MELT


def no_constants(params, ctx) -> tuple[float, float, float, float]:
    """A law without constants: (0, 0, 0, 0)."""
    return (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class BalanceLaw:
    """Whose heat loss fills an attached liquid particle's freezing integral (eq. 14), ``balance = NAME``.

    ``gather(cooling: float, q: float, dt: float, gain: float) -> float``: the integral [J/m² of 4πr_d²] after this
    substep, from its value ``cooling``, the particle's own balance ``q`` = Qs + Qi [W/m²] (negative: it loses
    heat; :func:`~glaze_ice.freeze.physics.paper_heat_balance`), the substep ``dt`` [s] and ``gain`` [J/m²], the
    share of the wetted surface's loss the surface patches gave it this substep (0 unless ``surface``).

    ``surface``: the law needs the surface patches (``particle_surface_area``, the stores ``particle_surface_heat``,
    the dry skin's cold and its conduction; ``glaze_ice.freeze.surface``); layer growth needs it."""

    name: str
    gather: Any
    surface: bool
    doc: str = ""


@dataclass(frozen=True)
class GrowthLaw:
    """How the surface balance's heat loss makes ice, ``growth = NAME``.

    ``layer``: False — the covering liquid collects the loss and freezes whole by the stage's criterion (no
    function); True — each wet patch freezes its loss into its deposit below a particle's mass
    (``glaze_ice.freeze.layer``), the ice it freezes this substep given by
    ``freeze(heat: float, L_w: float, room: float) -> float`` [kg]: ``heat`` [J] the patch's loss plus its store,
    ``L_w`` [J/kg] what turns the water at its temperature into ice at T_m
    (:func:`~glaze_ice.freeze.physics.latent_enthalpy`), ``room`` [kg] the most the patch may freeze this substep
    (a tip's ice before its next particle; 1e30 elsewhere). The kernel takes that ice from the water (what the water
    cannot give stays in the store), spends ``ice·L_w`` of the heat and keeps the rest in the store, so any law
    conserves the enthalpy. Needs a ``surface`` balance."""

    name: str
    layer: bool
    freeze: Any = None
    doc: str = ""


@dataclass(frozen=True)
class TipLaw:
    """How an icicle's tip lengthens under layer growth, ``tip = NAME``.

    ``pendant``: False — the tip is dense (a full particle of ice each m_0 its patch freezes; no function is
    called); True — the tip holds a pendant drop below a particle's mass (``particle_pendant_mass``,
    ``particle_pendant_heat``) and makes its next particle, 2r_d below, once its patch has frozen the tip's ice,
    holding m_0 minus that ice of the drop's water. Its functions (``c``: the law's ``constants``):

    - ``ice(T_w: float, patch: float, m0: float, L_f: float, c_liq: float, c: wp.vec4) -> float``: the tip's ice
      [kg] before its next particle, for water at ``T_w`` [K] hanging from a patch of ``patch`` [m²], m0 a full
      particle's mass [kg]; ≤ 0: the tip is dense for that water; at most m0;
    - ``takes(T_drop: float, c: wp.vec4) -> int``: 1 where the tip takes a drop at ``T_drop`` [K] lighter than a
      particle into its pendant drop;
    - ``waits(store: float, c: wp.vec4) -> float``: the part of the patch's store [J] (its skin's stored cold)
      that waits while the tip grows (0: the store freezes the drop's water too).

    ``constants(params, ctx) -> (4 floats)``: ``c``, from the stage's parameters and context at assembly."""

    name: str
    pendant: bool
    ice: Any
    takes: Any
    waits: Any
    constants: Callable[[Any, Any], tuple[float, float, float, float]] = no_constants
    doc: str = ""


# -- the freezing criteria (the stages' own, ``FreezeStage.criterion``) ------------------------------------------------

@wp.func
def heat_balance_criterion(cooling: float, T_particle: float, T_air: float, c: wp.vec4) -> int:
    """Eq. 14: freeze when the attached cooling ∫|Qs+Qi|dt [J/m²] reaches H_f = c[0]."""
    if cooling >= c[0]:
        return 1
    return 0


@wp.func
def threshold_criterion(cooling: float, T_particle: float, T_air: float, c: wp.vec4) -> int:
    """Freeze an attached particle whose temperature is below T_freeze = c[0]."""
    if T_particle < c[0]:
        return 1
    return 0


# -- the built-in balance laws ----------------------------------------------------------------------------------------

@wp.func
def particle_gather(cooling: float, q: float, dt: float, gain: float) -> float:
    """The paper's rule: the particle's own cooling, max(0, −(Qs+Qi))·dt."""
    return cooling + wp.max(0.0, -q) * dt


@wp.func
def surface_gather(cooling: float, q: float, dt: float, gain: float) -> float:
    """The wetted surface's: the share of its loss the patches gave the particle."""
    return cooling + gain


# -- the built-in growth law ------------------------------------------------------------------------------------------

@wp.func
def layer_freeze(heat: float, L_w: float, room: float) -> float:
    """All of the heat freezes water, heat/L_w, up to ``room``."""
    return wp.min(heat / L_w, room)


# -- the built-in tip laws --------------------------------------------------------------------------------------------

@wp.func
def no_tip_ice(T_w: float, patch: float, m0: float, L_f: float, c_liq: float, c: wp.vec4) -> float:
    """A dense tip holds no sponge: no ice of its own."""
    return 0.0


@wp.func
def takes_no_drop(T_drop: float, c: wp.vec4) -> int:
    """A dense tip holds no pendant drop."""
    return 0


@wp.func
def nothing_waits(store: float, c: wp.vec4) -> float:
    """The store freezes the drop's water too."""
    return 0.0


@wp.func
def spongy_ice(T_w: float, patch: float, m0: float, L_f: float, c_liq: float, c: wp.vec4) -> float:
    """The dendrites' φ·m0, φ = c_liq·(T_m − T_w)/L_f: the part of water supercooled by T_m − T_w that freezes as it
    nucleates, warming the rest to T_m (≤ 0: water at T_m is not supercooled, the tip is dense)."""
    return c_liq * (T_MELT - T_w) / L_f * m0


@wp.func
def takes_supercooled(T_drop: float, c: wp.vec4) -> int:
    """Dendrites grow into supercooled water only."""
    if T_drop >= T_MELT:
        return 0
    return 1


@wp.func
def tube_ice(T_w: float, patch: float, m0: float, L_f: float, c_liq: float, c: wp.vec4) -> float:
    """The wall of 2r_d of Makkonen's tube, c[0]·patch (c[0] = 4·ρ_i·δ·r_d/W [kg/m²]: the tube δ thick and W wide,
    grown from the loss of the part ``patch`` of the drop's surface π·W²/2), at most m0; whatever T_w."""
    return wp.min(c[0] * patch, m0)


@wp.func
def takes_any_drop(T_drop: float, c: wp.vec4) -> int:
    """The tube grows round any water: the drop's own loss freezes the wall."""
    return 1


@wp.func
def store_waits(store: float, c: wp.vec4) -> float:
    """The tube grows from the drop's own loss: the skin's stored cold is ice below T_m, on which water freezes
    dense, not a tube into the drop, so it waits until the particle is a tip no more."""
    return store


def tube_constants(params, ctx) -> tuple[float, float, float, float]:
    """(4·ρ_i·δ·r_d/W [kg/m²], 0, 0, 0): the tube's wall per patch area (δ = ``tube_wall``, W = ``tube_width``)."""
    return (4.0 * ctx.materials.ice.density * params.tube_wall * ctx.particle_radius / params.tube_width,
            0.0, 0.0, 0.0)


def builtin_laws() -> list:
    """glaze_ice's own laws (registered through ``glaze_freeze_laws`` as a third party's are)."""
    return [
        BalanceLaw("particle", particle_gather, surface=False,
                   doc="the paper's: each attached liquid particle's own loss, reset when it detaches"),
        BalanceLaw("surface", surface_gather, surface=True,
                   doc="the wetted surface's, each fixed particle's patch of it, given to the liquid covering it "
                       "(Makkonen 2000)"),
        GrowthLaw("whole", layer=False, doc="the covering liquid freezes whole at its own m·L_f"),
        GrowthLaw("layer", layer=True, freeze=layer_freeze,
                  doc="each wet patch freezes its loss out of the water on it, below a particle's mass"),
        TipLaw("dense", pendant=False, ice=no_tip_ice, takes=takes_no_drop, waits=nothing_waits,
               doc="a full particle of ice each m_0 its patch freezes"),
        TipLaw("spongy", pendant=True, ice=spongy_ice, takes=takes_supercooled, waits=nothing_waits,
               doc="Maeno et al. 1994: dendrites grow into the supercooled pendant drop and hold its water"),
        TipLaw("tube", pendant=True, ice=tube_ice, takes=takes_any_drop, waits=store_waits, constants=tube_constants,
               doc="Makkonen 1988: a hollow tube of ice, tube_wall thick and tube_width wide, round the drop"),
    ]


KINDS = {BalanceLaw: "balance", GrowthLaw: "growth", TipLaw: "tip"}
"""A law's type -> the stage parameter that names it."""


def collect(registry) -> dict[str, dict[str, tuple[Any, str]]]:
    """Every registered law: ``kind -> name -> (law, plugin)``, from the hook ``glaze_freeze_laws`` of every plugin
    of ``registry``, in registration order. A law of no known type, or a name two plugins give the same kind, is a
    PluginError naming the plugin (the later of the two)."""
    from glaze_core.errors import PluginError

    out: dict[str, dict[str, tuple[Any, str]]] = {kind: {} for kind in KINDS.values()}
    if not hasattr(registry.pm.hook, "glaze_freeze_laws"):
        return out
    order = list(registry.plugins)  # registration order: the later of two plugins giving a name is the one named
    results = sorted(registry.call_each("glaze_freeze_laws"),
                     key=lambda r: order.index(r[0]) if r[0] in order else len(order))
    for plugin, laws in results:
        where = registry.plugins[plugin].distribution if plugin in registry.plugins else "?"
        for law in laws:
            kind = KINDS.get(type(law))
            if kind is None:
                raise PluginError(plugin, where, f"glaze_freeze_laws returned {law!r}, not a BalanceLaw, GrowthLaw "
                                                 f"or TipLaw of glaze_ice.freeze.laws")
            if law.name in out[kind]:
                raise PluginError(plugin, where, f"{kind} law {law.name!r} is already registered by plugin "
                                                 f"{out[kind][law.name][1]!r}")
            out[kind][law.name] = (law, plugin)
    return out


_TABLES: dict[int, tuple[Any, dict]] = {}


def registered(registry=None) -> dict[str, dict[str, tuple[Any, str]]]:
    """:func:`collect` of ``registry`` (default: the installed plugins' registry), once per registry."""
    from glaze_core.plugins import default_registry

    reg = registry or default_registry()
    held = _TABLES.get(id(reg))
    if held is None or held[0] is not reg:
        held = _TABLES[id(reg)] = (reg, collect(reg))
    return held[1]


def lookup(kind: str, name: str, registry=None):
    """The ``kind`` law (``"balance"``, ``"growth"``, ``"tip"``) named ``name``; a ValueError naming the parameter
    and the registered names when there is none (the config's error, exit 2)."""
    table = registered(registry)[kind]
    if name not in table:
        import difflib

        near = difflib.get_close_matches(name, list(table), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise ValueError(f"{kind} = {name!r} is no registered {kind} law (registered: {', '.join(sorted(table))}; "
                         f"a plugin adds one through glaze_freeze_laws, docs/freeze-laws.md){hint}")
    return table[name][0]
