"""Physically based stills of the surfaces with Mitsuba 3: clear ice on a bark-coloured branch.

Scene (one per frame): the phase surfaces of ``meshing`` as triangle meshes —

- ice a smooth dielectric of refractive index n = 1.31 filled with a purely absorbing medium of the
  measured absorption coefficient of ice, α = 4π·m_im/λ from the Warren & Brandt (2008, J. Geophys. Res.
  113, D14220) compilation at 650, 550 and 450 nm (``ICE_ABSORPTION``; 0.28, 0.052, 0.0026 m⁻¹: over the
  millimetres of a glaze the tint is below 0.1 %, as it is in nature: glaze is clear);
- liquid water n = 1.33 (Hale & Querry 1973, Appl. Opt. 12, 555), both against air, n = 1.000277;
- the branch a texture-free Lambertian (fully rough) diffuse surface of bark colour; the ice's faces on the
  branch are left out, so that light in the ice meets the bark there, not a second surface in the same place —

lit by a sky (``sky``): ``"overcast"`` (default; freezing rain falls from an overcast sky) is an
environment map made here, the CIE standard overcast sky L(θ) = L_z·(1 + 2 cos θ)/3 (Moon & Spencer 1942;
CIE S 011/E:2003 type 1) over a ground of albedo ``GROUND`` (``overcast_envmap``), with a weak sun (a
directional emitter from above and in front, ``SUN``: a path tracer cannot follow a delta sun through a
smooth dielectric, so under a strong one the bark under the ice would show only the sky's share);
``"sunsky"`` is Mitsuba's Hosek–Wilkie sun and sky (Mitsuba ≥ 3.6; a clear day), exposed so that a white
horizontal Lambertian surface shows the same as under the overcast sky (``sky_exposure``). A neutral grey
ground plane (``GROUND``) lies under the scene instead of a backdrop. The path tracer (``volpath``: the
ice's medium) follows up to ``max_depth`` bounces (dielectrics need many).

Denoising: Mitsuba's OptiX denoiser (``mi.OptixDenoiser``) on a CUDA variant; on the CPU variants there is
none, and the image is the path tracer's own (``denoiser_of``).

Camera (``frame_camera``): given (``eye``, ``target``) or framed on a box, which ``render_run`` makes the
union of every rendered frame's, so a sequence keeps one camera. ``view``: ``"auto"`` — a scene thin along z
(a 2-D x–y section, one cell thick) nearly face-on, a 3-D scene obliquely from the front, a little from
above and to the side (the underside, where icicles hang, in view); ``"paper"`` — the paper's figures' view
of a branch: from the side, square to the branch's axis (the box's longest horizontal side) and 20° from
above, framed on the middle half of its length; ``"end"`` — along the axis, 10° from above (the cross-section:
the windward side of Fig. 10). The box is the branch's and its ice's (rain drops falling elsewhere are left
out); the distance fits the box's projection into the field of view.

Variant: ``cuda_ad_rgb`` when Warp sees a GPU, else ``llvm_ad_rgb`` if a test render in a
subprocess succeeds (it can abort the process: Mitsuba 3.9.1's LLVM back end against an
older system libLLVM), else ``scalar_rgb``. ``GLAZE_MITSUBA_VARIANT`` forces one.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from glaze_core.errors import GlazeError
from glaze_core.safe_files import writing

from .reconstruct import Surface
from .writers import write_ply_mesh

IOR_AIR = 1.000277
IOR = {"ice": 1.31, "liquid": 1.33}
# absorption coefficient of pure ice [1/m] at 650, 550, 450 nm (R, G, B): 4π·m_im/λ with m_im = 1.43e-8, 2.29e-9,
# 9.24e-11 of the Warren & Brandt (2008) compilation
ICE_ABSORPTION = (0.276, 0.0523, 0.00258)
BARK = (0.14, 0.095, 0.065)  # linear RGB reflectance of grey-brown bark (albedo about 0.1)
GROUND = (0.30, 0.30, 0.30)  # linear RGB reflectance of the neutral ground (wet soil, asphalt: 0.1–0.3)
SKIES = ("overcast", "sunsky")
VIEWS = ("auto", "paper", "end")
# Freezing rain falls from an overcast sky: the light is mostly the sky's, the sun weak (less than half the sky's
# irradiance on a horizontal surface, π·SKY). A path tracer cannot follow a directional sun through a smooth
# dielectric (its shadow rays stop at the ice), so under a strong sun the bark beneath the clear ice would show
# only the sky's share and look dark; with the sky dominant it shows through the ice as it would.
SKY = (0.90, 0.95, 1.05)  # overcast sky radiance at the zenith [W/(m²·sr)], linear RGB
SUN = (1.5, 1.45, 1.3)  # sun irradiance [W/m²], linear RGB
SUN_DIRECTION = (-0.35, -1.0, -0.45)  # the way the sunlight travels: from above, in front, a little from the side
_PROBE = ("import mitsuba as mi; mi.set_variant('{v}'); "
          "mi.render(mi.load_dict(mi.cornell_box()), spp=1); print('ok')")
_variant_cache: dict[str, str] = {}


def choose_variant(device: str = "auto") -> str:
    """The Mitsuba variant to render with (module docs); probed once per process."""
    forced = os.environ.get("GLAZE_MITSUBA_VARIANT")
    if forced:
        return forced
    if device in _variant_cache:
        return _variant_cache[device]
    import mitsuba as mi

    candidates = []
    if device != "cpu":
        import warp as wp

        if wp.is_cuda_available():
            candidates.append("cuda_ad_rgb")
    candidates.append("llvm_ad_rgb")
    chosen = "scalar_rgb"
    for v in candidates:
        if v not in mi.variants():
            continue
        try:
            r = subprocess.run([sys.executable, "-c", _PROBE.format(v=v)], capture_output=True, text=True,
                               timeout=120)
        except subprocess.TimeoutExpired:
            continue
        if r.returncode == 0 and r.stdout.strip().endswith("ok"):
            chosen = v
            break
    _variant_cache[device] = chosen
    return chosen


def check_variant(variant: str) -> str:
    """``variant`` if this Mitsuba build has it, else a GlazeError naming the ones it has."""
    import mitsuba as mi

    if variant not in mi.variants():
        raise GlazeError(f"Mitsuba variant {variant!r} is not in this build (mitsuba {mi.__version__}); "
                         f"it has: {', '.join(mi.variants())}")
    return variant


@dataclass
class Camera:
    """A pinhole camera: eye and target [m], up vector, horizontal field of view [deg]."""

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float


def frame_camera(lo: np.ndarray, hi: np.ndarray, width: int, height: int, fov: float = 30.0,
                 up=(0.0, 1.0, 0.0), view: str = "auto") -> Camera:
    """A camera that shows the box [lo, hi] from the ``view`` preset (module docs)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    if view not in VIEWS:
        raise GlazeError(f"--view: {view!r} is not one of {', '.join(VIEWS)}")
    size = np.maximum(hi - lo, 1e-9)
    if view == "auto":
        thin = size[2] < 0.25 * max(size[0], size[1])
        look = np.array([0.12, 0.22, 1.0]) if thin else np.array([0.45, 0.3, 1.0])  # from the target to the eye
    else:
        axis = 0 if size[0] >= size[2] else 2  # the branch's axis: the longest horizontal side
        side = np.array([0.0, 0.0, 1.0]) if axis == 0 else np.array([-1.0, 0.0, 0.0])
        along = np.eye(3)[axis]
        if view == "paper":  # square to the axis, 20° from above, the middle half of the length in frame
            look = side * np.cos(np.radians(20.0)) + np.array([0.0, np.sin(np.radians(20.0)), 0.0])
            mid, half = 0.5 * (lo[axis] + hi[axis]), 0.25 * size[axis]
            lo, hi = lo.copy(), hi.copy()
            lo[axis], hi[axis] = mid - half, mid + half
        else:  # end: along the axis, 10° from above
            look = along * np.cos(np.radians(10.0)) + np.array([0.0, np.sin(np.radians(10.0)), 0.0])
    centre = 0.5 * (lo + hi)
    look = look / np.linalg.norm(look)
    up = np.asarray(up, float)
    right = np.cross(up, look)
    right /= np.linalg.norm(right)
    cam_up = np.cross(look, right)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    tan_x = np.tan(np.radians(fov) / 2)
    tan_y = tan_x * height / width
    dist = 0.0
    for c in corners:  # each corner inside the frustum, with a 6 % margin
        depth = c @ look
        dist = max(dist, depth + abs(c @ right) / (0.94 * tan_x), depth + abs(c @ cam_up) / (0.94 * tan_y))
    return Camera(centre + look * dist, centre, up, fov)


