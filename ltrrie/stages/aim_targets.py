"""What the viewpoints of a floor aim at: the scene's labelled objects (targets and receptacles), or, on a floor
without labels, the geometric segments of :mod:`ltrrie.geometry.segments` (things standing in the room).

``aim_source``: ``labels`` (the labelled objects only; a floor without them gets no viewpoints), ``geometry`` (the
segments, even where there are labels: e.g. to measure the geometry aim against the labelled one), ``auto`` (labels
where the floor has labelled objects, else geometry). The segments are written to ``segments.jsonl`` by the
viewpoints stage and drawn in ``topdown_floor<k>.png``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Optional

from ltrrie.core.records import Segment

AimSourceOption = Literal["auto", "labels", "geometry"]


@dataclass
class AimTarget:
    """One thing a viewpoint may aim at (``aabb`` is what :func:`ltrrie.stages.viewpoints.aim` reads)."""

    aabb: list
    instance_id: Optional[int] = None
    segment_id: Optional[str] = None


def segment_record(seg, env_id: str) -> Segment:
    return Segment(env_id=env_id, **seg.to_dict())


def floor_targets(objects: list, grid, caster, option: AimSourceOption, env_id: str, segment_params=None
                  ) -> tuple[list[AimTarget], Optional[str], list[Segment]]:
    """``(targets, aim source used, segments)`` of one floor; ``objects`` are its labelled objects with a role.
    The source is None when there is nothing to aim at with the chosen option."""
    if option == "labels" or (option == "auto" and objects):
        return [AimTarget(o.aabb, instance_id=o.instance_id) for o in objects], ("labels" if objects else None), []
    from ltrrie.geometry.segments import floor_segments

    segs = floor_segments(caster, grid, segment_params)
    records = [segment_record(s, env_id) for s in segs]
    targets = [AimTarget(r.aabb, segment_id=r.segment_id) for r in records]
    return targets, ("geometry" if targets else None), records
