"""Lifting boxes into the world with depth + pose, and associating them across views (ltrrie.geometry.lift)."""
import math

import numpy as np
import pytest

from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov, project
from ltrrie.geometry.lift import (AssociationParams, Item, LiftParams, associate, estimate_floor_z, lift_box,
                                  lift_points)
from ltrrie.synth.boxes import SceneBuilder

INTR = intrinsics_from_hfov(640, 480, 60.0)


def _render(scene, position, yaw_deg):
    from ltrrie.stages.render.raycast import RaycastBackend

    T = camera_to_world_from_yaw(position, math.radians(yaw_deg))
    with RaycastBackend(scene) as backend:
        r = backend.render(INTR, T)
    return r, T


def _box_of(ids, iid):
    rows, cols = np.nonzero(ids == iid)
    return [float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1)]


def _chair_room():
    """A chair (four legs, a seat, a back), a table with a cup behind it, walls at x = 4 and y = 2.8."""
    b = SceneBuilder()
    b.box((-3, -3, -0.2), (6, 3, 0.0), "floor")
    b.box((4.0, -3, 0.0), (4.2, 3, 2.7), "wall")
    b.box((-3, 2.8, 0.0), (4.0, 3.0, 2.7), "wall")
    parts = [((2.0, -0.2, 0.0), (2.04, -0.16, 0.45)), ((2.36, -0.2, 0.0), (2.4, -0.16, 0.45)),
             ((2.0, 0.16, 0.0), (2.04, 0.2, 0.45)), ((2.36, 0.16, 0.0), (2.4, 0.2, 0.45)),
             ((2.0, -0.2, 0.45), (2.4, 0.2, 0.49)), ((2.36, -0.2, 0.49), (2.4, 0.2, 0.95))]
    chair = [b.box(lo, hi, "chair", "chair", "receptacle") for lo, hi in parts]
    table = b.box((1.8, 0.9, 0.0), (2.6, 1.7, 0.75), "table", "table", "receptacle")
    cup = b.box((2.1, 1.2, 0.75), (2.18, 1.28, 0.85), "cup", "cup", "target")
    return b.build(), chair, table, cup


def _aabb_of(scene, ids):
    boxes = [np.asarray(o.aabb) for o in scene.record.objects if o.instance_id in ids]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def test_thin_chair_lifts_onto_the_chair_not_the_wall_behind():
    scene, chair, _, _ = _chair_room()
    r, T = _render(scene, (2.2, -2.0, 1.0), 90.0)  # from the side: legs, the seat's edge, the back's edge
    ids = r.instances
    mask = np.isin(ids, chair)
    rows, cols = np.nonzero(mask)
    bbox = [float(cols.min()), float(rows.min()), float(cols.max() + 1), float(rows.max() + 1)]
    # most of the box shows what is behind the chair
    x0, y0, x1, y1 = (int(v) for v in bbox)
    assert mask[y0:y1, x0:x1].mean() < 0.5
    lo, hi = _aabb_of(scene, chair)
    got = lift_box(r.depth, INTR, T, bbox, floor_z=0.0)
    assert got.ok
    assert np.all(got.point >= lo - 0.05) and np.all(got.point <= hi + 0.05), (got.point, lo, hi)
    assert got.size == pytest.approx(hi[2] - lo[2], rel=0.25)  # the box's metric height
    assert got.visible_fraction == pytest.approx(1.0)  # nothing in front of it
    assert got.lo[2] >= LiftParams().floor_tolerance  # the floor between the legs is not part of it


