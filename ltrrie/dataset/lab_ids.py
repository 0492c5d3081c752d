"""Ids that survive the DM2RM lab's parsing (RelaX-Former; see the README's "Training with the lab's code").

Their code splits an image id ``image_{env}_{img}`` on ``_`` and an environment group (several scenes, one gallery)
on ``-``, and derives file paths by plain string replaces (``features`` -> ``llava_features_latent_full_bit``,
``image_features`` -> ``EXTRACTED_IMGS_``, ``npy`` -> ``jpg``). So a lab id is letters and digits only, and does not
contain ``npy``, ``jpg`` or ``features`` (an ``x`` is put after their first letter: ``npy`` -> ``nxpy``).

- environment: the scene's own id from BUILD/scenes/<env_id>/scene.json (``scene_id``: the HM3D hash such as
  ``TEEsavR23oF``, the MP3D scan, a file stem), else the env_id without its source prefix;
- image: the view id (``vp0003_c`` -> ``vp0003c``); a view of an MP3D panorama with a ``lab_image_name``
  (``<scan>/<pano>/idNN.jpg``, the ``skybox`` renderer's) is named as the lab's MP3D images are: waypoint ``<pano>``
  and view ``idNN`` (:func:`mp3d_view_name`), so its lab image id is ``image_{env}_{pano}_{idNN}`` (their
  ``convert_mp3d_dataset.py``: ``"image_" + "_".join(image_path.split("/")[-3:])`` without ``.jpg``) and its file
  ``EXTRACTED_IMGS_/{env}/{pano}/idNN.jpg``; the ``{img}`` of its instruction ids stays the cleaned view id;
- a group of environments (one gallery): its members' lab ids joined by ``-`` in env_id order;
- the ``{serial}`` of an instruction id ``{env}_target_{img}_to_dest_{img}_{serial}``: the respondent's serial
  (SoSci ``RD01_01``, as the lab's create_database_json.py takes it) where the instruction has one, else the
  export's serial (the instructions of the same image pair counted in sample-id order).

Two ids that come out the same get ``x2``, ``x3``, ... in sorted order of the originals, so the map is one to one
(serials: among the instructions of the same image pair).
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Iterable, Optional

from ltrrie.core import layout

_NOT_ALNUM = re.compile(r"[^A-Za-z0-9]+")
_RESERVED = ("npy", "jpg", "features")


def clean(text: str, fallback: str = "x") -> str:
    out = _NOT_ALNUM.sub("", text) or fallback
    for word in _RESERVED:
        out = out.replace(word, word[0] + "x" + word[1:])
    return out


def unique(originals: Iterable[str], cleaned: dict[str, str]) -> dict[str, str]:
    """original -> cleaned id, made one to one by suffixes in sorted order of the originals."""
    taken: set[str] = set()
    out = {}
    for o in sorted(set(originals)):
        base = cleaned[o]
        cand, n = base, 1
        while cand in taken:
            n += 1
            cand = f"{base}x{n}"
        taken.add(cand)
        out[o] = cand
    return out


def scene_id_of(build, env_id: str) -> Optional[str]:
    path = layout.env_dir(build, env_id) / layout.SCENE_JSON
    try:
        sid = json.loads(Path(path).read_text(encoding="utf-8")).get("scene_id")
    except (OSError, ValueError, AttributeError):
        return None
    return str(sid) if sid else None


def environment_ids(build, env_ids: Iterable[str]) -> dict[str, str]:
    """env_id -> lab environment id (see the module docstring)."""
    env_ids = sorted(set(env_ids))
    cleaned = {}
    for e in env_ids:
        sid = scene_id_of(build, e) if build is not None else None
        if sid is None:
            sid = e.split("-", 1)[1] if "-" in e else e
            sid = sid.rsplit("-", 1)[-1] if re.fullmatch(r"\d{5}-\w+", sid) else sid  # HM3D NNNNN-hash
        cleaned[e] = clean(sid, "env")
    return unique(env_ids, cleaned)


def image_ids(view_ids: Iterable[str]) -> dict[str, str]:
    """view_id -> lab image id, one to one within one environment."""
    view_ids = sorted(set(view_ids))
    return unique(view_ids, {v: clean(v, "img") for v in view_ids})


_LAB_VIEW = re.compile(r"id\d\d")
VIEWS = 36  # the simulator's discretized views of a panorama: idNN, NN = 00..35


def mp3d_view_name(lab_image_name: str) -> Optional[tuple[str, str]]:
    """(waypoint, view) of a ``<scan>/<pano>/idNN.jpg`` lab image name: the pano id cleaned (a Matterport pano id,
    32 hex digits, is unchanged) and ``idNN``; None when the name is not of that form."""
    parts = lab_image_name.split("/")
    stem = parts[-1][:-4] if parts[-1].endswith(".jpg") else ""
    if len(parts) != 3 or not parts[1] or not _LAB_VIEW.fullmatch(stem) or int(stem[2:]) >= VIEWS:
        return None
    return clean(parts[1], "vp"), stem


def group_id(members: Iterable[str], lab_env: dict[str, str]) -> str:
    return "-".join(lab_env[e] for e in sorted(members))


def instruction_serials(instructions: Iterable[tuple[str, Optional[str]]]) -> dict[str, str]:
    """(export instruction_id, respondent serial or None) -> {instruction_id: the lab serial}; unique among the
    instructions of one image pair (the ids that differ only in the serial)."""
    by_pair: dict[str, dict[str, str]] = {}
    for iid, respondent in instructions:
        pair, own = iid.rsplit("_", 1)
        given = _NOT_ALNUM.sub("", respondent or "")
        by_pair.setdefault(pair, {})[iid] = clean(given) if given else own
    out: dict[str, str] = {}
    for cleaned in by_pair.values():
        out.update(unique(cleaned, cleaned))
    return out
