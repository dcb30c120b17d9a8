"""The ``surface`` observer: phase surfaces every N steps during a run, and a rendered still at its end."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field

from glaze_core import Observer

from .meshing import Frame, SurfaceParams, mesh_frame, up_of
from .writers import combined, write_ply_mesh


class SurfaceObserverParams(SurfaceParams):
    every: int = Field(2500, ge=1, le=100_000_000, description="mesh every N steps (and the last step) [1]")
    directory: str = Field(".", min_length=1, max_length=4096,
                           description="folder of the PLY files and the still (relative to the run's folder)")
    ply: bool = Field(True, description="write surfaces_NNNNNN.ply (every phase, per-face phase) per meshed step")
    render: bool = Field(True, description="render the last meshed step to render.png (Mitsuba 3)")
    width: int = Field(480, ge=16, le=8192, description="still width [px]")
    height: int = Field(300, ge=16, le=8192, description="still height [px]")
    spp: int = Field(32, ge=1, le=65536, description="samples per pixel of the still [1]")


class SurfaceObserver(Observer):
    """Surfaces of ice, liquid and branch (anisotropic kernels + marching cubes) every N steps; a still at the end."""

    name = "surface"
    Params = SurfaceObserverParams
    final = True
    paths = {"directory": ("dir", ())}

    def existing_outputs(self) -> list[tuple[Path, str]]:
        folder = self.path("directory")
        if folder is None:
            return []
        return [*((p, "ply") for p in sorted(folder.glob("surfaces_*.ply"))),
                *(((folder / "render.png", "png"),) if (folder / "render.png").exists() else ())]

    def on_start(self, sim) -> None:
        self.dir = self.path("directory")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.last: Frame | None = None
        self.meshed = 0

    def on_step(self, sim, step: int) -> None:
        st = sim.state
        get = st.live_particles
        frame = Frame(step, sim.time, get("particle_x"), get("particle_phase"),
                      get("particle_mass") if st.has("particle_mass") else None,
                      deposit=get("particle_deposit") if st.has("particle_deposit") else None)
        cfg = sim.config
        mesh_frame(frame, self.params, cfg.particles.radius, cfg.materials, device=sim.device, up=up_of(cfg.pipeline))
        if self.params.ply:
            V, F, P = combined(frame.surfaces)
            write_ply_mesh(self.dir / f"surfaces_{step:06d}.ply", V, F, P, **self.file_rule(sim))
        self.last = frame
        self.meshed += 1

    def on_end(self, sim, summary: dict) -> None:
        summary["surface.frames"] = self.meshed
        if self.last is None:
            return
        for name, s in self.last.surfaces.items():
            if s.target_volume > 0:  # the level set's own volume: smoothing gives the mesh its target back
                summary[f"surface.{name}_volume_ratio"] = s.level_set_volume / s.target_volume
        if self.params.render and any(len(s.faces) for s in self.last.surfaces.values()):
            from .render import choose_variant, render_frame, write_png

            p = self.params
            variant = choose_variant("cpu" if not sim.device.is_cuda else "auto")
            summary["surface.render_variant"] = variant
            img = render_frame(self.last.surfaces, width=p.width, height=p.height, spp=p.spp, variant=variant)
            summary["surface.render"] = str(write_png(self.dir / "render.png", img, **self.file_rule(sim)))
