"""The fields of the surface film (docs/film.md): per fixed particle, its surface element's film."""

from __future__ import annotations

import warp as wp

from glaze_core import FieldSpec
from glaze_core.physics import T_MELT

FILM_FIELDS = (
    FieldSpec("particle_film_mass", "particle", wp.float64, "kg",
              "fixed particles (film/lubrication): the water of the film on the particle's surface element"),
    FieldSpec("particle_film_heat", "particle", wp.float64, "J",
              "fixed particles (film/lubrication): the film's enthalpy relative to liquid water at T_m, "
              "m·c_w·(T − T_m)"),
    FieldSpec("particle_film_ice", "particle", wp.float64, "kg",
              "fixed particles (film/lubrication): ice the film froze on the element, not yet a particle (a whole "
              "particle's mass of it moves to particle_deposit and becomes an ICE particle)"),
    FieldSpec("particle_film_velocity", "particle", wp.vec3, "m/s",
              "fixed particles (film/lubrication): the film's depth-averaged velocity in the last flow substep"),
    FieldSpec("particle_film_normal", "particle", wp.vec3, "1",
              "fixed particles (film/lubrication): the surface element's unit normal (0: buried)"),
    FieldSpec("particle_film_base", "particle", wp.vec4, "m",
              "fixed particles (film/lubrication): xyz the substrate point the element's ice grew from, w the "
              "thickness of that ice B"),
    FieldSpec("particle_film_T", "particle", wp.float32, "K",
              "fixed particles (film/lubrication): the element's surface temperature (T_m wet, below when dry)",
              fill=T_MELT),
)
