"""The hook of glaze_ice's freezing laws (added to glaze's plugin manager through ``glaze_addhooks``).

glaze_ice adds this spec when it is registered, as glaze_lab adds its own, so the core knows no plugin's laws.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from glaze_core.hookspecs import hookspec

if TYPE_CHECKING:
    from .laws import BalanceLaw, GrowthLaw, TipLaw


@hookspec
def glaze_freeze_laws() -> Sequence[BalanceLaw | GrowthLaw | TipLaw]:
    """Provide laws of the freezing stage ``freeze/heat_balance`` (docs/freeze-laws.md).

    :return: :class:`glaze_ice.freeze.laws.BalanceLaw`, :class:`~glaze_ice.freeze.laws.GrowthLaw` and
        :class:`~glaze_ice.freeze.laws.TipLaw` records, each with a ``name`` that the stage's ``balance``, ``growth``
        or ``tip`` parameter selects and the ``@wp.func``\\ s of its documented signature, which the kernel
        factories fuse into the kernels at assembly. glaze_ice's built-in laws come the same way
        (``glaze_ice.freeze.laws.builtin_laws``); a name that two plugins give the same kind of law is an error
        naming the second.
    """
