"""Sharded float64 dot products: the reductions of the solvers, the same on CPU and CUDA.

A kernel that reduces accumulates its own terms in a float64 register (grid-stride loop),
then adds that partial into one of ``SHARDS`` slots of a row of ``part`` chosen by its
thread index, so millions of threads do not serialise on one address; ``fold_rows``
adds the slots up into the scalar array and clears them for the next reduction. Float64
keeps the sums of float32 products exact enough for a relative residual of 1e-7 on 10⁷
unknowns.
"""

from __future__ import annotations

import warp as wp

SHARDS = wp.constant(256)
"""Partial sums per reduced quantity (slots of one row of ``part``)."""


@wp.func
def add_to_shard(part: wp.array2d(dtype=wp.float64), row: int, tid: int, value: wp.float64):
    """Atomic add of a thread's partial sum into slot tid mod SHARDS of ``row`` (no atomic for a zero)."""
    if value != wp.float64(0.0):
        wp.atomic_add(part, row, tid % SHARDS, value)


@wp.kernel
def fold_rows(part: wp.array2d(dtype=wp.float64), first: int, rows: int, scal: wp.array(dtype=wp.float64)):
    """scal[r] += Σ part[r, :] for r in [first, first + rows), and clear those partials."""
    s = wp.tid()
    for r in range(first, first + rows):
        v = part[r, s]
        if v != wp.float64(0.0):
            wp.atomic_add(scal, r, v)
            part[r, s] = wp.float64(0.0)


def fold(part: wp.array, first: int, rows: int, scal: wp.array, device) -> None:
    """Launch ``fold_rows`` (SHARDS threads)."""
    wp.launch(fold_rows, dim=int(SHARDS), inputs=[part, first, rows, scal], device=device)
