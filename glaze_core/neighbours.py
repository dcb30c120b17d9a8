"""Cell-binned neighbour lists of the particles, shared by every stage of a run.

Each live particle is pushed onto a singly linked list of the grid cell it lies in
(``head[cell]`` -> ``next[i]`` -> ... -> −1), one ``atomic_exch`` per particle: no sort,
no prefix sum, no allocation after construction, the same code on CPU and CUDA. A build
empties only the cells the previous build filled (remembered per particle slot), so its
cost follows the particles, not the grid.

One :class:`SharedBins` per state (:func:`shared_bins`) serves every stage, and it is
built **once per substep**:

- a stage that moves and reorders particles (an advection, which compacts the store)
  calls ``bins.maintain(key)`` in ``setup`` (the bins are built then, for the first
  substep) and ``bins.moved(key, state)`` at the end of its ``step``: the later stages of
  the substep (sticking, freeze) and the next substep's advection read them;
- any other stage calls ``bins.refresh(key, state)`` where it needs the bins: that
  builds them only when no stage maintains them and this is the first such caller.

Particles emitted after the build are not in the lists until the next build (they are
rain at the emitter, far from any surface). Fixed particles (ICE, SOLID) do not move, so
their entries are exact; a liquid particle moved by a later stage of the substep
(a contact push of less than 2·r_d) may sit one cell from its entry.

The walk over the lists is written once here: :func:`first_neighbour` and
:func:`next_neighbour` step a cursor through the particles listed in the 7 (``FACES``) or
27 (``CUBE``) cells around a cell, one particle a call, and every stage loops over it with
its own work per particle (the sticking force over N_i, the contact push-out, the surface
balance's wettest liquid, FLIP's surface normal). Built on it: :func:`nearest_fixed_index`
(the nearest ICE or SOLID particle in the 3×3×3 cells around a position),
:func:`nearest_fixed` ("is this particle wet on a surface", the contact normal) and
:func:`first_contact` (the swept contact of a moving drop).
"""

from __future__ import annotations

import warp as wp

from .gridfuncs import cell_of
from .phases import is_fixed, is_liquid

FAR = wp.constant(1.0e30)
"""Squared distance :func:`nearest_fixed` returns when no fixed particle is near [m²]."""


@wp.func
def face_offset(k: int) -> wp.vec3i:
    """k = 0: the cell itself; 1..6: the 6 face neighbours (−x, +x, −y, +y, −z, +z): the paper's N_i (§3.2.2)."""
    if k == 1:
        return wp.vec3i(-1, 0, 0)
    if k == 2:
        return wp.vec3i(1, 0, 0)
    if k == 3:
        return wp.vec3i(0, -1, 0)
    if k == 4:
        return wp.vec3i(0, 1, 0)
    if k == 5:
        return wp.vec3i(0, 0, -1)
    if k == 6:
        return wp.vec3i(0, 0, 1)
    return wp.vec3i(0, 0, 0)


@wp.func
def cube_offset(k: int) -> wp.vec3i:
    """k = 0..26: the 3×3×3 block of cells around a cell (13 is the cell itself)."""
    return wp.vec3i(k % 3 - 1, (k / 3) % 3 - 1, k / 9 - 1)


@wp.func
def in_grid(c: wp.vec3i, nx: int, ny: int, nz: int) -> bool:
    return c[0] >= 0 and c[0] < nx and c[1] >= 0 and c[1] < ny and c[2] >= 0 and c[2] < nz


CUBE = wp.constant(27)
"""Cells of the 3×3×3 block around a cell (``cube_offset``): the walks of contact and wetting."""
FACES = wp.constant(7)
"""A cell and its 6 face neighbours (``face_offset``): the paper's N_i (§3.2.2)."""


@wp.func
def block_offset(k: int, cells: int) -> wp.vec3i:
    """Offset of block cell k: of the 7 face cells (``cells`` = FACES) or of the 27 cube cells (CUBE)."""
    if cells == 7:
        return face_offset(k)
    return cube_offset(k)


@wp.func
def next_neighbour(c: wp.vec3i, at: wp.vec2i, cells: int, head: wp.array3d(dtype=wp.int32),
                   nxt: wp.array(dtype=wp.int32)) -> wp.vec2i:
    """The walk over the particles listed in the ``cells`` cells around cell c (FACES or CUBE), one particle a
    call: from the cursor ``at`` = (block cell k, particle j) to the next one, (k, −1) at the end. Cells in block
    order, each list from its head; cells beyond the grid are skipped. Start with :func:`first_neighbour`."""
    k = at[0]
    j = at[1]
    if j >= 0:
        j = nxt[j]
    while j < 0 and k < cells - 1:
        k += 1
        cc = c + block_offset(k, cells)
        if in_grid(cc, head.shape[0], head.shape[1], head.shape[2]):
            j = head[cc[0], cc[1], cc[2]]
    return wp.vec2i(k, j)


