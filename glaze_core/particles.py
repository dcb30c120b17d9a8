"""Particle-store utilities shared by stages: removal with on-device compaction.

The particle store has a fixed capacity (``particles.capacity``); live particles occupy
slots ``[0, particle_count[0])``. A stage that removes particles (they left the domain,
evaporated, were merged...) must keep that invariant without reallocating and without a
host read-back, so that the substep stays capturable as a CUDA graph.

:class:`ParticleCompactor` does this:

1. the stage marks particles to remove by writing ``0`` into ``compactor.keep[i]``
   (``keep`` is all ones between compactions; :func:`remove_particle` is a ``wp.func``
   doing it from inside any kernel);
2. ``compactor.compact()`` builds ``flag[i] = keep[i]`` for live slots (0 beyond the
   count), an exclusive prefix sum ``offset`` of the flags (``wp.utils.array_scan``,
   capturable), moves every allocated particle field (``state.specs`` with location
   ``particle``, whatever its dtype) so that survivor ``i`` lands in slot ``offset[i]``
   (order preserved), sets ``particle_count[0]`` to the survivors and adds the number
   of removed particles to the global field ``particles_removed`` (and their mass to
   ``particles_removed_mass`` when a ``particle_mass`` field [kg] is allocated), then
   resets ``keep`` to ones.

Every kernel is launched over the capacity and returns early for free slots or when no
particle was marked (a device flag), so a step without removals costs one flag pass and
one scan. Stage-private per-particle scratch arrays are *not* moved: keep per-particle
data that must survive a step in declared fields.

Persistent ids: every pipeline with particles holds the core fields ``particle_id``
(int32, one per slot) and ``particle_next_id`` (int32, shape (1,)). A scene builder's
``State.set_particles`` numbers the initial particles ``0..n-1``; a stage that appends
particles (emission) calls :func:`assign_new_ids` with the count before it appended, which
numbers the new slots on the device from ``particle_next_id``. Compaction moves ids with
every other particle field, so an id names one particle for the whole run.

Sorting: :class:`ParticleSorter` reorders the store by cell on the device (every particle
field, ids included, permuted alike), run by the scheduler every ``particles.sort_every``
steps (0: never), through the same scratch layout as the compactor.

Fields (declared by the core, ``glaze_core.fields.CORE_FIELDS``; a stage that removes
particles lists them in its ``writes``) — each shape (1,):

- ``particles_removed`` [1] int32: particles removed from the store since the start.
- ``particles_removed_mass`` [kg] float32: mass of those particles (needs ``particle_mass``).
- ``particles_removed_heat`` (vec4d, declared by the core, allocated when a stage lists it): float64 (m [kg], m·T [kg·K])
  of the removed liquid, then of the removed ice, when that field, ``particle_mass``,
  ``particle_T`` and ``particle_phase`` are allocated (an energy ledger's outflow term).
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .gridfuncs import cell_of
from .physics import is_liquid

REMOVED_COUNT = "particles_removed"
REMOVED_MASS = "particles_removed_mass"
REMOVED_HEAT = "particles_removed_heat"  # allocated when a stage lists it (glaze_ice's emit, for its energy ledger)
MASS_FIELD = "particle_mass"


@wp.func
def remove_particle(keep: wp.array(dtype=wp.int32), i: int):
    """Mark live particle ``i`` for removal at the next ``ParticleCompactor.compact()``."""
    keep[i] = 0


@wp.kernel
def flag_survivors(keep: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                   flag: wp.array(dtype=wp.int32), any_removed: wp.array(dtype=wp.int32)):
    i = wp.tid()
    f = int(0)
    if i < count[0]:
        f = 1
        if keep[i] == 0:
            f = 0
            any_removed[0] = 1
    flag[i] = f


@wp.kernel
def accumulate_removed_mass(flag: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                            mass: wp.array(dtype=wp.float32), removed_mass: wp.array(dtype=wp.float32)):
    i = wp.tid()
    if i < count[0] and flag[i] == 0:
        wp.atomic_add(removed_mass, 0, mass[i])


@wp.kernel
def accumulate_removed_heat(flag: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                            mass: wp.array(dtype=wp.float32), T: wp.array(dtype=wp.float32),
                            phase: wp.array(dtype=wp.int32), removed: wp.array(dtype=wp.vec4d)):
    """(m, m·T) of removed liquid (SUPERCOOLED, WATER) and of removed ice/solid, in float64."""
    i = wp.tid()
    if i < count[0] and flag[i] == 0:
        m = wp.float64(mass[i])
        mT = m * wp.float64(T[i])
        if is_liquid(phase[i]):
            wp.atomic_add(removed, 0, wp.vec4d(m, mT, wp.float64(0.0), wp.float64(0.0)))
        else:
            wp.atomic_add(removed, 0, wp.vec4d(wp.float64(0.0), wp.float64(0.0), m, mT))


@wp.kernel
def finish_compaction(flag: wp.array(dtype=wp.int32), offset: wp.array(dtype=wp.int32),
                      count: wp.array(dtype=wp.int32), removed: wp.array(dtype=wp.int32), last: int):
    survivors = offset[last] + flag[last]
    removed[0] = removed[0] + (count[0] - survivors)
    count[0] = survivors


@wp.kernel
def scatter_survivors(src: wp.array(dtype=Any), flag: wp.array(dtype=wp.int32), offset: wp.array(dtype=wp.int32),
                      any_removed: wp.array(dtype=wp.int32), dst: wp.array(dtype=Any)):
    i = wp.tid()
    if any_removed[0] == 0:
        return
    if flag[i] != 0:
        dst[offset[i]] = src[i]


@wp.kernel
def gather_survivors(src: wp.array(dtype=Any), count: wp.array(dtype=wp.int32),
                     any_removed: wp.array(dtype=wp.int32), dst: wp.array(dtype=Any)):
    i = wp.tid()
    if any_removed[0] == 0:
        return
    if i < count[0]:
        dst[i] = src[i]


@wp.kernel
def reset_keep(keep: wp.array(dtype=wp.int32), any_removed: wp.array(dtype=wp.int32)):
    i = wp.tid()
    keep[i] = 1
    if i == 0:
        any_removed[0] = 0


@wp.kernel
def number_new_particles(ids: wp.array(dtype=wp.int32), next_id: wp.array(dtype=wp.int32),
                         old: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if i >= old[0] and i < count[0]:
        ids[i] = next_id[0] + (i - old[0])


@wp.kernel
def advance_next_id(next_id: wp.array(dtype=wp.int32), old: wp.array(dtype=wp.int32),
                    count: wp.array(dtype=wp.int32)):
    next_id[0] = next_id[0] + wp.max(count[0] - old[0], 0)


def assign_new_ids(state, old_count: wp.array) -> None:
    """Give the particles in slots ``[old_count[0], particle_count[0])`` fresh persistent ids.

    ``old_count`` (int32, shape (1,), on the device) is the live count before the stage
    appended particles. Warp launches only (capturable); a no-op when ids are not held.
    """
    if not state.has("particle_id") or state.capacity == 0:
        return
    dev = state.device
    wp.launch(number_new_particles, dim=state.capacity,
              inputs=[state.particle_id, state.particle_next_id, old_count, state.particle_count], device=dev)
    wp.launch(advance_next_id, dim=1, inputs=[state.particle_next_id, old_count, state.particle_count], device=dev)


@wp.kernel
def remember_count(count: wp.array(dtype=wp.int32), old: wp.array(dtype=wp.int32)):
    old[0] = count[0]


@wp.kernel
def reset_new_slots(arr: wp.array(dtype=Any), old: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32),
                    value: Any):
    i = wp.tid()
    if i >= old[0] and i < count[0]:
        arr[i] = value


class NewSlots:
    """The bookkeeping of a stage that appends particles to the store (emission, a deposit that becomes a particle).

    ``begin()`` remembers the live count in ``old`` (int32 (1,), on the device); the stage then appends at
    ``wp.atomic_add(count, 0, n)`` and writes the fields it owns (``own``: field names); ``finish()`` sets every
    other particle field of the new slots ``[old[0], particle_count[0])`` to its declared fill (a slot freed by
    compaction may hold a removed particle's data: APIC matrices, cooling integrals, ...) and numbers them with fresh
    persistent ids (:func:`assign_new_ids`). Build it in ``setup(state)``: the overloads are made then, so nothing
    is compiled while a graph is captured. Warp launches only."""

    def __init__(self, state, own):
        self.state = state
        self.old = wp.zeros(1, dtype=wp.int32, device=state.device)
        mine = {*own, "particle_id"}  # ids: numbered by assign_new_ids
        self.resets = []
        for name, arr in state.fields.items():
            spec = state.specs[name]
            if spec.location != "particle" or name in mine:
                continue
            if arr.dtype in (wp.float32, wp.float64):
                value = arr.dtype(spec.fill)
            elif arr.dtype in (wp.int32, wp.uint8):
                value = arr.dtype(int(spec.fill))
            else:
                value = arr.dtype(*([spec.fill] * arr.dtype._length_))
            wp.overload(reset_new_slots, {"arr": wp.array(dtype=arr.dtype), "value": arr.dtype})
            self.resets.append((arr, value))

    def begin(self) -> None:
        wp.launch(remember_count, dim=1, inputs=[self.state.particle_count, self.old], device=self.state.device)

    def finish(self) -> None:
        st = self.state
        for arr, value in self.resets:
            wp.launch(reset_new_slots, dim=st.capacity, inputs=[arr, self.old, st.particle_count, value],
                      device=st.device)
        assign_new_ids(st, self.old)


class ParticleScratch:
    """The per-particle temporaries of a store-wide move, in two blocks: ``pair``, int32 of 2 × capacity, and
    ``region``, capacity × (the widest particle field, at least 8) bytes, with typed views of ``region``.

    Borrowed from the state's scratch pool (``glaze_core.scratch``) for ``holder`` (live only during its step),
    or the holder's own arrays when ``holder`` is None. The compactor and the sorter lay out the same two blocks
    in the same order, so in the pool they fall on the same bytes (they never run at the same time)."""

    def __init__(self, state, holder=None):
        cap = max(state.capacity, 1)
        fields = [a for n, a in state.fields.items() if state.specs[n].location == "particle"]
        self.width = max([8, *(wp.types.type_size_in_bytes(a.dtype) for a in fields)])
        self.capacity = cap
        if holder is None:
            self.pair = wp.zeros(2 * cap, dtype=wp.int32, device=state.device)
            self.region = wp.zeros((cap, self.width), dtype=wp.uint8, device=state.device)
        else:
            self.pair = state.scratch.borrow(holder, 2 * cap, wp.int32, "particles.pair")
            self.region = state.scratch.borrow(holder, (cap, self.width), wp.uint8, "particles.region")
        self._views: dict[Any, wp.array] = {}

    def view(self, dtype, length: int | None = None) -> wp.array:
        """``region`` as a 1-D array of ``dtype`` (``length`` entries, default the capacity)."""
        n = self.capacity if length is None else length
        key = (dtype, n)
        if key not in self._views:
            v = wp.array(ptr=self.region.ptr, dtype=dtype, shape=(n,), capacity=n * wp.types.type_size_in_bytes(dtype),
                         device=self.region.device)
            v._ref = self.region
            self._views[key] = v
        return self._views[key]


class ParticleCompactor:
    """Removes marked particles and compacts the store on the device (see the module docstring).

    Build it in a stage's ``setup(state)`` (it allocates ``keep``, int32 of shape (capacity,), and
    the :class:`ParticleScratch` it moves through: ``flag`` and ``offset`` are the halves of its
    pair, one view of its region per particle dtype; with ``holder`` = the stage they are
    borrowed from the state's scratch pool); call ``compact()`` from ``step``. The removed
    count goes to ``particles_removed`` when that field is allocated (list it in the stage's
    ``writes``), and to the compactor's own counter ``removed_total`` otherwise.
    """

    def __init__(self, state, holder=None):
        self.state = state
        self.device = state.device
        cap = state.capacity
        self.capacity = cap
        self.keep = wp.ones(max(cap, 1), dtype=wp.int32, device=self.device)
        self.work = ParticleScratch(state, holder)
        self.flag = self.work.pair[: max(cap, 1)]
        self.offset = self.work.pair[max(cap, 1):]
        self.any_removed = wp.zeros(1, dtype=wp.int32, device=self.device)
        self.removed_total = (state.fields[REMOVED_COUNT] if state.has(REMOVED_COUNT)
                              else wp.zeros(1, dtype=wp.int32, device=self.device))
        self.removed_mass = state.fields[REMOVED_MASS] if state.has(REMOVED_MASS) else None
        self.mass = state.fields[MASS_FIELD] if state.has(MASS_FIELD) else None
        self.removed_heat = (state.fields[REMOVED_HEAT] if state.has(REMOVED_HEAT) and self.mass is not None
                             else None)
        self.particle_fields = [arr for name, arr in state.fields.items()
                                if state.specs[name].location == "particle"]
        self._scratch: dict[Any, wp.array] = {}
        for arr in self.particle_fields:
            if arr.dtype not in self._scratch:
                self._scratch[arr.dtype] = self.work.view(arr.dtype)  # one field at a time: the views may overlap
                # explicit overloads, created at assembly so nothing is compiled while a graph is captured
                typed = wp.array(dtype=arr.dtype)
                wp.overload(scatter_survivors, {"src": typed, "dst": typed})
                wp.overload(gather_survivors, {"src": typed, "dst": typed})

    def compact(self) -> None:
        """Remove the marked particles and compact the survivors (Warp launches only)."""
        cap, dev, st = self.capacity, self.device, self.state
        if cap == 0:
            return
        wp.launch(flag_survivors, dim=cap, inputs=[self.keep, st.particle_count, self.flag, self.any_removed],
                  device=dev)
        wp.utils.array_scan(self.flag, self.offset, inclusive=False)
        if self.mass is not None and self.removed_mass is not None:
            wp.launch(accumulate_removed_mass, dim=cap,
                      inputs=[self.flag, st.particle_count, self.mass, self.removed_mass], device=dev)
        if self.removed_heat is not None:
            wp.launch(accumulate_removed_heat, dim=cap,
                      inputs=[self.flag, st.particle_count, self.mass, st.particle_T, st.particle_phase,
                              self.removed_heat], device=dev)
        wp.launch(finish_compaction, dim=1,
                  inputs=[self.flag, self.offset, st.particle_count, self.removed_total, cap - 1], device=dev)
        for arr in self.particle_fields:
            tmp = self._scratch[arr.dtype]
            wp.launch(scatter_survivors, dim=cap, inputs=[arr, self.flag, self.offset, self.any_removed, tmp],
                      device=dev)
            wp.launch(gather_survivors, dim=cap, inputs=[tmp, st.particle_count, self.any_removed, arr], device=dev)
        wp.launch(reset_keep, dim=cap, inputs=[self.keep, self.any_removed], device=dev)


SORT_HOLDER = "particles/sort"
"""The scratch pool's name for the sorter (it runs between steps, when no stage's scratch is live)."""


@wp.kernel
def cell_keys(x: wp.array(dtype=wp.vec3), count: wp.array(dtype=wp.int32), origin: wp.vec3, inv_h: float,
              n: wp.vec3i, keys: wp.array(dtype=wp.int32), values: wp.array(dtype=wp.int32)):
    """Key of each slot: the flat C-order index of its particle's cell (clamped into the grid), free slots the
    number of cells (after every live one); value: the slot."""
    i = wp.tid()
    key = n[0] * n[1] * n[2]
    if i < count[0]:
        c = cell_of(x[i], origin, inv_h, n[0], n[1], n[2])
        key = (c[0] * n[1] + c[1]) * n[2] + c[2]
    keys[i] = key
    values[i] = i


@wp.kernel
def copy_slots(src: wp.array(dtype=wp.int32), dst: wp.array(dtype=wp.int32)):
    i = wp.tid()
    dst[i] = src[i]


@wp.kernel
def gather_slots(src: wp.array(dtype=Any), order: wp.array(dtype=wp.int32), dst: wp.array(dtype=Any)):
    """dst[j] = src[order[j]]: slot j takes the particle of slot order[j]."""
    j = wp.tid()
    dst[j] = src[order[j]]


class ParticleSorter:
    """Sorts the particle store by cell on the device, so that the particles of a cell, and of neighbouring cells,
    lie next to one another in memory (the particle kernels' reads of the grid and of the fields coalesce).

    ``sort()``: the key of every slot is its particle's flat cell index (free slots last), ``wp.utils.
    radix_sort_pairs`` sorts (key, slot) over the whole capacity (stable: a cell keeps its particles' order; no
    live count is read back), and every particle field — ``particle_id`` with the rest, so a persistent id keeps
    naming its particle — is gathered through the scratch into its new order, then the neighbour bins are
    rebuilt (they name slots). Warp launches only, no host read-back; the scheduler runs it between steps every
    ``particles.sort_every`` steps. Its buffers (:class:`ParticleScratch`, the compactor's layout) are borrowed
    from the scratch pool, so it shares the compactor's bytes: sorting costs no memory where a stage compacts.
    Stage-private per-particle arrays are not moved (as with compaction: keep what must survive a step in
    declared fields)."""

    def __init__(self, state):
        self.state = state
        self.device = state.device
        self.capacity = state.capacity
        g = state.grid
        self.n = wp.vec3i(*g.shape)
        self.origin = wp.vec3(*g.origin)
        self.inv_h = 1.0 / g.cell_size
        self.end_bit = max(1, int(g.cell_count).bit_length())  # keys ≤ cell_count: the passes that matter
        self.work = ParticleScratch(state, SORT_HOLDER)
        self.keys = self.work.pair  # (2·capacity,) int32 [1]: flat cell index per slot, as radix_sort_pairs needs
        self.values = self.work.view(wp.int32, 2 * self.work.capacity)  # (2·capacity,) int32: the slot per key
        self.order = self.work.pair[: self.work.capacity]  # (capacity,) int32: the permutation, once the keys are spent
        self.fields = [a for name, a in state.fields.items() if state.specs[name].location == "particle"]
        for arr in self.fields:
            typed = wp.array(dtype=arr.dtype)
            wp.overload(gather_slots, {"src": typed, "dst": typed})  # at assembly: nothing compiles later

    def sort(self) -> None:
        """Sort every particle field by cell (launches only)."""
        cap, dev, st = self.capacity, self.device, self.state
        if cap < 2:
            return
        wp.launch(cell_keys, dim=cap, inputs=[st.particle_x, st.particle_count, self.origin, self.inv_h, self.n,
                                              self.keys, self.values], device=dev)
        wp.utils.radix_sort_pairs(self.keys, self.values, cap, 0, self.end_bit)
        wp.launch(copy_slots, dim=cap, inputs=[self.values, self.order], device=dev)  # frees the region
        for arr in self.fields:
            tmp = self.work.view(arr.dtype)
            wp.launch(gather_slots, dim=cap, inputs=[arr, self.order, tmp], device=dev)
            wp.copy(arr, tmp, count=cap)
        bins = st.__dict__.get("_shared_bins")
        if bins is not None:
            bins.build(st)
