"""Shared helpers of the glaze-ice stages: scene facts, constants."""

from __future__ import annotations

T_MELT = 273.15  # K
L_FUSION = 333.4e3  # J/kg, latent heat of fusion of water (paper Table 2)
GRAVITY = 9.81  # m/s^2; "up" is +y in every glaze-ice stage (a 2-D scene is x-y, one cell thick in z)


def from_scene(value, ctx, key: str, param: str, default=None):
    """A stage parameter that may be left to the scene: the param if given, else the scene
    builder's published fact ``key`` (a field of ``glaze_core.facts.SceneFacts``), else ``default``; raises naming the parameter when
    none is available."""
    if value is not None:
        return value
    published = getattr(ctx.scene, key)
    if published is not None:
        return published
    if default is not None:
        return default
    raise ValueError(f"parameter {param!r} is not given and the scene builder publishes no {key!r}")


def ice_mass(state) -> float:
    """The ice of a state [kg]: the ICE particles' mass plus the deposits layer growth holds below a particle's
    mass (``particle_deposit``, when allocated) and the surface film's ice not yet a particle (``particle_film_ice``,
    film/lubrication; host, between steps)."""
    ph = state.live_particles("particle_phase")
    ice = float(state.live_particles("particle_mass").astype("float64")[ph == 2].sum())
    for name in ("particle_deposit", "particle_film_ice"):
        if state.has(name):
            ice += float(state.live_particles(name).astype("float64").sum())
    return ice


def liquid_mass(state) -> float:
    """The liquid water of a state [kg]: the liquid particles' mass plus the pendant drops spongy or tube tips hold below a
    particle's mass (``particle_pendant_mass``, when allocated) and the surface film (``particle_film_mass``,
    film/lubrication; host, between steps)."""
    ph = state.live_particles("particle_phase")
    liquid = float(state.live_particles("particle_mass").astype("float64")[ph <= 1].sum())
    for name in ("particle_pendant_mass", "particle_film_mass"):
        if state.has(name):
            liquid += float(state.live_particles(name).astype("float64").sum())
    return liquid
