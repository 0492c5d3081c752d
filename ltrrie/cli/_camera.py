"""The camera flags of ``ltrrie viewpoints`` and ``ltrrie render``: one per field of
:class:`ltrrie.core.camera.Camera` (the config's ``camera:`` section), generated from the model."""
from __future__ import annotations

PREFIX = "camera_"
ALIASES = {"hfov_deg": ["--hfov"], "above_floor": ["--camera-height"], "pitch_deg": ["--pitch"]}


def add_camera_flags(p, note: str) -> None:
    from ltrrie.core.camera import Camera
    from ltrrie.core.options import add_flags

    group = p.add_argument_group("camera", f"the camera (the config's top-level `camera:` section); {note}")
    add_flags(group, Camera, aliases=ALIASES, dest_prefix=PREFIX)


def camera_from_args(args, base=None):
    """The camera the flags ask for (``base``'s values, default the default camera's, for the fields not given), or
    None when no camera flag was given."""
    from ltrrie.core.camera import Camera
    from ltrrie.core.options import from_args, given

    if not given(args, Camera, PREFIX):
        return None
    return from_args(args, Camera, base=(base or Camera()).model_dump(), dest_prefix=PREFIX)


def camera_or_default(args):
    from ltrrie.core.camera import Camera

    return camera_from_args(args) or Camera()


def camera_for_env(args, env_dir):
    """For ``ltrrie render``: the camera recorded in the environment (``camera.json``) with the given flags on top,
    or None when no camera flag was given (the stage then takes the recorded one)."""
    from ltrrie.core.camera import read_recorded
    from ltrrie.core.errors import InputError

    try:
        recorded = read_recorded(env_dir)
    except InputError:  # a broken camera.json: that environment's render reports it, the others go on
        recorded = None
    return camera_from_args(args, recorded)
