"""Built-in thermal stages (paper §3.2.1).

- ``exchange/fourier``: particle ↔ cell heat exchange by Fourier's law (eqs. 5–6).
- ``conduction/crank_nicolson``: ∂T/∂t = a∇²T on the cells, Crank–Nicolson (eq. 7).
- ``conduction/backward_euler``: the same equation, backward Euler (first order, L-stable).
- ``conduction/explicit_euler``: forward Euler, substepped (or refused) beyond its limit.
"""

from glaze_core import hookimpl

from .conduction import BackwardEulerConduction, CrankNicolsonConduction, ExplicitEulerConduction
from .exchange import FourierExchange


@hookimpl
def glaze_stages():
    return [FourierExchange, CrankNicolsonConduction, BackwardEulerConduction, ExplicitEulerConduction]
