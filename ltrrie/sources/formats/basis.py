"""Basis Universal images (``.basis`` / KTX 2) to RGBA8, with the PyPI package ``opengl-basisu``.

HM3D ``.basis.glb`` files store their textures as ``image/x-basis`` under the legacy glTF extension
``GOOGLE_texture_basis``; KTX 2 (``KHR_texture_basisu``) is read the same way. Rows come back top row first:
a ``.basis`` file flagged ``y_flipped`` (rows flipped at encode time) is flipped back, so the result follows the
image convention of :class:`~ltrrie.sources.base.TexturedMesh` (row 0 = top).
"""
from __future__ import annotations

import numpy as np

from ltrrie.core.errors import InputError

KTX2_IDENTIFIER = b"\xabKTX 20\xbb\r\n\x1a\n"


def is_basis(data: bytes) -> bool:
    return data[:2] == b"sB" or data[:12] == KTX2_IDENTIFIER


def decode(data: bytes, source: str = "<bytes>") -> np.ndarray:
    """Level 0 of the first image as (H, W, 4) uint8; InputError when the package is missing or the data is bad."""
    try:
        import opengl_basisu
    except ImportError:  # pragma: no cover - a core dependency, but say what to install if it is absent
        raise InputError(source, "Basis Universal textures need the package 'opengl-basisu' "
                                  "(pip install opengl-basisu)") from None
    try:
        tex = opengl_basisu.open(bytes(data))
        img = tex.transcode(opengl_basisu.Target.RGBA8, level=0)
    except (opengl_basisu.BasisuError, ValueError, IndexError) as e:
        raise InputError(source, f"Basis Universal data does not transcode ({e})") from None
    rgba = np.asarray(img.data, dtype=np.uint8).reshape(img.height, img.width, 4)
    if getattr(tex, "y_flipped", False):
        rgba = rgba[::-1]
    return np.ascontiguousarray(rgba)
