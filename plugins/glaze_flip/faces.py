"""The two walks over the MAC faces of the liquid cells, written once for every FLIP stage that updates faces.

Both run over the liquid list ``cells[0:count]`` (flat cell indices, ``cell_liquid_list``) with a grid stride and
hand each face to a stage's ``@wp.func`` together with the face array of its axis (u, v or w), so the per-axis
dispatch of the staggered grid is written here only:

- :func:`liquid_face_kernel`: every face of a liquid cell once (its low faces, and its high faces that border air:
  ``common.liquid_owns_face``) — body forces, adhesion;
- :func:`interior_face_kernel`: the faces between two liquid cells (a liquid cell's low face whose low neighbour is
  liquid) — the viscosity sweep and its copy back.

A stage's ``face_op`` takes its own parameters as one ``wp.struct`` (``Args``); the kernels are built once per
(function, struct), when the pipeline is assembled. (This module evaluates its annotations at definition time, so
the closure's ``Args`` types the kernel argument.)
"""

import warp as wp

from .common import LIQUID, axis_step, kind_at, liquid_owns_face, unflatten
from .fields import FaceMarks

_KERNELS: dict = {}

F3 = wp.array3d(dtype=wp.float32)
I3 = wp.array3d(dtype=wp.int32)
I1 = wp.array(dtype=wp.int32)
M3 = FaceMarks


def liquid_face_kernel(face_op, Args):
    """Kernel over the faces of the liquid cells, each once: ``face_op(face, mass, kind, open_walls, axis, f, args)``
    on face f (index in the face array ``face`` of ``axis``; ``mass`` the face marks of that axis, ``face_mark_*``).

    Launch inputs: ``cells, count, kind, open_walls, u, v, w, mu, mv, mw, args, stride``."""
    key = ("liquid", face_op, Args)
    if key in _KERNELS:
        return _KERNELS[key]

    @wp.kernel(module="unique")
    def over_liquid_faces(cells: I1, count: I1, kind: I3, open_walls: I1, u: F3, v: F3, w: F3, mu: M3, mv: M3,
                          mw: M3, args: Args, stride: int):
        for a in range(wp.tid(), count[0], stride):
            c = unflatten(cells[a], kind.shape[1], kind.shape[2])
            ow = open_walls[0]
            for axis in range(3):
                for side in range(2):
                    f = c + axis_step(axis, side)
                    if liquid_owns_face(kind, ow, c, axis, side):
                        if axis == 0:
                            face_op(u, mu, kind, ow, 0, f, args)
                        elif axis == 1:
                            face_op(v, mv, kind, ow, 1, f, args)
                        else:
                            face_op(w, mw, kind, ow, 2, f, args)

    _KERNELS[key] = over_liquid_faces
    return over_liquid_faces


def interior_face_kernel(face_op, Args):
    """Kernel over the faces between two liquid cells: ``face_op(face, mass, other, axis, f, args)`` on the low face
    f of a liquid cell whose low neighbour is liquid (``other``: a second face array of that axis, e.g. scratch).

    Launch inputs: ``cells, count, kind, open_walls, u, v, w, mu, mv, mw, ou, ov, ow, args, stride``."""
    key = ("interior", face_op, Args)
    if key in _KERNELS:
        return _KERNELS[key]

    @wp.kernel(module="unique")
    def over_interior_faces(cells: I1, count: I1, kind: I3, open_walls: I1, u: F3, v: F3, w: F3, mu: M3, mv: M3,
                            mw: M3, ou: F3, ov: F3, ow: F3, args: Args, stride: int):
        for a in range(wp.tid(), count[0], stride):
            c = unflatten(cells[a], kind.shape[1], kind.shape[2])
            walls = open_walls[0]
            for axis in range(3):
                lo = c - axis_step(axis, 1)
                if kind_at(kind, walls, lo[0], lo[1], lo[2]) == LIQUID:
                    if axis == 0:
                        face_op(u, mu, ou, 0, c, args)
                    elif axis == 1:
                        face_op(v, mv, ov, 1, c, args)
                    else:
                        face_op(w, mw, ow, 2, c, args)

    _KERNELS[key] = over_interior_faces
    return over_interior_faces
