import numpy as np
import pytest
from scipy.spatial import cKDTree

from ltrrie.geometry.floors import detect_floors
from ltrrie.geometry.navgrid import NavParams, navigable_grid, sample_points
from ltrrie.synth.boxes import SceneBuilder, box_house


def _surface_points_in_band(scene, z_lo, z_hi, n=400_000):
    import trimesh

    m = trimesh.Trimesh(scene.color.vertices, scene.color.faces, process=False)
    pts, _ = trimesh.sample.sample_surface_even(m, n, seed=0)
    return pts[(pts[:, 2] >= z_lo) & (pts[:, 2] <= z_hi)]


@pytest.fixture(scope="module")
def house():
    scene = box_house(2)
    return scene, detect_floors(scene)


def test_grid_points_are_collision_free(house):
    scene, floors = house
    p = NavParams()
    for floor in floors:
        g = navigable_grid(scene, floor, p)
        assert len(g.points) > 50
        pts = _surface_points_in_band(scene, floor.height + p.clearance_bottom, floor.height + p.robot_height)
        d, _ = cKDTree(pts[:, :2]).query(g.points[:, :2])
        assert d.min() >= p.robot_radius - 0.02, "a grid point has geometry within the robot radius"
        assert np.allclose(g.points[:, 2], floor.height, atol=0.02)


def test_grid_spacing_and_lattice(house):
    scene, floors = house
    g = navigable_grid(scene, floors[0], NavParams(spacing=0.5))
    steps = np.diff(np.unique(np.round(g.points[:, 0], 4)))
    assert np.allclose(steps[steps < 0.75], 0.5)
    assert np.allclose(g.points[:, 0] - g.points[0, 0] - 0.5 * (g.lattice[:, 0] - g.lattice[0, 0]), 0, atol=1e-6)


def test_grid_is_one_connected_region_and_islands_are_dropped():
    b = SceneBuilder()
    b.box((0, 0, -0.2), (10, 5, 0), "floor")
    b.box((0, 0, 2.8), (10, 5, 3.0), "ceiling")
    for x in (0, 10):
        b.box((x - 0.1, 0, 0), (x, 5, 2.8), "wall")
    b.box((0, -0.1, 0), (10, 0, 2.8), "wall")
    b.box((0, 5, 0), (10, 5.1, 2.8), "wall")
    b.box((3.0, 0, 0), (3.1, 5, 2.8), "wall")  # a closed wall: the room x < 3 is an island
    b.box((6.0, 0, 0), (6.1, 2.0, 2.8), "wall")  # this wall leaves a 3 m gap: both sides are one region
    scene = b.build()
    (floor,) = detect_floors(scene)
    g = navigable_grid(scene, floor)
    assert (g.points[:, 0] > 3.1).all(), "the smaller room is an island"
    assert (g.points[:, 0] > 6.1).any() and (g.points[:, 0] < 6.0).any()
    # the points lie in one 8-connected component of the free raster
    from scipy import ndimage

    labels, _ = ndimage.label(g.free, structure=np.ones((3, 3), bool))
    assert len(np.unique(labels[g.cells[:, 0], g.cells[:, 1]])) == 1


def test_no_points_outside_the_building():
    b = SceneBuilder()
    b.box((0, 0, -0.2), (12, 6, 0), "floor")
    b.box((0, 0, 2.8), (6, 6, 3.0), "ceiling")  # only the half x < 6 is roofed: a terrace beyond
    scene = b.build()
    (floor,) = detect_floors(scene)
    g = navigable_grid(scene, floor)
    assert len(g.points) and (g.points[:, 0] < 6.0).all()


def test_sampling_is_seeded():
    scene = box_house(1)
    (floor,) = detect_floors(scene)
    g = navigable_grid(scene, floor)
    a = sample_points(g, np.random.default_rng(5), count=10)
    b = sample_points(g, np.random.default_rng(5), count=10)
    c = sample_points(g, np.random.default_rng(6), count=10)
    assert len(a) == 10 and (a == b).all() and (a != c).any()
    assert len(sample_points(g, np.random.default_rng(0), fraction=0.5)) == round(0.5 * len(g.points))
    assert len(sample_points(g, np.random.default_rng(0))) == len(g.points)
