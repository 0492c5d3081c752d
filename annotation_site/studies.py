"""Studies: their settings, importing pairs (and gold pairs) into them, invite tokens."""
from __future__ import annotations

import copy
import json
import os
import random
import re
import secrets
import time
import types
import typing
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, Optional
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError
from sqlalchemy import delete, func, select

from ltrrie.core.errors import InputError
from ltrrie.core.io import iter_jsonl_numbered
from ltrrie.core.options import error_keys, format_errors, split_assignment, value_for
from ltrrie.core.records import Pair as PairRecord

from annotation_site.db import Database
from annotation_site.models import Invite, Pair, Study, Task
from annotation_site.security import new_id, sha256_hex

STUDY_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}\Z")

# -- settings: one model per group (the study's, its QC thresholds); ``ltrrie annotate init --set KEY=VALUE``
# changes one (dotted keys for qc.*), and every value is checked at init (type and range). QC thresholds only
# decide which flags are shown; nothing is excluded automatically.
_PRINTABLE = r"^[^\x00-\x1f\x7f]*$"


class QCSettings(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    min_seconds: float = Field(10.0, ge=0, description="annotation flag too_fast below this time on task (seconds)")
    min_words: int = Field(5, ge=0, description="annotation flag too_short below this many words")
    english_min_score: float = Field(0.5, ge=0, le=1, description="annotation flag not_english below this score")
    near_duplicate: float = Field(0.8, gt=0, le=1, description="Jaccard similarity of character 4-grams counted as "
                                                               "near-duplicate")
    annotator_min_annotations: int = Field(3, ge=1, description="annotator flags need at least this many annotations")
    annotator_repeat_fraction: float = Field(0.3, gt=0, le=1, description="annotator flag repeats: this share of "
                                                                          "own texts (near-)duplicate")
    annotator_fast_fraction: float = Field(0.5, gt=0, le=1, description="annotator flag too_fast: this share of "
                                                                        "annotations too fast")
    annotator_not_english_fraction: float = Field(0.5, gt=0, le=1)


class StudySettings(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)
    per_pair: int = Field(3, ge=1, le=100, description="annotations wanted per pair (K task slots); --per-pair")
    title: str = Field("Tell a robot what to carry where", min_length=1, max_length=200, pattern=_PRINTABLE)
    lease_seconds: float = Field(900.0, gt=0, le=7 * 86400, description="a task is reserved for its annotator this "
                                                                         "long (15 min); --lease-minutes")
    lease_max_seconds: Optional[float] = Field(
        None, gt=0, description="the longest a task stays reserved while its annotator keeps working (the page "
                                "renews the reservation while they type); default 4 x lease_seconds")
    tasks_per_session: int = Field(10, ge=1, le=100000, description="tasks one visit (Prolific session, MTurk "
                                                                    "assignment, invite use) gets")
    completion_code: Optional[str] = Field(None, min_length=1, max_length=64, pattern=_PRINTABLE,
                                           description="shown after the last task; generated for a new study")
    completion_url: Optional[str] = Field(None, max_length=2000, description="redirect after the last task; {code} "
                                                                             "and the entry parameters are filled in")
    entry: Literal["open", "invite"] = Field("open", description="open: platform ids in the entry URL are enough; "
                                                                 "invite: only invite links work")
    gold_every: int = Field(0, ge=0, le=100000, description="0: no gold tasks; N: a gold task after every N tasks "
                                                            "(each annotator gets each gold once)")
    min_chars: int = Field(1, ge=1, le=20000, description="shorter is refused (4xx)")
    max_chars: int = Field(1000, ge=1, le=20000, description="longer is refused (4xx)")
    qc: QCSettings = Field(default_factory=QCSettings)

    @field_validator("completion_url")
    @classmethod
    def _http_url(cls, v: Optional[str]) -> Optional[str]:
        if v is not None:
            parts = urlsplit(v)
            if parts.scheme not in ("http", "https") or not parts.netloc or re.search(r"[\x00-\x20\x7f]", v):
                raise PydanticCustomError("url", "{v!r} is not an http:// or https:// URL", {"v": v})
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "StudySettings":
        if self.min_chars > self.max_chars:
            raise PydanticCustomError("min_max", "min_chars {lo} is more than max_chars {hi}",
                                      {"lo": self.min_chars, "hi": self.max_chars})
        if self.lease_max_seconds is not None and self.lease_max_seconds < self.lease_seconds:
            raise PydanticCustomError("lease_max", "lease_max_seconds {m:g} is less than lease_seconds {s:g}",
                                      {"m": self.lease_max_seconds, "s": self.lease_seconds})
        return self


# what each check of the model allows, for the error message (a model-level check: the key it names)
_ALLOWED_CHECKS = {"min_chars": "at most max_chars", "lease_max_seconds": "at least lease_seconds"}

DEFAULTS: dict[str, Any] = StudySettings().model_dump()


def lease_max_seconds(cfg: dict) -> float:
    """The longest one task stays reserved with renewals (``lease_max_seconds``, default 4 x ``lease_seconds``)."""
    return float(cfg.get("lease_max_seconds") or 4 * float(cfg["lease_seconds"]))


def merged_config(config: Optional[dict]) -> dict:
    out = copy.deepcopy(DEFAULTS)
    for k, v in (config or {}).items():
        if k == "qc" and isinstance(v, dict):
            out["qc"].update(v)
        else:
            out[k] = v
    return out


def _setting_field(key: str):
    model, name = (QCSettings, key[3:]) if key.startswith("qc.") else (StudySettings, key)
    return model.model_fields.get(name)


def allowed_values(key: str) -> str:
    """What a setting takes, in words: ``a whole number 1..100000``, ``one of: open, invite``, ..."""
    if key in _ALLOWED_CHECKS:
        return _ALLOWED_CHECKS[key]
    info = _setting_field(key)
    if info is None:
        return ""
    ann = info.annotation
    if typing.get_origin(ann) in (typing.Union, types.UnionType):  # Optional[X]: what X takes
        ann = next(a for a in typing.get_args(ann) if a is not type(None))
    if key == "completion_url":
        text = "an http:// or https:// URL"
    elif typing.get_origin(ann) is typing.Literal:
        text = "one of: " + ", ".join(typing.get_args(ann))
    elif ann in (int, float):
        lo = hi = None
        for m in info.metadata:
            for attr, op in (("ge", ">="), ("gt", ">")):
                if getattr(m, attr, None) is not None:
                    lo = (op, getattr(m, attr))
            for attr, op in (("le", "<="), ("lt", "<")):
                if getattr(m, attr, None) is not None:
                    hi = (op, getattr(m, attr))
        text = "a whole number" if ann is int else "a number"
        if ann is int and lo and hi and lo[0] == ">=" and hi[0] == "<=":
            text += f" {lo[1]:g}..{hi[1]:g}"
        else:
            text += "".join(f" {op} {v:g}" for op, v in ([lo] if lo else [])) + \
                    (" and" if lo and hi else "") + "".join(f" {op} {v:g}" for op, v in ([hi] if hi else []))
    elif ann is str:
        lengths = [(getattr(m, "min_length", None), getattr(m, "max_length", None)) for m in info.metadata]
        lo = next((a for a, _ in lengths if a is not None), 0)
        hi = next((b for _, b in lengths if b is not None), None)
        text = f"text of {lo}..{hi} printable characters" if hi else "text"
    else:
        text = ann.__name__
    return text


def settings_keys() -> list[str]:
    return sorted([k for k in StudySettings.model_fields if k != "qc"] + [f"qc.{k}" for k in QCSettings.model_fields])


def parse_setting(item: str) -> tuple[str, Any]:
    """``KEY=VALUE`` from the command line, read by :mod:`ltrrie.core.options` (VALUE as JSON when it parses:
    numbers, null, true; a YAML list; else the text; the text as typed for a text setting)."""
    key, raw = split_assignment(item, "--set")
    if key not in settings_keys():
        raise InputError("--set", f"unknown setting {key!r}; known: {', '.join(settings_keys())}")
    return key, value_for(StudySettings, key, raw)


def check_settings(config: dict, flags: Optional[dict[str, str]] = None) -> dict:
    """A study's stored settings (``config``: the keys set, qc as a dict) checked against :class:`StudySettings`;
    the first bad one is an InputError naming its flag (``flags``: key -> flag it came from) or ``--set`` and key,
    and what it allows. Returns the config with each value as the model has it (``"5"`` stays refused)."""
    flags = flags or {}
    data = {k: v for k, v in (config or {}).items()}
    try:
        model = StudySettings.model_validate(data)
    except ValidationError as e:
        key, msg = error_keys(e)[0]
        if not key or key in _ALLOWED_CHECKS:  # a check of the model: name the first key it names
            key = next((k for k in _ALLOWED_CHECKS if k in msg), key)
        allowed = allowed_values(key)
        where = flags.get(key, "--set")
        label = "" if where != "--set" else f"key '{key}': "
        raise InputError(where, f"{label}{msg}" + (f" (allowed: {allowed})" if allowed else "")) from None
    dumped = model.model_dump()
    out = {k: dumped[k] for k in data if k != "qc"}
    if "qc" in data:
        out["qc"] = {k: dumped["qc"][k] for k in data["qc"]}
    return out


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
               settings: Optional[dict[str, Any]] = None, images_root=None,
               flags: Optional[dict[str, str]] = None) -> ImportReport:
    """Create study ``name`` or extend it: new pairs get K task slots, known pair ids are left as they are
    (re-importing adds nothing twice), a new K adds or removes open slots of every pair. Image files (links
    resolved) must lie inside the pairs file's folder or inside ``images_root``. The settings with those stored
    before are checked (:func:`check_settings`; ``flags``: the command-line flag each key came from) before
    anything is stored."""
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
            config = check_settings(apply_settings({"completion_code": secrets.token_hex(4).upper()}, settings), flags)
            study = Study(name=name, per_pair=per_pair or DEFAULTS["per_pair"], config=config, created_at=now)
            s.add(study)
            s.flush()
            report.created_study = True
        else:
            if settings:
                study.config = check_settings(apply_settings(study.config, settings), flags)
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
