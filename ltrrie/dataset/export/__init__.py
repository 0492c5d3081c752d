"""Exporters: dataset formats (jsonl, lab, hf, webdataset, croissant), COCO, MCAP, COLMAP."""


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
