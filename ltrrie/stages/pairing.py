"""Pairs: a target-object candidate image with a receptacle candidate image of the same environment.

Hard rules: the two images differ; the target and the receptacle are different instances; the target does not
already rest on or in that receptacle (3D boxes from scene.json, or for instances associated from boxes-only
detections the boxes of ``instances.jsonl``: the target's footprint centre lies over the receptacle's footprint and
its bottom lies within the receptacle's height band, both with ``rest_margin``, or ``rest_margin_associated`` for
associated instances, whose boxes are the lifted points of what the views saw; where boxes were associated, one
that could not be placed in 3D is not paired); at most
one pair per (target instance, receptacle instance); one image serves in at most ``max_image_uses`` pairs.

Balance: pairs are picked greedily, each time the allowed combination whose target class and receptacle class have
been used least so far in this environment, then whose instances and images have been used least, then (with
``prefer_rare_classes``) whose classes are rarer in HM3D-Semantics (the vocabulary's frequencies), then the one with
the larger, more visible boxes; remaining ties are broken by a random order seeded from (run seed, env id).
Environments stay independent (the unit of parallel work): balance holds within each environment, and the rarity
preference keeps the classes found in every home (pillow, cabinet) from taking every environment's first picks,
so no class dominates the run either; the command's summary reports the class shares across the run.
"""
from __future__ import annotations

import collections
import hashlib
import random
from typing import Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import read_json, read_jsonl, write_jsonl
from ltrrie.core.records import CandidateBox, Detection, Pair, PairSide, Scene, View
from ltrrie.core.seeds import derive_seed


class PairOptions(BaseModel):
    """The ``pair`` section of a build config."""

    model_config = ConfigDict(extra="forbid")
    per_env: int = Field(20, ge=0, description="pairs per environment at most")
    max_image_uses: int = Field(3, ge=1, description="pairs one image may appear in")
    rest_margin: float = Field(0.05, ge=0, description="metres of slack for the 'already on or in' test")
    rest_margin_associated: float = Field(0.1, ge=0, description="the same for associated instances (boxes of "
                                          "the points their views saw)")
    combos_per_instance_pair: int = Field(3, ge=1, description="best image combinations kept per instance pair")
    prefer_rare_classes: bool = Field(True, description="among equally used classes, pick the rarer ones first")


def class_commonness() -> dict[str, float]:
    """Each vocabulary class's share of its role's objects in HM3D-Semantics (0 for classes it does not know)."""
    from ltrrie import vocab

    rows = vocab.classes()
    totals = collections.Counter()
    for c in rows:
        totals[c["role"]] += c["frequency"] or 0
    return {c["name"]: (c["frequency"] or 0) / max(1, totals[c["role"]]) for c in rows}


def rests_on_or_in(target_aabb, receptacle_aabb, margin: float) -> bool:
    (tlo, thi), (rlo, rhi) = np.asarray(target_aabb, float), np.asarray(receptacle_aabb, float)
    cx, cy = (tlo[:2] + thi[:2]) / 2.0
    over = rlo[0] - margin <= cx <= rhi[0] + margin and rlo[1] - margin <= cy <= rhi[1] + margin
    return bool(over and rlo[2] - margin <= tlo[2] <= rhi[2] + margin)


def _instance_key(d: Detection, index: int):
    return ("i", d.instance_id) if d.instance_id is not None else ("d", d.view_id, index)


def _quality(d: Detection, view: View) -> float:
    x0, y0, x1, y1 = d.bbox
    share = max(0.0, (x1 - x0) * (y1 - y0)) / float(view.width * view.height)
    return float(np.sqrt(share) * (d.visible_fraction if d.visible_fraction is not None else 1.0) * d.score)


def _pair_id(env_id: str, t: Detection, r: Detection) -> str:
    key = "|".join(map(str, (env_id, t.view_id, t.instance_id, t.bbox, r.view_id, r.instance_id, r.bbox)))
    return f"{env_id}_{hashlib.sha1(key.encode()).hexdigest()[:12]}"


def _side(env_id: str, d: Detection, view: View, image_boxes: list[Detection]) -> PairSide:
    others = [CandidateBox(bbox=o.bbox, class_=o.class_, role=o.role, instance_id=o.instance_id, score=o.score,
                           instance_source=o.instance_source)
              for o in image_boxes if o is not d]
    return PairSide(view_id=d.view_id, image=f"{layout.SCENES}/{env_id}/{view.image}", bbox=d.bbox, class_=d.class_,
                    instance_source=d.instance_source,
                    instance_id=d.instance_id, score=d.score, width=view.width, height=view.height, candidates=others)


