"""Field catalogue: every array a stage may read or write, with its unit, shape and dtype.

A field is declared once (by the core or by a plugin's ``glaze_fields`` hook) and
allocated only when a selected stage or the scene names it, so a scene without a
thermal stage holds no temperature arrays.

Locations and the shape they give (grid ``(nx, ny, nz)``, particle store capacity ``P``):

- ``particle``: ``(P,)``, one entry per particle slot; slots ``>= particle_count[0]`` are free.
- ``cell``: ``(nx, ny, nz)``, cell centres.
- ``face_x`` / ``face_y`` / ``face_z``: ``(nx+1, ny, nz)`` / ``(nx, ny+1, nz)`` / ``(nx, ny, nz+1)``,
  the faces of a MAC grid normal to that axis.
- ``global``: ``(1,)``, one value for the whole scene (a counter, an accumulator).

A field that more than one plugin reads or writes (or that the core itself reads) is declared
here in :data:`CORE_FIELDS`, so that no plugin depends on another one's declarations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import warp as wp

LOCATIONS = ("particle", "cell", "face_x", "face_y", "face_z", "global")


@dataclass(frozen=True)
class FieldSpec:
    """Declaration of one field.

    ``dtype`` is a Warp scalar or vector type; ``unit`` an SI unit string (``"K"``,
    ``"m/s"``, ``"1"`` for dimensionless, ``"enum"`` for codes); ``fill`` the value a
    freshly allocated field holds.
    """

    name: str
    location: str
    dtype: Any
    unit: str
    description: str
    fill: float = 0.0

    def __post_init__(self) -> None:
        if self.location not in LOCATIONS:
            raise ValueError(f"field {self.name!r}: location must be one of {LOCATIONS}, got {self.location!r}")

    def shape(self, grid_shape: tuple[int, int, int], capacity: int) -> tuple[int, ...]:
        """Array shape of this field for a grid and a particle-store capacity."""
        nx, ny, nz = grid_shape
        return {
            "particle": (capacity,),
            "cell": (nx, ny, nz),
            "face_x": (nx + 1, ny, nz),
            "face_y": (nx, ny + 1, nz),
            "face_z": (nx, ny, nz + 1),
            "global": (1,),
        }[self.location]

    def doc(self) -> str:
        """One line for docs and ``glaze plugins``: name, unit, location, dtype, description."""
        return f"{self.name} [{self.unit}] ({self.location}, {wp.types.type_repr(self.dtype)}): {self.description}"


CORE_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec("particle_x", "particle", wp.vec3, "m", "particle positions"),
    FieldSpec("particle_v", "particle", wp.vec3, "m/s", "particle velocities"),
    FieldSpec("particle_T", "particle", wp.float32, "K", "particle temperatures"),
    FieldSpec("particle_phase", "particle", wp.int32, "enum",
              "particle phase: 0 supercooled, 1 water, 2 ice, 3 solid (glaze_core.phases)"),
    FieldSpec("particle_id", "particle", wp.int32, "1",
              "persistent particle id: unique in a run, kept through compaction and resume (-1 = unassigned slot)",
              fill=-1.0),
    FieldSpec("particle_next_id", "global", wp.int32, "1", "the id the next created particle gets"),
    FieldSpec("cell_T", "cell", wp.float32, "K", "temperature of the grid medium (air) in each cell"),
    FieldSpec("cell_T_fixed", "cell", wp.uint8, "1",
              "1 where the cell temperature is a held (Dirichlet) boundary value, 0 where it evolves"),
    FieldSpec("cell_phi", "cell", wp.float32, "m",
              "signed distance to the surface where held temperatures apply: < 0 in free cells, > 0 in held ones"),
    # Shared by several plugins (flip and ice write them; the core's particle store reads them), so declared here.
    FieldSpec("particle_mass", "particle", wp.float32, "kg",
              "mass a particle stands for (a rain particle carries a share of its drop; solids: rho*4/3*pi*r^3); "
              "the particle store adds the mass of removed particles to particles_removed_mass"),
    FieldSpec("particles_removed", "global", wp.int32, "1",
              "particles removed from the store since the start of the run (left the domain, ...)"),
    FieldSpec("particles_removed_mass", "global", wp.float32, "kg",
              "mass of the removed particles (accumulated when a particle_mass field is allocated)"),
    FieldSpec("particles_removed_heat", "global", wp.vec4d, "kg, kg*K",
              "removed particles (left the domain): (mass, Σ m·T) of the liquid, then (mass, Σ m·T) of the ice; "
              "accumulated by the core's ParticleCompactor (when allocated: glaze_ice's emit lists it), read by the ice_ledger's energy and mass terms"),
    # glaze_flip's stages read and write it; glaze_ice's builders place their film at 0
    FieldSpec("particle_in_flight", "particle", wp.int32, "1",
              "1 for a rain drop in flight (ballistic: gravity and drag, swept contact; not on the grid), 0 for "
              "liquid that has joined the film (P2G, G2P and the grid advection move it). A new particle starts at "
              "the fill 1 (the emitter resets new slots to it); scene builders place their liquid at 0",
              fill=1),
    # glaze_ice's layer growth writes it; glaze_surface's meshes read it
    FieldSpec("particle_deposit", "particle", wp.float32, "kg",
              "fixed particles (freeze/heat_balance with growth = \"layer\"): ice frozen onto the particle's patch, at "
              "T_m, not yet a particle of its own (it becomes one at a full particle's mass; freeze.layer)"),
)
