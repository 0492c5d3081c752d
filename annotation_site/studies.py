"""Studies: their settings, importing pairs (and gold pairs) into them, invite tokens."""
from __future__ import annotations

import copy
import json
import os
import random
import re
import secrets
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

from pydantic import ValidationError
from sqlalchemy import delete, func, select

from ltrrie.core.errors import InputError
from ltrrie.core.io import iter_jsonl_numbered
from ltrrie.core.options import format_errors, parse_value, split_assignment
from ltrrie.core.records import Pair as PairRecord

from annotation_site.db import Database
from annotation_site.models import Invite, Pair, Study, Task
from annotation_site.security import new_id, sha256_hex

STUDY_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}\Z")

# Every setting a study has, with its default. ``ltrrie annotate init --set KEY=VALUE`` changes one
# (dotted keys for qc.*). QC thresholds only decide which flags are shown; nothing is excluded automatically.
DEFAULTS: dict[str, Any] = {
    "per_pair": 3,  # annotations wanted per pair (K task slots); --per-pair, or --set per_pair=K
    "title": "Tell a robot what to carry where",
    "lease_seconds": 900,  # a task is reserved for its annotator this long (15 min)
    "tasks_per_session": 10,  # tasks one visit (Prolific session, MTurk assignment, invite use) gets
    "completion_code": None,  # shown after the last task; generated when the study is created
    "completion_url": None,  # redirect after the last task; {code} and the entry parameters are filled in
    "entry": "open",  # open: platform ids in the entry URL are enough; invite: only invite links work
    "gold_every": 0,  # 0: no gold tasks; N: a gold task after every N tasks (each annotator gets each gold once)
    "min_chars": 1,  # shorter is refused (4xx)
    "max_chars": 1000,  # longer is refused (4xx)
    "qc": {
        "min_seconds": 10.0,  # annotation flag too_fast below this time on task
        "min_words": 5,  # annotation flag too_short below this many words
        "english_min_score": 0.5,  # annotation flag not_english below this score (0..1)
        "near_duplicate": 0.8,  # Jaccard similarity of character 4-grams counted as near-duplicate
        "annotator_min_annotations": 3,  # annotator flags need at least this many annotations
        "annotator_repeat_fraction": 0.3,  # annotator flag repeats: this share of own texts (near-)duplicate
        "annotator_fast_fraction": 0.5,  # annotator flag too_fast: this share of annotations too fast
        "annotator_not_english_fraction": 0.5,
    },
}


def merged_config(config: Optional[dict]) -> dict:
    out = copy.deepcopy(DEFAULTS)
    for k, v in (config or {}).items():
        if k == "qc" and isinstance(v, dict):
            out["qc"].update(v)
        else:
            out[k] = v
    return out


