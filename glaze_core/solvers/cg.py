"""One capturable preconditioned conjugate-gradient solver for the stencil systems of ``stencil``.

Solves A x = b for the unknowns of a :class:`~glaze_core.solvers.stencil.Operator`
(pressure projection, implicit conduction), matrix-free, with Warp kernels only:

- **warm start**: CG starts from whatever the caller left in ``x`` (the last solution, or 0);
- **stopping**: ‖r‖₂ ≤ ``tolerance``·‖b‖₂, or ‖r‖₂² ≤ ``absolute_tolerance``²·n (an RMS
  residual per unknown, in the equation's unit), or after ``max_iterations`` in all;
- **capturable loop**: the iterations run in ``wp.capture_while`` on a device flag that the
  solver clears itself, so inside a CUDA graph the loop is a conditional node (no host
  read-back; the whole substep stays one graph) and an eager run reads the flag;
- **true-residual restarts**: after convergence r = b − A x is recomputed and CG restarted
  from it ``refinements`` times (the float32 recursive residual drifts below the true one
  on large systems; ``max_iterations`` bounds the total);
- **reductions**: float64 dot products through sharded partial sums (``reduce``);
- **preconditioner**: Jacobi (fused into the update kernel: 6 launches per iteration) or
  any object with ``prepare()`` and ``apply(r, z)`` launching z ≈ A⁻¹ r symmetrically and
  positively (the multigrid cycle of ``multigrid``); one with ``fuses_dot`` true takes
  ``apply(r, z, (part, row))`` and adds Σ r·z into that row of the shards itself (the
  multigrid does it in its last sweep), sparing the CG a launch and a pass over r and z.
"""

from __future__ import annotations

import math

import warp as wp

from .reduce import SHARDS, add_to_shard, fold
from .stencil import Operator, own_array

# slots of ``scal`` (and rows of the shards): current r·z, p·Ap, new r·z, current r·r, b·b, new r·r
RZ, PAP, RZ_NEW, RR, BB, RR_NEW = 0, 1, 2, 3, 4, 5
N_SCAL = 6


@wp.kernel
def cg_jacobi_start(count: wp.array(dtype=wp.int32), r: wp.array(dtype=wp.float32), diag: wp.array(dtype=wp.float32),
                    z: wp.array(dtype=wp.float32), p: wp.array(dtype=wp.float32), part: wp.array2d(dtype=wp.float64),
                    stride: int):
    """z = p = D⁻¹ r, Σ r·z into row RZ."""
    tid = wp.tid()
    rz = wp.float64(0.0)
    for a in range(tid, count[0], stride):
        zi = r[a] / diag[a]
        z[a] = zi
        p[a] = zi
        rz += wp.float64(r[a]) * wp.float64(zi)
    add_to_shard(part, 0, tid, rz)


@wp.kernel
def cg_dot(count: wp.array(dtype=wp.int32), r: wp.array(dtype=wp.float32), z: wp.array(dtype=wp.float32),
           p: wp.array(dtype=wp.float32), set_p: int, part: wp.array2d(dtype=wp.float64), row: int, stride: int):
    """Σ r·z into ``row``; with ``set_p`` also p = z (the first direction)."""
    tid = wp.tid()
    rz = wp.float64(0.0)
    for a in range(tid, count[0], stride):
        rz += wp.float64(r[a]) * wp.float64(z[a])
        if set_p != 0:
            p[a] = z[a]
    add_to_shard(part, row, tid, rz)


