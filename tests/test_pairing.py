"""Pairing: the hard rules (different images and instances, not already on/in, one pair per instance pair, image
reuse cap), class balance, determinism, the candidates carried along, and `ltrrie pair`."""
import collections
import json

import pytest

from ltrrie.core import layout
from ltrrie.cli import main
from ltrrie.stages.detect import detect_env
from ltrrie.synth import rooms as synthetic
from ltrrie.stages.filters import filter_env
from ltrrie.core.io import read_jsonl
from ltrrie.stages.pairing import PairOptions, make_pairs, rests_on_or_in
from ltrrie.core.records import Detection, Pair, Scene, SceneObject, View


def view(vid):
    return View(view_id=vid, env_id="e", viewpoint_id="p", yaw_offset_deg=0, width=640, height=480,
                image=f"images/{vid}.jpg", intrinsics=dict(width=640, height=480, fx=320, fy=320, cx=320, cy=240),
                camera_to_world=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def cand(vid, cls, role, iid, box=(100, 100, 200, 200)):
    return Detection(view_id=vid, env_id="e", class_=cls, role=role, bbox=list(box), score=1.0, instance_id=iid)


def scene(objects=()):
    return Scene(env_id="e", source="hm3d", scene_id="e", objects=[
        SceneObject(instance_id=i, raw_category=c, class_=c, role=r, aabb=a) for i, c, r, a in objects])


def test_rests_on_or_in():
    table = [[0, 0, 0], [1, 1, 0.75]]
    assert rests_on_or_in([[0.4, 0.4, 0.75], [0.5, 0.5, 0.85]], table, 0.05)  # on it
    assert rests_on_or_in([[0.4, 0.4, 0.3], [0.5, 0.5, 0.4]], table, 0.05)  # in it (a shelf of a cabinet)
    assert not rests_on_or_in([[2.4, 0.4, 0.75], [2.5, 0.5, 0.85]], table, 0.05)  # elsewhere
    assert not rests_on_or_in([[0.4, 0.4, 1.5], [0.5, 0.5, 1.6]], table, 0.05)  # above it (on a shelf above)


def test_allowed_combinations_follow_the_rules_pair_by_pair():
    """The vectorised hard rules give the combinations the rules give one (target, receptacle) at a time:
    different images and instances, not on or in (the associated margin where either instance is associated),
    boxes without an instance id or without a 3D box always allowed; the best few per instance pair."""
    import numpy as np

    from ltrrie.stages.pairing import _instance_key, _quality, allowed_combos

    rng = np.random.default_rng(5)
    lo = rng.uniform(0, 4, (30, 3))
    boxes = {i + 1: [lo[i].tolist(), (lo[i] + rng.uniform(0.05, 1.5, 3)).tolist()] for i in range(30)}
    associated = {26, 27, 28, 29, 30}
    cands = [cand(f"v{rng.integers(6)}", "c", ["target", "receptacle"][k % 2],
                  None if k % 11 == 0 else int(rng.integers(1, 33)),  # 31, 32: no 3D box
                  (10, 10, 10 + int(rng.integers(20, 300)), 200)) for k in range(160)]
    views = {f"v{k}": view(f"v{k}") for k in range(6)}
    opts = PairOptions(rest_margin=0.2, rest_margin_associated=0.6, combos_per_instance_pair=2)
    targets = [(n, c) for n, c in enumerate(cands) if c.role == "target"]
    recs = [(n, c) for n, c in enumerate(cands) if c.role == "receptacle"]
    keys = [_instance_key(c, n) for n, c in enumerate(cands)]
    table = {k: n for n, k in enumerate(dict.fromkeys(keys))}
    quality = np.array([_quality(c, views[c.view_id]) for c in cands])
    i, j, q, pair = allowed_combos(targets, recs, np.array([table[k] for k in keys]), quality, views, boxes,
                                   associated, opts, chunk=7)
    best = collections.defaultdict(list)
    for ti, t in targets:
        for rj, r in recs:
            if t.view_id == r.view_id or keys[ti] == keys[rj]:
                continue
            margin = opts.rest_margin_associated if {t.instance_id, r.instance_id} & associated else opts.rest_margin
            if t.instance_id in boxes and r.instance_id in boxes and rests_on_or_in(
                    boxes[t.instance_id], boxes[r.instance_id], margin):
                continue
            best[(keys[ti], keys[rj])].append((quality[ti] * quality[rj], ti, rj))
    want = {(ti, rj, qq) for v in best.values() for qq, ti, rj in sorted(v, key=lambda x: (-x[0], x[1], x[2]))[:2]}
    assert len(want) > 100 and any(len(v) > 2 for v in best.values())
    assert set(zip(i.tolist(), j.tolist(), q.tolist())) == want and len(i) == len(want)
    assert len(set(pair.tolist())) == len(best)


def test_hard_rules():
    views = {v: view(v) for v in ("v0", "v1", "v2")}
    sc = scene([(1, "cup", "target", [[0.4, 0.4, 0.75], [0.5, 0.5, 0.85]]),
                (2, "table", "receptacle", [[0, 0, 0], [1, 1, 0.75]]),
                (3, "book", "target", [[5, 5, 0], [5.2, 5.2, 0.1]]),
                (4, "sofa", "receptacle", [[8, 8, 0], [9, 9, 0.8]])])
    cands = [cand("v0", "cup", "target", 1), cand("v0", "table", "receptacle", 2), cand("v1", "table", "receptacle", 2),
             cand("v1", "book", "target", 3), cand("v2", "sofa", "receptacle", 4), cand("v2", "cup", "target", 1)]
    pairs = make_pairs(sc, views, cands, PairOptions(per_env=50), seed=1)
    got = {(p.target.instance_id, p.receptacle.instance_id) for p in pairs}
    assert (1, 2) not in got  # the cup is already on the table
    assert got == {(1, 4), (3, 2), (3, 4)}
    assert len(pairs) == len(got)  # one pair per instance pair
    for p in pairs:
        assert p.target.view_id != p.receptacle.view_id
        assert p.target.image == f"scenes/e/images/{p.target.view_id}.jpg"
        assert (p.target.width, p.target.height) == (640, 480) and p.source == "hm3d"
        # the image's other kept boxes ride along, not the chosen one
        same_view = [c for c in cands if c.view_id == p.target.view_id and c.instance_id != p.target.instance_id]
        assert [c.instance_id for c in p.target.candidates] == [c.instance_id for c in same_view]


def test_image_reuse_cap_and_balance():
    views = {f"v{k}": view(f"v{k}") for k in range(12)}
    cands = [cand(f"v{k}", "cup", "target", 10 + k) for k in range(6)]  # six cups
    cands += [cand("v6", "book", "target", 30), cand("v7", "book", "target", 31)]  # two books
    cands += [cand(f"v{k}", "table", "receptacle", 50 + k) for k in range(8, 12)]
    opts = PairOptions(per_env=8, max_image_uses=2)
    pairs = make_pairs(scene(), views, cands, opts, seed=3)
    assert len(pairs) == 8
    uses = collections.Counter()
    for p in pairs:
        uses[p.target.view_id] += 1
        uses[p.receptacle.view_id] += 1
    assert max(uses.values()) <= 2
    classes = collections.Counter(p.target.class_ for p in pairs)
    assert classes["book"] == 4  # both books used up to their image cap before the cups take over
    # the four cup pairs use four different cups (instances are spread before any is reused)
    assert len({p.target.instance_id for p in pairs if p.target.class_ == "cup"}) == 4


def test_deterministic_and_seeded():
    views = {f"v{k}": view(f"v{k}") for k in range(10)}
    cands = [cand(f"v{k}", "cup", "target", k) for k in range(5)] + \
            [cand(f"v{k}", "table", "receptacle", k) for k in range(5, 10)]
    a = make_pairs(scene(), views, cands, PairOptions(per_env=5), seed=1)
    b = make_pairs(scene(), views, cands, PairOptions(per_env=5), seed=1)
    c = make_pairs(scene(), views, cands, PairOptions(per_env=5), seed=2)
    assert [p.to_json() for p in a] == [p.to_json() for p in b]
    assert {p.pair_id for p in a} != {p.pair_id for p in c}


def build(tmp_path, n=2):
    for k in range(n):
        synthetic.write_env(tmp_path, f"env{k}", cameras=[synthetic.Camera((0, 0, 1), y) for y in range(-30, 31, 15)],
                            width=640, height=480)
        detect_env(tmp_path, f"env{k}")
        filter_env(tmp_path, f"env{k}")


def test_cli_pair_writes_env_and_build_files_byte_identical(tmp_path, capsys):
    build(tmp_path)
    assert main(["pair", str(tmp_path), "--per-env", "4", "--seed", "7"]) == 0
    out = capsys.readouterr().out
    assert "pairs.jsonl: 8 pairs" in out and "target classes" in out
    all_pairs = (tmp_path / layout.PAIRS).read_bytes()
    lines = [json.loads(x) for x in all_pairs.decode().splitlines()]
    assert [x["env_id"] for x in lines] == sorted(x["env_id"] for x in lines)
    for env in ("env0", "env1"):
        per_env = read_jsonl(layout.env_dir(tmp_path, env) / layout.PAIRS, Pair)
        assert len(per_env) == 4 and [p.pair_id for p in per_env] == sorted(p.pair_id for p in per_env)
        for p in per_env:
            assert (tmp_path / p.target.image).exists() and (tmp_path / p.receptacle.image).exists()
    assert main(["pair", str(tmp_path), "--per-env", "4", "--seed", "7"]) == 0
    assert (tmp_path / layout.PAIRS).read_bytes() == all_pairs
    # one environment again: BUILD/pairs.jsonl still holds every environment
    assert main(["pair", str(tmp_path), "--per-env", "4", "--seed", "7", "--env", "env1"]) == 0
    assert (tmp_path / layout.PAIRS).read_bytes() == all_pairs


def test_pair_options_validated():
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        PairOptions.model_validate({"per_envv": 3})


def test_rarer_classes_first_among_equally_used():
    from ltrrie import vocab

    rare = [c["name"] for c in vocab.classes() if c["role"] == "target"][-1]
    views = {f"v{k}": view(f"v{k}") for k in range(3)}
    cands = [cand("v0", "pillow", "target", 1, (0, 0, 300, 300)), cand("v1", rare, "target", 2, (0, 0, 50, 50)),
             cand("v2", "table", "receptacle", 3)]
    pick = make_pairs(scene(), views, cands, PairOptions(per_env=1), seed=0)
    assert pick[0].target.class_ == rare
    pick = make_pairs(scene(), views, cands, PairOptions(per_env=1, prefer_rare_classes=False), seed=0)
    assert pick[0].target.class_ == "pillow"  # then the larger box wins


def _associated_env(build, env_id: str, unit: float, units_per_metre=None):
    """An environment of boxes-only detections associated into instances, its world ``unit`` units per metre: a
    table (1 x 1 x 0.75 m), a cup resting on it (its lifted box 8 cm above the table's top: the points of its
    bottom rim are not seen), a book and a sofa elsewhere, each seen in its own view."""
    from ltrrie.core.io import write_json, write_jsonl
    from ltrrie.core.records import Instance

    env = layout.env_dir(build, env_id)
    env.mkdir(parents=True)
    objects = [(1, "table", "receptacle", [[0, 0, 0], [1, 1, 0.75]]), (2, "cup", "target", [[0.4, 0.4, 0.83],
               [0.5, 0.5, 0.93]]), (3, "book", "target", [[3, 3, 0], [3.2, 3.2, 0.1]]),
               (4, "sofa", "receptacle", [[5, 5, 0], [6, 6, 0.8]])]
    write_json(env / layout.SCENE_JSON, Scene(env_id=env_id, source="robot", scene_id=env_id).to_dict())
    write_jsonl(env / layout.VIEWS, [view(f"v{iid}").model_copy(update={"env_id": env_id, "scale_known": False})
                                     for iid, *_ in objects])
    cands, insts = [], []
    for iid, cls, role, box in objects:
        box = [[unit * x for x in corner] for corner in box]
        c = cand(f"v{iid}", cls, role, iid).model_copy(update={
            "env_id": env_id, "instance_source": "associated", "world_box": box,
            "position": [(a + b) / 2 for a, b in zip(*box)]})
        cands.append(c)
        insts.append(Instance(instance_id=iid, env_id=env_id, class_=cls, role=role, position=c.position,
                              world_box=box, views=[c.view_id], detections=1, units_per_metre=units_per_metre))
    write_jsonl(env / layout.CANDIDATES, cands)
    write_jsonl(env / layout.INSTANCES, insts)
    return env


def test_rest_margins_in_the_units_of_the_instances(tmp_path):
    """A photo model of unknown scale is in its own units (here 4 per metre): instances.jsonl records them and the
    'already on or in' margins (metres) are scaled by them, so the cup resting on the table is not paired with it,
    as in the same room in metres (the margins in model units would make it a pair)."""
    from ltrrie.stages.pairing import pair_env

    metres = _associated_env(tmp_path, "metres", 1.0)
    model = _associated_env(tmp_path, "model", 4.0, units_per_metre=4.0)
    assert "units_per_metre" not in (metres / layout.INSTANCES).read_text()  # metres: the records as they were
    got = {}
    for env in ("metres", "model"):
        assert pair_env(tmp_path, env, PairOptions(per_env=50))["pairs"] > 0
        got[env] = {(p.target.class_, p.receptacle.class_)
                    for p in read_jsonl(layout.env_dir(tmp_path, env) / layout.PAIRS, Pair)}
    assert got["metres"] == {("cup", "sofa"), ("book", "table"), ("book", "sofa")}
    assert got["model"] == got["metres"]


def test_instances_in_different_units_are_refused(tmp_path):
    from ltrrie.core.errors import InputError
    from ltrrie.core.io import write_jsonl
    from ltrrie.core.records import Instance
    from ltrrie.stages.pairing import pair_env

    env = _associated_env(tmp_path, "e", 4.0, units_per_metre=4.0)
    rows = read_jsonl(env / layout.INSTANCES, Instance)
    rows[0] = rows[0].model_copy(update={"units_per_metre": 3.0})
    write_jsonl(env / layout.INSTANCES, rows)
    with pytest.raises(InputError, match=r"instances in different units per metre \(3, 4\)"):
        pair_env(tmp_path, "e")
