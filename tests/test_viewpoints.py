import math

import numpy as np
import pytest

from ltrrie.core.camera import Camera
from ltrrie.core.frames import camera_to_world_from_yaw, intrinsics_from_hfov, project
from ltrrie.geometry.raycast import Caster
from ltrrie.synth.boxes import SceneBuilder, box_house
from ltrrie.stages.viewpoints import ViewpointOptions, aim, compute_viewpoints, framed


def _room(builder, size=(10.0, 6.0)):
    W, D = size
    builder.box((0, 0, -0.2), (W, D, 0), "floor")
    builder.box((0, 0, 2.8), (W, D, 3.0), "ceiling")
    for lo, hi in [((-0.1, 0, 0), (0, D, 2.8)), ((W, 0, 0), (W + 0.1, D, 2.8)), ((0, -0.1, 0), (W, 0, 2.8)),
                   ((0, D, 0), (W, D + 0.1, 2.8))]:
        builder.box(lo, hi, "wall")


_CAM = np.array([[1.5, 3.0, 1.0]])  # the aim tests' camera: 1.5 m from the west wall, half way across
_VASE = ((1.3, 0.5, 0.8), (1.6, 0.8, 1.2), "vase", "target")


def _room_scene(*boxes):
    """The room with these boxes ``(lo, hi, name, role)``: their instance ids, the objects with a role, a caster."""
    b = SceneBuilder()
    _room(b)
    ids = [b.box(lo, hi, name, name, role) for lo, hi, name, role in boxes]
    scene = b.build()
    return ids, [o for o in scene.record.objects if o.role], Caster(scene.color)


def test_nearest_visible_object_wins_over_a_nearer_hidden_one():
    b = SceneBuilder()
    _room(b)
    hidden = b.box((3.0, 2.8, 0.7), (3.2, 3.0, 0.9), "cup", "cup", "target")
    b.box((2.5, 2.0, 0.0), (2.6, 4.0, 2.0), "wall")  # a partition between the camera and the cup
    visible = b.box((1.0, 5.0, 0.6), (1.3, 5.3, 1.1), "vase", "vase", "target")
    b.box((8.0, 3.0, 0.0), (8.5, 3.5, 0.8), "wall")  # role null: never aimed at
    scene = b.build()
    caster = Caster(scene.color)
    objs = [o for o in scene.record.objects if o.role]
    best, dist, _ = aim(caster, _CAM, objs, ViewpointOptions())
    assert objs[best[0]].instance_id == visible != hidden
    # with no mesh to look through (no caster: a panorama scan without its segmentation mesh) the nearer box wins
    best, _, fit = aim(None, _CAM, objs, ViewpointOptions(aim="nearest_framed"))
    assert objs[best[0]].instance_id == hidden and not fit.any()
    # without the partition the cup is nearer and is chosen
    (cup, _), objs2, caster2 = _room_scene(((3.0, 2.8, 0.7), (3.2, 3.0, 0.9), "cup", "target"),
                                           ((1.0, 5.0, 0.6), (1.3, 5.3, 1.1), "vase", "target"))
    best2, _, _ = aim(caster2, _CAM, objs2, ViewpointOptions())
    assert objs2[best2[0]].instance_id == cup


def test_objects_out_of_the_vertical_view_are_not_aimed_at():
    _, objs, caster = _room_scene(((2.0, 3.0, 0.0), (2.1, 3.1, 0.1), "cup", "target"))  # on the floor, 60 deg below
    best, _, _ = aim(caster, _CAM, objs, ViewpointOptions())
    assert best[0] == -1