@wp.func
def first_neighbour(c: wp.vec3i, cells: int, head: wp.array3d(dtype=wp.int32),
                    nxt: wp.array(dtype=wp.int32)) -> wp.vec2i:
    """The cursor at the first particle of the walk around cell c (``next_neighbour``); every walk over the
    bins is this loop::

        at = first_neighbour(c, CUBE, head, nxt)
        while at[1] >= 0:
            j = at[1]
            ...  # the caller's work on particle j
            at = next_neighbour(c, at, CUBE, head, nxt)
    """
    return next_neighbour(c, wp.vec2i(-1, -1), cells, head, nxt)


@wp.func
def nearest_fixed_index(xi: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                        head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3,
                        inv_h: float) -> int:
    """Index of the nearest ICE or SOLID particle in the 3×3×3 cells around xi's cell; −1 when there is none."""
    c = cell_of(xi, origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
    best = float(FAR)
    k = int(-1)
    at = first_neighbour(c, CUBE, head, nxt)
    while at[1] >= 0:
        j = at[1]
        if is_fixed(phase[j]):
            d = x[j] - xi
            dd = wp.dot(d, d)
            if dd < best:
                best = dd
                k = j
        at = next_neighbour(c, at, CUBE, head, nxt)
    return k


@wp.func
def nearest_fixed(xi: wp.vec3, x: wp.array(dtype=wp.vec3), phase: wp.array(dtype=wp.int32),
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3,
                  inv_h: float) -> wp.vec4:
    """(x_j − xi, |x_j − xi|²) of the nearest ICE or SOLID particle j in the 3×3×3 cells around xi's cell
    [m, m²]; (0, 0, 0, FAR) when there is none."""
    k = nearest_fixed_index(xi, x, phase, head, nxt, origin, inv_h)
    if k < 0:
        return wp.vec4(0.0, 0.0, 0.0, FAR)
    d = x[k] - xi
    return wp.vec4(d[0], d[1], d[2], wp.dot(d, d))


@wp.kernel
def clear_listed(cells: wp.array(dtype=wp.int32), listed: wp.array(dtype=wp.int32), head: wp.array(dtype=wp.int32)):
    """Empty the cells the last build put particles in (``head`` flattened): the cost follows the particles."""
    i = wp.tid()
    if i < listed[0]:
        head[cells[i]] = -1


@wp.kernel
def bin_particles(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), cells: wp.array(dtype=wp.int32),
                  listed: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i == 0:
        listed[0] = count[0]
    if i >= count[0]:
        return
    c = cell_of(x[i], origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
    cells[i] = (c[0] * head.shape[1] + c[1]) * head.shape[2] + c[2]
    nxt[i] = wp.atomic_exch(head, c[0], c[1], c[2], i)


class CellBins:
    """Per-cell linked lists of the live particles (allocated once, rebuilt by ``build``).

    ``head`` int32 (nx, ny, nz): first particle of each cell, −1 if empty; ``next`` int32
    (capacity,): the particle after each one in its cell's list, −1 at the end. ``cells`` int32
    (capacity,) and ``listed`` (1,) remember which cells the last build filled, so the next one empties
    only those (not the whole grid)."""

    def __init__(self, grid, capacity: int, device):
        self.grid = grid
        self.device = device
        self.head = wp.full(grid.shape, -1, dtype=wp.int32, device=device)
        self.head_flat = self.head.flatten()
        self.next = wp.full(max(1, capacity), -1, dtype=wp.int32, device=device)
        self.cells = wp.zeros(max(1, capacity), dtype=wp.int32, device=device)
        self.listed = wp.zeros(1, dtype=wp.int32, device=device)
        self.origin = wp.vec3(*grid.origin)
        self.inv_h = 1.0 / grid.cell_size

    def build(self, state) -> None:
        """Rebuild the lists from ``state.particle_x`` (two launches over the particle slots)."""
        wp.launch(clear_listed, dim=len(self.cells), inputs=[self.cells, self.listed, self.head_flat],
                  device=self.device)
        wp.launch(bin_particles, dim=state.capacity,
                  inputs=[state.particle_x, state.particle_count, self.origin, self.inv_h, self.head, self.next,
                          self.cells, self.listed], device=self.device)


class SharedBins(CellBins):
    """The one :class:`CellBins` of a run, with who builds it (module docstring)."""

    def __init__(self, grid, capacity: int, device):
        super().__init__(grid, capacity, device)
        self.maintainer: str | None = None
        self.first_user: str | None = None

    def maintain(self, key: str, state) -> None:
        """Stage ``key`` moves and reorders particles: it rebuilds the bins after every move (``moved``)."""
        if self.maintainer not in (None, key):
            raise ValueError(f"stages {self.maintainer} and {key} both move particles and maintain the neighbour "
                             f"bins; a pipeline has one advection")
        self.maintainer = key
        self.build(state)

    def moved(self, key: str, state) -> None:
        """Called by the maintaining stage at the end of its step."""
        if key == self.maintainer:
            self.build(state)

    def refresh(self, key: str, state) -> None:
        """Called by a reading stage where it needs the bins: builds them only if no stage maintains them and
        ``key`` is the first reader (decided at the first call, after every stage's setup)."""
        if self.maintainer is not None:
            return
        if self.first_user is None:
            self.first_user = key
        if key == self.first_user:
            self.build(state)


def shared_bins(state) -> SharedBins:
    """The neighbour bins of ``state`` (created on first use; one per state)."""
    bins = state.__dict__.get("_shared_bins")
    if bins is None:
        bins = SharedBins(state.grid, state.capacity, state.device)
        state.__dict__["_shared_bins"] = bins
    return bins


@wp.func
def segment_hit(a: wp.vec3, b: wp.vec3, p: wp.vec3, R: float) -> float:
    """Smallest s in [0, 1] with |a + s(b − a) − p| = R, or 2 when the segment misses the sphere
    (a start already inside counts as a hit at 0)."""
    d = b - a
    f = a - p
    A = wp.dot(d, d)
    C = wp.dot(f, f) - R * R
    if C <= 0.0:
        return 0.0
    if A <= 0.0:
        return 2.0
    B = wp.dot(f, d)
    if B >= 0.0:
        return 2.0
    disc = B * B - A * C
    if disc < 0.0:
        return 2.0
    s = (-B - wp.sqrt(disc)) / A
    if s > 1.0:
        return 2.0
    return wp.max(s, 0.0)


@wp.func
def first_contact(a: wp.vec3, b: wp.vec3, R: float, i: int, x: wp.array(dtype=wp.vec3),
                  phase: wp.array(dtype=wp.int32), in_flight: wp.array(dtype=wp.int32), use_film: int,
                  head: wp.array3d(dtype=wp.int32), nxt: wp.array(dtype=wp.int32), origin: wp.vec3,
                  inv_h: float) -> wp.vec2:
    """Swept contact of particle i moving from a to b (|b − a| ≤ h − R, so the 3×3×3 cells around a hold every
    particle it can touch): (s, j) of the first particle j whose centre comes within R, at a + s·(b − a);
    (2, −1) when none does. Targets: ICE and SOLID particles, and with ``use_film`` also the liquid
    particles j ≠ i that are not in flight (``in_flight[j] == 0``: the film)."""
    c = cell_of(a, origin, inv_h, head.shape[0], head.shape[1], head.shape[2])
    best = float(2.0)
    best_j = int(-1)
    at = first_neighbour(c, CUBE, head, nxt)
    while at[1] >= 0:
        j = at[1]
        target = is_fixed(phase[j])
        if use_film != 0 and j != i and not target:
            target = is_liquid(phase[j]) and in_flight[j] == 0
        if target:
            sh = segment_hit(a, b, x[j], R)
            if sh < best:
                best = sh
                best_j = j
        at = next_neighbour(c, at, CUBE, head, nxt)
    return wp.vec2(best, float(best_j))


@wp.func
def fall_velocity(v: wp.vec3, g: wp.vec3, wind: wp.vec3, tau: float, dt: float, mean: int) -> wp.vec3:
    """Exact solution of a drop's dv/dt = g + (U − v)/τ over dt (τ = 0: no drag): the velocity at the end
    (``mean`` = 0) or averaged over the step (``mean`` = 1, the displacement over dt) [m/s]. The swept
    movers of both pipelines (``advect/ballistic``, ``advect/rk`` rain) use it."""
    if tau <= 0.0:
        if mean != 0:
            return v + 0.5 * g * dt
        return v + g * dt
    v_inf = wind + g * tau
    e = wp.exp(-dt / tau)
    if mean != 0:
        return v_inf + (v - v_inf) * (tau / dt) * (1.0 - e)
    return v_inf + (v - v_inf) * e
