"""Stage commands in place (ltrrie.run.per_env.run_in_place, issue 24 items 1 and 2): a refused or failed stage
leaves every earlier output byte-identical (its outputs are made in a private copy and swapped in only when it
worked); a stage run again makes the later outputs stale, and the next stage command refuses them (exit 2) unless
the stage that changed ran with --rerun-after; `ltrrie build` over such a folder still builds.

One small chain (a two-storey box house as a generic mesh, 2 viewpoints per floor at 64x48) made once with the
stage commands; each case works on a copy."""
import json
import shutil
import textwrap

import pytest
from plugin_fixtures import install_plugin

from ltrrie.cli import main

ENV = "generic-house"
CAMERA = ["--width", "64", "--height", "48"]


def _files(root):
    """Every file under ``root`` with its bytes (the private copies under .work must be gone too)."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    from ltrrie.synth.boxes import box_house, write_generic

    root = tmp_path_factory.mktemp("chain")
    write_generic(box_house(2), root / "raw")
    build = root / "build"
    for argv in (["scan", str(root / "raw"), "--out", str(build)], ["viewpoints", str(build), "--per-floor", "2", *CAMERA],
                 ["render", str(build)], ["detect", str(build)], ["filter", str(build)], ["pair", str(build)],
                 ["preview", str(build)]):
        assert main([*argv, "--quiet"]) == 0, argv
    return root


@pytest.fixture
def work(chain, tmp_path):
    shutil.copytree(chain, tmp_path / "w")
    return tmp_path / "w"


FAILING_RENDERER = '''
from ltrrie.stages.render.raycast import RaycastBackend


class FailingBackend(RaycastBackend):
    """The raycast renderer, failing at its fourth view (a renderer error mid-way)."""

    def render(self, *args, **kwargs):
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls == 4:
            raise RuntimeError("the renderer failed at view 4")
        return super().render(*args, **kwargs)
'''


def _failing_renderer(work, monkeypatch):
    """A renderer plug-in of the ltrrie.renderers entry points that fails mid-way (outside the compared tree)."""
    install_plugin(work.parent / "plugin", "ltrrie.renderers", "failing", "ltrrie_failing", "FailingBackend",
                   FAILING_RENDERER, monkeypatch)


def _corrupt(work, name):
    (work / "build" / "scenes" / ENV / name).write_text('{"cut off\n')


def _broken_mesh(work):
    (work / "raw" / "house.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\n")


def _corrupt_image(work):
    img = sorted((work / "build" / "scenes" / ENV / "images").iterdir())[0]
    img.write_bytes(img.read_bytes()[:50])


# (command, refused | fails, what breaks first, arguments after BUILD (ROOT for scan), exit code, error text)
CASES = [
    ("scan", "refused", None, ["--source", "hm3d"], 2, "no scenes found"),
    ("scan", "fails", _broken_mesh, [], 2, "house.ply"),
    ("viewpoints", "refused", None, ["--spacing", "0"], 2, "--spacing"),
    ("viewpoints", "fails", lambda w: _corrupt(w, "scene.json"), [], 2, "scene.json:1"),
    ("render", "refused", None, ["--backend", "skybox"], 2, "needs a scan of the mp3d-panoramas source"),
    ("render", "refused", None, ["--hfov-deg", "90"], 2, "differs from the one the viewpoints were aimed with"),
    ("render", "fails", "failing renderer", ["--backend", "failing"], 1, "the renderer failed at view 4"),
    ("detect", "refused", None, ["--detector", "reverie-bboxes", "--options", "file=/nonexistent/BBoxes.json"], 2,
     "BBoxes.json"),
    ("detect", "fails", lambda w: (w / "bad.json").write_text("[{"),
     ["--detector", "coco-json", "--options", "results=BAD"], 2, "bad.json"),
    ("filter", "refused", None, ["--set", "tiny.min_width=abc"], 2, "tiny.min_width"),
    ("filter", "fails", lambda w: _corrupt(w, "detections.jsonl"), [], 2, "detections.jsonl:1"),
    ("pair", "refused", None, ["--max-image-uses", "0"], 2, "--max-image-uses"),
    ("pair", "fails", lambda w: _corrupt(w, "candidates.jsonl"), [], 2, "candidates.jsonl:1"),
    ("preview", "refused", lambda w: (w / "file").write_text("x"), ["--out", "FILE"], 2, "exists and is not a folder"),
    ("preview", "fails", _corrupt_image, [], None, "images/"),
]


@pytest.mark.parametrize("command,kind,breakage,extra,rc,text", CASES,
                         ids=[f"{c[0]}-{c[1]}-{i}" for i, c in enumerate(CASES)])
def test_a_refused_or_failed_stage_leaves_the_outputs_as_they_were(work, monkeypatch, capsys, command, kind,
                                                                    breakage, extra, rc, text):
    if breakage == "failing renderer":
        _failing_renderer(work, monkeypatch)
    elif breakage is not None:
        breakage(work)
    build = work / "build"
    before = _files(work)
    extra = [a.replace("BAD", str(work / "bad.json")).replace("FILE", str(work / "file")) for a in extra]
    target = [str(work / "raw"), "--out", str(build)] if command == "scan" else [str(build)]
    got = main([command, *target, *extra, "--quiet"])
    err = "".join(capsys.readouterr())
    assert (got != 0) if rc is None else (got == rc), (got, err)
    assert text in err and ".work" not in err  # the files named where they are, not in the private copy
    after = _files(work)
    if command == "scan":  # the report says what this scan found; the scene's folder is as it was
        before.pop("build/scan_report.jsonl"), after.pop("build/scan_report.jsonl", None)
    assert after.keys() == before.keys() and all(after[k] == before[k] for k in before), \
        sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))


def _marker(build):
    return json.loads((build / "scenes" / ENV / ".ltrrie-done.json").read_text())


def test_a_stage_run_again_makes_the_later_outputs_stale_and_the_next_stage_refuses_them(work, capsys):
    build = work / "build"
    assert main(["viewpoints", str(build), "--per-floor", "3", *CAMERA, "--quiet"]) == 0
    assert "the views are now from an older viewpoints.jsonl: run `ltrrie render` again" in capsys.readouterr().err
    before = _files(work)
    for command in ("detect", "filter", "pair", "preview"):
        assert main([command, str(build), "--quiet"]) == 2, command
        err = capsys.readouterr().err
        assert (f"{build / 'scenes' / ENV / 'views.jsonl'}: views are from an older viewpoints.jsonl: run `ltrrie "
                f"render` again (with --rerun-after it runs detect, filter, pair again too)") in err, err
    assert _files(work) == before
    # the stage the refusal names, run again with --rerun-after: everything after it again, with its recorded options
    assert main(["render", str(build), "--rerun-after", "--quiet"]) == 0
    views = {json.loads(line)["viewpoint_id"] for line in (build / "scenes" / ENV / "views.jsonl").open()}
    viewpoints = {json.loads(line)["viewpoint_id"] for line in (build / "scenes" / ENV / "viewpoints.jsonl").open()}
    assert views == viewpoints and len(viewpoints) == 6
    detected = {json.loads(line)["view_id"].rsplit("_", 1)[0] for line in (build / "scenes" / ENV / "detections.jsonl").open()}
    paired = {json.loads(line)["target"]["view_id"].rsplit("_", 1)[0] for line in (build / "pairs.jsonl").open()}
    assert detected <= viewpoints and paired <= viewpoints and paired
    marker = _marker(build)
    assert list(marker["stage_hashes"]) == ["scan", "viewpoints", "render", "detect", "filter", "pair"]
    names = list(marker["stage_hashes"])
    assert all(marker["stage_runs"][b]["input"] == marker["stage_hashes"][a] for a, b in zip(names, names[1:]))
    assert marker["counts"]["viewpoints"] == 6 and marker["counts"]["pairs"] == len(list((build / "pairs.jsonl").open()))
    for command in ("detect", "filter", "pair", "preview"):
        assert main([command, str(build), "--quiet"]) == 0, command
    assert not any(b"/.work/" in data for data in _files(work).values())  # no path of the private copies kept
    # a stage run again with the same options on the same input: nothing after it is stale
    capsys.readouterr()
    assert main(["pair", str(build), "--quiet"]) == 0 and "older" not in capsys.readouterr().err
    # --rerun-after from the first stage: scan, then every stage after it
    (work / "raw" / "house.ply").touch()  # the source changed (its time)
    assert main(["scan", str(work / "raw"), "--out", str(build), "--rerun-after", "--quiet"]) == 0
    assert main(["preview", str(build), "--quiet"]) == 0


def test_rerun_after_needs_the_options_the_later_stages_ran_with(work, capsys):
    """A folder made without a marker (an older ltrrie): its outputs are taken as made from one another, but
    --rerun-after cannot know their options and says so before touching anything."""
    build = work / "build"
    (build / "scenes" / ENV / ".ltrrie-done.json").unlink()
    before = _files(work)
    assert main(["filter", str(build), "--quiet"]) == 0  # adopted: the chain is taken as it is
    capsys.readouterr()
    (build / "scenes" / ENV / ".ltrrie-done.json").unlink()
    before = _files(work)
    assert main(["render", str(build), "--rerun-after", "--quiet"]) == 2
    assert "--rerun-after: the options detect, filter, pair last ran with are not recorded" in capsys.readouterr().err
    assert _files(work) == before


def test_build_over_a_folder_made_by_stage_commands(work, capsys):
    """`ltrrie build` over the stage commands' folder: their hashes never match the build's, so it builds the
    environment again (the same as a build in a fresh folder), and a stage command after it uses the build's marker."""
    config = work / "build.yaml"
    config.write_text(textwrap.dedent(f"""\
        scenes: [{{root: {work / 'raw'}}}]
        camera: {{width: 64, height: 48}}
        viewpoints: {{per_floor: 2}}
    """))
    build = work / "build"
    assert main(["build", str(config), "--out", str(build), "--quiet"]) == 0
    assert main(["build", str(config), "--out", str(work / "fresh"), "--quiet"]) == 0
    assert (build / "pairs.jsonl").read_bytes() == (work / "fresh" / "pairs.jsonl").read_bytes()
    assert _marker(build)["stage_hashes"] == _marker(work / "fresh")["stage_hashes"]
    capsys.readouterr()
    assert main(["filter", str(build), "--set", "tiny.min_width=10", "--quiet"]) == 0
    assert main(["preview", str(build), "--quiet"]) == 2
    assert "pairs are from an older candidates.jsonl: run `ltrrie pair` again" in capsys.readouterr().err
    assert main(["build", str(config), "--out", str(build), "--quiet"]) == 0  # filter and pair again, as configured
    assert (build / "pairs.jsonl").read_bytes() == (work / "fresh" / "pairs.jsonl").read_bytes()
    assert _marker(build)["stage_hashes"] == _marker(work / "fresh")["stage_hashes"]