def test_framed_means_every_box_corner_projects_inside_the_aimed_image():
    """framed() against the renderer's own projection of the box corners, for boxes in many places."""
    rng = np.random.default_rng(3)
    cams = rng.uniform([0, 0, 0.8], [1, 1, 1.3], (400, 3))
    centre = cams + np.column_stack([rng.uniform(0.5, 4, 400) * np.cos(a := rng.uniform(0, 6.3, 400)),
                                     rng.uniform(0.5, 4, 400) * np.sin(a), rng.uniform(-0.8, 0.3, 400)])
    half = rng.uniform(0.05, 1.0, (400, 3))
    lo, hi = centre - half, centre + half
    for pitch in (0.0, -15.0):
        got = framed(cams, lo, hi, Camera(pitch_deg=pitch))
        intr = intrinsics_from_hfov(640, 480, 60.0)
        want = []
        for c, l, h in zip(cams, lo, hi):
            ctr = 0.5 * (l + h)
            T = camera_to_world_from_yaw(c, math.atan2(ctr[1] - c[1], ctr[0] - c[0]), math.radians(pitch))
            corners = np.array([[x, y, z] for x in (l[0], h[0]) for y in (l[1], h[1]) for z in (l[2], h[2])])
            uv, z = project(corners, T, intr)
            want.append(bool((z > 0).all() and (uv >= 1).all() and (uv[:, 0] <= 639).all() and (uv[:, 1] <= 479).all()))
        want = np.array(want)
        assert 0.1 < want.mean() < 0.9  # both kinds present
        assert (got == want).mean() > 0.98, (got != want).sum()


def test_nearest_framed_prefers_an_object_that_fits_the_picture():
    """A wardrobe 0.5 m away does not fit a 60 degree view; a vase 3 m away does: nearest aims at the wardrobe,
    nearest_framed at the vase."""
    (wardrobe, vase), objs, caster = _room_scene(((2.0, 2.2, 0.0), (2.6, 3.8, 2.2), "wardrobe", "receptacle"), _VASE)
    best, _, fit = aim(caster, _CAM, objs, ViewpointOptions())
    assert objs[best[0]].instance_id == wardrobe and not fit[0]
    best, _, fit = aim(caster, _CAM, objs, ViewpointOptions(aim="nearest_framed"))
    assert objs[best[0]].instance_id == vase and fit[0]
    # nothing fits: the nearest visible object, as with nearest
    only_wardrobe = [o for o in objs if o.instance_id == wardrobe]
    best, _, fit = aim(caster, _CAM, only_wardrobe, ViewpointOptions(aim="nearest_framed"))
    assert best[0] == 0 and not fit[0]


def test_nearest_framed_checks_the_cameras_field_of_view():
    """A shelf 1.5 m away, 2 m wide, fits a 90 degree view but not a 60 degree one; a vase 2.2 m away fits both: with
    the camera's hfov at 90 nearest_framed aims at the shelf, at 60 at the vase (the framing follows the camera)."""
    (shelf, vase), objs, caster = _room_scene(((3.0, 2.0, 0.4), (3.4, 4.0, 1.6), "shelf", "receptacle"), _VASE)
    best, _, fit = aim(caster, _CAM, objs, ViewpointOptions(aim="nearest_framed"))
    assert objs[best[0]].instance_id == vase and fit[0]
    best, _, fit = aim(caster, _CAM, objs, ViewpointOptions(aim="nearest_framed", camera=Camera(hfov_deg=90)))
    assert objs[best[0]].instance_id == shelf and fit[0]
    # and its aspect: a wide, low picture (640x240 at 90 degrees: 41 degrees high) cuts the shelf's top and bottom
    wide = ViewpointOptions(aim="nearest_framed", camera=Camera(hfov_deg=90, width=640, height=240))
    assert objs[aim(caster, _CAM, objs, wide)[0][0]].instance_id == vase
    best, _, fit = aim(caster, _CAM, objs, ViewpointOptions(aim="nearest_framed", camera=Camera(hfov_deg=50)))
    assert objs[best[0]].instance_id == vase


