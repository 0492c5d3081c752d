"""What every robot ingester is: a plug-in (:data:`ltrrie.sources.robot.INGESTERS`) with a ``name``, an ``Options``
model (:mod:`ltrrie.sources.robot.options`) and ``ingest(source, build, env_id, images=None, overwrite=False,
quiet=True) -> Path``, which writes ``BUILD/scenes/<env_id>/`` like a rendered environment (scene.json with source
``robot``, views.jsonl, images/, optional depth/, ingest_report.json) and returns that folder."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from ltrrie.core.plugins import validate_options
from ltrrie.sources.robot.options import IngesterOptions


class Ingester:
    name = "?"
    Options: type[IngesterOptions] = IngesterOptions

    def __init__(self, options: Optional[IngesterOptions] = None, **settings):
        self.options = options if options is not None else validate_options(self.Options, settings,
                                                                             f"ingester '{self.name}'")

    def ingest(self, source, build, env_id: str, images=None, overwrite: bool = False,
               quiet: bool = True) -> Path:  # pragma: no cover - interface
        """``source``: the log, photo folder or model; ``images``: the images a model names (colmap)."""
        raise NotImplementedError