def parse_setting(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` from the command line, read by :mod:`ltrrie.core.options` (VALUE as JSON when it parses:
    numbers, null, true; a YAML list; else the text)."""
    key, raw = split_assignment(item, "--set")
    known = set(DEFAULTS) | {f"qc.{k}" for k in DEFAULTS["qc"]}
    if key not in known or key == "qc":
        raise InputError("--set", f"unknown setting {key!r}; known: {', '.join(sorted(known - {'qc'}))}")
    return key, parse_value(raw)


def apply_settings(config: dict, settings: dict[str, Any]) -> dict:
    config = copy.deepcopy(config or {})
    for key, value in settings.items():
        if key.startswith("qc."):
            config.setdefault("qc", {})[key[3:]] = value
        else:
            config[key] = value
    return config


@dataclass
class ImportReport:
    study: str
    created_study: bool = False
    pairs_added: int = 0
    pairs_unchanged: int = 0
    pairs_changed_kept: list[str] = field(default_factory=list)
    gold_added: int = 0
    tasks_added: int = 0
    tasks_removed: int = 0
    per_pair: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


def _safe_relative(rel: str) -> bool:
    if not rel or "\x00" in rel or rel.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", rel):
        return False
    parts = re.split(r"[\\/]+", rel)
    return ".." not in parts


def _inside(path: str, folder: str) -> bool:
    return os.path.commonpath([path, folder]) == folder


def image_path(root: str, rel: str, images_root: Optional[str] = None) -> Optional[Path]:
    """The file ``root/rel`` names, with every link resolved (``realpath``), when rel is a plain relative path
    (no '..', not absolute) and the resolved file lies inside ``root`` or inside ``images_root``; None otherwise.
    The image is read from the returned path, so a link in the pairs folder can never lead outside both."""
    if not _safe_relative(rel):
        return None
    real = os.path.realpath(os.path.join(root, rel))
    folders = [os.path.realpath(root)] + ([os.path.realpath(images_root)] if images_root else [])
    return Path(real) if any(_inside(real, f) for f in folders) else None


def _image_size(path: Path) -> tuple[int, int]:
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def _check_side(pairs_path: Path, line: int, root: str, name: str, side: dict,
                images_root: Optional[str] = None) -> dict:
    rel = side["image"]
    if not _safe_relative(rel):
        raise InputError(pairs_path, f"{name}.image {rel!r} must be a path relative to the pairs file's folder, "
                                     "without '..'", line)
    p = image_path(root, rel, images_root)
    if p is None:
        real = os.path.realpath(os.path.join(root, rel))
        allowed = f"the pairs file's folder {root}" + (f" or --images-root {images_root}" if images_root else "")
        raise InputError(pairs_path, f"{name}.image {rel!r} resolves to {real}, outside {allowed} (a link that "
                                     "leads out of it; give --images-root DIR to allow images under DIR)", line)
    if not p.is_file():
        raise InputError(pairs_path, f"{name}.image {rel!r}: no such file {p}", line)
    if not side.get("width") or not side.get("height"):
        try:
            side["width"], side["height"] = _image_size(p)
        except Exception as e:  # noqa: BLE001 - report any unreadable image with its path
            raise InputError(pairs_path, f"{name}.image {rel!r}: not a readable image ({e})", line) from None
    w, h = side["width"], side["height"]
    for label, box in [(name, side["bbox"])] + [(f"{name}.candidates[{i}]", c["bbox"]) for i, c in enumerate(side.get("candidates") or [])]:
        if len(box) != 4 or not (0 <= box[0] < box[2] <= w and 0 <= box[1] < box[3] <= h):
            raise InputError(pairs_path, f"{label}.bbox {box} is not inside the {w}x{h} image as [x0,y0,x1,y1]", line)
    return side


def read_pairs(pairs_path: Path, gold: bool = False,
               images_root: Optional[str] = None) -> list[tuple[dict, Optional[dict]]]:
    """(Pair record dict with image sizes filled in, gold expectation) per line, checked; InputError names the line.

    A gold file's line is either a Pair record (the expectation is then: the shown boxes are right and the text
    names both classes) or ``{"pair": <Pair>, "expect": {"target_instance_id": .., "receptacle_instance_id": ..,
    "words": [["mug", "cup"], ["shelf"]]}}`` (each word group must be matched by one of its words)."""
    pairs_path = Path(pairs_path)
    root = str(pairs_path.resolve().parent)
    out, seen = [], {}
    if not pairs_path.is_file():
        raise InputError(pairs_path, "file not found")
    for lineno, obj in iter_jsonl_numbered(pairs_path):
        expect = None
        if gold and isinstance(obj, dict) and "pair" in obj:
            expect = obj.get("expect") or {}
            obj = obj["pair"]
        try:
            rec = PairRecord.model_validate(obj).to_dict()
        except ValidationError as e:
            raise InputError(pairs_path, f"not a valid Pair: {format_errors(e, limit=1)}", lineno) from None
        if rec["pair_id"] in seen:
            raise InputError(pairs_path, f"pair_id {rec['pair_id']!r} also on line {seen[rec['pair_id']]}", lineno)
        seen[rec["pair_id"]] = lineno
        for name in ("target", "receptacle"):
            _check_side(pairs_path, lineno, root, name, rec[name], images_root)
        if gold:
            expect = _gold_expectation(rec, expect)
        out.append((rec, expect))
    return out


def _class_words(cls: Optional[str]) -> list[str]:
    if not cls:
        return []
    name = cls.replace("_", " ").lower().strip()
    words = {name, name.split()[-1]}
    words |= {w + "s" for w in list(words)} | {w + "es" for w in list(words)}
    return sorted(words)


def _gold_expectation(rec: dict, expect: Optional[dict]) -> dict:
    expect = dict(expect or {})
    expect.setdefault("target_instance_id", rec["target"].get("instance_id"))
    expect.setdefault("receptacle_instance_id", rec["receptacle"].get("instance_id"))
    if "words" not in expect:
        expect["words"] = [g for g in (_class_words(rec["target"]["class"]), _class_words(rec["receptacle"]["class"])) if g]
    return expect


def _comparable(data: dict) -> dict:
    return json.loads(json.dumps(data, sort_keys=True))


def init_study(db: Database, name: str, pairs_path=None, per_pair: Optional[int] = None, gold_path=None,
               settings: Optional[dict[str, Any]] = None, images_root=None) -> ImportReport:
    """Create study ``name`` or extend it: new pairs get K task slots, known pair ids are left as they are
    (re-importing adds nothing twice), a new K adds or removes open slots of every pair. Image files (links
    resolved) must lie inside the pairs file's folder or inside ``images_root``."""
    if not STUDY_NAME.match(name):
        raise InputError("--study", f"study name {name!r}: letters, digits, '_', '.', '-' only (at most 64)")
    settings = dict(settings or {})
    from_set = settings.pop("per_pair", None)  # --set per_pair=K: the study's K (kept on the study, not in its config)
    per_pair = per_pair if per_pair is not None else from_set
    if per_pair is not None and not 1 <= per_pair <= 100:
        raise InputError("--per-pair", f"K must be 1..100, got {per_pair}")
    if images_root is not None:
        if not Path(images_root).is_dir():
            raise InputError("--images-root", f"{images_root}: no such folder")
        images_root = os.path.realpath(images_root)
    records = read_pairs(Path(pairs_path), images_root=images_root) if pairs_path else []
    gold_records = read_pairs(Path(gold_path), gold=True, images_root=images_root) if gold_path else []
    roots = (str(Path(pairs_path).resolve().parent) if pairs_path else None,
             str(Path(gold_path).resolve().parent) if gold_path else None)
    report = ImportReport(study=name)
    now = time.time()
    with db.write() as s:
        study = s.scalar(select(Study).where(Study.name == name))
        if study is None:
            config = apply_settings({"completion_code": secrets.token_hex(4).upper()}, settings or {})
            study = Study(name=name, per_pair=per_pair or DEFAULTS["per_pair"], config=config, created_at=now)
            s.add(study)
            s.flush()
            report.created_study = True
        else:
            if settings:
                study.config = apply_settings(study.config, settings)
            if per_pair is not None:
                study.per_pair = per_pair
        report.per_pair = study.per_pair
        existing = {p.pair_id: p for p in s.scalars(select(Pair).where(Pair.study_id == study.id))}
        seq = max((p.seq for p in existing.values()), default=0)
        for (rec, expect), root, is_gold in [(r, roots[0], False) for r in records] + [(r, roots[1], True) for r in gold_records]:
            old = existing.get(rec["pair_id"])
            if old is not None:
                if images_root is not None and old.image_root == root:
                    old.images_root = images_root  # an explicit --images-root also applies to pairs stored before
                if _comparable(old.data) == _comparable(rec) and old.is_gold == is_gold:
                    report.pairs_unchanged += 1
                else:
                    report.pairs_changed_kept.append(rec["pair_id"])
                continue
            seq += 1
            p = Pair(study_id=study.id, pair_id=rec["pair_id"], seq=seq, pub=new_id(), env_id=rec["env_id"],
                     image_root=root, images_root=images_root, data=rec, is_gold=is_gold, gold=expect,
                     created_at=now)
            s.add(p)
            existing[p.pair_id] = p
            if is_gold:
                report.gold_added += 1
            else:
                report.pairs_added += 1
        s.flush()
        report.tasks_added, report.tasks_removed = _sync_slots(s, study)
    return report


def _sync_slots(s, study: Study) -> tuple[int, int]:
    """Give every (non-gold) pair of the study slots 0..K-1; drop open slots at or above K."""
    rng = random.Random()
    have: dict[int, set[int]] = {}
    for pair_pk, slot in s.execute(select(Task.pair_id, Task.slot).where(Task.study_id == study.id)):
        have.setdefault(pair_pk, set()).add(slot)
    added = 0
    pair_pks = s.scalars(select(Pair.id).where(Pair.study_id == study.id, Pair.is_gold.is_(False))).all()
    rows = []
    for pk in pair_pks:
        for slot in range(study.per_pair):
            if slot not in have.get(pk, ()):
                rows.append({"study_id": study.id, "pair_id": pk, "slot": slot, "order_key": rng.randrange(1 << 30),
                             "state": "open"})
    if rows:
        s.execute(Task.__table__.insert(), rows)
        added = len(rows)
    removed = s.execute(delete(Task).where(Task.study_id == study.id, Task.slot >= study.per_pair,
                                           Task.state == "open")).rowcount
    return added, removed or 0


def get_study(s, name: Optional[str]) -> Study:
    if name is None:
        studies = s.scalars(select(Study).order_by(Study.id)).all()
        if len(studies) == 1:
            return studies[0]
        if not studies:
            raise InputError("DB", "no study yet: run `ltrrie annotate init DB --pairs BUILD/pairs.jsonl` first")
        raise InputError("--study", f"several studies, name one: {', '.join(x.name for x in studies)}")
    study = s.scalar(select(Study).where(Study.name == name))
    if study is None:
        known = ", ".join(s.scalars(select(Study.name)).all()) or "none"
        raise InputError("--study", f"no study {name!r}; known: {known}")
    return study


def create_invites(db: Database, study_name: Optional[str], count: int) -> list[str]:
    tokens = [secrets.token_urlsafe(18) for _ in range(count)]
    now = time.time()
    with db.write() as s:
        study = get_study(s, study_name)
        for t in tokens:
            s.add(Invite(study_id=study.id, token_hash=sha256_hex(t), created_at=now))
    return tokens


def study_counts(s, study_id: int) -> dict:
    pairs = s.scalar(select(func.count()).select_from(Pair).where(Pair.study_id == study_id, Pair.is_gold.is_(False)))
    gold = s.scalar(select(func.count()).select_from(Pair).where(Pair.study_id == study_id, Pair.is_gold.is_(True)))
    tasks = dict(s.execute(select(Task.state, func.count()).where(Task.study_id == study_id).group_by(Task.state)).all())
    return {"pairs": pairs or 0, "gold_pairs": gold or 0, "tasks": {k: tasks.get(k, 0) for k in ("open", "leased", "done")}}
