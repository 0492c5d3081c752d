"""The filament backend (open3d OffscreenRenderer, headless on mesa's software Vulkan) against the raycast one.

Each backend runs its engine in a child process of its own (see ltrrie.stages.render.filament)."""
import math

import numpy as np
import pytest

from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov, project
from ltrrie.stages.render.raycast import RaycastBackend
from ltrrie.synth.boxes import box_house, textured_quad

W, H = 160, 120


def _filament(scene, **kw):
    from ltrrie.stages.render.filament import FilamentBackend

    # a first frame that never ends (it happens) is given up on after 20 s, and a fresh engine asked
    return FilamentBackend(scene, **{"start_timeout_s": 60.0, "timeout_s": 20.0, **kw})


def test_backends_agree_on_depth():
    # subdivided: llvmpipe is very slow on the few huge triangles of the plain box house near the camera
    scene = box_house(2, subdivide=3)
    intr = intrinsics_from_hfov(W, H, 60)
    fil = _filament(scene)
    ray = RaycastBackend(scene)
    for pos, yaw in [([4.0, 3.0, 1.0], 150), ([2.0, 1.5, 4.0], 40)]:
        T = camera_to_world_from_yaw(pos, math.radians(yaw))
        a, b = ray.render(intr, T), fil.render(intr, T)
        both = (a.depth > 0) & (b.depth > 0)
        assert both.mean() > 0.9
        close = np.abs(a.depth - b.depth)[both] < 0.02
        assert close.mean() > 0.97, f"only {close.mean():.3f} of pixels within 2 cm"
        assert np.abs(a.rgb.astype(int) - b.rgb.astype(int)).mean() < 12
    fil.close()


def test_filament_texture_orientation_matches_raycast():
    tex = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    tex = np.repeat(np.repeat(tex, 32, 0), 32, 1)
    scene = textured_quad(tex, size=2.0)
    intr = intrinsics_from_hfov(W, H, 90)
    T = camera_to_world_from_yaw([1.0, 1.0, 1.5], math.radians(90), math.radians(-90))
    fil = _filament(scene)
    b = fil.render(intr, T)
    for (x, y), colour in {(0.5, 0.5): (0, 0, 255), (1.5, 1.5): (0, 255, 0), (0.5, 1.5): (255, 0, 0)}.items():
        uv, _ = project(np.array([[x, y, 0.0]]), T, intr)
        got = b.rgb[int(uv[0, 1]), int(uv[0, 0])].astype(int)
        assert np.abs(got - colour).max() < 40, ((x, y), got)
    fil.close()


def test_a_child_that_gives_no_answer_is_killed_and_the_view_fails_clearly():
    from ltrrie.stages.render.filament import FilamentTimeout

    fil = _filament(box_house(1), start_timeout_s=0.01, timeout_s=0.01)  # no engine starts in 10 ms
    with pytest.raises(FilamentTimeout, match=r"gave no answer in 0.01 s \(3 engines tried\)"):
        fil.render(intrinsics_from_hfov(W, H, 60), np.eye(4))
    assert fil.restarts == 3 and fil._proc is None  # two fresh engines were tried, and nothing is left running
    fil.close()


def test_a_dead_child_is_replaced_and_a_new_size_gets_a_fresh_engine():
    scene = box_house(1)
    fil = _filament(scene)
    T = camera_to_world_from_yaw([2.0, 1.5, 1.0], math.radians(30))
    first = fil.render(intrinsics_from_hfov(W, H, 60), T)
    fil._proc.kill()
    fil._proc.wait()
    again = fil.render(intrinsics_from_hfov(W, H, 60), T)
    assert np.array_equal(first.depth, again.depth)
    wide = fil.render(intrinsics_from_hfov(2 * W, 2 * H, 60), T)
    assert wide.depth.shape == (2 * H, 2 * W)
    centre = first.depth[H // 2, W // 2]
    assert abs(wide.depth[H, W] - centre) < 0.05 * centre
    fil.close()
    assert fil._proc is None


def test_the_engine_log_stays_out_of_the_output_and_a_failure_shows_it(capfd):
    from ltrrie.stages.render.filament import FilamentBackend

    fil = _filament(box_house(1))
    fil.render(intrinsics_from_hfov(W, H, 60), np.eye(4))
    log = fil._log
    out, err = capfd.readouterr()
    assert "FEngine" not in out + err  # Filament's start-up banner went to the child's log, not to our streams
    assert "FEngine" in open(log).read()
    fil._proc.kill()  # a dead engine is replaced by a fresh one, which here answers an error
    fil._proc.wait()
    original = FilamentBackend._start

    def start_and_die(self, w, h):
        why = original(self, w, h)
        self._conn.send(("die",))  # not a request the child knows: it answers an error, then is asked to render
        return why

    FilamentBackend._start = start_and_die
    try:
        with pytest.raises(RuntimeError, match="filament renderer failed: .*the engine printed"):
            fil.render(intrinsics_from_hfov(W, H, 60), np.eye(4))
    finally:
        FilamentBackend._start = original
    fil.close()
    import os

    assert not os.path.exists(log)  # the log goes with its engine


def test_huge_triangles_are_split_before_the_upload_and_their_uvs_and_colours_follow():
    from ltrrie.stages.render.filament import _split_large

    # a 4 m x 2 m quad of two triangles, uv = (x / 4, y / 2), colour = (x / 4, y / 2, 0.5): both linear in position
    quad = np.array([[0, 0, 0], [4, 0, 0], [4, 2, 0], [0, 0, 0], [4, 2, 0], [0, 2, 0]], float)
    lin = lambda v: np.c_[v[:, 0] / 4, v[:, 1] / 2]  # noqa: E731
    part = {"name": "p", "vertices": quad, "uv": lin(quad), "colors": np.c_[lin(quad), np.full(6, 0.5)]}
    out = _split_large(part, 1.0)
    tri = out["vertices"].reshape(-1, 3, 3)
    assert len(tri) == 2 * 4 ** 3  # the 4.47 m diagonal needs three halvings to be under 1 m
    assert np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).max() <= 1.0
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert np.isclose(area.sum(), 8.0) and area.min() > 0
    assert np.allclose(out["uv"], lin(out["vertices"]))
    assert np.allclose(out["colors"], np.c_[lin(out["vertices"]), np.full(len(out["vertices"]), 0.5)])
    assert _split_large(part, 0) is part  # 0: as it is
    assert len(_split_large(part, 1e-6, levels=2)["vertices"]) == 6 * 16  # never more than `levels` times

    fil = _filament(box_house(1), max_edge_m=0.5)  # the backend uploads its scene split
    T = camera_to_world_from_yaw([2.0, 1.5, 1.0], math.radians(30))
    assert (fil.render(intrinsics_from_hfov(W, H, 60), T).depth > 0).mean() > 0.9
    v = np.concatenate([p["vertices"] for p in fil._parts]).reshape(-1, 3, 3)
    assert np.linalg.norm(v - np.roll(v, -1, axis=1), axis=2).max() <= 0.5
    fil.close()