def overcast_envmap(height: int = 64) -> np.ndarray:
    """The CIE standard overcast sky over a grey ground as a (height, 2·height, 3) float32 lat-long map, +y up
    (Mitsuba's ``envmap`` layout): L(θ) = L_z·(1 + 2 cos θ)/3 above the horizon, L_z = ``SKY``; below it the
    ground's radiance under that sky, ``GROUND``·E/π with E = 7π/9·L_z the sky's irradiance on the ground."""
    theta = (np.arange(height) + 0.5) / height * np.pi  # zenith angle of each row
    sky = np.asarray(SKY, np.float32)
    above = ((1.0 + 2.0 * np.cos(theta)) / 3.0)[:, None] * sky[None, :]
    ground = np.asarray(GROUND, np.float32) * (7.0 / 9.0) * sky  # ρ·E/π, E = ∫ L cos θ dω = 7π/9·L_z
    rows = np.where((theta < np.pi / 2)[:, None], above, ground[None, :]).astype(np.float32)
    return np.repeat(rows[:, None, :], 2 * height, axis=1)


def _sky_emitters(sky: str) -> dict:
    import mitsuba as mi

    if sky == "overcast":
        return {"sky": {"type": "envmap", "bitmap": mi.Bitmap(overcast_envmap())},
                "sun": {"type": "directional", "direction": list(SUN_DIRECTION),
                        "irradiance": {"type": "rgb", "value": SUN}}}
    if sky == "sunsky":
        return {"sky": {"type": "sunsky"}}
    raise GlazeError(f"--sky: {sky!r} is not one of {', '.join(SKIES)}")


