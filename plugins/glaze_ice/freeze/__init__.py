"""Freezing, melting and the liquid phases (paper §3.2.3): the stages ``freeze/heat_balance`` and
``freeze/threshold`` (docs/freeze-laws.md).

- ``physics.py``  the formulas and constants, as ``@wp.func`` and named constants: the one home;
- ``laws.py``     the surface balance, layer growth and tip laws, chosen by name, registered through the hook
                  ``glaze_freeze_laws`` (``hookspecs.py``);
- ``params.py``   the stages' parameters and the coefficient presets;
- ``kernels.py``  the freeze kernel (the criterion and the balance law fused in) over a constants ``wp.struct``;
- ``surface.py``  the surface patches, the dry skin's stores and their conduction;
- ``layer.py``    layer growth (the growth and tip laws fused in);
- ``stage.py``    the stages: setup and step (launches only), diagnostics.

The stage classes and parameters are imported on first use (PEP 562), so that a module that needs only the
formulas (``from glaze_ice.freeze.physics import ...``, e.g. ``glaze_ice.common``) imports no stage.
"""

from __future__ import annotations

_LAZY = {"FreezeStage": "stage", "HeatBalanceFreeze": "stage", "ThresholdFreeze": "stage",
         "heat_balance_criterion": "laws", "threshold_criterion": "laws", "PRESETS": "params",
         "FreezeParams": "params", "HeatBalanceParams": "params", "ThresholdParams": "params"}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
