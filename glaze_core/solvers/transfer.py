"""Transfer between multigrid levels: the cell-centred trilinear prolongation and its transpose, and the
coarsening of face conductances and cell kinds, as ``@wp.func``.

They are shared by the dense level kernels (:mod:`.multigrid`) and the list operator's first coarsening
(:mod:`.stencil`'s factory kernels), so they live in a module both import and that imports neither.
"""

from __future__ import annotations

import warp as wp


@wp.func
def parent_pair(i: int, coarsened: int, n_coarse: int) -> wp.vec4:
    """(parent index, its weight, the other coarse neighbour's index, its weight) of fine index i along one axis for
    trilinear prolongation (cell-centred: ¾ and ¼); an axis not coarsened maps i to itself with weight 1."""
    if coarsened == 0:
        return wp.vec4(float(i), 1.0, float(i), 0.0)
    p = i // 2
    o = p + 1
    if i % 2 == 0:
        o = p - 1
    o = wp.clamp(o, 0, n_coarse - 1)
    return wp.vec4(float(p), 0.75, float(o), 0.25)


@wp.func
def corner(c: wp.vec3i, coarsened: wp.vec3i, coarse: wp.vec3i, n: int) -> wp.vec4:
    """(trilinear weight, coarse i, j, k) of corner n ∈ [0, 8) of fine cell c's prolongation stencil (weight 0 for
    the second corner along an axis not coarsened)."""
    px = parent_pair(c[0], coarsened[0], coarse[0])
    py = parent_pair(c[1], coarsened[1], coarse[1])
    pz = parent_pair(c[2], coarsened[2], coarse[2])
    a = n // 4
    b = (n // 2) % 2
    e = n % 2
    return wp.vec4(px[1 + 2 * a] * py[1 + 2 * b] * pz[1 + 2 * e], px[2 * a], py[2 * b], pz[2 * e])


@wp.func
def scatter_restrict(bc: wp.array3d(dtype=wp.float32), c: wp.vec3i, coarsened: wp.vec3i, value: float):
    """bc += value·Pᵀ/2^d at the 8 (or 4, 2) coarse cells of fine cell c."""
    shape = wp.vec3i(bc.shape[0], bc.shape[1], bc.shape[2])
    scale = value / float(1 << (coarsened[0] + coarsened[1] + coarsened[2]))
    for n in range(8):
        cw = corner(c, coarsened, shape, n)
        if cw[0] > 0.0:
            wp.atomic_add(bc, int(cw[1]), int(cw[2]), int(cw[3]), cw[0] * scale)


@wp.func
def gather_prolong(xc: wp.array3d(dtype=wp.float32), c: wp.vec3i, coarsened: wp.vec3i) -> float:
    """(P x_c) at fine cell c: trilinear from the 8 (or 4, 2) nearest coarse cells."""
    shape = wp.vec3i(xc.shape[0], xc.shape[1], xc.shape[2])
    s = float(0.0)
    for n in range(8):
        cw = corner(c, coarsened, shape, n)
        if cw[0] > 0.0:
            s += cw[0] * xc[int(cw[1]), int(cw[2]), int(cw[3])]
    return s


@wp.func
def coarsen_face(c: wp.vec3i, f: int, g: float, fine_shape: wp.vec3i, coarsened: wp.vec3i, gx: wp.array3d(dtype=wp.float32),
                 gy: wp.array3d(dtype=wp.float32), gz: wp.array3d(dtype=wp.float32)):
    """Add fine face f of cell c (conductance g ≥ 0) to the coarse face it lies on, if any."""
    axis = f // 2
    fi = c[axis] + f % 2
    pc = c
    for d in range(3):
        if coarsened[d] != 0:
            pc[d] = c[d] // 2
    scale = float(1.0)
    if coarsened[axis] != 0:
        if fi % 2 != 0 and fi != fine_shape[axis]:
            return  # interior to a coarse cell
        pc[axis] = (fi + 1) // 2
        scale = 0.25
    else:
        pc[axis] = fi
    children = 1
    for d in range(3):
        if d != axis and coarsened[d] != 0:
            children = children * 2
    v = g * scale / float(children)
    if axis == 0:
        wp.atomic_add(gx, pc[0], pc[1], pc[2], v)
    elif axis == 1:
        wp.atomic_add(gy, pc[0], pc[1], pc[2], v)
    else:
        wp.atomic_add(gz, pc[0], pc[1], pc[2], v)


@wp.func
def mark_parent(kind_c: wp.array3d(dtype=wp.int32), c: wp.vec3i, coarsened: wp.vec3i, code: int):
    """Raise the kind of c's parent to ``code`` (1 unknown, 2 Dirichlet: a Dirichlet child wins)."""
    pc = c
    for d in range(3):
        if coarsened[d] != 0:
            pc[d] = c[d] // 2
    wp.atomic_max(kind_c, pc[0], pc[1], pc[2], code)


@wp.func
def same_parent(c: wp.vec3i, n: wp.vec3i, coarsened: wp.vec3i) -> bool:
    for d in range(3):
        if coarsened[d] != 0 and c[d] // 2 != n[d] // 2:
            return False
    return True