def test_ingest_again_records_the_marker_like_render(work, capsys):
    """`ltrrie ingest ... --overwrite` into an environment detected since: the ingest is recorded in the marker
    (was: none), the detections stay as they were but are from older views, so `filter` refuses them with the
    usual message and `detect` runs; the same ingest again changes nothing (the views are the same)."""
    from ltrrie.core.io import read_jsonl
    from ltrrie.run import markers

    assert main(["export-colmap", str(work / "build"), ENV, "--out", str(work / "model")]) == 0
    robot = work / "robot"
    env = robot / "scenes" / "r"
    ingest = ["ingest", "colmap", str(work / "model" / "sparse" / "0"), str(work / "model" / "images"), "--out",
              str(robot), "--env", "r", "--quiet"]
    assert main([*ingest, "--scale", "1"]) == 0
    assert list(markers.read(env)["stage_hashes"]) == ["scan", "render"]
    views = read_jsonl(env / "views.jsonl")
    (work / "coco.json").write_text(json.dumps({
        "images": [{"id": i + 1, "file_name": f"scenes/r/{v['image']}"} for i, v in enumerate(views)],
        "categories": [{"id": 1, "name": "chair"}],
        "annotations": [{"image_id": i + 1, "category_id": 1, "bbox": [5, 5, 30, 20], "score": 0.9}
                        for i in range(len(views))]}))
    detect = ["detect", str(robot), "--detector", "coco-json", "--options", f"results={work / 'coco.json'}", "--quiet"]
    assert main(detect) == 0 and main(["filter", str(robot), "--quiet"]) == 0
    assert main([*ingest, "--scale", "1", "--overwrite"]) == 0  # the same views: the detections still hold
    assert main(["filter", str(robot), "--quiet"]) == 0
    detections = (env / "detections.jsonl").read_bytes()
    capsys.readouterr()
    assert main([*ingest, "--scale", "2", "--overwrite"]) == 0
    assert (env / "detections.jsonl").read_bytes() == detections
    assert main(["filter", str(robot), "--quiet"]) == 2
    assert (f"r: error: {env / 'detections.jsonl'}: detections are from an older views.jsonl: run `ltrrie detect` "
            "again") in capsys.readouterr().err
    assert main([*detect, "--rerun-after"]) == 0  # detect, then filter with the options it last ran with
    assert markers.stale(markers.read(env)) is None and main(["pair", str(robot), "--quiet"]) == 0
