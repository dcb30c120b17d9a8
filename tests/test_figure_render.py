"""``glaze render --figure`` and ``--movie`` on a tiny run, the fixed camera of a sequence, the sky and the writer."""

from __future__ import annotations

import numpy as np
import pytest

from glaze_surface import render as R
from glaze_surface.figure import time_label, time_lapse_of

from .conftest import run_glaze
from .test_export import tiny_run  # noqa: F401  (the module-scoped fixture: a 3-step run, snapshots 0, 2, 3)


def test_figure_and_movie_from_the_command_line(tiny_run, tmp_path):  # noqa: F811
    import imageio.v3 as iio
    import imageio_ffmpeg

    out = tmp_path / "r"
    r = run_glaze("render", str(tiny_run), "--frames", "0,3", "--width", "64", "--height", "40", "--spp", "4",
                  "--device", "cpu", "--figure", "--movie", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "denoiser: none (the" in r.stdout and "OptiX is CUDA only" in r.stdout
    names = sorted(p.name for p in out.iterdir())
    assert names == [".glaze-files", "figure.png", "render.gif", "render.mp4", "render_000000.png", "render_000003.png"]
    fig = iio.imread(out / "figure.png")
    assert fig.shape[1] == 2 * 64 and fig.shape[0] > 40  # two panels in a row, the labels under them
    panel = iio.imread(out / "render_000003.png")
    assert fig[:, 64:128].std() > 5 and panel.std() > 5  # the second panel is a picture, not a blank
    labels = fig[-(fig.shape[0] - 40) // 2:, :64]  # the label band under the first panel holds dark text
    assert labels.min() < 100
    reader = imageio_ffmpeg.read_frames(str(out / "render.mp4"))
    meta = next(reader)
    frames = list(reader)
    assert meta["size"] == (64, 40) and len(frames) == 2


def test_movie_alone_takes_every_snapshot(tiny_run, tmp_path):  # noqa: F811
    r = run_glaze("render", str(tiny_run), "--width", "32", "--height", "20", "--spp", "2", "--device", "cpu",
                  "--movie", "--no-gif", "--out", str(tmp_path / "m"))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == [".glaze-files", "render.mp4", "render_000000.png",
                                                                   "render_000002.png", "render_000003.png"]


def test_bad_view_and_sky_are_clear_errors(tiny_run, tmp_path):  # noqa: F811
    r = run_glaze("render", str(tiny_run), "--view", "top", "--out", str(tmp_path / "v"))
    assert r.returncode == 2 and "--view" in r.stderr and "paper" in r.stderr
    r = run_glaze("render", str(tiny_run), "--sky", "stormy", "--out", str(tmp_path / "s"))
    assert r.returncode == 2 and "--sky" in r.stderr and "overcast" in r.stderr
    assert not (tmp_path / "v").exists() and not (tmp_path / "s").exists()


def test_one_camera_ground_and_exposure_for_the_whole_sequence(tiny_run, tmp_path, monkeypatch):  # noqa: F811
    from glaze_surface.export import _union_bounds, render_run
    from glaze_surface.meshing import load_meshed

    seen = []

    def record(surfaces, **kw):
        seen.append((kw["camera"], kw["floor"], kw["exposure"]))
        return np.zeros((kw["height"], kw["width"], 3), np.uint8)

    monkeypatch.setattr(R, "render_frame", record)
    render_run(tiny_run, tmp_path / "c", [0, 2, 3], 32, 20, 1, False, "cpu", log=lambda *_: None, view="paper")
    assert len(seen) == 3
    for cam, floor, exposure in seen[1:]:
        assert np.array_equal(cam.eye, seen[0][0].eye) and np.array_equal(cam.target, seen[0][0].target)
        assert floor == seen[0][1] and exposure == seen[0][2] == 1.0
    _, fr = load_meshed(tiny_run, [0, 2, 3])
    lo, hi = _union_bounds(fr)
    want = R.frame_camera(lo, hi, 32, 20, view="paper")
    assert np.allclose(seen[0][0].eye, want.eye) and floor < lo[1]


def test_view_presets_look_at_the_branch_from_where_they_say():
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([0.02, 0.02, 0.3])  # a branch along z
    side = R.frame_camera(lo, hi, 64, 40, view="paper")
    end = R.frame_camera(lo, hi, 64, 40, view="end")
    d_side = (side.eye - side.target) / np.linalg.norm(side.eye - side.target)
    d_end = (end.eye - end.target) / np.linalg.norm(end.eye - end.target)
    assert abs(d_side[2]) < 1e-9 and d_side[0] < 0 and np.degrees(np.arcsin(d_side[1])) == pytest.approx(20.0)
    assert d_end[2] > 0.98 and np.degrees(np.arcsin(d_end[1])) == pytest.approx(10.0)
    full = R.frame_camera(lo, hi, 64, 40, view="auto")
    assert np.linalg.norm(side.eye - side.target) < np.linalg.norm(full.eye - full.target)  # the middle half
    with pytest.raises(Exception, match="--view"):
        R.frame_camera(lo, hi, 64, 40, view="top")


def test_overcast_sky_is_the_cie_overcast_distribution_over_a_grey_ground():
    env = R.overcast_envmap(64)
    assert env.shape == (64, 128, 3) and env.dtype == np.float32
    theta = (np.arange(64) + 0.5) / 64 * np.pi
    lum = env[:, 0, 1] / R.SKY[1]
    up = theta < np.pi / 2
    assert np.allclose(lum[up], (1 + 2 * np.cos(theta[up])) / 3, rtol=1e-6)  # 1 at the zenith, 1/3 at the horizon
    assert np.allclose(env[~up, 0], np.asarray(R.GROUND) * 7 / 9 * np.asarray(R.SKY), rtol=1e-6)
    assert R.sky_exposure("overcast", "scalar_rgb") == 1.0
    assert R.denoiser_of("llvm_ad_rgb") is None and R.denoiser_of("scalar_rgb") is None


def test_ice_is_an_absorbing_dielectric_and_there_is_no_checkerboard(tmp_path):
    from .test_render import box

    scene = {"solid": box([-0.02, -0.004, -0.004], [0.02, 0.0, 0.004]), "ice": box([-0.01, 0.0, -0.003],
                                                                                  [0.01, 0.006, 0.003])}
    cam = R.frame_camera(*R.bounds(scene), 32, 20)
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    d = R.scene_dict(scene, cam, 32, 20, 1, tmp_path)
    assert d["ice"]["bsdf"] == {"type": "dielectric", "int_ior": 1.31, "ext_ior": R.IOR_AIR}
    assert d["ice"]["interior"]["albedo"] == 0.0 and d["ice"]["interior"]["sigma_t"]["value"] == R.ICE_ABSORPTION
    assert d["integrator"]["type"] == "volpath" and "checkerboard" not in repr(d)
    assert d["ground"]["bsdf"]["reflectance"]["value"] == R.GROUND


def test_time_labels_say_the_storm_time_under_a_time_lapse():
    assert time_label(1000, 2.0) == "step 1000 · t = 2 s"
    assert time_label(4000, 8.0, 500.0) == "step 4000 · t = 8 s (66.7 min of storm)"
    assert time_label(10, 0.02, 50.0) == "step 10 · t = 0.02 s (1 s of storm)"
    assert time_lapse_of({"scene": {"params": {"time_lapse": 500.0}}}) == 500.0 and time_lapse_of({}) == 1.0



def _cuda_variant() -> bool:
    import mitsuba as mi
    import warp as wp

    return wp.is_cuda_available() and "cuda_ad_rgb" in mi.variants()


@pytest.mark.skipif(not _cuda_variant(), reason="the OptiX denoiser needs a CUDA variant and a GPU")
def test_the_optix_denoiser_removes_grain_on_cuda():
    from .test_render import box

    scene = {"solid": box([-0.02, -0.004, -0.004], [0.02, 0.0, 0.004]), "ice": box([-0.01, 0.0, -0.003],
                                                                                  [0.01, 0.006, 0.003])}
    cam = R.frame_camera(*R.bounds(scene), 96, 60)
    kw = dict(width=96, height=60, spp=4, camera=cam, variant="cuda_ad_rgb")
    assert R.denoiser_of("cuda_ad_rgb") == "optix"
    noisy = R.render_frame(scene, denoise=False, **kw).astype(float)
    clean = R.render_frame(scene, denoise=True, **kw).astype(float)
    assert clean.shape == noisy.shape == (60, 96, 3)
    def grain(img):  # mean difference between neighbouring pixels: the path tracer's noise at 4 spp
        return np.abs(np.diff(img, axis=1)).mean() + np.abs(np.diff(img, axis=0)).mean()

    assert grain(clean) < 0.7 * grain(noisy)
    assert abs(clean.mean() - noisy.mean()) < 0.1 * noisy.mean()  # the same picture, less grain
