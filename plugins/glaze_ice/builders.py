"""Scene builders of the glaze scenes: weather (air, rain, wind) plus solid objects as particles.

Every builder sets the air temperature of every cell (``cell_T``; held as a reservoir
when ``hold_air`` is on, the default: the open sky around a branch does not warm up from
a few drops freezing), places the object's particles as SOLID at ``T_solid`` with mass
ρ_solid·4/3·π·r_d³ (``materials.solid``), and publishes the weather as scene facts that
the ice stages use when their own parameters are left unset: ``T_air``, ``T_rain``,
``rain_rate``, ``wind``, ``up`` (+y).

- ``rain_box``: weather only, no object.
- ``cylinder``: a circular cylinder along z (a horizontal wire or branch in a 2-D x-y scene).
- ``branch``: tubes of one radius along one or more polylines (bent or forked branch).
- ``mesh``: particles sampled on (and inside) a closed triangle mesh from an OBJ file.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from glaze_core import ConfigError, SceneBuilder, SceneFacts, StageParams
from glaze_core.facts import fact_field
from glaze_core.model import Coordinate, Length, Position, Temperature, Velocity
from glaze_core.phases import SOLID
from glaze_core.physics import T_MELT

from . import geometry

def bad_param(name: str, message: str) -> ConfigError:
    """A scene parameter the builder rejects, named as in the file (``scene.params.radius``)."""
    return ConfigError("<scene>", [(f"scene.params.{name}", message)])


class WeatherParams(StageParams):
    T_air: float = Field(268.15, gt=150.0, le=400.0, description="air temperature [K]")
    T_solid: float | None = Field(None, gt=150.0, le=400.0, description="initial object temperature [K] "
                                                                        "(default T_air)")
    T_rain: float | None = Field(None, gt=150.0, le=400.0,
                                 description="rain temperature at the emitter [K] (default min(T_air, 273.15 − 2))")
    rain_rate: float = fact_field("rain_rate", 6.944e-6,
                                  description="rain rate R [m/s of water] (25 mm/h = 6.944e-6 m/s), 0..1e-4")
    wind: Velocity = Field((0.0, 0.0, 0.0), description="uniform wind velocity [m/s]")
    hold_air: bool = Field(True, description="hold every cell's air temperature (an infinite reservoir)")
    time_lapse: float | None = fact_field("time_lapse",
                                          description="storm compression k, 1..1e6: rain flux and every heat flux "
                                                      "run k times faster, so the freezing fraction is the storm's "
                                                      "(docs/ice.md, Time-lapse); unset: 1, real time [1]")
    spacing: float = Field(2.0, gt=0.5, le=4.0, description="solid sample spacing in particle radii [1]")
    layers: int = Field(0, ge=0, le=1000, description="solid sample layers below the surface (0 = filled) [1]")


class WeatherScene(SceneBuilder):
    """Weather only: uniform air temperature, published rain rate and wind, no object."""

    name = "rain_box"
    Params = WeatherParams
    provides = ("cell_T", "cell_T_fixed")

    def __init__(self, params):
        super().__init__(params)
        self._cache = None

    def facts(self) -> SceneFacts:
        p = self.params
        T_rain = p.T_rain if p.T_rain is not None else min(p.T_air, T_MELT - 2.0)
        return SceneFacts(T_air=p.T_air, T_rain=T_rain, rain_rate=p.rain_rate, wind=tuple(p.wind),
                          time_lapse=p.time_lapse)

    def solid_positions(self, ctx) -> np.ndarray:
        return np.zeros((0, 3))

    def sample_estimate(self, ctx) -> tuple[str, int]:
        """(the parameter that sets it, how many samples the object takes) before sampling it."""
        return "", 0

    def _solids(self, ctx) -> np.ndarray:
        if self._cache is None:
            param, n = self.sample_estimate(ctx)
            limit = max(4 * ctx.capacity, 50_000)  # samples outside the domain are dropped, so allow some
            if n > limit:
                raise bad_param(param, f"the object would take about {n:.3g} samples (more than "
                                       f"{limit} = max(4 × particles.capacity, 50000)); shrink it or coarsen it")
            pts = self.solid_positions(ctx)
            lo = np.asarray(ctx.grid.origin)
            hi = lo + np.asarray(ctx.grid.extent)
            inside = np.all((pts >= lo) & (pts < hi), axis=1)
            self._cache = pts[inside]
        return self._cache

    def particle_count(self, ctx) -> int:
        return len(self._solids(ctx))

    def build(self, state, ctx) -> None:
        p = self.params
        state.set_field("cell_T", np.full(ctx.grid.shape, p.T_air))
        state.set_field("cell_T_fixed", np.full(ctx.grid.shape, 1 if p.hold_air else 0, dtype=np.uint8))
        pts = self._solids(ctx)
        n = len(pts)
        if n:
            r = ctx.particle_radius
            m = ctx.materials.solid.density * 4.0 / 3.0 * math.pi * r**3
            state.set_particles(particle_x=pts, particle_v=np.zeros((n, 3)),
                                particle_T=np.full(n, p.T_solid if p.T_solid is not None else p.T_air),
                                particle_phase=np.full(n, int(SOLID)), particle_mass=np.full(n, m),
                                particle_cooling=np.zeros(n), particle_in_flight=np.zeros(n, dtype=np.int32))


class _ObjectScene(WeatherScene):
    provides = ("cell_T", "cell_T_fixed", "particle_x", "particle_v", "particle_T", "particle_phase",
                "particle_mass", "particle_cooling")


class CylinderParams(WeatherParams):
    centre: tuple[Coordinate, Coordinate] = Field(description="axis position (x, y) [m]; the axis runs along z")
    radius: Length(10.0) = Field(description="cylinder radius [m]")
    z_range: tuple[Coordinate, Coordinate] | None = Field(None, description="axial extent [m] (default: the whole domain)")


class CylinderScene(_ObjectScene):
    """A circular cylinder along z, sampled in rings (its surface is exact at the nominal radius)."""

    name = "cylinder"
    Params = CylinderParams

    def _z(self, g) -> tuple[float, float]:
        return self.params.z_range if self.params.z_range is not None else (g.origin[2], g.origin[2] + g.extent[2])

    def sample_estimate(self, ctx) -> tuple[str, int]:
        p, r = self.params, ctx.particle_radius
        if p.radius <= r:
            raise bad_param("radius", f"{p.radius} m must exceed the particle radius {r} m")
        z0, z1 = self._z(ctx.grid)
        return "radius", geometry.tube_estimate(abs(z1 - z0), p.radius, r, p.spacing * r, p.layers)

    def solid_positions(self, ctx) -> np.ndarray:
        p, g, r = self.params, ctx.grid, ctx.particle_radius
        z0, z1 = self._z(g)
        return geometry.sample_tube((p.centre[0], p.centre[1], z0), (p.centre[0], p.centre[1], z1), p.radius, r,
                                    p.spacing * r, p.layers)


class BranchParams(WeatherParams):
    polylines: list[Annotated[list[Position], Field(max_length=1000)]] = Field(min_length=1, max_length=64, description="branch axes: one or more polylines of "
                                                                  "points [m] (a fork: polylines sharing a point)")
    radius: Length(10.0) = Field(description="branch radius [m]")


class BranchScene(_ObjectScene):
    """A bent or forked branch: tubes of one radius along polylines, with rounded joints."""

    name = "branch"
    Params = BranchParams

    def sample_estimate(self, ctx) -> tuple[str, int]:
        p, r = self.params, ctx.particle_radius
        if p.radius <= r:
            raise bad_param("radius", f"{p.radius} m must exceed the particle radius {r} m")
        for k, poly in enumerate(p.polylines):
            if len(poly) < 2:
                raise bad_param(f"polylines[{k}]", "needs at least 2 points")
        return "polylines", geometry.polyline_estimate([np.asarray(q) for q in p.polylines], p.radius, r,
                                                       p.spacing * r, p.layers)

    def solid_positions(self, ctx) -> np.ndarray:
        p, r = self.params, ctx.particle_radius
        return geometry.sample_polyline([np.asarray(q) for q in p.polylines], p.radius, r, p.spacing * r, p.layers)


class MeshParams(WeatherParams):
    path: str = Field(min_length=1, max_length=4096, description="OBJ file (relative paths: to the working directory, then to "
                                                "this plugin's data folder)")
    scale: float = Field(1.0, ge=1.0e-9, le=1.0e3, description="scale applied to the mesh coordinates [1] (1e-9: a mesh in nm)")
    translate: Position = Field((0.0, 0.0, 0.0), description="offset added after scaling [m]")
    fill: bool = Field(True, description="also fill the inside of the (closed) mesh")


class MeshScene(_ObjectScene):
    """Particles sampled on and inside a triangle mesh read from an OBJ file."""

    name = "mesh"
    Params = MeshParams

    def _path(self) -> Path:
        p = Path(self.params.path)
        if p.is_file():
            return p
        q = Path(__file__).parent / "data" / p
        if q.is_file():
            return q
        raise bad_param("path", f"no such OBJ file {self.params.path!r}")

    def _mesh(self) -> tuple[np.ndarray, np.ndarray]:
        try:
            V, F = geometry.read_obj(self._path())
        except (ValueError, IndexError, OSError) as exc:
            raise bad_param("path", f"not a readable OBJ mesh: {exc}") from None
        if F.min() < 0 or F.max() >= len(V) or not np.isfinite(V).all():
            raise bad_param("path", "the OBJ mesh has faces naming missing vertices or non-finite coordinates")
        return V * self.params.scale + np.asarray(self.params.translate), F

    def sample_estimate(self, ctx) -> tuple[str, int]:
        V, F = self._mesh()
        return "scale", geometry.mesh_estimate(V, F, self.params.spacing * ctx.particle_radius, self.params.fill)

    def solid_positions(self, ctx) -> np.ndarray:
        V, F = self._mesh()
        return geometry.sample_mesh(V, F, self.params.spacing * ctx.particle_radius, self.params.fill)


class PlacedParams(WeatherParams):
    positions: list[Position] = Field(default_factory=list, max_length=100_000, description="particle positions [m]")
    phases: list[Literal["supercooled", "water", "ice", "solid"]] = Field(
        default_factory=list, max_length=100_000, description="phase of each particle (same length as positions)")
    temperatures: list[Temperature] = Field(default_factory=list, max_length=100_000, description="temperature of each particle [K] "
                                                                        "(empty: T_air)")
    velocities: list[Velocity] = Field(default_factory=list, max_length=100_000, description="velocity of each particle [m/s] (empty: 0)")


class PlacedScene(_ObjectScene):
    """Hand-placed particles (tests, small experiments); liquid particles carry ρ_w·4/3·π·r_d³."""

    name = "placed"
    Params = PlacedParams

    def __init__(self, params):
        super().__init__(params)
        n = len(params.positions)
        for name in ("phases", "temperatures", "velocities"):
            k = len(getattr(params, name))
            if k not in ((0, n) if name != "phases" else (n,)):
                raise bad_param(name, f"has {k} entries, positions has {n}")

    def particle_count(self, ctx) -> int:
        return len(self.params.positions)

    def build(self, state, ctx) -> None:
        p = self.params
        state.set_field("cell_T", np.full(ctx.grid.shape, p.T_air))
        state.set_field("cell_T_fixed", np.full(ctx.grid.shape, 1 if p.hold_air else 0, dtype=np.uint8))
        n = len(p.positions)
        if not n:
            return
        codes = np.array([("supercooled", "water", "ice", "solid").index(q) for q in p.phases], dtype=np.int32)
        r = ctx.particle_radius
        dens = np.array([ctx.materials.liquid.density, ctx.materials.liquid.density, ctx.materials.ice.density,
                         ctx.materials.solid.density])[codes]
        state.set_particles(particle_x=np.asarray(p.positions, float),
                            particle_v=np.asarray(p.velocities, float) if p.velocities else np.zeros((n, 3)),
                            particle_T=np.asarray(p.temperatures, float) if p.temperatures else np.full(n, p.T_air),
                            particle_phase=codes, particle_mass=dens * 4.0 / 3.0 * math.pi * r**3,
                            particle_cooling=np.zeros(n), particle_in_flight=np.zeros(n, dtype=np.int32))


BUILDERS = [WeatherScene, CylinderScene, BranchScene, MeshScene, PlacedScene]
