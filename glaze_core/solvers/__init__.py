"""Linear solvers of the core: one capturable PCG (``cg``) on one operator form (``stencil``), preconditioned by
Jacobi or by a multigrid V-cycle (``multigrid``). Pressure projection and implicit conduction both assemble a
:class:`Operator` (matrix-free: Warp functions of their own arrays) and solve it with
:class:`ConjugateGradient`."""

from .cg import ConjugateGradient
from .multigrid import Cycle, Multigrid
from .stencil import Operator, OperatorFuncs, rows_operator

PRECONDITIONERS = ("jacobi", "multigrid")


def make_solver(system: Operator, device, preconditioner: str, alloc=None, cycle: Cycle | None = None,
                **cg) -> ConjugateGradient:
    """A CG on ``system`` with the named preconditioner (``"jacobi"`` or ``"multigrid"``, its ``cycle``: default
    ``Cycle()``); ``alloc(shape, dtype, name)`` makes the CG's vectors and the cycle's arrays (default: their own;
    see ``ConjugateGradient``)."""
    if preconditioner not in PRECONDITIONERS:
        raise ValueError(f"preconditioner must be one of {PRECONDITIONERS}, got {preconditioner!r}")
    solver = ConjugateGradient(system, device, alloc=alloc, **cg)  # its vectors first: the large arrays
    if preconditioner == "multigrid":
        if system.stored:  # built with its diagonal vector: the V-cycle's level-0 kernels compute it instead
            system.drop_diagonal()
        solver.pre = Multigrid(system, device, alloc, cycle)
    return solver


__all__ = ["PRECONDITIONERS", "ConjugateGradient", "Cycle", "Multigrid", "Operator", "OperatorFuncs", "make_solver",
           "rows_operator"]