def test_cup_loses_its_table_top_and_the_table_keeps_it():
    scene, _, table, cup = _chair_room()
    r, T = _render(scene, (0.0, 1.25, 1.0), 0.0)
    lo, hi = _aabb_of(scene, [cup])
    x0, y0, x1, y1 = _box_of(r.instances, cup)
    wide = [x0 - 3, y0 - 4, x1 + 3, y1]  # a looser box (a detector's): the table top shows beside the cup
    got = lift_box(r.depth, INTR, T, wide, floor_z=0.0, target=True)
    assert np.all(got.point >= lo - 0.03) and np.all(got.point <= hi + 0.03), (got.point, lo, hi)
    assert got.lo[2] > 0.75 + 0.01 and got.hi[0] <= hi[0] + 0.02  # the table top around it was dropped
    as_receptacle = lift_box(r.depth, INTR, T, wide, floor_z=0.0, target=False)
    assert as_receptacle.hi[0] > hi[0] + 0.05  # kept: it reaches back over the table
    tight = lift_box(r.depth, INTR, T, [x0, y0, x1, y1], floor_z=0.0, target=True)
    assert tight.lo[2] <= 0.75 + 0.01, "the cup's own front face is not a support"
    tlo, thi = _aabb_of(scene, [table])
    t = lift_box(r.depth, INTR, T, _box_of(r.instances, table), floor_z=0.0)
    assert np.all(t.point >= tlo - 0.05) and np.all(t.point <= thi + 0.05)


def test_occluder_in_front_lowers_visible_fraction_and_no_depth_is_a_reason():
    b = SceneBuilder()
    b.box((-3, -3, -0.2), (6, 3, 0.0), "floor")
    shelf = b.box((3.0, -0.5, 0.0), (3.4, 0.5, 1.6), "shelf", "shelf", "receptacle")
    b.box((1.5, -0.6, 0.0), (1.7, -0.15, 1.7), "screen")  # hides a third of it (its -y side: the image's right)
    scene = b.build()
    r, T = _render(scene, (0.0, 0.0, 1.0), 0.0)
    box = _box_of(r.instances, shelf)
    # the box a detector would draw around the shelf as a whole (only its left side is visible)
    lo, hi = _aabb_of(scene, [shelf])
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    uv, _ = project(corners, T, INTR)
    full = [float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max())]
    assert full[2] - full[0] > box[2] - box[0] + 40
    got = lift_box(r.depth, INTR, T, full, floor_z=0.0)
    assert got.ok and 0.4 < got.visible_fraction < 0.8
    assert lift_box(r.depth, INTR, T, box, floor_z=0.0).visible_fraction > 0.95  # its visible part alone
    assert np.all(got.point[:2] >= lo[:2] - 0.1) and np.all(got.point[:2] <= hi[:2] + 0.1)
    none = lift_box(np.zeros_like(r.depth), INTR, T, full, floor_z=0.0)
    assert not none.ok and "no depth" in none.reason
    outside = lift_box(r.depth, INTR, T, [700, 10, 720, 30], floor_z=0.0)
    assert not outside.ok and "outside" in outside.reason


def _model_points(r, T, n, seed=0):
    """What a structure-from-motion model of the view would hold: ``n`` random pixels (features) with their 3D
    points (the rendered depth back-projected), and point ids."""
    rng = np.random.default_rng(seed)
    H, W = r.depth.shape
    rows, cols = rng.integers(0, H, n), rng.integers(0, W, n)
    d = r.depth[rows, cols].astype(float)
    ok = d > 0
    u, v, d = cols[ok] + 0.5, rows[ok] + 0.5, d[ok]
    cam = np.stack([(u - INTR["cx"]) / INTR["fx"] * d, (v - INTR["cy"]) / INTR["fy"] * d, d], axis=1)
    return np.stack([u, v], axis=1), cam @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3], np.arange(len(u)) + 100


