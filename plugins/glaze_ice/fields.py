"""Fields the glaze-ice stages declare (see ``glaze_core.fields``)."""

from __future__ import annotations

import warp as wp

from glaze_core import FieldSpec

ICE_FIELDS = (
    FieldSpec("particle_cooling", "particle", wp.float32, "J/m^2",
              "liquid: heat lost per unit area while attached to a surface, the integral of eq. 14 "
              "(restarts at 0 when the particle detaches; with freeze/heat_balance's balance = \"surface\", the "
              "wetted surface's loss it received, given back to the surface when it detaches); ice: heat taken up towards melting per unit "
              "area [J/m^2]"),
    FieldSpec("particle_surface_heat", "particle", wp.float32, "J",
              "fixed particles (freeze/heat_balance with balance = \"surface\"): heat the particle's surface patch "
              "lost while wet that liquid leaving the surface gave back, passed on to the next liquid covering it"),
    FieldSpec("particle_surface_area", "particle", wp.float32, "m^2",
              "fixed particles (freeze/heat_balance with balance = \"surface\"): the particle's patch of the surface "
              "liquid touches (its exposed cap of radius 2·r_d, projected on the cap's normal; 0 if buried)"),
    FieldSpec("particle_pendant_mass", "particle", wp.float32, "kg",
              "fixed particles (freeze/heat_balance with tip = \"spongy\" or \"tube\"): water hanging from the particle, "
              "an icicle's tip, as a pendant drop below a particle's mass (it and the tip's ice in the deposit become "
              "a tip particle at a full particle's mass; freeze.layer); liquid in the mass ledger"),
    FieldSpec("particle_pendant_heat", "particle", wp.float32, "J",
              "fixed particles (tip = \"spongy\" or \"tube\"): the heat that turns the pendant drop's water (particle_pendant_mass) "
              "into ice at T_m, Σ m·(L_f + c_liq·(T_w − T_m)) over the drops it took in"),
    FieldSpec("particle_anchor", "particle", wp.vec4, "m",
              "xyz: position at the end of the last sticking substep; w: 1 if the particle was then wet on a "
              "fixed particle (sticking's no-slip hold, allocated only when hold > 0)"),
    FieldSpec("rain_mass_emitted", "global", wp.float64, "kg",
              "total water mass the emit stage has put into the particle store since the start"),
)
