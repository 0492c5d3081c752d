"""Detector registry (built-ins, entry-point plug-ins, unknown names), the semantic detector's boxes, visible
fractions (mesh and 3D-box methods) and truncation on scenes whose truths are known, and `ltrrie detect`."""
import json
import sys
import textwrap

import numpy as np
import pytest

from ltrrie.core import layout
from ltrrie.cli import main
from ltrrie.core.plugins import UnknownPlugin
from ltrrie.stages.detect import DETECTORS, DetectOptions, detect_env, load_env_views, run_detector
from ltrrie.synth import rooms as synthetic
from ltrrie.stages.detect.semantic import SemanticDetector
from ltrrie.core.errors import LtrrieError
from ltrrie.core.io import read_jsonl
from ltrrie.core.records import Detection

W, H = 320, 240  # hfov 90: fx = 160, cx = 160, cy = 120; camera at (0, 0, 1) looking along +X, image right = -Y


def known_boxes():
    """table: 40x40 px front face fully visible; book: its right half hidden by a panel; bottle: cut by the right
    image border (27 of its 53 pixel columns inside)."""
    return [
        synthetic.Box(1, (4.0, -0.5, 0.5), (4.01, 0.5, 1.5), "dining table", "table", "receptacle"),
        synthetic.Box(2, (4.0, 1.0, 0.5), (4.01, 2.0, 1.5), "books", "book", "target"),
        synthetic.Box(0, (2.0, 0.5, 0.3), (2.02, 0.75, 1.7), "panel"),
        synthetic.Box(3, (3.0, -3.5, 0.7), (3.01, -2.5, 1.3), "bottle", "bottle", "target"),
    ]


def make_known(tmp_path, **kw):
    return synthetic.write_env(tmp_path, "known", boxes=known_boxes(), cameras=[synthetic.Camera((0, 0, 1), 0.0)],
                               width=W, height=H, **kw)


def by_instance(dets):
    return {d.instance_id: d for d in dets}


@pytest.mark.parametrize("write_mesh,method", [(True, "mesh"), (False, "aabb")])
def test_semantic_truths(tmp_path, write_mesh, method):
    make_known(tmp_path, write_mesh=write_mesh)
    summary = detect_env(tmp_path, "known")
    assert summary["detector"] == "semantic" and summary["visible_method"] == {method: 3}
    dets = by_instance(read_jsonl(layout.env_dir(tmp_path, "known") / layout.DETECTIONS, Detection))
    assert set(dets) == {1, 2, 3}
    table, book, bottle = dets[1], dets[2], dets[3]
    assert table.bbox == [140.0, 100.0, 180.0, 140.0] and table.area_px == 1600
    assert table.visible_fraction == 1.0 and table.truncated is False
    assert (table.class_, table.role, table.score, table.detector) == ("table", "receptacle", 1.0, "semantic")
    assert book.bbox == [80.0, 100.0, 100.0, 140.0]
    assert book.visible_fraction == pytest.approx(0.5, abs=0.01) and book.truncated is False
    assert bottle.bbox[2] == W and bottle.truncated is True
    assert bottle.visible_fraction == pytest.approx(27 / 53, abs=0.01)
    assert all(d.visible_method == method for d in dets.values())
    if not write_mesh:
        assert "3D boxes" in summary["note"]


def test_box_is_tight_box_of_visible_pixels(tmp_path):
    env = synthetic.write_env(tmp_path, "room")
    scene, views, _ = load_env_views(tmp_path, "room")
    dets = run_detector(SemanticDetector(), views, scene)
    assert dets
    for d in dets:
        ids = next(v for v in views if v.view_id == d.view_id).instances()
        rows, cols = np.nonzero(ids == d.instance_id)
        assert d.bbox == [cols.min(), rows.min(), cols.max() + 1, rows.max() + 1]
        assert d.area_px == len(rows)
        assert 0 < d.visible_fraction <= 1
    labelled = {b.instance_id for b in env.boxes if b.role}
    assert {d.instance_id for d in dets} <= labelled


def test_mesh_method_uses_the_instance_triangles(tmp_path):
    """An object whose mesh is half of its 3D box: the box estimate says 0.5 visible, the mesh says all of it."""
    from ltrrie.core.views import write_view_files
    from ltrrie.sources.base import LoadedScene, SemanticLayer, TexturedMesh

    env = make_known(tmp_path, write_mesh=False)
    # the table's front face as one triangle (lower-left half in the image: corners (140,100),(140,140),(180,140))
    tri_v = np.array([[4.0, 0.5, 1.5], [4.0, 0.5, 0.5], [4.0, -0.5, 0.5]])
    ids = np.zeros((H, W), np.uint16)
    cols, rows = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    inside = (cols >= 140) & (rows <= 140) & (cols <= 180) & (rows - 100 >= cols - 140)
    ids[inside] = 1
    view = read_jsonl(env.env_dir / layout.VIEWS)[0]
    assert write_view_files(env.env_dir, view["view_id"], np.zeros((H, W, 3), np.uint8),
                            instances=ids)["instances"] == view["instances"]
    mesh = TexturedMesh(vertices=tri_v, faces=np.array([[0, 1, 2]]))
    loaded = LoadedScene(record=env.scene, color=mesh, semantic=SemanticLayer(mesh=mesh, face_instance=np.array([1])))
    scene, views, _ = load_env_views(tmp_path, "known")
    mesh_det = by_instance(run_detector(SemanticDetector(geometry_loader=lambda s: loaded), views, scene))[1]
    box_det = by_instance(run_detector(SemanticDetector(visibility="aabb"), views, scene))[1]
    assert mesh_det.visible_method == "mesh" and mesh_det.visible_fraction > 0.97
    assert box_det.visible_method == "aabb" and box_det.visible_fraction == pytest.approx(0.5, abs=0.03)


