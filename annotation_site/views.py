"""What a task and a finished session look like to the annotator, the same for the JSON API and the pages."""
from __future__ import annotations

import re
from typing import Optional
from urllib.parse import quote

from annotation_site.images import image_urls
from annotation_site.models import Lease, Pair, Study
from annotation_site.studies import lease_max_seconds, merged_config


def side_view(pair: Pair, side: str) -> dict:
    d = pair.data[side]
    url, srcset = image_urls(pair, side)
    return {"image_url": url, "image_srcset": srcset, "width": d["width"], "height": d["height"], "bbox": d["bbox"],
            "class": d.get("class"),
            # largest first, so a small box drawn later (on top) stays clickable inside a large one
            "candidates": sorted(({"index": i, "bbox": c["bbox"], "class": c.get("class")}
                                  for i, c in enumerate(d.get("candidates") or [])),
                                 key=lambda c: -(c["bbox"][2] - c["bbox"][0]) * (c["bbox"][3] - c["bbox"][1]))}


def task_view(study: Study, lease: Lease, pair: Pair, completed: int, quota: int) -> dict:
    cfg = merged_config(study.config)
    return {"task_id": lease.id, "study": study.name, "position": completed + 1, "quota": quota,
            "expires_at": lease.expires_at, "max_expires_at": lease.created_at + lease_max_seconds(cfg),
            "lease_seconds": float(cfg["lease_seconds"]), "target": side_view(pair, "target"),
            "receptacle": side_view(pair, "receptacle")}


def utc(seconds) -> str:
    """A UNIX time as the admin pages say it: ``2026-12-16 14:03:07 UTC``."""
    from datetime import datetime, timezone

    return datetime.fromtimestamp(float(seconds), timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def duration(seconds) -> str:
    """A time span as the pages say it: "45 seconds", "1 minute", "15 minutes", "1.5 minutes"."""
    s = float(seconds)
    if s < 60:
        n = round(s)
        return f"{n} second{'' if n == 1 else 's'}"
    m = round(s / 60, 1)
    text = f"{m:g}"
    return f"{text} minute{'' if text == '1' else 's'}"


_PARAM = re.compile(r"\{(\w+)\}")


def completion(study: Study, params: dict, completed: int, done: bool) -> tuple[Optional[str], Optional[str]]:
    """The completion code and URL once a session is done with at least one task stored."""
    if not done or completed < 1:
        return None, None
    cfg = merged_config(study.config)
    code = cfg.get("completion_code")
    url = cfg.get("completion_url")
    if url:
        values = {**{k: str(v) for k, v in (params or {}).items()}, "code": code or ""}
        url = _PARAM.sub(lambda m: quote(values.get(m.group(1), ""), safe=""), url)
    return code, url


# where MTurk's ExternalQuestion HITs are answered (the turkSubmitTo it appends to the entry link): the worker site
# and its sandbox; the completion page posts the assignment back to {turkSubmitTo}/mturk/externalSubmit
MTURK_SUBMIT_TO = ("https://www.mturk.com", "https://workersandbox.mturk.com")
MTURK_PREVIEW = "ASSIGNMENT_ID_NOT_AVAILABLE"


def mturk_submit(params: dict) -> Optional[tuple[str, str]]:
    """(form action, assignmentId) of a session entered from an MTurk HIT (``assignmentId`` and ``turkSubmitTo``
    in its entry link, turkSubmitTo one of MTurk's own sites); None otherwise."""
    assignment = str((params or {}).get("assignmentId") or "")
    to = str((params or {}).get("turkSubmitTo") or "").rstrip("/")
    if not assignment or assignment == MTURK_PREVIEW or to not in MTURK_SUBMIT_TO:
        return None
    return f"{to}/mturk/externalSubmit", assignment


def preview_pair(pair: Pair) -> dict:
    """What an MTurk preview shows of a task: both images with their boxes, nothing to type into."""
    out = {}
    for side in ("target", "receptacle"):
        d = pair.data[side]
        out[side] = {"url": image_urls(pair, side, 640)[0], "width": d["width"], "height": d["height"],
                     "bbox": d["bbox"]}
    return out