def make_pairs(scene: Scene, views: dict[str, View], candidates: list[Detection], opts: PairOptions,
               seed: int, instance_boxes: Optional[dict] = None) -> list[Pair]:
    """Pick up to ``opts.per_env`` pairs of one environment (deterministic for the same inputs and seed);
    ``instance_boxes``: world boxes of the associated instances (instances.jsonl) by instance id."""
    env_id = scene.env_id
    cands = [c for c in candidates if c.view_id in views]
    # where boxes were associated into 3D instances, a box that could not be placed (no depth in it) cannot be
    # checked against the hard rules: it stays a candidate box on the pair sides but is not paired itself
    placed_only = any(c.instance_source == "associated" for c in cands)
    pairable = [c.instance_id is not None or not placed_only for c in cands]
    targets = [(i, c) for i, c in enumerate(cands) if c.role == "target" and pairable[i]]
    recs = [(j, c) for j, c in enumerate(cands) if c.role == "receptacle" and pairable[j]]
    aabb = {o.instance_id: o.aabb for o in scene.objects}
    associated = set(instance_boxes or {}) - set(aabb)
    aabb.update({k: v for k, v in (instance_boxes or {}).items() if k in associated})
    by_view: dict[str, list[Detection]] = collections.defaultdict(list)
    for c in cands:
        by_view[c.view_id].append(c)

    # allowed combinations, the best few per instance pair
    best: dict = collections.defaultdict(list)
    for i, t in targets:
        tk = _instance_key(t, i)
        qt = _quality(t, views[t.view_id])
        for j, r in recs:
            if t.view_id == r.view_id:
                continue
            rk = _instance_key(r, j)
            if tk == rk:
                continue
            margin = opts.rest_margin_associated if {t.instance_id, r.instance_id} & associated else opts.rest_margin
            if (t.instance_id in aabb and r.instance_id in aabb
                    and rests_on_or_in(aabb[t.instance_id], aabb[r.instance_id], margin)):
                continue
            best[(tk, rk)].append((qt * _quality(r, views[r.view_id]), i, j))
    combos = []
    for key in sorted(best, key=repr):
        for q, i, j in sorted(best[key], key=lambda x: (-x[0], x[1], x[2]))[: opts.combos_per_instance_pair]:
            combos.append((key, q, i, j))
    if not combos or opts.per_env == 0:
        return []

    rng = random.Random(derive_seed(seed, env_id, "pair"))
    tie = np.array([rng.random() for _ in combos])
    quality = np.array([c[1] for c in combos])
    share = class_commonness() if opts.prefer_rare_classes else {}
    t_det = [cands[c[2]] for c in combos]
    r_det = [cands[c[3]] for c in combos]

    def codes(values):  # small integer codes, so the use counters are arrays
        table: dict = {}
        return np.array([table.setdefault(v, len(table)) for v in values]), len(table)

    commonness = np.array([share.get(t.class_, 0.0) + share.get(r.class_, 0.0) for t, r in zip(t_det, r_det)])
    pair_code, _ = codes(c[0] for c in combos)
    tc, n_tc = codes(d.class_ for d in t_det)
    rc, n_rc = codes(d.class_ for d in r_det)
    inst, n_inst = codes([c[0][0] for c in combos] + [c[0][1] for c in combos])
    t_inst, r_inst = inst[: len(combos)], inst[len(combos):]
    img, n_img = codes([d.view_id for d in t_det] + [d.view_id for d in r_det])
    t_img, r_img = img[: len(combos)], img[len(combos):]
    tc_use, rc_use = np.zeros(n_tc, int), np.zeros(n_rc, int)
    inst_use, img_use = np.zeros(n_inst, int), np.zeros(n_img, int)
    alive = np.ones(len(combos), dtype=bool)
    chosen: list[int] = []
    while len(chosen) < opts.per_env and alive.any():
        idx = np.nonzero(alive)[0]
        order = np.lexsort((tie[idx], -quality[idx], commonness[idx], img_use[t_img[idx]] + img_use[r_img[idx]],
                            inst_use[t_inst[idx]] + inst_use[r_inst[idx]], tc_use[tc[idx]] + rc_use[rc[idx]]))
        k = int(idx[order[0]])
        chosen.append(k)
        tc_use[tc[k]] += 1
        rc_use[rc[k]] += 1
        inst_use[[t_inst[k], r_inst[k]]] += 1
        img_use[t_img[k]] += 1
        img_use[r_img[k]] += 1
        alive &= (pair_code != pair_code[k]) & (img_use[t_img] < opts.max_image_uses) & (
            img_use[r_img] < opts.max_image_uses)

    pairs = []
    for k in chosen:
        t, r = t_det[k], r_det[k]
        pairs.append(Pair(pair_id=_pair_id(env_id, t, r), env_id=env_id, source=scene.source,
                          target=_side(env_id, t, views[t.view_id], by_view[t.view_id]),
                          receptacle=_side(env_id, r, views[r.view_id], by_view[r.view_id])))
    return sorted(pairs, key=lambda p: p.pair_id)


def pair_env(build, env_id: str, opts: Optional[PairOptions] = None, seed: int = 0) -> dict:
    """Write ``scenes/<env>/pairs.jsonl`` from its candidates; ``seed`` is the environment's seed (as the build
    runner passes it: derive_seed(run seed, env id))."""
    opts = opts or PairOptions()
    env = layout.env_dir(build, env_id)
    scene = read_json(env / layout.SCENE_JSON, Scene)
    views = {v.view_id: v for v in read_jsonl(env / layout.VIEWS, View)}
    if not (env / layout.CANDIDATES).exists():
        raise InputError(env / layout.CANDIDATES, "no candidates: run `ltrrie filter` first")
    candidates = read_jsonl(env / layout.CANDIDATES, Detection)
    boxes = None
    if (env / layout.INSTANCES).exists():
        from ltrrie.core.records import Instance
        from ltrrie.stages.instances import instance_boxes

        boxes = instance_boxes(read_jsonl(env / layout.INSTANCES, Instance))
    pairs = make_pairs(scene, views, candidates, opts, seed, boxes)
    write_jsonl(env / layout.PAIRS, pairs)
    return {"env_id": env_id, "pairs": len(pairs),
            "target_classes": dict(collections.Counter(p.target.class_ for p in pairs)),
            "receptacle_classes": dict(collections.Counter(p.receptacle.class_ for p in pairs))}