@wp.kernel
def cg_update(count: wp.array(dtype=wp.int32), p: wp.array(dtype=wp.float32), Ap: wp.array(dtype=wp.float32),
              diag: wp.array(dtype=wp.float32), x: wp.array(dtype=wp.float32), r: wp.array(dtype=wp.float32),
              z: wp.array(dtype=wp.float32), jacobi: int, scal: wp.array(dtype=wp.float64),
              part: wp.array2d(dtype=wp.float64), stride: int):
    """x += αp, r −= αAp (α = r·z / p·Ap), Σ r·r into RR_NEW; with ``jacobi`` also z = D⁻¹ r and Σ r·z into RZ_NEW."""
    tid = wp.tid()
    rz = wp.float64(0.0)
    rr = wp.float64(0.0)
    pap = scal[1]
    n = count[0]
    if pap <= wp.float64(0.0):
        n = 0  # breakdown (or an exact solve): leave x, the swap stops the loop
    alpha = wp.float32(0.0)
    if n > 0:
        alpha = wp.float32(scal[0] / pap)
    for a in range(tid, n, stride):
        x[a] = x[a] + alpha * p[a]
        ri = r[a] - alpha * Ap[a]
        r[a] = ri
        rr += wp.float64(ri) * wp.float64(ri)
        if jacobi != 0:
            zi = ri / diag[a]
            z[a] = zi
            rz += wp.float64(ri) * wp.float64(zi)
    add_to_shard(part, 2, tid, rz)
    add_to_shard(part, 5, tid, rr)


@wp.kernel
def cg_direction(count: wp.array(dtype=wp.int32), z: wp.array(dtype=wp.float32), p: wp.array(dtype=wp.float32),
                 scal: wp.array(dtype=wp.float64), stride: int):
    """p = z + βp, β = new r·z / r·z."""
    beta = wp.float32(0.0)
    if scal[0] > wp.float64(0.0):
        beta = wp.float32(scal[2] / scal[0])
    for a in range(wp.tid(), count[0], stride):
        p[a] = z[a] + beta * p[a]


@wp.func
def converged(scal: wp.array(dtype=wp.float64), rr: wp.float64, rel2: float, abs2: float, n: int) -> bool:
    return rr <= wp.float64(rel2) * scal[4] or rr <= wp.float64(abs2) * wp.float64(n)


@wp.kernel
def cg_start(scal: wp.array(dtype=wp.float64), active: wp.array(dtype=wp.int32), iters: wp.array(dtype=wp.int32),
             rel2: float, abs2: float, restart: int, max_iterations: int, count: wp.array(dtype=wp.int32)):
    """Raise the loop flag unless the (true) residual already meets the tolerance or the budget is spent."""
    if restart == 0:
        iters[0] = 0
    active[0] = 1
    if iters[0] >= max_iterations or converged(scal, scal[3], rel2, abs2, count[0]):
        active[0] = 0


@wp.kernel
def cg_swap(scal: wp.array(dtype=wp.float64), active: wp.array(dtype=wp.int32), iters: wp.array(dtype=wp.int32),
            rel2: float, abs2: float, max_iterations: int, count: wp.array(dtype=wp.int32)):
    """End of an iteration: count it, roll the new dot products over, and clear the flag when done."""
    iters[0] = iters[0] + 1
    broke = scal[1] <= wp.float64(0.0)
    scal[0] = scal[2]
    scal[3] = scal[5]
    scal[1] = wp.float64(0.0)
    scal[2] = wp.float64(0.0)
    scal[5] = wp.float64(0.0)
    if converged(scal, scal[3], rel2, abs2, count[0]) or broke or scal[3] != scal[3] or iters[0] >= max_iterations:
        active[0] = 0


