"""Pairs: a target-object candidate image with a receptacle candidate image of the same environment.

Hard rules: the two images differ; the target and the receptacle are different instances; the target does not
already rest on or in that receptacle (3D boxes from scene.json, or for instances associated from boxes-only
detections the boxes of ``instances.jsonl``: the target's footprint centre lies over the receptacle's footprint and
its bottom lies within the receptacle's height band, both with ``rest_margin``, or ``rest_margin_associated`` for
associated instances, whose boxes are the lifted points of what the views saw; the margins are metres, scaled by
the ``units_per_metre`` instances.jsonl records for a photo model of unknown scale; where boxes were associated, one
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
    rest_margin: float = Field(0.05, ge=0, description="metres of slack for the 'already on or in' test (times "
                               "the units per metre of a photo model of unknown scale, from instances.jsonl)")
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


def allowed_combos(targets: list, recs: list, key_code: np.ndarray, quality: np.ndarray, views: dict[str, View],
                   aabb: dict, associated: set, opts: PairOptions, chunk: int = 512, unit: float = 1.0) -> tuple:
    """The allowed (target ``cands[i]``, receptacle ``cands[j]``) combinations (the hard rules of the module
    docstring), the ``combos_per_instance_pair`` best per instance pair: arrays ``(i, j, quality, pair)`` in the
    order of the instance pairs' keys' ``repr``, each pair's best first (quality, then i, then j). ``key_code``,
    ``quality``: per candidate, the code of its instance key (:func:`_instance_key`) and :func:`_quality`; ``pair``
    = target code * number of codes + receptacle code; ``unit``: the world's units per metre (the margins are
    metres). Vectorised over the receptacles (``chunk`` targets at a time), with the floating-point operations of
    :func:`rests_on_or_in`, so the same combinations."""
    empty = np.zeros(0, np.int64)
    if not targets or not recs:
        return empty, empty, np.zeros(0), empty

    def side(items):
        idx = np.array([k for k, _ in items], np.int64)
        dets = [d for _, d in items]
        has_id = np.array([d.instance_id is not None for d in dets])
        iid = np.array([d.instance_id if d.instance_id is not None else 0 for d in dets], dtype=np.int64)
        boxed = np.array([d.instance_id is not None and d.instance_id in aabb for d in dets])
        box = np.full((len(dets), 2, 3), np.nan)
        for n, d in enumerate(dets):
            if boxed[n]:
                box[n] = np.asarray(aabb[d.instance_id], float)
        assoc = np.array([d.instance_id in associated for d in dets])
        return idx, has_id, iid, boxed, box, assoc, [d.view_id for d in dets]

    ti, t_has, t_iid, t_boxed, t_box, t_assoc, t_views = side(targets)
    rj, r_has, r_iid, r_boxed, r_box, r_assoc, r_views = side(recs)
    view_code: dict = {}
    tv = np.array([view_code.setdefault(v, len(view_code)) for v in t_views])
    rv = np.array([view_code.setdefault(v, len(view_code)) for v in r_views])
    centre = (t_box[:, 0, :2] + t_box[:, 1, :2]) / 2.0  # the target's footprint centre
    r_lo, r_hi = r_box[:, 0], r_box[:, 1]
    parts = []
    for s0 in range(0, len(ti), chunk):
        t = slice(s0, s0 + chunk)
        margin = np.where(t_assoc[t, None] | r_assoc[None, :], opts.rest_margin_associated * unit,
                          opts.rest_margin * unit)
        cx, cy, bottom = centre[t, 0, None], centre[t, 1, None], t_box[t, 0, 2, None]
        rests = (t_boxed[t, None] & r_boxed[None, :]
                 & (r_lo[None, :, 0] - margin <= cx) & (cx <= r_hi[None, :, 0] + margin)
                 & (r_lo[None, :, 1] - margin <= cy) & (cy <= r_hi[None, :, 1] + margin)
                 & (r_lo[None, :, 2] - margin <= bottom) & (bottom <= r_hi[None, :, 2] + margin))
        same_instance = t_has[t, None] & r_has[None, :] & (t_iid[t, None] == r_iid[None, :])
        a, b = np.nonzero(~((tv[t, None] == rv[None, :]) | same_instance | rests))
        parts.append((ti[a + s0], rj[b]))
    i, j = (np.concatenate([p[k] for p in parts]) for k in range(2))
    q = quality[i] * quality[j]
    n_keys = int(key_code.max()) + 1
    pair = key_code[i] * n_keys + key_code[j]
    order = np.lexsort((j, i, -q, pair))
    i, j, q, pair = i[order], j[order], q[order], pair[order]
    first = np.r_[True, pair[1:] != pair[:-1]] if len(pair) else np.zeros(0, bool)
    start = np.maximum.accumulate(np.where(first, np.arange(len(pair)), 0)) if len(pair) else empty
    keep = (np.arange(len(pair)) - start) < opts.combos_per_instance_pair
    i, j, q, pair = i[keep], j[keep], q[keep], pair[keep]
    return i, j, q, pair


def _first_by(idx: np.ndarray, keys: tuple) -> int:
    """The first of ``idx`` in the order of ``keys`` (each maps indices to values, the first key the primary one),
    then of ``idx`` itself: what ``idx[np.lexsort(...)[0]]`` picks, without sorting every combination for each
    pick. Each key keeps only the indices at its smallest value (NaN last, as in numpy's sort; -0.0 == 0.0 in both),
    so the later keys are read for a few ties only."""
    for key in keys:
        if len(idx) == 1:
            break
        v = key(idx)
        if v.dtype.kind == "f":
            nan = np.isnan(v)
            if nan.all():
                continue  # all equal to numpy's sort
            low = np.min(v[~nan]) if nan.any() else np.min(v)
        else:
            low = np.min(v)
        idx = idx[v == low]
    return int(idx[0])


def make_pairs(scene: Scene, views: dict[str, View], candidates: list[Detection], opts: PairOptions,
               seed: int, instance_boxes: Optional[dict] = None, units_per_metre: float = 1.0) -> list[Pair]:
    """Pick up to ``opts.per_env`` pairs of one environment (deterministic for the same inputs and seed);
    ``instance_boxes``: world boxes of the associated instances (instances.jsonl) by instance id;
    ``units_per_metre``: the world's units (instances.jsonl's, 1 for metres), which scale the metric margins."""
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

    def codes(values):  # small integer codes, so the use counters are arrays
        table: dict = {}
        return np.array([table.setdefault(v, len(table)) for v in values], np.int64), len(table)

    keys = [_instance_key(c, n) for n, c in enumerate(cands)]
    key_code, _ = codes(keys)
    quality_of = np.array([_quality(c, views[c.view_id]) for c in cands], dtype=np.float64)
    i, j, quality, pair_code = allowed_combos(targets, recs, key_code, quality_of, views, aabb, associated, opts,
                                              unit=units_per_metre)
    if not len(i) or opts.per_env == 0:
        return []
    # the instance pairs in the order of their keys' repr (each pair's best combinations first, as they come)
    uniq, first = np.unique(pair_code, return_index=True)
    names = {int(p): repr((keys[int(i[f])], keys[int(j[f])])) for p, f in zip(uniq, first)}
    rank = {p: n for n, p in enumerate(sorted(names, key=names.get))}
    order = np.argsort(np.array([rank[int(p)] for p in pair_code]), kind="stable")
    i, j, quality, pair_code = i[order], j[order], quality[order], pair_code[order]

    rng = random.Random(derive_seed(seed, env_id, "pair"))
    tie = np.array([rng.random() for _ in range(len(i))])
    share = class_commonness() if opts.prefer_rare_classes else {}
    common_of = np.array([share.get(c.class_, 0.0) for c in cands], dtype=np.float64)
    commonness = common_of[i] + common_of[j]
    cls, n_cls = codes(c.class_ for c in cands)
    tc, rc, n_tc, n_rc = cls[i], cls[j], n_cls, n_cls
    t_inst, r_inst, n_inst = key_code[i], key_code[j], len(keys)
    img, n_img = codes(c.view_id for c in cands)
    t_img, r_img = img[i], img[j]
    tc_use, rc_use = np.zeros(n_tc, int), np.zeros(n_rc, int)
    inst_use, img_use = np.zeros(n_inst, int), np.zeros(n_img, int)
    alive = np.ones(len(i), dtype=bool)
    chosen: list[int] = []
    # the order of the picks (module doc), each key read at the combinations' indices (the use counts as they are)
    pick_order = (lambda c: tc_use[tc[c]] + rc_use[rc[c]], lambda c: inst_use[t_inst[c]] + inst_use[r_inst[c]],
                  lambda c: img_use[t_img[c]] + img_use[r_img[c]], lambda c: commonness[c], lambda c: -quality[c],
                  lambda c: tie[c])
    while len(chosen) < opts.per_env and alive.any():
        k = _first_by(np.nonzero(alive)[0], pick_order)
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
        t, r = cands[int(i[k])], cands[int(j[k])]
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
    boxes, unit = None, 1.0
    if (env / layout.INSTANCES).exists():
        from ltrrie.core.records import Instance
        from ltrrie.stages.instances import instance_boxes, instances_unit

        found = read_jsonl(env / layout.INSTANCES, Instance)
        boxes, unit = instance_boxes(found), instances_unit(found, env / layout.INSTANCES)
    pairs = make_pairs(scene, views, candidates, opts, seed, boxes, unit)
    write_jsonl(env / layout.PAIRS, pairs)
    return {"env_id": env_id, "pairs": len(pairs),
            "target_classes": dict(collections.Counter(p.target.class_ for p in pairs)),
            "receptacle_classes": dict(collections.Counter(p.receptacle.class_ for p in pairs))}