def test_camera_height_and_pitch_place_the_viewpoints(house_viewpoints):
    scene, vps, _, _ = house_viewpoints
    cam = Camera(above_floor=1.25, pitch_deg=-10.0)
    up, _, _ = compute_viewpoints(scene, ViewpointOptions(per_floor=8, camera=cam), seed=7)
    assert up
    for v in up:
        assert v.position[2] == pytest.approx(v.floor_height + 1.25) and v.pitch_deg == -10.0


@pytest.fixture(scope="module")
def house_viewpoints():
    scene = box_house(2)
    vps, grids, counts = compute_viewpoints(scene, ViewpointOptions(per_floor=8), seed=7)
    return scene, vps, grids, counts


def test_viewpoints_per_floor_height_and_seed(house_viewpoints):
    scene, vps, grids, counts = house_viewpoints
    assert counts["sampled"] == 16 and counts["viewpoints"] + counts["no_visible_object"] == 16
    assert {v.floor_index for v in vps} == {0, 1}
    for v in vps:
        assert v.position[2] == pytest.approx(v.floor_height + 1.0)
        assert v.floor_height == pytest.approx(3.0 * v.floor_index, abs=0.02)
        assert v.pitch_deg == 0.0
    again, _, _ = compute_viewpoints(scene, ViewpointOptions(per_floor=8), seed=7)
    assert [v.to_dict() for v in again] == [v.to_dict() for v in vps]
    other, _, _ = compute_viewpoints(scene, ViewpointOptions(per_floor=8), seed=8)
    assert [v.viewpoint_id for v in other] != [v.viewpoint_id for v in vps]


def test_aimed_view_looks_at_the_aimed_object(house_viewpoints):
    scene, vps, _, _ = house_viewpoints
    objects = {o.instance_id: o for o in scene.record.objects}
    intr = intrinsics_from_hfov(640, 480, 60)
    for v in vps:
        o = objects[v.aimed_instance_id]
        assert o.role in ("target", "receptacle")
        c = (np.asarray(o.aabb[0]) + np.asarray(o.aabb[1])) / 2
        T = camera_to_world_from_yaw(v.position, math.radians(v.yaw_deg), math.radians(v.pitch_deg))
        uv, z = project(c[None], T, intr)
        assert z[0] > 0 and abs(uv[0, 0] - 320) < 1.0 and 0 <= uv[0, 1] < 480
        assert v.aimed_distance <= np.linalg.norm(c - np.asarray(v.position)) + 1e-6


def test_topdown_picture(house_viewpoints, tmp_path):
    import cv2

    from ltrrie.stages.render.topdown import write_topdown

    scene, vps, grids, _ = house_viewpoints
    write_topdown(tmp_path / "t.png", grids[0], [v for v in vps if v.floor_index == 0], scene.record)
    img = cv2.imread(str(tmp_path / "t.png"))
    assert img is not None and img.shape[0] > 100
    red = (img[..., 2] > 180) & (img[..., 1] < 80) & (img[..., 0] < 80)
    assert red.sum() > 20, "viewpoints are drawn"


def test_a_floor_without_grid_points_says_why():
    """A storey with nothing over it (no roof) gets no grid points (a point needs something above): the counts say
    which floor and why, and the command prints it; with the roof, no floor is empty."""
    from ltrrie.geometry.floors import detect_floors

    roofless = box_house(storeys=2, furniture=False, roof=False)
    # the storeys as a house file gives them (MP3D's levels): floor detection itself finds no floor with nothing over
    roofless.record.floors = detect_floors(box_house(storeys=2, furniture=False))
    vps, grids, counts = compute_viewpoints(roofless, ViewpointOptions(per_floor=4), seed=0)
    assert len(grids[0].points) and not len(grids[1].points)
    assert list(counts["empty_floors"]) == ["1"] and "nothing above the floor" in counts["empty_floors"]["1"]
    assert counts["sampled"] == 4  # floor 0's only
    _, _, counts = compute_viewpoints(box_house(storeys=2, furniture=False), ViewpointOptions(per_floor=4), seed=0)
    assert counts["empty_floors"] == {}
