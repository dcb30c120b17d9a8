"""A VTKHDF time series (h5py) that ParaView and VTK's ``vtkHDFReader`` open: particles and surfaces.

One file ``RUN.vtkhdf``, ``VTKHDF`` group of ``Type = "PolyData"``, ``Version = (2, 2)``,
one partition per time step, the steps in ``Steps`` (``Values`` = simulated time [s]).
Each step's points are the particles, then the vertices of the phase surfaces: the
particles are ``Vertices`` cells, the surfaces ``Polygons`` (triangles). Point data:
``phase`` (glaze_core.phases codes; a surface vertex carries its surface's phase: 2 ice,
1 liquid (water), 3 solid), ``temperature`` [K] (NaN on surfaces), ``mass`` [kg] (0 on
surfaces), ``velocity`` [m/s] (0 on surfaces), ``id`` (persistent particle id, −1 on
surfaces), ``particle`` (1 particle, 0 surface vertex). Cell data ``phase`` likewise.
Arrays the run did not store are left out. Layout: the VTKHDF specification (VTK
documentation, "VTKHDF File Format", temporal data). The root's attribute ``format =
"glaze-vtkhdf-1"`` marks the file as glaze's (``glaze_core.safe_files``); it is written by
glaze's file rule (complete or absent, never over a file glaze did not write).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from glaze_core.safe_files import write_hdf5

FORMAT = "glaze-vtkhdf-1"

SURFACE_PHASE = {"ice": 2, "liquid": 1, "solid": 3}
TOPOLOGIES = ("Vertices", "Lines", "Polygons", "Strips")


def _step_arrays(f) -> dict:
    """Points, point data, and cells per topology of one frame."""
    n = len(f.x)
    V = [f.x.astype(np.float32)]
    phase = [f.phase.astype(np.int32)]
    T = [f.T.astype(np.float32) if f.T is not None else None]
    mass = [f.mass.astype(np.float32) if f.mass is not None else None]
    vel = [f.v.astype(np.float32) if f.v is not None else None]
    ids = [f.ids.astype(np.int64) if f.ids is not None else None]
    polys, poly_phase, base = [], [], n
    for name, s in f.surfaces.items():
        m = len(s.vertices)
        V.append(s.vertices.astype(np.float32))
        phase.append(np.full(m, SURFACE_PHASE[name], np.int32))
        T.append(np.full(m, np.nan, np.float32))
        mass.append(np.zeros(m, np.float32))
        vel.append(np.zeros((m, 3), np.float32))
        ids.append(np.full(m, -1, np.int64))
        polys.append(s.faces.astype(np.int64) + base)
        poly_phase.append(np.full(len(s.faces), SURFACE_PHASE[name], np.int32))
        base += m
    point_data = {"phase": np.concatenate(phase), "particle": (np.arange(base) < n).astype(np.uint8)}
    for key, parts in (("temperature", T), ("mass", mass), ("velocity", vel), ("id", ids)):
        if parts[0] is not None:
            point_data[key] = np.concatenate(parts)
    tris = np.concatenate(polys) if polys else np.zeros((0, 3), np.int64)
    cells = {"Vertices": (np.arange(n + 1, dtype=np.int64), np.arange(n, dtype=np.int64)),
             "Lines": (np.zeros(1, np.int64), np.zeros(0, np.int64)),
             "Polygons": (3 * np.arange(len(tris) + 1, dtype=np.int64), tris.reshape(-1)),
             "Strips": (np.zeros(1, np.int64), np.zeros(0, np.int64))}
    cell_phase = np.concatenate([f.phase.astype(np.int32), *poly_phase])  # VTK orders cells Vertices, ..., Polygons
    return {"points": np.concatenate(V), "point_data": point_data, "cells": cells, "cell_phase": cell_phase}


def write_vtkhdf(path: Path, frames, **rule) -> Path:
    """Write the time series (module docs; ``rule``: ``safe_files.writing``'s owner, force, protect);
    returns its path."""
    steps = [_step_arrays(f) for f in frames]
    return write_hdf5(path, "vtkhdf", lambda h: _fill(h, frames, steps), **rule)


def _fill(h: h5py.File, frames, steps: list[dict]) -> None:
    """The VTKHDF layout (module docs) of ``steps`` (``_step_arrays`` of each frame) into the open file ``h``."""
    h.attrs["format"] = FORMAT
    root = h.create_group("VTKHDF")
    root.attrs["Version"] = np.array([2, 2], dtype=np.int64)
    root.attrs.create("Type", np.bytes_("PolyData"), dtype=h5py.string_dtype("ascii", len("PolyData")))
    npts = np.array([len(s["points"]) for s in steps], np.int64)
    root.create_dataset("NumberOfPoints", data=npts)
    root.create_dataset("Points", data=np.concatenate([s["points"] for s in steps]).astype(np.float32))
    for topo in TOPOLOGIES:
        g = root.create_group(topo)
        g.create_dataset("NumberOfCells", data=np.array([len(s["cells"][topo][0]) - 1 for s in steps], np.int64))
        g.create_dataset("NumberOfConnectivityIds",
                         data=np.array([len(s["cells"][topo][1]) for s in steps], np.int64))
        g.create_dataset("Offsets", data=np.concatenate([s["cells"][topo][0] for s in steps]))
        g.create_dataset("Connectivity", data=np.concatenate([s["cells"][topo][1] for s in steps]))
    pd = root.create_group("PointData")
    names = list(steps[0]["point_data"])
    for k in names:
        pd.create_dataset(k, data=np.concatenate([s["point_data"][k] for s in steps]))
    cd = root.create_group("CellData")
    cd.create_dataset("phase", data=np.concatenate([s["cell_phase"] for s in steps]))

    st = root.create_group("Steps")
    st.attrs["NSteps"] = len(steps)
    st.create_dataset("Values", data=np.array([f.time for f in frames], np.float64))
    st.create_dataset("PartOffsets", data=np.arange(len(steps), dtype=np.int64))
    st.create_dataset("NumberOfParts", data=np.ones(len(steps), np.int64))
    point_off = np.concatenate([[0], np.cumsum(npts)[:-1]]).astype(np.int64)
    st.create_dataset("PointOffsets", data=point_off)
    ncells = np.array([[len(s["cells"][t][0]) - 1 for t in TOPOLOGIES] for s in steps], np.int64)
    nconn = np.array([[len(s["cells"][t][1]) for t in TOPOLOGIES] for s in steps], np.int64)
    st.create_dataset("CellOffsets", data=np.vstack([np.zeros((1, 4), np.int64), np.cumsum(ncells, 0)[:-1]]))
    st.create_dataset("ConnectivityIdOffsets",
                      data=np.vstack([np.zeros((1, 4), np.int64), np.cumsum(nconn, 0)[:-1]]))
    pdo = st.create_group("PointDataOffsets")
    for k in names:
        pdo.create_dataset(k, data=point_off)
    cdo = st.create_group("CellDataOffsets")
    cell_tot = ncells.sum(axis=1)
    cdo.create_dataset("phase", data=np.concatenate([[0], np.cumsum(cell_tot)[:-1]]).astype(np.int64))
