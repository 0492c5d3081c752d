"""`ltrrie scan` and load_scene on a mixed root of hand-written scenes, good and bad."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import scene_fixtures as fx
from ltrrie.cli import main
from ltrrie.core.errors import InputError
from ltrrie.stages.scan import scan
from ltrrie.core.plugins import UnknownPlugin
from ltrrie.sources import SOURCES, load_scene
from ltrrie.sources.generic import ref_for
from test_scenes_mp3d import SCAN, habitat_scan, original_scan


def _report_lines(build) -> list:
    return [json.loads(l) for l in (Path(build) / "scan_report.jsonl").read_text().splitlines()]


def _report(build) -> dict:
    return {r["env_id"]: r for r in _report_lines(build)}


def _mixed_root(tmp_path) -> Path:
    root = tmp_path / "raw"
    fx.write_hm3d_scene(root / "hm3d", "00800-TEEsavR23oF", split="val")
    habitat_scan(root / "mp3d")
    original_scan(root / "matterport")
    import trimesh

    (root / "loose").mkdir()
    trimesh.creation.box(extents=(1, 1, 1)).export(root / "loose" / "crate.ply")
    return root


def test_mixed_root(tmp_path):
    root, build = _mixed_root(tmp_path), tmp_path / "build"
    report = scan(root, build)
    by = {r["env_id"]: r for r in report}
    assert set(by) == {"hm3d-00800-TEEsavR23oF", f"mp3d-{SCAN}", "mp3d-2azQ1b91cZZ", "generic-crate"}
    assert all(r["status"] == "ok" for r in report), report
    assert _report(build) == by
    h = by["hm3d-00800-TEEsavR23oF"]
    assert (h["source"], h["triangles"], h["objects"]) == ("hm3d", 4, 2)
    assert set(h) >= {"env_id", "source", "path", "status", "error", "triangles", "objects", "unmapped"}
    scene = json.loads((build / "scenes" / "hm3d-00800-TEEsavR23oF" / "scene.json").read_text())
    assert scene["env_id"] == "hm3d-00800-TEEsavR23oF" and scene["source"] == "hm3d"
    assert {"instance_id", "raw_category", "class", "role", "aabb"} <= set(scene["objects"][0])
    assert scene["unmapped_raw_categories"] == h["unmapped"]
    m = json.loads((build / "scenes" / f"mp3d-{SCAN}" / "scene.json").read_text())
    assert [f["height"] for f in m["floors"]] == pytest.approx([0.0, 3.0], abs=0.01)
    assert all(f["source"] == "house" for f in m["floors"])
    assert by["generic-crate"]["source"] == "generic"


def test_load_scene_reads_the_files_again(tmp_path):
    root, build = _mixed_root(tmp_path), tmp_path / "build"
    scan(root, build)
    for env in ("hm3d-00800-TEEsavR23oF", f"mp3d-{SCAN}", "mp3d-2azQ1b91cZZ", "generic-crate"):
        p = build / "scenes" / env / "scene.json"
        loaded = load_scene(p)
        assert loaded.record.env_id == env
        assert loaded.color.triangle_count == loaded.record.triangle_count
        assert loaded.record.to_dict() == json.loads(p.read_text())
    hm = load_scene(build / "scenes" / "hm3d-00800-TEEsavR23oF" / "scene.json")
    assert hm.semantic.id_textures[0].max() == 2


def test_a_scanned_scene_is_read_once_while_its_files_are_unchanged(tmp_path, monkeypatch):
    """The scan keeps the scene it loaded; load_scene (the viewpoints, render and detect stages in the same worker)
    gets its meshes from memory, with records of its own, until a file changes; one scene is kept at a time."""
    import os

    from ltrrie.sources import hm3d

    calls = []
    real = hm3d.load
    monkeypatch.setattr(hm3d, "load", lambda ref: calls.append(ref.env_id) or real(ref))
    root, build = tmp_path / "raw", tmp_path / "build"
    fx.write_hm3d_scene(root / "hm3d", "00800-TEEsavR23oF", split="val")
    scan(root, build)
    assert len(calls) == 1
    p = build / "scenes" / "hm3d-00800-TEEsavR23oF" / "scene.json"
    a, b = load_scene(p), load_scene(p)
    assert len(calls) == 1 and a.color is b.color and a.semantic is b.semantic
    assert a.record.to_dict() == json.loads(p.read_text())  # the scan's floors and classes: scene.json's record
    a.record.objects.clear()
    a.extras["warnings"] = ["mine"]
    c = load_scene(p)
    assert c.record.objects and c.extras.get("warnings") != ["mine"]
    glb = root / "hm3d" / "val" / "00800-TEEsavR23oF" / "TEEsavR23oF.glb"
    st = glb.stat()
    os.utime(glb, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # the same bytes, touched: read again
    d = load_scene(p)
    assert len(calls) == 2 and d.color is not a.color
    assert np.array_equal(d.color.vertices, a.color.vertices)


def test_load_scene_missing_file(tmp_path):
    root, build = _mixed_root(tmp_path), tmp_path / "build"
    scan(root, build)
    (root / "hm3d" / "val" / "00800-TEEsavR23oF" / "TEEsavR23oF.glb").unlink()
    with pytest.raises(InputError) as e:
        load_scene(build / "scenes" / "hm3d-00800-TEEsavR23oF" / "scene.json")
    assert "TEEsavR23oF.glb" in e.value.path and "missing" in e.value.reason


def _break(root: Path, how: str):
    hm = root / "hm3d" / "val" / "00800-TEEsavR23oF"
    mp = root / "mp3d" / SCAN
    if how == "missing glb":
        (hm / "TEEsavR23oF.glb").unlink()
        return "hm3d-00800-TEEsavR23oF", "TEEsavR23oF.glb", None, "missing"
    if how == "truncated glb":
        p = hm / "TEEsavR23oF.glb"
        p.write_bytes(p.read_bytes()[:100])
        return "hm3d-00800-TEEsavR23oF", "TEEsavR23oF.glb", None, "truncated"
    if how == "texture does not decode":
        pos, tri, uv = fx.quad(0, 0, 1, 1)
        fx.write_glb(hm / "TEEsavR23oF.glb", [{"positions": pos, "indices": tri, "uv": uv, "image": b"garbage",
                                               "mime": "image/png"}])
        return "hm3d-00800-TEEsavR23oF", "TEEsavR23oF.glb", None, "does not decode"
    if how == "malformed semantic.txt":
        (hm / "TEEsavR23oF.semantic.txt").write_text(fx.SEM_TXT + '8,123456,"lamp"\n')
        return "hm3d-00800-TEEsavR23oF", "TEEsavR23oF.semantic.txt", 5, "expected"
    if how == "bad house line":
        (mp / f"{SCAN}.house").write_text(fx.HOUSE.replace("O  0 0 0  1 1 0.5", "O  0 0 0  1 x 0.5"))
        return f"mp3d-{SCAN}", f"{SCAN}.house", 10, "number"
    if how == "NaN vertices":
        pos, tri, uv = fx.quad(0, 0, 4, 4)
        pos[0, 2] = np.inf
        fx.write_glb(mp / f"{SCAN}.glb", [{"positions": pos, "indices": tri}])
        return f"mp3d-{SCAN}", f"{SCAN}.glb", None, "NaN or infinite"
    if how == "empty mesh":
        (root / "loose" / "crate.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                                                  "property float y\nproperty float z\nelement face 0\n"
                                                  "property list uchar int vertex_indices\nend_header\n")
        return "generic-crate", "crate.ply", None, ""
    raise AssertionError(how)


@pytest.mark.parametrize("how", ["missing glb", "truncated glb", "texture does not decode", "malformed semantic.txt",
                                 "bad house line", "NaN vertices", "empty mesh"])
def test_bad_scene_is_reported_and_the_others_still_load(tmp_path, how):
    root, build = _mixed_root(tmp_path), tmp_path / "build"
    env, fname, line, reason = _break(root, how)
    rc = main(["scan", str(root), "--out", str(build), "--quiet", "--workers", "1"])
    assert rc == 2  # bad input: the CLI's exit code when a file is wrong (1: any other failure)
    rep = _report(build)
    bad = rep.pop(env)
    assert bad["status"] == "error" and bad["error"]["file"].endswith(fname)
    assert bad["error"]["line"] == line and reason in bad["error"]["reason"]
    assert not (build / "scenes" / env / "scene.json").exists()
    assert len(rep) == 3 and all(r["status"] == "ok" for r in rep.values())
    for e in rep:
        assert (build / "scenes" / e / "scene.json").exists()
    # a broken label file says how to use the scene without its labels, and that way it loads
    hint = "to use the scene without its labels: `ltrrie scan --no-semantics`"
    assert (hint in bad["error"]["reason"]) == (how == "malformed semantic.txt")
    if how == "malformed semantic.txt":
        assert main(["scan", str(root), "--out", str(tmp_path / "plain"), "--quiet", "--no-semantics"]) == 0
        assert (tmp_path / "plain" / "scenes" / env / "scene.json").exists()


def test_cli_ok_exit_and_source_filter(tmp_path, capsys):
    root, build = _mixed_root(tmp_path), tmp_path / "build"
    assert main(["scan", str(root), "--out", str(build), "--source", "mp3d", "--quiet"]) == 0
    assert set(_report(build)) == {f"mp3d-{SCAN}", "mp3d-2azQ1b91cZZ"}
    assert "2 scenes: 2 ok, 0 failed" in capsys.readouterr().out
    assert main(["scan", str(root), "--out", str(build), "--source", "nope"]) == 2
    assert "known scene sources: generic, hm3d, mp3d" in capsys.readouterr().err


def test_scan_in_parallel_matches_serial(tmp_path):
    """In-process (the Python API) and through the executors with 1 or 3 workers (the command): the same lines."""
    root = _mixed_root(tmp_path)
    here = scan(root, tmp_path / "here")
    for workers in ("1", "3"):
        assert main(["scan", str(root), "--out", str(tmp_path / workers), "--quiet", "--workers", workers]) == 0
    strip = lambda rep: [{k: v for k, v in r.items() if k != "seconds"} for r in rep]  # noqa: E731
    assert strip(here) == strip(_report_lines(tmp_path / "1")) == strip(_report_lines(tmp_path / "3"))


def test_empty_root(tmp_path):
    (tmp_path / "raw").mkdir()
    with pytest.raises(InputError) as e:
        scan(tmp_path / "raw", tmp_path / "build")
    assert "no scenes found" in e.value.reason


def test_registry_entry_point_source(tmp_path, monkeypatch):
    class EP:
        name = "toy"

        def load(self):
            import ltrrie.sources.generic as g

            return g

    from ltrrie.core import plugins

    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: [EP()] if group == "ltrrie.sources" else [])
    monkeypatch.setattr(SOURCES, "_loaded", {})
    assert "toy" in SOURCES.names()
    assert SOURCES.get("toy").NAME == "generic"
    with pytest.raises(UnknownPlugin) as e:
        SOURCES.get("nope")
    assert "toy" in str(e.value) and "hm3d" in str(e.value)


def test_generic_labels(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=(2, 2, 2))
    box.export(tmp_path / "room.obj")
    labels = np.zeros(12, np.int64)
    labels[:4] = 3
    labels[4:6] = 5
    np.save(tmp_path / "room.labels.npy", labels)
    (tmp_path / "room.labels.json").write_text(json.dumps({"3": "chair", "5": "wall"}))
    loaded = ref_for(tmp_path / "room.obj").load()
    rec = loaded.record
    assert rec.has_semantics and loaded.semantic.face_instance.tolist() == labels.tolist()
    objs = {o.instance_id: o for o in rec.objects}
    assert objs[3].raw_category == "chair" and objs[3].class_ == "chair" and objs[5].class_ is None
    assert "wall" in rec.unmapped_raw_categories
    np.save(tmp_path / "room.labels.npy", labels[:5])
    with pytest.raises(InputError) as e:
        ref_for(tmp_path / "room.obj").load()
    assert "5 labels for a mesh of 12 triangles" in e.value.reason


def test_scan_ref_dict_is_the_runner_scan_stage(tmp_path):
    from ltrrie.run.sources import ref_to_dict
    from ltrrie.stages.scan import scan_ref_dict
    from ltrrie.sources import discover

    root = _mixed_root(tmp_path)
    refs = {r.env_id: r for r in discover(root)}
    assert set(refs) == {"hm3d-00800-TEEsavR23oF", f"mp3d-{SCAN}", "mp3d-2azQ1b91cZZ", "generic-crate"}
    for r in refs.values():
        scan_ref_dict(ref_to_dict(r), tmp_path / "b")
        assert (tmp_path / "b" / "scenes" / r.env_id / "scene.json").exists()
    (root / "hm3d" / "val" / "00800-TEEsavR23oF" / "TEEsavR23oF.glb").unlink()
    d = ref_to_dict(next(iter(discover(root, source="hm3d"))))
    with pytest.raises(InputError) as e:
        scan_ref_dict(d, tmp_path / "c")
    assert e.value.path.endswith("00800-TEEsavR23oF/TEEsavR23oF.glb")


def test_same_scan_in_two_layouts_is_reported_once(tmp_path):
    root = tmp_path / "raw"
    habitat_scan(root / "habitat")
    original_scan(root / "orig", scan=SCAN)
    report = scan(root, tmp_path / "build")
    assert [r["status"] for r in report] == ["ok", "error"]
    assert "duplicate" in report[1]["error"]["reason"] and report[0]["env_id"] == report[1]["env_id"]


def test_lone_named_glb_is_generic_not_mp3d(tmp_path):
    pos, tri, uv = fx.quad(0, 0, 1, 1)
    fx.write_glb(tmp_path / "raw" / "kitchen" / "kitchen.glb", [{"positions": pos, "indices": tri}])
    (r,) = scan(tmp_path / "raw", tmp_path / "build")
    assert (r["env_id"], r["source"], r["status"]) == ("generic-kitchen", "generic", "ok")


@pytest.mark.parametrize("layout", ["folders", "downloads"])
def test_minival_copy_of_a_val_scene_is_that_scene_once(tmp_path, layout):
    """HM3D's minival download repeats val's scenes 00800-00809: a root holding both has each scene once, as val's
    (its files and split from the val folder), and the minival copy is not taken for a loose mesh."""
    root = tmp_path / "raw"
    if layout == "folders":
        val, minival = root / "val", root / "minival"
    else:  # the downloads unpacked side by side; minival's glb only, val's glb and semantic annotations
        val, minival = root / "hm3d-val-glb-v0.2", root / "hm3d-minival-glb-v0.2"
    for split_root in (minival, val):
        fx.write_hm3d_scene(split_root, "00800-TEEsavR23oF", split=None)
    report = scan(root, tmp_path / "build")
    assert [(r["env_id"], r["status"], r.get("split_hint")) for r in report] == [
        ("hm3d-00800-TEEsavR23oF", "ok", "val")]
    scene = json.loads((tmp_path / "build" / "scenes" / "hm3d-00800-TEEsavR23oF" / "scene.json").read_text())
    assert all(Path(p).parent.parent == val for p in scene["files"].values())


def test_progress_counts_a_failed_scene_and_ends_its_line(tmp_path, capsys):
    """The progress display (stderr, here not a terminal) counts a scene whose scan failed as failed, as the closing
    line does, and ends its last line, so that the next message starts a line of its own."""
    import re

    root, build = _mixed_root(tmp_path), tmp_path / "build"
    _break(root, "truncated glb")
    assert main(["scan", str(root), "--out", str(build), "--workers", "1"]) == 2
    captured = capsys.readouterr()
    assert "4 scenes: 3 ok, 1 failed" in captured.out
    assert re.search(r"environments\s+3 done\s+1 failed", captured.err), captured.err
    progress = [line for line in captured.err.splitlines() if "running:" in line]
    assert progress and all(line.rstrip().endswith("running:") for line in progress), captured.err
