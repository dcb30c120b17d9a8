"""Physically based stills of the surfaces with Mitsuba 3: clear ice on a bark-coloured branch.

Scene (one per frame): the phase surfaces of ``meshing`` as triangle meshes — ice a smooth
dielectric of refractive index n = 1.31, liquid water n = 1.33 (both against air,
n = 1.000277; ice and water indices at visible wavelengths: Warren & Brandt 2008,
J. Geophys. Res. 113, D14220; Hale & Querry 1973, Appl. Opt. 12, 555), the branch a
Lambertian (fully rough) diffuse surface of bark colour; the ice's faces on the branch
are left out, so that light in the ice meets the bark there, not a second surface in the
same place —, lit by a uniform overcast sky and a weak
sun (a directional emitter from above and in front; ``SKY``, ``SUN``), before a grey checkered backdrop so
that refraction through the clear ice shows. The path tracer follows up to ``max_depth``
bounces (dielectrics need many).

Camera: given (``eye``, ``target``) or framed automatically on the bounding box of every
surface: a scene thin along z (a 2-D x–y section, one cell thick) is seen nearly
face-on, a 3-D scene obliquely from the front, a little from above and to the side (the
underside, where icicles hang, in view); the box is the branch's and its ice's (rain drops
falling elsewhere are left out of the framing); the distance fits the box's projection
into the field of view, whatever the scene's size.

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
BARK = (0.22, 0.13, 0.07)  # linear RGB reflectance of dark bark
# Freezing rain falls from an overcast sky: the light is mostly the sky's, the sun weak (less than half the sky's
# irradiance on a horizontal surface, π·SKY). A path tracer cannot follow a directional sun through a smooth
# dielectric (its shadow rays stop at the ice), so under a strong sun the bark beneath the clear ice would show
# only the sky's share and look dark; with the sky dominant it shows through the ice as it would.
SKY = (0.90, 0.95, 1.05)  # sky radiance [W/(m²·sr)], linear RGB
SUN = (1.5, 1.45, 1.3)  # sun irradiance [W/m²], linear RGB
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
                 up=(0.0, 1.0, 0.0)) -> Camera:
    """A camera that shows the whole box [lo, hi] (module docs), nearly face-on when the box is thin in z."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre, size = 0.5 * (lo + hi), np.maximum(hi - lo, 1e-9)
    thin = size[2] < 0.25 * max(size[0], size[1])
    view = np.array([0.12, 0.22, 1.0]) if thin else np.array([0.45, 0.3, 1.0])  # from the target to the eye
    view /= np.linalg.norm(view)
    up = np.asarray(up, float)
    right = np.cross(up, view)
    right /= np.linalg.norm(right)
    cam_up = np.cross(view, right)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    tan_x = np.tan(np.radians(fov) / 2)
    tan_y = tan_x * height / width
    dist = 0.0
    for c in corners:  # each corner inside the frustum, with a 6 % margin
        depth = c @ view
        dist = max(dist, depth + abs(c @ right) / (0.94 * tan_x), depth + abs(c @ cam_up) / (0.94 * tan_y))
    return Camera(centre + view * dist, centre, up, fov)


def scene_dict(surfaces: dict[str, Surface], camera: Camera, width: int, height: int, spp: int, folder: Path,
               max_depth: int = 16) -> dict:
    """The Mitsuba scene description of one frame (meshes written as PLY files into ``folder``)."""
    view = camera.eye - camera.target
    dist = float(np.linalg.norm(view))
    view = view / dist
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": max_depth},
        "sensor": {"type": "perspective", "fov": camera.fov, "fov_axis": "x",
                   "to_world": _look_at(camera.eye, camera.target, camera.up),
                   "film": {"type": "hdrfilm", "width": width, "height": height, "rfilter": {"type": "gaussian"}},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": SKY}},
        "sun": {"type": "directional", "direction": [-0.35, -1.0, -0.45],
                "irradiance": {"type": "rgb", "value": SUN}},
    }
    # backdrop: a checkered card facing the camera, behind the target (as far behind as the eye is in front)
    half = dist * np.tan(np.radians(camera.fov) / 2) * 2.2
    centre = camera.target - view * 0.8 * dist
    scene["backdrop"] = {"type": "rectangle", "to_world": _card(centre, view, camera.up, half),
                         "bsdf": {"type": "diffuse", "reflectance": {
                             "type": "checkerboard", "color0": {"type": "rgb", "value": [0.55, 0.55, 0.55]},
                             "color1": {"type": "rgb", "value": [0.22, 0.22, 0.24]},
                             "to_uv": _uv_scale(10.0)}}}
    for name, s in surfaces.items():
        if len(s.faces) == 0:
            continue
        verts, faces = s.vertices, s.faces
        if s.on_base is not None:  # where ice meets bark, the bark shows: the ice's inner face goes
            used, faces = np.unique(faces[~s.on_base], return_inverse=True)
            verts, faces = verts[used], faces.reshape(-1, 3)
        path = write_ply_mesh(folder / f"{name}.ply", verts, faces)
        if name == "solid":
            bsdf = {"type": "diffuse", "reflectance": {"type": "rgb", "value": BARK}}
        else:
            bsdf = {"type": "dielectric", "int_ior": IOR[name], "ext_ior": IOR_AIR}
        scene[name] = {"type": "ply", "filename": str(path), "bsdf": bsdf}
    return scene


def _look_at(eye, target, up):
    import mitsuba as mi

    return mi.ScalarTransform4f().look_at(origin=[float(v) for v in eye], target=[float(v) for v in target],
                                          up=[float(v) for v in up])


def _card(centre, normal, up, half):
    """A square of half-width ``half`` at ``centre`` facing ``normal`` (Mitsuba's rectangle faces +z)."""
    import mitsuba as mi

    return (mi.ScalarTransform4f().look_at(origin=[float(v) for v in centre],
                                           target=[float(v) for v in centre + normal],
                                           up=[float(v) for v in up])
            @ mi.ScalarTransform4f().scale([float(half), float(half), 1.0]))


def _uv_scale(k: float):
    import mitsuba as mi

    return mi.ScalarTransform3f().scale([k, k]) if hasattr(mi, "ScalarTransform3f") else mi.ScalarTransform4f().scale([k, k, 1.0])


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
                 camera: Camera | None = None, variant: str | None = None, device: str = "auto") -> np.ndarray:
    """Render one frame: an (height, width, 3) uint8 sRGB image."""
    import mitsuba as mi

    mi.set_variant(check_variant(variant or choose_variant(device)))
    if camera is None:
        camera = frame_camera(*bounds(surfaces), width, height)
    with tempfile.TemporaryDirectory(prefix="glaze-render-") as tmp:
        scene = mi.load_dict(scene_dict(surfaces, camera, width, height, spp, Path(tmp)))
        img = mi.render(scene, spp=spp)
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