def test_sampled_rays_for_large_projections(tmp_path):
    make_known(tmp_path)
    scene, views, _ = load_env_views(tmp_path, "known")
    dets = by_instance(run_detector(SemanticDetector(max_rays_per_object=64), views, scene))
    assert dets[1].visible_fraction == pytest.approx(1.0, abs=0.05)
    assert dets[2].visible_fraction == pytest.approx(0.5, abs=0.08)


def test_visibility_mesh_required_but_missing(tmp_path):
    make_known(tmp_path, write_mesh=False)
    with pytest.raises(LtrrieError, match="visibility=mesh"):
        detect_env(tmp_path, "known", DetectOptions(detector="semantic", options={"visibility": "mesh"}))


def test_semantic_needs_instance_images(tmp_path):
    synthetic.write_env(tmp_path, "noinst", write_instances=False)
    with pytest.raises(LtrrieError, match="no instance image"):
        detect_env(tmp_path, "noinst", DetectOptions(detector="semantic"))


def test_registry_names_and_unknown():
    assert {"semantic", "owlv2", "coco-json"} <= set(DETECTORS.names())
    with pytest.raises(UnknownPlugin) as e:
        DETECTORS.get("nope")
    assert "coco-json, owlv2, reverie-bboxes, semantic" in str(e.value)


def test_bad_detector_options_list_the_known_ones():
    with pytest.raises(LtrrieError, match="max_rays_per_object"):
        DETECTORS.create("semantic", {"bogus": 1})


def test_entry_point_plugin_loaded_lazily(tmp_path, monkeypatch):
    dist = tmp_path / "fakeplug-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fakeplug\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[ltrrie.detectors]\nfake = fakeplug_mod:FakeDetector\n")
    (tmp_path / "fakeplug_mod.py").write_text(textwrap.dedent("""
        from ltrrie.stages.detect.base import Detector
        from ltrrie.core.records import Detection

        class FakeDetector(Detector):
            name = "fake"

            def detect(self, views, scene):
                return [Detection(view_id=v.view_id, class_="cup", role="target", bbox=[0, 0, 5, 5], score=0.5)
                        for v in views]
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "fake" in DETECTORS.names()
    assert "fakeplug_mod" not in sys.modules  # listed without importing
    synthetic.write_env(tmp_path / "b", "e1")
    s = detect_env(tmp_path / "b", "e1", DetectOptions(detector="fake"))
    assert s["detector"] == "fake" and s["detections"] == 3
    assert "fakeplug_mod" in sys.modules


def test_cli_detect(tmp_path, capsys):
    synthetic.write_env(tmp_path, "e1")
    synthetic.write_env(tmp_path, "e2")
    assert main(["detect", str(tmp_path), "--env", "e2"]) == 0
    assert (layout.env_dir(tmp_path, "e2") / layout.DETECTIONS).exists()
    assert not (layout.env_dir(tmp_path, "e1") / layout.DETECTIONS).exists()
    out = capsys.readouterr().out
    assert "e2: semantic: 3 views" in out
    assert main(["detect", str(tmp_path), "--json", "--options", "visibility=aabb"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [x["env_id"] for x in lines] == ["e1", "e2"] and lines[0]["visible_method"].keys() == {"aabb"}
    assert main(["detect", str(tmp_path), "--detector", "nope"]) == 2
    assert "known detectors: coco-json, owlv2, reverie-bboxes, semantic" in capsys.readouterr().err
    assert main(["detect", "--list"]) == 0
    assert "semantic" in capsys.readouterr().out.split()


def test_bench_pipeline_reports_both_rates(capsys):
    assert main(["bench", "pipeline", "--synthetic", "--width", "160", "--height", "120", "--repeat", "1",
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["source"] == "synthetic" and r["views"] == 45 and r["visible_method"] == {"mesh": r["detections"]}
    assert r["detect_filter_views_per_s"] > 0 and r["render_views_per_s"] > 0
    assert r["detect_filter_vs_render"] == pytest.approx(r["detect_filter_views_per_s"] / r["render_views_per_s"],
                                                         rel=0.05)


def test_face_instances_from_hm3d_id_textures():
    """HM3D: per-face ids come from the id texture under each face's UV centroid (the loader's estimate)."""
    from ltrrie.stages.detect.visibility import InstanceMeshes, face_instances
    from ltrrie.sources.base import SemanticLayer, TexturedMesh

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0], [2, 1, 0]], float)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    uv = np.array([[0.1, 0.4], [0.3, 0.4], [0.1, 0.6], [0.7, 0.4], [0.9, 0.4], [0.7, 0.6]])
    mesh = TexturedMesh(vertices=v, faces=faces, uv=uv, face_texture=np.array([0, 0]))
    ids = np.array([[5, 7]], np.int32)  # a 1 x 2 id texture: left texel instance 5, right texel instance 7
    got = face_instances(SemanticLayer(mesh=mesh, id_textures=[ids]))
    assert got.tolist() == [5, 7]
    m = InstanceMeshes(v, faces, got)
    assert m.has(5) and m.has(7) and not m.has(0)
