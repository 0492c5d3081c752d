"""Dataset export: the records (:mod:`.dataset`), the driver (:mod:`.driver`) and the formats, plug-ins found by name
(:data:`EXPORTERS`): built in ``jsonl`` (always written), ``lab``, ``hf``, ``webdataset``, ``croissant``, plus any
registered under the entry-point group ``ltrrie.exporters``. An exporter is a module or object with
``write(data: DatasetRecords, out: Path) -> list[str]`` (the files it wrote, relative to ``out``) and optionally
``CARD_LINE``, its line in the dataset card's list of files.
"""
from ltrrie.core.plugins import Registry

EXPORTERS = Registry("exporter", "ltrrie.exporters", {
    "jsonl": "ltrrie.dataset.export.jsonl",
    "lab": "ltrrie.dataset.export.lab",
    "hf": "ltrrie.dataset.export.hf",
    "webdataset": "ltrrie.dataset.export.webdataset",
    "croissant": "ltrrie.dataset.export.croissant",
}, requires=("write",))


def read_env_views(build, env_id: str):
    """(environment folder, its View records) for the per-environment exporters; errors name the file."""
    from ltrrie.core.errors import InputError
    from ltrrie.core.io import read_jsonl
    from ltrrie.core.layout import VIEWS, env_dir
    from ltrrie.core.records import View

    env = env_dir(build, env_id)
    if not (env / VIEWS).exists():
        raise InputError(env / VIEWS, "no views: render or ingest the environment first")
    views = read_jsonl(env / VIEWS, View)
    if not views:
        raise InputError(env / VIEWS, "the environment has no views")
    return env, views