class ConjugateGradient:
    """PCG on one :class:`Operator`; the caller fills the operator's arrays and ``mass``, ``b`` and ``x`` (the start).

    ``absolute_tolerance`` is an RMS residual per unknown in the unit of b. ``preconditioner``:
    None for Jacobi, else an object with ``prepare()`` and ``apply(r, z)``. ``alloc(shape, dtype, name)`` makes the
    vectors x, b, r, z, p (default: arrays of their own); a stage passes its scratch pool's ``borrow``
    (``glaze_core.scratch``) when it refills x and b at every step, so that they live only during its step.
    The dot products, the loop flag and the iteration count are always the solver's own (``stats()`` reads them
    between steps).
    """

    def __init__(self, system: Operator, device, *, tolerance: float, absolute_tolerance: float,
                 max_iterations: int, refinements: int = 1, preconditioner=None, alloc=None):
        self.sys = system
        self.device = device
        self.pre = preconditioner
        self.rel2 = tolerance**2
        self.abs2 = absolute_tolerance**2
        self.max_iterations = max_iterations
        self.refinements = refinements
        size = system.size
        alloc = alloc or own_array(device)
        self.x, self.b, self.r, self.z, self.p = (alloc(size, wp.float32, f"cg.{v}") for v in "xbrzp")
        # A p and the preconditioned residual z share one vector: A p is dead once r is updated (cg_update reads
        # Ap[a] before it writes z[a]), and z once p is updated (before the next A p)
        self.Ap = self.z
        self.scal = wp.zeros(N_SCAL, dtype=wp.float64, device=device)
        self.part = wp.zeros((N_SCAL, int(SHARDS)), dtype=wp.float64, device=device)
        self.active = wp.zeros(1, dtype=wp.int32, device=device)
        self.iters = wp.zeros(1, dtype=wp.int32, device=device)

    def solve(self) -> None:
        """Launch the whole solve (capturable): diagonal, preconditioner set-up, CG with restarts."""
        self.sys.prepare()
        if self.pre is not None:
            self.pre.prepare()
        for restart in range(1 + self.refinements):
            self._start(restart)
            wp.capture_while(self.active, self._iterate)

    def residual(self) -> None:
        """r = b − A x with ‖r‖², ‖b‖² into ``scal`` (the diagonal must be prepared)."""
        self.scal.zero_()
        self.sys.residual(self.x, self.b, self.r, self.part, RR, BB)
        fold(self.part, RR, 2, self.scal, self.device)

    def _start(self, restart: int) -> None:
        s, dev = self.sys, self.device
        self.residual()
        if self.pre is None:
            wp.launch(cg_jacobi_start, dim=s.dim, inputs=[s.count, self.r, s.diag, self.z, self.p, self.part, s.dim],
                      device=dev)
        else:
            self.pre.apply(self.r, self.z)
            wp.launch(cg_dot, dim=s.dim, inputs=[s.count, self.r, self.z, self.p, 1, self.part, RZ, s.dim], device=dev)
        fold(self.part, RZ, 1, self.scal, dev)
        wp.launch(cg_start, dim=1, inputs=[self.scal, self.active, self.iters, self.rel2, self.abs2, restart,
                                           self.max_iterations, s.count], device=dev)

    def _iterate(self) -> None:
        s, dev, dim = self.sys, self.device, self.sys.dim
        s.launch(s.k.apply_dot, *s.diagonal_args, self.p, self.Ap, self.part, PAP)
        fold(self.part, PAP, 1, self.scal, dev)
        jac = 1 if self.pre is None else 0
        wp.launch(cg_update, dim=dim, inputs=[s.count, self.p, self.Ap, s.diag, self.x, self.r, self.z, jac,
                                              self.scal, self.part, dim], device=dev)
        if getattr(self.pre, "fuses_dot", False):  # the preconditioner's last sweep adds r·z into RZ_NEW
            self.pre.apply(self.r, self.z, (self.part, RZ_NEW))
        elif self.pre is not None:
            self.pre.apply(self.r, self.z)
            wp.launch(cg_dot, dim=dim, inputs=[s.count, self.r, self.z, self.p, 0, self.part, RZ_NEW, dim], device=dev)
        fold(self.part, RZ_NEW, 4, self.scal, dev)  # rows RZ_NEW..RR_NEW (RR, BB rows are empty here)
        wp.launch(cg_direction, dim=dim, inputs=[s.count, self.z, self.p, self.scal, dim], device=dev)
        wp.launch(cg_swap, dim=1, inputs=[self.scal, self.active, self.iters, self.rel2, self.abs2,
                                          self.max_iterations, s.count], device=dev)

    def stats(self) -> dict[str, float]:
        """Iterations and residual of the last solve (host read-back: between steps only)."""
        s = self.scal.numpy()
        n = max(int(self.sys.count.numpy()[0]), 1)
        rr, bb = float(s[RR]), float(s[BB])
        return {"iterations": int(self.iters.numpy()[0]),
                "relative_residual": math.sqrt(rr / bb) if bb > 0 else 0.0,
                "residual_rms": math.sqrt(max(rr, 0.0) / n),
                "converged": int(rr <= self.rel2 * bb or rr <= self.abs2 * n)}