def test_lift_points_a_photo_without_depth_in_any_units():
    """The model points of a photo in place of depth: the cup on the table loses the table top, the shelf behind a
    screen is found behind it with a lower visible fraction, and a model 4 units to the metre gives the same
    objects 4 times as far out (the metric tolerances scaled by LiftParams.in_units)."""
    scene, _, table, cup = _chair_room()
    r, T = _render(scene, (0.0, 1.25, 1.0), 0.0)
    uv, xyz, ids = _model_points(r, T, 6000)
    lo, hi = _aabb_of(scene, [cup])
    x0, y0, x1, y1 = _box_of(r.instances, cup)
    wide = [x0 - 3, y0 - 4, x1 + 3, y1]
    got = lift_points(uv, xyz, ids, INTR, T, wide, floor_z=0.0, target=True)
    assert got.ok and np.all(got.point >= lo - 0.03) and np.all(got.point <= hi + 0.03), (got.point, lo, hi)
    assert got.lo[2] > 0.75 - 0.01  # the table top around it was dropped
    inside = (uv[:, 0] >= wide[0]) & (uv[:, 0] < wide[2]) & (uv[:, 1] >= wide[1]) & (uv[:, 1] < wide[3])
    assert set(got.point_ids) < set(ids[inside]) and len(got.point_ids) >= 3
    tlo, thi = _aabb_of(scene, [table])
    t = lift_points(uv, xyz, ids, INTR, T, _box_of(r.instances, table), floor_z=0.0)
    assert np.all(t.point >= tlo - 0.05) and np.all(t.point <= thi + 0.05)
    k = 4.0  # the same in a model of unknown scale, 4 units to the metre
    Tk = np.asarray(T, float).copy()
    Tk[:3, 3] *= k
    again = lift_points(uv, xyz * k, ids, INTR, Tk, wide, floor_z=0.0, target=True, params=LiftParams().in_units(k))
    np.testing.assert_allclose(again.point, k * got.point, atol=1e-9)
    assert again.visible_fraction == got.visible_fraction and set(again.point_ids) == set(got.point_ids)

    b = SceneBuilder()
    b.box((-3, -3, -0.2), (6, 3, 0.0), "floor")
    shelf = b.box((3.0, -0.5, 0.0), (3.4, 0.5, 1.6), "shelf", "shelf", "receptacle")
    b.box((1.5, -0.6, 0.0), (1.7, -0.15, 1.7), "screen")
    scene2 = b.build()
    r2, T2 = _render(scene2, (0.0, 0.0, 1.0), 0.0)
    slo, shi = _aabb_of(scene2, [shelf])
    corners = np.array([[x, y, z] for x in (slo[0], shi[0]) for y in (slo[1], shi[1]) for z in (slo[2], shi[2])])
    c_uv, _ = project(corners, T2, INTR)
    full = [float(c_uv[:, 0].min()), float(c_uv[:, 1].min()), float(c_uv[:, 0].max()), float(c_uv[:, 1].max())]
    uv2, xyz2, ids2 = _model_points(r2, T2, 6000, seed=1)
    s2 = lift_points(uv2, xyz2, ids2, INTR, T2, full, floor_z=0.0)
    assert s2.ok and 0.4 < s2.visible_fraction < 0.85
    assert np.all(s2.point[:2] >= slo[:2] - 0.1) and np.all(s2.point[:2] <= shi[:2] + 0.1)
    few = lift_points(uv2[:2], xyz2[:2], ids2[:2], INTR, T2, full, floor_z=0.0)
    assert not few.ok and "too few model points" in few.reason


def test_associate_by_shared_model_points():
    """Boxes of two photos observing the same model points join even where their lifted points lie too far apart
    for the distance rule (a model of unknown scale, a sparse part); two boxes of one photo never do."""
    a = Item("a", "sofa", np.array([0.0, 0.0, 0.5]), 0.4, points=frozenset(range(10)))
    b = Item("b", "sofa", np.array([1.5, 0.0, 0.5]), 0.4, points=frozenset(range(5, 30)))
    c = Item("c", "sofa", np.array([1.6, 0.0, 0.5]), 0.4, points=frozenset(range(100, 110)))  # near b, other points
    d = Item("a", "sofa", np.array([0.05, 0.0, 0.5]), 0.4, points=frozenset(range(5)))  # a's photo again
    lab = associate([a, b, c, d], AssociationParams(tau_abs=0.1, tau_rel=0.5))
    assert lab[0] == lab[1] and lab[2] != lab[0] and lab[3] != lab[0]
    one = [a, Item("b", "sofa", b.point, 0.4, points=frozenset({9, 200, 201, 202, 203, 204}))]  # one point shared
    assert len(set(associate(one))) == 2


