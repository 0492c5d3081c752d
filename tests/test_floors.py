import numpy as np
import pytest

from ltrrie.geometry.floors import detect_floors, floor_of_height, height_candidates
from ltrrie.synth.boxes import SceneBuilder, box_house


@pytest.mark.parametrize("storeys", [1, 2, 3])
def test_box_house_floors(storeys):
    floors = detect_floors(box_house(storeys))
    assert [f.index for f in floors] == list(range(storeys))
    assert [f.height for f in floors] == pytest.approx([3.0 * k for k in range(storeys)], abs=0.02)
    for f, g in zip(floors, floors[1:]):
        assert f.z_max == pytest.approx(g.z_min)
        assert f.z_min < f.height < f.z_max
    assert all(f.source == "geometry" and f.area_m2 > 40 for f in floors)


def test_tabletops_beds_and_stair_treads_are_not_floors():
    scene = box_house(2)
    cands = [h for h, _ in height_candidates(scene.color.vertices, scene.color.faces)]
    assert any(abs(h - 0.5) < 0.05 for h in cands), "the bed top is a candidate the checks must reject"
    heights = [f.height for f in detect_floors(scene)]
    assert len(heights) == 2 and not any(0.2 < h < 2.9 for h in heights)


def test_roof_is_not_a_floor():
    # two slabs with walls between; the top of the upper slab has nothing above it
    assert [f.height for f in detect_floors(box_house(1))] == pytest.approx([0.0])


def test_many_small_tables_are_not_a_floor():
    b = SceneBuilder()
    b.box((0, 0, -0.2), (12, 12, 0), "floor")
    b.box((0, 0, 2.8), (12, 12, 3.0), "ceiling")
    for i in range(5):
        for j in range(5):
            b.box((0.5 + 2.3 * i, 0.5 + 2.3 * j, 0), (1.7 + 2.3 * i, 1.5 + 2.3 * j, 0.75), "table", "table", "receptacle")
    floors = detect_floors(b.build())
    assert [f.height for f in floors] == pytest.approx([0.0])


def test_house_levels_are_used(monkeypatch):
    scene = box_house(2)
    scene.extras["house"] = {"levels": [{"bbox": [[0, 0, -0.1], [8, 6, 2.9]], "label": "-"},
                                        {"bbox": [[0, 0, 2.9], [8, 6, 6.2]], "label": "up"}]}
    floors = detect_floors(scene)
    assert [f.source for f in floors] == ["house", "house"]
    assert [f.height for f in floors] == pytest.approx([0.0, 3.0], abs=0.02)
    assert (floors[1].z_min, floors[1].z_max, floors[1].label) == (2.9, 6.2, "up")


def test_floor_of_height():
    floors = detect_floors(box_house(2))
    assert floor_of_height(floors, 0.8) == 0
    assert floor_of_height(floors, 3.9) == 1


def test_empty_scene_has_no_floors():
    scene = box_house(1)
    scene.color.faces = np.zeros((0, 3), int)
    assert detect_floors(scene) == []


def test_demo_homes_floors(tmp_path):
    demo = pytest.importorskip("ltrrie.synth.demo")
    scenes = pytest.importorskip("ltrrie.sources")
    if not hasattr(scenes, "load_scene") or not hasattr(demo, "generate"):
        pytest.skip("demo generator or loaders not there yet")
    _check_demo_floors(tmp_path, demo, scenes)


def _check_demo_floors(tmp_path, demo, scenes):
    homes = demo.generate(tmp_path, hm3d=2, mp3d=1, seed=3, size="small")
    from ltrrie.stages.scan import scan

    scan(tmp_path, tmp_path / "build")
    from ltrrie.core.io import read_json
    from ltrrie.core.records import Scene

    checked = 0
    for scene_json in sorted((tmp_path / "build" / "scenes").glob("*/scene.json")):
        rec = read_json(scene_json, Scene)
        home = _match_home(homes, rec)
        loaded = scenes.load_scene(rec)
        floors = detect_floors(loaded, use_house=False)
        assert len(floors) == home.num_floors, (rec.env_id, [f.height for f in floors])
        assert [f.height for f in floors] == pytest.approx(list(home.floor_heights), abs=0.1)
        checked += 1
    assert checked == len(homes)


def _match_home(homes, rec):
    for h in homes:
        if getattr(h, "env_id", None) == rec.env_id or str(getattr(h, "scene_id", "")) == rec.scene_id:
            return h
    raise AssertionError(f"no demo home for {rec.env_id}")


def test_one_caster_per_mesh_while_it_lives():
    """shared_caster: the floors, the navigable grid, the viewpoints and the renderer of one mesh cast against one
    scene (built once); another mesh gets its own, and a mesh that is gone takes its caster with it."""
    import gc

    import trimesh

    from ltrrie.geometry import raycast

    a, b = trimesh.creation.box(), trimesh.creation.icosphere()
    ca = raycast.shared_caster(a)
    assert raycast.shared_caster(a) is ca and raycast.shared_caster(a, nthreads=1) is not ca
    cb = raycast.shared_caster(b)
    assert cb is not ca and raycast.shared_caster(b) is cb
    assert cb.cast(np.array([[0.0, 0.0, 5.0]]), np.array([[0.0, 0.0, -1.0]])).hit.all()
    del b, cb
    gc.collect()
    assert raycast._SHARED == []
