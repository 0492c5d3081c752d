"""The marker of an environment folder, ``scenes/<env>/.ltrrie-done.json``: what its outputs were made from.

``ltrrie build`` writes it when it moves a finished environment into place, and every stage command updates it when
it swaps its outputs in (:mod:`ltrrie.run.per_env`). One hash per stage (``stage_hashes``, in stage order: the
build's :func:`ltrrie.run.runner.stage_hashes`, a chain over each stage's options and the hash of the stage before
it) and, per stage, how it was run (``stage_runs``: ``input``, the hash of the stage before it when it ran;
``options``, its options as JSON; ``seed``). A stage whose ``input`` is not the current hash of the stage before it
was made from older inputs: :func:`stale` finds it, and the stage commands after it refuse to use it.

A folder without a marker (stage commands or ``ltrrie ingest`` of an older ltrrie) is :func:`adopt`-ed: its outputs
are taken to be from one another, as they were before markers recorded it. ``ltrrie ingest`` records the scene and
the views it writes (:func:`ltrrie.run.per_env.ingest_in_place`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

from ltrrie import __version__
from ltrrie.core import layout
from ltrrie.core.io import read_json
from ltrrie.run.config import canonical_hash
from ltrrie.run.stages import STAGES

MARKER = ".ltrrie-done.json"
ORDER = ("scan",) + tuple(s.name for s in STAGES)  # the stages of an environment, in order
OUTPUTS = {"scan": (layout.SCENE_JSON,), **{s.name: s.outputs for s in STAGES}}
# what each stage's outputs are called in a message, and its main file
MADE = {"scan": ("the scene", layout.SCENE_JSON), "viewpoints": ("viewpoints", layout.VIEWPOINTS),
        "render": ("views", layout.VIEWS), "detect": ("detections", layout.DETECTIONS),
        "filter": ("candidates", layout.CANDIDATES), "pair": ("pairs", layout.PAIRS)}


def read(env_dir) -> Optional[dict]:
    """The marker of ``env_dir``, or None (none, or unreadable: the folder is then as if made without one)."""
    p = Path(env_dir) / MARKER
    if not p.exists():
        return None
    try:
        marker = read_json(p)
    except Exception:
        return None
    return marker if isinstance(marker, dict) else None


def stage_hash(stage: str, options: Any, up: Optional[str], seed: Optional[int]) -> str:
    """The hash a stage command gives a stage's outputs: its options, its seed and the hash of its input. (The
    build's chain leaves the seed to the scan's hash; the two never coincide, so a build over a folder of stage
    commands reruns what they made.)"""
    return canonical_hash({"stage": stage, "opts": options, "up": up, "seed": seed, "by": "stage command"})


def has_outputs(env_dir, stage: str) -> bool:
    env_dir = Path(env_dir)
    return any(True for pattern in OUTPUTS[stage] for _ in env_dir.glob(pattern))


def before(marker: dict, stage: str) -> Optional[str]:
    """The stage whose outputs ``stage`` reads: the nearest earlier one that the marker has (robot environments
    have no viewpoints and render: their detect reads what ingest wrote)."""
    have = marker.get("stage_hashes") or {}
    earlier = [s for s in ORDER[: ORDER.index(stage)] if s in have]
    return earlier[-1] if earlier else None


def runs(marker: dict) -> dict:
    """``stage_runs`` of the marker; a build marker of an older ltrrie has none: its chain is in order."""
    if "stage_runs" in marker:
        return dict(marker["stage_runs"])
    have = marker.get("stage_hashes") or {}
    names = list(have)
    return {name: {"input": have[names[i - 1]] if i else None, "options": None, "seed": None}
            for i, name in enumerate(names)}


def adopt(env_dir) -> dict:
    """A marker for a folder made without one: every stage with outputs there, each made from the one before."""
    marker: dict = {"env_id": Path(env_dir).name, "code_version": __version__, "stage_hashes": {}, "stage_runs": {},
                    "adopted": True}
    up = None
    for stage in ORDER:
        if has_outputs(env_dir, stage):
            h = canonical_hash({"adopted": stage, "up": up})
            marker["stage_hashes"][stage] = h
            marker["stage_runs"][stage] = {"input": up, "options": None, "seed": None}
            up = h
    return marker


def stale(marker: dict, upto: Optional[str] = None, only: bool = False) -> Optional[tuple[str, str]]:
    """The first stage before ``upto`` (all of them: None; ``only``: ``upto`` itself) made from an older input
    than the one there now, as (that stage, the stage it reads); None when every one is up to date."""
    have = marker.get("stage_hashes") or {}
    ran = runs(marker)
    for stage in [upto] if only else ORDER[: ORDER.index(upto)] if upto else ORDER:
        prev = before(marker, stage) if stage in have else None
        if prev is not None and (ran.get(stage) or {}).get("input") != have[prev]:
            return stage, prev
    return None


def stale_message(marker: dict, stage: str, prev: str) -> str:
    """"views are from an older viewpoints.jsonl: run `ltrrie render` again (...)"."""
    after = later(marker, stage)
    also = f" (with --rerun-after it runs {', '.join(after)} again too)" if after else ""
    return f"{MADE[stage][0]} are from an older {MADE[prev][1]}: run `ltrrie {stage}` again{also}"


def later(marker: dict, stage: str) -> list[str]:
    """The stages after ``stage`` that have outputs, in order."""
    have = marker.get("stage_hashes") or {}
    return [s for s in ORDER[ORDER.index(stage) + 1:] if s in have]


def record(marker: dict, stage: str, options: Any, seed: Optional[int]) -> dict:
    """The marker with ``stage`` run again (options, seed) on what its input stage has now."""
    marker = {**marker, "stage_hashes": dict(marker.get("stage_hashes") or {}), "stage_runs": runs(marker),
              "code_version": __version__}
    up_stage = before(marker, stage)
    up = marker["stage_hashes"][up_stage] if up_stage else None
    have = marker["stage_hashes"]
    have[stage] = stage_hash(stage, options, up, seed)
    marker["stage_hashes"] = {s: have[s] for s in ORDER if s in have}  # kept in stage order
    marker["stage_runs"][stage] = {"input": up, "options": options, "seed": seed}
    return marker