def test_estimate_floor_z():
    rng = np.random.default_rng(0)
    z = np.concatenate([rng.normal(0.31, 0.005, 2000), rng.uniform(0.35, 2.5, 3000)])
    assert estimate_floor_z(z, camera_z=1.3) == pytest.approx(0.31, abs=0.02)
    assert estimate_floor_z(np.array([1.2, 1.25]), camera_z=1.3) is None


def _item(view, cls, x, y=0.0, z=0.5, size=0.4, group=None):
    return Item(view, cls, np.array([x, y, z], float), size, group)


def test_associate_joins_views_never_two_boxes_of_one_view():
    items = [_item("a", "chair", 0.0), _item("b", "chair", 0.1), _item("c", "chair", 0.05),
             _item("a", "chair", 0.25),  # a second chair in view a, close to the first: its own instance
             _item("b", "table", 0.05),  # another class at the same place
             _item("d", "chair", 3.0)]
    lab = associate(items)
    assert lab[0] == lab[1] == lab[2]
    assert lab[3] != lab[0] and lab[4] not in (lab[0], lab[3]) and lab[5] not in (lab[0], lab[3], lab[4])
    assert list(lab) == [0, 0, 0, 1, 2, 3]  # numbered by first appearance
    for inst in set(lab):  # one view never holds two boxes of one instance
        views = [it.view for it, k in zip(items, lab) if k == inst]
        assert len(views) == len(set(views))


def test_associate_limits_and_compatible_groups():
    # the limit: tau_abs + tau_rel * the larger size = 0.1 + 0.5 * 0.1 = 0.15 m
    near = [_item("a", "cup", 0.0, size=0.1), _item("b", "cup", 0.14, size=0.1)]
    assert len(set(associate(near, AssociationParams(tau_abs=0.1, tau_rel=0.5)))) == 1
    far = [_item("a", "cup", 0.0, size=0.1), _item("b", "cup", 0.16, size=0.1)]
    assert len(set(associate(far, AssociationParams(tau_abs=0.1, tau_rel=0.5)))) == 2
    mixed = [_item("a", "dresser", 0.0, group="drawers"), _item("b", "nightstand", 0.1, group="drawers"),
             _item("c", "bed", 0.05)]
    lab = associate(mixed)
    assert lab[0] == lab[1] != lab[2]
    assert len(set(associate([_item("a", "dresser", 0.0), _item("b", "nightstand", 0.1)]))) == 2


def test_associate_does_not_chain_and_is_order_independent():
    # a row of detections 0.15 m apart, each within the limit of its neighbour: the group's mean must stay close
    row = [_item(f"v{i}", "box", 0.15 * i, size=0.1) for i in range(8)]
    lab = associate(row, AssociationParams(tau_abs=0.1, tau_rel=0.5))
    pts = np.array([it.point for it in row])
    for inst in set(lab):
        sel = pts[lab == inst]
        assert np.ptp(sel[:, 0]) <= 2 * 0.15 + 1e-9
    rng = np.random.default_rng(1)
    items = [_item(f"v{rng.integers(6)}", str(rng.choice(["cup", "book"])), *rng.uniform(0, 3, 2), size=0.2)
             for _ in range(60)]
    base = associate(items)
    order = rng.permutation(len(items))
    again = associate([items[i] for i in order])
    # the same partition (numbering follows the input order)
    pairs = {(i, j) for i in range(60) for j in range(60) if base[i] == base[j]}
    inv = np.argsort(order)
    pairs2 = {(i, j) for i in range(60) for j in range(60) if again[inv[i]] == again[inv[j]]}
    assert pairs == pairs2
