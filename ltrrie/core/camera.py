"""The one camera of a build: the picture it takes (width, height, horizontal field of view) and where it sits on
the robot (height of the optical centre above the floor, pitch).

Viewpoints aim with it (the camera height, the pitch, and the framing check of ``aim: nearest_framed``: the same
field of view and aspect as the rendered image) and write it to ``scenes/<env>/camera.json``; the renderer takes the
camera from there, so the views are the pictures the aim was computed for. The build config has one ``camera:``
section; ``ltrrie viewpoints`` and ``ltrrie render`` have one flag per field (``--width``, ``--hfov-deg``, ...).
Intrinsics follow :mod:`ltrrie.core.frames` (square pixels, centred principal point).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core import layout
from ltrrie.core.frames import intrinsics_from_hfov
from ltrrie.core.io import read_json, write_json


class Camera(BaseModel):
    """A pinhole camera on the robot (defaults: the Toyota HSR head camera, as in the paper)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    width: int = Field(640, ge=8, le=8192, description="image width (pixels)")
    height: int = Field(480, ge=8, le=8192, description="image height (pixels)")
    hfov_deg: float = Field(60.0, gt=1, lt=179, description="horizontal field of view (degrees; HSR head camera: "
                            "~58-60, habitat: 90)")
    above_floor: float = Field(1.0, gt=0, description="optical centre above the floor (metres; HSR-like)")
    pitch_deg: float = Field(0.0, gt=-90, lt=90, description="tilt of the optical axis (degrees, positive up)")

    @property
    def aspect(self) -> float:
        """width / height."""
        return self.width / self.height

    def intrinsics(self) -> dict:
        """``{width, height, fx, fy, cx, cy}`` of :func:`ltrrie.core.frames.intrinsics_from_hfov`."""
        return intrinsics_from_hfov(self.width, self.height, self.hfov_deg)

    def differences(self, other: "Camera") -> dict:
        """``{field: (self's value, other's value)}`` of the fields where the two cameras differ."""
        return {k: (getattr(self, k), getattr(other, k)) for k in type(self).model_fields
                if getattr(self, k) != getattr(other, k)}


DEFAULT = Camera()


def write_recorded(env_dir, camera: Camera) -> None:
    """``scenes/<env>/camera.json``: the camera the viewpoints were aimed with (the renderer reads it)."""
    write_json(Path(env_dir) / layout.CAMERA, camera.model_dump(mode="json"))


def read_recorded(env_dir) -> Optional[Camera]:
    """The camera of ``scenes/<env>/camera.json``; None where there is none (viewpoints written without it)."""
    p = Path(env_dir) / layout.CAMERA
    if not p.exists():
        return None
    return read_json(p, Camera)


def camera_schemas() -> dict[str, dict]:
    """The JSON Schema of camera.json (``ltrrie schemas``)."""
    schema = Camera.model_json_schema(mode="serialization")
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = "https://ltrrie.dev/schemas/camera.schema.json"
    return {"camera": schema}