def check_sky(sky: str, variant: str) -> str:
    """``sky`` if this Mitsuba build can light with it, else a GlazeError."""
    import mitsuba as mi

    if sky not in SKIES:
        raise GlazeError(f"--sky: {sky!r} is not one of {', '.join(SKIES)}")
    if sky == "sunsky":
        mi.set_variant(variant)
        try:
            mi.load_dict({"type": "sunsky"})
        except Exception as exc:  # an older Mitsuba: no such plugin
            raise GlazeError(f"--sky sunsky: this Mitsuba ({mi.__version__}) has no sunsky emitter ({exc}); "
                             "use --sky overcast") from None
    return sky


def sky_exposure(sky: str, variant: str) -> float:
    """The factor [1] that makes a white horizontal Lambertian surface under ``sky`` look as it does under the
    overcast sky (whose radiance there is E/π = 7/9·L_z plus the sun's share): 1 for the overcast sky; for the
    sun-sky measured once, on a small render of such a surface seen from above."""
    if sky == "overcast":
        return 1.0
    import mitsuba as mi

    mi.set_variant(variant)
    scene = {"type": "scene", "integrator": {"type": "path", "max_depth": 2},
             "sensor": {"type": "perspective", "fov": 5.0,
                        "to_world": _look_at([0.0, 10.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
                        "film": {"type": "hdrfilm", "width": 4, "height": 4},
                        "sampler": {"type": "independent", "sample_count": 256}},
             **_sky_emitters(sky),
             "plane": {"type": "rectangle", "to_world": mi.ScalarTransform4f().rotate([1.0, 0.0, 0.0], -90.0),
                       "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 1.0}}}}
    measured = float(np.mean(np.asarray(mi.render(mi.load_dict(scene)))))
    cos_sun = -SUN_DIRECTION[1] / float(np.linalg.norm(SUN_DIRECTION))  # the sun's incidence on the ground
    want = float(np.mean(7.0 / 9.0 * np.asarray(SKY) + np.asarray(SUN) * cos_sun / np.pi))
    return want / measured if measured > 0 else 1.0


def denoiser_of(variant: str) -> str | None:
    """``"optix"`` where the variant can denoise (a CUDA variant with ``mi.OptixDenoiser``), else None."""
    import mitsuba as mi

    return "optix" if variant.startswith("cuda") and hasattr(mi, "OptixDenoiser") else None


def scene_dict(surfaces: dict[str, Surface], camera: Camera, width: int, height: int, spp: int, folder: Path,
               max_depth: int = 16, sky: str = "overcast", floor: float | None = None) -> dict:
    """The Mitsuba scene description of one frame (meshes written as PLY files into ``folder``); the ground
    plane at height ``floor`` [m] (default: a box height below the surfaces' box)."""
    import mitsuba as mi

    dist = float(np.linalg.norm(camera.eye - camera.target))
    scene = {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": max_depth},
        "sensor": {"type": "perspective", "fov": camera.fov, "fov_axis": "x",
                   "to_world": _look_at(camera.eye, camera.target, camera.up),
                   "film": {"type": "hdrfilm", "width": width, "height": height, "rfilter": {"type": "gaussian"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        **_sky_emitters(sky),
    }
    if floor is None:
        lo, hi = bounds(surfaces)
        floor = float(lo[1] - max(hi[1] - lo[1], 0.25 * float(np.max(hi - lo))))
    half = 60.0 * dist  # far enough to reach the horizon in any view
    scene["ground"] = {"type": "rectangle",
                       "to_world": mi.ScalarTransform4f().translate([float(camera.target[0]), floor,
                                                                     float(camera.target[2])])
                       @ mi.ScalarTransform4f().rotate([1.0, 0.0, 0.0], -90.0)
                       @ mi.ScalarTransform4f().scale([half, half, 1.0]),
                       "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": GROUND}}}
    for name, s in surfaces.items():
        if len(s.faces) == 0:
            continue
        verts, faces = s.vertices, s.faces
        if s.on_base is not None:  # where ice meets bark, the bark shows: the ice's inner face goes
            used, faces = np.unique(faces[~s.on_base], return_inverse=True)
            verts, faces = verts[used], faces.reshape(-1, 3)
        path = write_ply_mesh(folder / f"{name}.ply", verts, faces)
        if name == "solid":
            scene[name] = {"type": "ply", "filename": str(path),
                           "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": BARK}}}
            continue
        scene[name] = {"type": "ply", "filename": str(path),
                       "bsdf": {"type": "dielectric", "int_ior": IOR[name], "ext_ior": IOR_AIR}}
        if name == "ice":  # pure absorption (albedo 0) at the measured coefficient, metres being the scene's unit
            scene[name]["interior"] = {"type": "homogeneous", "albedo": 0.0,
                                       "sigma_t": {"type": "rgb", "value": ICE_ABSORPTION}}
    return scene


def _look_at(eye, target, up):
    import mitsuba as mi

    return mi.ScalarTransform4f().look_at(origin=[float(v) for v in eye], target=[float(v) for v in target],
                                          up=[float(v) for v in up])


def bounds(surfaces: dict[str, Surface]) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box [m] of the branch and its ice (of the liquid only when there is neither: falling rain
    anywhere in the domain would otherwise shrink the branch in the frame)."""
    pts = [s.vertices for k, s in surfaces.items() if len(s.vertices) and k != "liquid"]
    pts = pts or [s.vertices for s in surfaces.values() if len(s.vertices)]
    if not pts:
        raise GlazeError("nothing to render: the frame has no surface (no particles of the meshed phases)")
    allp = np.concatenate(pts)
    return allp.min(axis=0), allp.max(axis=0)


def render_frame(surfaces: dict[str, Surface], *, width: int = 640, height: int = 400, spp: int = 64,
                 camera: Camera | None = None, variant: str | None = None, device: str = "auto",
                 sky: str = "overcast", exposure: float = 1.0, denoise: bool = True,
                 floor: float | None = None) -> np.ndarray:
    """Render one frame: an (height, width, 3) uint8 sRGB image (``exposure`` scales the linear radiance; the
    OptiX denoiser runs where ``denoise`` and the variant has it, ``denoiser_of``)."""
    import mitsuba as mi

    variant = check_variant(variant or choose_variant(device))
    mi.set_variant(variant)
    if camera is None:
        camera = frame_camera(*bounds(surfaces), width, height)
    with tempfile.TemporaryDirectory(prefix="glaze-render-") as tmp:
        scene = mi.load_dict(scene_dict(surfaces, camera, width, height, spp, Path(tmp), sky=sky, floor=floor))
        img = mi.render(scene, spp=spp)
    if denoise and denoiser_of(variant):
        try:  # the Bitmap form: its size() is (width, height), as the denoiser's input_size wants it
            noisy = mi.Bitmap(img)
            img = mi.TensorXf(np.asarray(mi.OptixDenoiser(input_size=noisy.size(), albedo=False, normals=False,
                                                          temporal=False)(noisy)))
        except Exception as exc:  # an OptiX the driver lacks: say so, and how to render without it
            raise GlazeError(f"the OptiX denoiser failed on {variant} ({type(exc).__name__}: {exc}); "
                             "render with --no-denoise") from None
    if exposure != 1.0:
        img = img * exposure
    return np.asarray(mi.util.convert_to_bitmap(img))[..., :3].copy()


def write_png(path: Path, image: np.ndarray, **rule) -> Path:
    """A PNG of ``image`` by glaze's file rule (``glaze_core.safe_files.writing``; ``rule``: owner, force)."""
    import imageio.v3 as iio

    with writing(path, "png", **rule) as tmp:
        iio.imwrite(tmp, image)
    return path


def write_animation(path: Path, images: list[np.ndarray], fps: float = 4.0, **rule) -> Path:
    """An animated GIF of the frames (imageio), looping; by glaze's file rule like :func:`write_png`."""
    import imageio.v3 as iio

    with writing(path, "gif", **rule) as tmp:
        iio.imwrite(tmp, np.stack(images), duration=1000.0 / fps, loop=0)
    return path
