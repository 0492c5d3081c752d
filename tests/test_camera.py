"""The one camera (ltrrie.core.camera): intrinsics from ltrrie.core.frames, and the camera.json a build records."""
from __future__ import annotations

import pytest

from ltrrie.core.camera import DEFAULT, Camera, read_recorded, write_recorded
from ltrrie.core.errors import InputError
from ltrrie.core.frames import intrinsics_from_hfov


def test_defaults_are_the_hsr_like_camera_and_intrinsics_come_from_frames():
    assert (DEFAULT.width, DEFAULT.height, DEFAULT.hfov_deg, DEFAULT.above_floor, DEFAULT.pitch_deg) == \
        (640, 480, 60.0, 1.0, 0.0)
    assert DEFAULT.aspect == 4 / 3
    cam = Camera(width=320, height=200, hfov_deg=90)
    assert cam.intrinsics() == intrinsics_from_hfov(320, 200, 90) and cam.intrinsics()["fx"] == pytest.approx(160)
    assert cam.differences(DEFAULT) == {"width": (320, 640), "height": (200, 480), "hfov_deg": (90.0, 60.0)}
    with pytest.raises(ValueError, match="less than 179"):
        Camera(hfov_deg=200)


def test_recorded_camera_round_trips(tmp_path):
    assert read_recorded(tmp_path) is None
    cam = Camera(height=240, above_floor=1.25)
    write_recorded(tmp_path, cam)
    assert read_recorded(tmp_path) == cam
    (tmp_path / "camera.json").write_text('{"width": 640, "fov": 3}')
    with pytest.raises(InputError, match=r"camera\.json: not a valid Camera"):
        read_recorded(tmp_path)
