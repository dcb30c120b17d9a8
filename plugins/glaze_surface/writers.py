"""PLY and OBJ files of a frame: the phase surfaces (and, in PLY, the particles with their attributes).

Coordinates in metres, +y up (the scenes' ``up``). PLY (binary little-endian, Turk 1994
format): ``surfaces_NNNNNN.ply`` holds every phase's triangles with a per-face ``phase``
(0 ice, 1 liquid, 2 solid, in ``PHASE_CODES``), ``particles_NNNNNN.ply`` the particles as
vertices with ``phase`` (glaze_core.phases codes), ``temperature`` [K], ``mass`` [kg],
velocity ``vx, vy, vz`` [m/s] and ``id`` where the run stored them. OBJ:
``surfaces_NNNNNN.obj``, one object (``o ice``, ...) per phase.

Every file is written by glaze's file rule (``glaze_core.safe_files.writing``: complete or
absent, never over a file glaze did not write; ``rule`` passes ``owner``/``force`` on). A PLY's
header comment starts ``glaze`` and an OBJ's first line ``# glaze``: the marks by which glaze
knows its own files.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from glaze_core.safe_files import write_bytes

PHASE_CODES = {"ice": 0, "liquid": 1, "solid": 2}


def _ply_header(elements: list[tuple[str, int, list[tuple[str, str]]]], comment: str) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", f"comment {comment}"]
    for name, count, props in elements:
        lines.append(f"element {name} {count}")
        lines.extend(f"property {t} {p}" for t, p in props)
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def write_ply_mesh(path: Path, vertices: np.ndarray, faces: np.ndarray, face_phase: np.ndarray | None = None,
                   comment: str = "glaze surface, metres, +y up", **rule) -> Path:
    """A triangle mesh as binary PLY (``vertex``: x y z float32; ``face``: vertex_indices [+ phase uchar])."""
    v = np.ascontiguousarray(vertices, dtype="<f4").reshape(-1, 3)
    f = np.asarray(faces, dtype="<i4").reshape(-1, 3)
    fields = [("n", "u1"), ("idx", "<i4", (3,))] + ([("phase", "u1")] if face_phase is not None else [])
    rec = np.empty(len(f), dtype=fields)
    rec["n"] = 3
    rec["idx"] = f
    face_props = [("list uchar int", "vertex_indices")]
    if face_phase is not None:
        rec["phase"] = face_phase
        face_props.append(("uchar", "phase"))
    header = _ply_header([("vertex", len(v), [("float", "x"), ("float", "y"), ("float", "z")]),
                          ("face", len(f), face_props)], comment)
    return write_bytes(path, header + v.tobytes() + rec.tobytes(), "ply", **rule)


def combined(surfaces: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every phase's mesh in one vertex/face list, with the per-face phase code."""
    V, F, P, base = [], [], [], 0
    for name, s in surfaces.items():
        V.append(s.vertices)
        F.append(s.faces + base)
        P.append(np.full(len(s.faces), PHASE_CODES[name], np.uint8))
        base += len(s.vertices)
    if not V:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.uint8)
    return np.concatenate(V), np.concatenate(F), np.concatenate(P)


def write_ply_particles(path: Path, frame, **rule) -> Path:
    """The frame's particles as PLY vertices with their attributes (module docs)."""
    n = len(frame.x)
    cols = [("x", "<f4", frame.x[:, 0]), ("y", "<f4", frame.x[:, 1]), ("z", "<f4", frame.x[:, 2]),
            ("phase", "u1", frame.phase)]
    if frame.T is not None:
        cols.append(("temperature", "<f4", frame.T))
    if frame.mass is not None:
        cols.append(("mass", "<f4", frame.mass))
    if frame.v is not None:
        cols += [("vx", "<f4", frame.v[:, 0]), ("vy", "<f4", frame.v[:, 1]), ("vz", "<f4", frame.v[:, 2])]
    if frame.ids is not None:
        cols.append(("id", "<i4", frame.ids))
    rec = np.empty(n, dtype=[(c, t) for c, t, _ in cols])
    for c, _, data in cols:
        rec[c] = data
    ply_type = {"<f4": "float", "u1": "uchar", "<i4": "int"}
    header = _ply_header([("vertex", n, [(ply_type[t], c) for c, t, _ in cols])],
                         f"glaze particles, step {frame.step}, t = {frame.time} s; SI units")
    return write_bytes(path, header + rec.tobytes(), "ply", **rule)


def write_obj(path: Path, surfaces: dict, comment: str = "", **rule) -> Path:
    """The phase surfaces as one OBJ file, an object per phase (1-based, shared vertex list)."""
    base = 1
    fh = io.StringIO()
    fh.write(f"# glaze surfaces, metres, +y up. {comment}\n")
    for name, s in surfaces.items():
        if len(s.faces) == 0:
            continue
        fh.write(f"o {name}\n")
        np.savetxt(fh, s.vertices, fmt="v %.7g %.7g %.7g")
        np.savetxt(fh, s.faces + base, fmt="f %d %d %d")
        base += len(s.vertices)
    return write_bytes(path, fh.getvalue().encode("utf-8"), "obj", **rule)
