"""What every detector sees and returns.

A detector is a class with a ``name``, an ``Options`` pydantic model (its ``--options key=value`` settings) and
``detect(views, scene) -> list[Detection]``. ``views`` are :class:`ViewData` (defined with the view codec in
:mod:`ltrrie.core.views`, named here for plug-ins): the View record, the environment folder, and the image / depth /
instance arrays loaded on first use (a detector that needs only instance ids never decodes a JPEG).
"""
from __future__ import annotations

from typing import ClassVar, Optional

from pydantic import BaseModel, ConfigDict

from ltrrie.core.plugins import validate_options
from ltrrie.core.records import Detection, Scene
from ltrrie.core.views import ViewData  # noqa: F401  (plug-ins take it from here)


class DetectorOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Detector:
    """Base class of the detector plug-ins (third-party ones may subclass it or only follow its shape)."""

    name: ClassVar[str] = "?"
    Options: ClassVar[type[DetectorOptions]] = DetectorOptions

    def __init__(self, options: Optional[DetectorOptions] = None, **kwargs):
        self.options = options if options is not None else validate_options(self.Options, kwargs,
                                                                             f"detector '{self.name}'")
        self.setup()

    def setup(self) -> None:
        """What the detector sets up once its options are validated (``self.options``); nothing here."""

    def detect(self, views: list[ViewData], scene: Scene) -> list[Detection]:  # pragma: no cover - interface
        raise NotImplementedError

