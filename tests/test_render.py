"""Mitsuba renders of the surfaces (CPU, tiny images, few samples) and the ``surface`` observer in a run."""

import numpy as np
import pytest

from glaze_surface.reconstruct import Surface
from glaze_surface.render import bounds, choose_variant, frame_camera, render_frame


def box(lo, hi) -> Surface:
    lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
    V = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], np.float32)
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                  [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    return Surface(V, F, 0.0, float(np.prod(hi - lo)), float(np.prod(hi - lo)), 8, 0.001)


def test_variant_is_one_that_renders():
    assert choose_variant("cpu") in ("llvm_ad_rgb", "scalar_rgb")


def test_ice_on_a_branch_renders_and_the_ice_shows():
    branch = box([-0.02, -0.004, -0.004], [0.02, 0.0, 0.004])
    ice = box([-0.01, 0.0, -0.003], [0.01, 0.006, 0.003])
    W, H = 64, 40
    scene = {"solid": branch, "ice": ice}
    cam = frame_camera(*bounds(scene), W, H)
    with_ice = render_frame(scene, width=W, height=H, spp=8, camera=cam, device="cpu").astype(float)
    without = render_frame({"solid": branch}, width=W, height=H, spp=8, camera=cam, device="cpu").astype(float)
    assert with_ice.shape == (H, W, 3)
    assert with_ice.std() > 10, "not a blank image"
    diff = np.abs(with_ice - without).sum(axis=2)
    # the ice's box, seen from the camera, covers the middle of the image above the branch: it changes pixels there
    assert (diff > 30).sum() > 0.03 * W * H
    assert diff[: H // 2, W // 3: 2 * W // 3].mean() > 10


def test_empty_frame_is_a_clear_error():
    from glaze_core.errors import GlazeError

    with pytest.raises(GlazeError, match="nothing to render"):
        bounds({"ice": Surface(np.zeros((0, 3)), np.zeros((0, 3), np.int32), 0.0, 0.0, 0.0, 0, 0.001)})


def test_surface_observer_meshes_and_renders_the_last_step(tmp_path):
    """The observer on a 5-step placed-particle run with every = 2: steps 0, 2, 4 and the last (5) meshed."""
    from glaze_core import simulate

    from .test_export import tiny_run_doc

    doc = tiny_run_doc(tmp_path / "r.h5")
    doc["simulation"]["steps"] = 5
    doc["observers"] = [{"name": "surface", "params": {"every": 2, "directory": str(tmp_path / "s"), "width": 48,
                                                      "height": 32, "spp": 4}}]
    summary = simulate(doc).run(progress=False)
    names = sorted(p.name for p in (tmp_path / "s").iterdir() if p.name != ".glaze-files")  # the manifest
    assert names == ["render.png", "surfaces_000000.ply", "surfaces_000002.ply", "surfaces_000004.ply",
                     "surfaces_000005.ply"]
    assert summary["surface.frames"] == 4
    assert summary["surface.ice_volume_ratio"] == pytest.approx(1.0, abs=0.05)
    assert summary["surface.render_variant"] in ("llvm_ad_rgb", "scalar_rgb")


def test_render_and_skip_observer_from_the_command_line(tmp_path):
    """``glaze run --skip-observer surface`` writes no surface files; ``glaze render`` writes PNGs and a GIF."""
    import json

    from .conftest import run_glaze
    from .test_export import tiny_run_doc

    doc = tiny_run_doc(tmp_path / "r.h5")
    doc["observers"] = [{"name": "surface", "params": {"directory": str(tmp_path / "s")}}]
    (tmp_path / "scene.json").write_text(json.dumps(doc))
    r = run_glaze("run", str(tmp_path / "scene.json"), "--skip-observer", "surface")
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "s").exists()
    r = run_glaze("render", str(tmp_path / "r.h5"), "--frames", "0,last", "--width", "40", "--height", "24",
                  "--spp", "2", "--device", "cpu")
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in (tmp_path / "r_render").iterdir() if p.name != ".glaze-files")
    assert names == ["render.gif", "render_000000.png", "render_000003.png"]
    assert "Mitsuba variant" in r.stdout and "chosen for device 'cpu'" in r.stdout
    from glaze_core.devices import NO_DRIVER

    assert NO_DRIVER not in r.stderr
    r = run_glaze("render", str(tmp_path / "r.h5"), "--width", "24", "--height", "16", "--spp", "1",
                  "--variant", "scalar_rgb", "--out", str(tmp_path / "forced"))
    assert r.returncode == 0, r.stderr
    assert "Mitsuba variant scalar_rgb (given)" in r.stdout and (tmp_path / "forced" / "render_000003.png").is_file()
    r = run_glaze("render", str(tmp_path / "r.h5"), "--variant", "no_such_rgb")
    assert r.returncode == 2 and "no_such_rgb" in r.stderr and "scalar_rgb" in r.stderr
    r = run_glaze("render", str(tmp_path / "r.h5"), "--frames", "7")
    assert r.returncode == 2 and "step(s) 7" in r.stderr
