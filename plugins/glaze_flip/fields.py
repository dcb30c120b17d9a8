"""Fields of the FLIP stages (declared through ``glaze_fields``), with cell-kind codes.

MAC grid (grid shape ``(nx, ny, nz)``, cell size h): ``face_u`` lives on the x-faces,
shape (nx+1, ny, nz), at positions origin + (i, j+½, k+½)·h; ``face_v`` on the y-faces
(nx, ny+1, nz) at (i+½, j, k+½)·h; ``face_w`` on the z-faces (nx, ny, nz+1) at
(i+½, j+½, k)·h. A face between a solid cell (or a closed domain wall) and anything
holds the solid's velocity, 0.
"""

from __future__ import annotations

import warp as wp

from glaze_core import FieldSpec

MARK_EMPTY = wp.constant(0)
MARK_LIQUID = wp.constant(1)
MARK_SOLID = wp.constant(-1)
"""Face marks P2G writes into ``face_mark_*`` (int8): a liquid face (a non-solid face of a LIQUID cell: it carries
the transferred velocity), a solid one (velocity held at 0) or an empty one. One byte per face: the later stages
read only which of the three a face is, never the mass weight itself, which P2G accumulates in ``face_*_p2g``
before that array receives the transferred velocity."""

FaceMarks = wp.array3d(dtype=wp.int8)
"""Kernel argument type of a ``face_mark_*`` field."""

AIR = wp.constant(0)
LIQUID = wp.constant(1)
SOLID_CELL = wp.constant(2)
KIND_NAMES = ("air", "liquid", "solid")

WALL_NAMES = ("x-", "x+", "y-", "y+", "z-", "z+")
"""Domain walls; bit ``2*axis + side`` of ``grid_open_walls`` is set for an open wall."""

_FACE = {"u": ("face_x", "x"), "v": ("face_y", "y"), "w": ("face_z", "z")}

FLIP_FIELDS: tuple[FieldSpec, ...] = (
    *(FieldSpec(f"face_{c}", loc, wp.float32, "m/s", f"MAC-grid velocity {ax}-component on the {ax}-faces")
      for c, (loc, ax) in _FACE.items()),
    *(FieldSpec(f"face_{c}_p2g", loc, wp.float32, "m/s",
                f"{ax}-face velocity as transferred by P2G, before forces and projection (FLIP's old velocity)")
      for c, (loc, ax) in _FACE.items()),
    *(FieldSpec(f"face_mark_{c}", loc, wp.int8, "enum",
                f"what each {ax}-face is after P2G: 1 liquid (a non-solid face of a LIQUID cell, holding the mass-"
                f"weighted velocity of the particles, or its cell's opposite face's if no particle reached it), "
                f"−1 solid (touching a solid cell or closed wall, or no open part with the level set: velocity 0), "
                f"0 empty")
      for c, (loc, ax) in _FACE.items()),
    *(FieldSpec(f"face_weight_{c}", loc, wp.float32, "1",
                f"open (non-solid) fraction w_f ∈ [0, 1] of each {ax}-face, from the solid's sub-cell geometry: 1 fully "
                f"open, 0 solid. The pressure operator of a LIQUID cell is A q_c = Σ_f w_f (q_c − q_n) with q_n = 0 "
                f"for AIR (Batty, Bertails & Bridson 2007 variational weights); written by the stage that builds the "
                f"solid geometry, read by projection when allocated (else 1 on every non-solid face)", fill=1.0)
      for c, (loc, ax) in _FACE.items()),
    FieldSpec("cell_solid_phi", "cell", wp.float32, "m",
              "signed distance from each cell centre to the solid (the union of the ICE and SOLID particles' "
              "spheres of radius r_d): > 0 outside, < 0 inside; capped at h − r_d (P2G with solid = 'levelset')",
              fill=1.0e3),
    FieldSpec("cell_kind", "cell", wp.int32, "enum", "cell classification: 0 air, 1 liquid, 2 solid"),
    FieldSpec("cell_p", "cell", wp.float32, "Pa", "pressure of the last projection in liquid cells (0 elsewhere)"),
    FieldSpec("cell_liquid_slot", "cell", wp.int32, "1",
              "position of each LIQUID cell in cell_liquid_list; meaningless for other cells"),
    FieldSpec("cell_liquid_list", "cell", wp.int32, "1",
              "compact list: entries [0, grid_liquid_cells[0]) of the flattened array hold the flat C-order indices "
              "of the LIQUID cells, by P2G's 8³-cell tiles in increasing tile index and in C order within a tile "
              "(deterministic); the rest is unused"),
    FieldSpec("grid_liquid_cells", "global", wp.int32, "1", "number of LIQUID cells (length of cell_liquid_list)"),
    FieldSpec("grid_open_walls", "global", wp.int32, "1",
              "bit mask of open domain walls: bit 2·axis + side (x-, x+, y-, y+, z-, z+); 0 = closed box"),
    *(FieldSpec(f"particle_apic_c{c}", "particle", wp.vec3, "1/s",
                f"APIC affine velocity: gradient ∇{c} of the {ax}-velocity component carried by each particle")
      for c, (_loc, ax) in _FACE.items()),
)

FACE_FIELDS = ("face_u", "face_v", "face_w")
FACE_P2G_FIELDS = ("face_u_p2g", "face_v_p2g", "face_w_p2g")
FACE_MARK_FIELDS = ("face_mark_u", "face_mark_v", "face_mark_w")
APIC_FIELDS = ("particle_apic_cu", "particle_apic_cv", "particle_apic_cw")
FACE_WEIGHT_FIELDS = ("face_weight_u", "face_weight_v", "face_weight_w")
LIST_FIELDS = ("cell_liquid_slot", "cell_liquid_list", "grid_liquid_cells")


def open_wall_mask(walls) -> int:
    """Bit mask of a list of wall names (``"x-"``, ``"y+"``...)."""
    mask = 0
    for w in walls:
        mask |= 1 << WALL_NAMES.index(w)
    return mask
