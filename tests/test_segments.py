"""Geometric segments (ltrrie.geometry.segments): the things standing in a room, not the building shell."""
import numpy as np
import pytest

from ltrrie.core.records import Floor
from ltrrie.geometry.navgrid import NavParams, navigable_grid
from ltrrie.geometry.raycast import Caster
from ltrrie.geometry.segments import SegmentParams, floor_segments
from ltrrie.synth.boxes import SceneBuilder


def _room(b, W=8.0, D=6.0, H=2.7):
    b.box((-0.1, -0.1, -0.2), (W + 0.1, D + 0.1, 0.0), "floor")
    b.box((-0.1, -0.1, H), (W + 0.1, D + 0.1, H + 0.2), "ceiling")
    for lo, hi in [((-0.1, 0, 0), (0, D, H)), ((W, 0, 0), (W + 0.1, D, H)), ((0, -0.1, 0), (W, 0, H)),
                   ((0, D, 0), (W, D + 0.1, H))]:
        b.box(lo, hi, "wall")


def _inside(point_xy, aabb, margin=0.0):
    lo, hi = np.asarray(aabb)
    return bool(np.all(point_xy >= lo[:2] - margin) and np.all(point_xy <= hi[:2] + margin))


@pytest.fixture(scope="module")
def room_segments():
    b = SceneBuilder()
    _room(b)
    things = {
        "table": b.box((1.0, 1.0, 0.0), (2.2, 1.8, 0.75), "table"),
        "wardrobe": b.box((6.9, 0.05, 0.0), (7.95, 0.65, 2.1), "wardrobe"),  # against the wall, 0.6 m below the ceiling
        "bed": b.box((4.0, 3.8, 0.0), (5.6, 5.85, 0.5), "bed"),
    }
    b.box((4.0, 5.85, 0.0), (5.6, 5.95, 1.1), "headboard")  # a thin strip touching the bed: part of it
    shell = {
        "door leaf": b.box((3.0, 0.05, 0.0), (3.04, 0.95, 2.0), "door"),  # thin: a strip, not a thing
        "partition": b.box((0.05, 3.0, 0.0), (2.5, 3.08, 1.2), "partition"),  # a low wall-like strip
        "pillar": b.box((7.0, 5.0, 0.0), (7.4, 5.4, 2.7), "pillar"),  # reaches the ceiling
    }
    b.box((5.0, 1.4, 2.2), (5.4, 1.8, 2.7), "lamp")  # hangs from the ceiling over open floor
    for i in range(8):  # a flight of stairs: tops spread over 1.6 m
        b.box((0.2 + 0.28 * i, 4.2, 0.0), (0.48 + 0.28 * i, 5.2, 0.2 * (i + 1)), "stairs")
    scene = b.build(floors=[Floor(index=0, height=0.0, z_min=-0.3, z_max=2.6)])
    caster = Caster(scene.color)
    grid = navigable_grid(scene, scene.record.floors[0], NavParams(), caster)
    return things, shell, floor_segments(caster, grid), scene, caster, grid


def test_furniture_found_shell_left_out(room_segments):
    things, shell, segs, scene, _, _ = room_segments
    aabb = {o.instance_id: o.aabb for o in scene.record.objects}
    for name, iid in things.items():
        hits = [s for s in segs if _inside(s.centre[:2], aabb[iid], 0.05)]
        assert len(hits) == 1, (name, [s.to_dict() for s in segs])
        s = hits[0]
        lo, hi = np.asarray(aabb[iid])
        assert s.aabb[0][2] == pytest.approx(0.0, abs=0.02)  # from the floor ...
        if name != "bed":
            assert s.aabb[1][2] == pytest.approx(hi[2], abs=0.03)  # ... to its top
        # the box covers the footprint (within a cell or two)
        assert np.all(s.aabb[0][:2] <= lo[:2] + 0.11) and np.all(s.aabb[1][:2] >= hi[:2] - 0.11), name
    bed = next(s for s in segs if _inside(s.centre[:2], aabb[things["bed"]], 0.05))
    assert bed.aabb[1][2] == pytest.approx(1.1, abs=0.03), "the headboard strip joined the bed"
    assert len(segs) == 3, [s.to_dict() for s in segs]  # nothing for the door leaf, partition, pillar, lamp, stairs
    for name, iid in shell.items():
        assert not any(_inside(s.centre[:2], aabb[iid], 0.02) for s in segs), name


def test_ids_deterministic_and_params_matter(room_segments):
    things, _, segs, scene, caster, grid = room_segments
    again = floor_segments(caster, grid)
    assert [s.to_dict() for s in again] == [s.to_dict() for s in segs]
    assert [s.segment_id for s in segs] == ["f0-s000", "f0-s001", "f0-s002"]
    # a stricter ceiling clearance leaves the wardrobe (0.6 m below the ceiling) out
    strict = floor_segments(caster, grid, SegmentParams(ceiling_clearance=0.7))
    wardrobe = {o.instance_id: o.aabb for o in scene.record.objects}[things["wardrobe"]]
    assert len(strict) == 2 and not any(_inside(s.centre[:2], wardrobe) for s in strict)
    # allowing tops to spread admits the stairs
    assert len(floor_segments(caster, grid, SegmentParams(max_top_spread=3.0))) == 4


def test_demo_home_segments_are_furniture():
    """A generated HM3D-format home: every segment lies on a piece of furniture of the ground truth, most standing
    furniture has one, and none lies on the stairs, a wall, a door frame or a window."""
    import tempfile
    from pathlib import Path

    from ltrrie.geometry.floors import detect_floors
    from ltrrie.sources import registry
    from ltrrie.synth import demo

    with tempfile.TemporaryDirectory() as tmp:
        home = demo.generate(Path(tmp), hm3d=2, mp3d=0, seed=0, size="small")[1]  # the two-storey one
        loaded = registry.discover(home.folder, "hm3d")[0].load()
        caster = Caster(loaded.color)
        floors = detect_floors(loaded, caster=caster)
        assert len(floors) == 2
        standing = found = 0
        for f in floors:
            grid = navigable_grid(loaded, f, NavParams(), caster)
            segs = floor_segments(caster, grid)
            objs = [o for o in home.objects if o.level == f.index]
            furniture = [o for o in objs if o.kind in ("receptacle", "other") and o.key != "picture"]
            for s in segs:
                under = [o for o in objs if _inside(s.centre[:2], o.aabb, 0.05) and o.kind != "structure"]
                assert under, f"segment {s.to_dict()} lies on no object"
                assert not any(_inside(s.centre[:2], o.aabb) for o in objs if o.key in ("stairs", "railing"))
            for o in furniture:
                standing += 1
                found += any(_inside(s.centre[:2], o.aabb, 0.05) or _inside(np.mean(o.aabb, axis=0)[:2], s.aabb)
                             for s in segs)
        assert standing > 20 and found >= 0.9 * standing, (found, standing)
