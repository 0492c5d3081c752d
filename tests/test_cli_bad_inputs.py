"""Bad input at the command line: each a clear one-line error naming the file or key and what was wrong, with the
README's exit codes (2 bad input, 1 anything else, a missing extra included), never a traceback; and the messages
that said too little (issue 24 items 5, 7, 9, 10, 11). One table, one row a case, so the list stays readable.

A row: (id, setup, argv, exit code, texts the output must hold, texts it must not). In setup and argv, ``{B}`` is a
copy of a small BUILD (two synthetic rooms, detected, filtered and paired), ``{D}`` a DATASET (``ltrrie export``),
``{S}`` the split BUILD it came from, ``{T}`` an empty folder and ``{F}`` a file there."""
import json
import shutil

import pytest
from plugin_fixtures import install_plugin

from ltrrie.cli import build_parser, main


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from dataset_fixtures import make_build, small_targets

    from ltrrie.synth import rooms

    root = tmp_path_factory.mktemp("bad-inputs")
    build = root / "build"
    for env in ("synth-a", "synth-b"):
        rooms.write_env(build, env, width=160, height=120)
    for command in ("detect", "filter", "pair"):
        assert main([command, str(build), "--quiet"]) == 0
    fb = make_build(root / "ds")
    (root / "targets.json").write_text(json.dumps(small_targets(fb)))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets",
                 str(root / "targets.json")]) == 0
    assert main(["export", str(fb.build), "--out", str(root / "dataset")]) == 0
    return {"B": build, "S": fb.build, "D": root / "dataset"}


NEEDS_EXTRA = '''
from ltrrie.core.errors import require
from ltrrie.stages.detect.base import Detector


class NeedsExtra(Detector):
    """A detector plug-in whose model lives in an extra that is not installed."""
    name = "needs-extra"

    def detect(self, views, scene):
        require("ltrrie_no_such_module", "imaginary", "the needs-extra detector")
'''


def _write(name, text):
    return lambda p: (p["T"] / name).write_text(text)


def _coco(names):
    """A COCO results file over images of these file names (one box each, a chair)."""
    def setup(p):
        images = [{"id": i + 1, "file_name": n} for i, n in enumerate(names)]
        (p["T"] / "coco.json").write_text(json.dumps({
            "images": images, "categories": [{"id": 1, "name": "chair"}],
            "annotations": [{"image_id": im["id"], "category_id": 1, "bbox": [10, 10, 40, 40], "score": 0.9}
                            for im in images]}))
    return setup


def _views_without_instances(p):
    """synth-a's views as a renderer without instance ids (filament) leaves them."""
    path = p["B"] / "scenes" / "synth-a" / "views.jsonl"
    views = [json.loads(line) for line in path.read_text().splitlines()]
    path.write_text("".join(json.dumps({**v, "instances": None, "renderer": "filament"}) + "\n" for v in views))


def _corrupt_candidates(p):
    (p["B"] / "scenes" / "synth-b" / "candidates.jsonl").write_text("{cut\n")


def _port_in_use(p):
    """A study database, and {P}: a port something listens on already."""
    import socket

    _init_db(p)
    p["sock"] = socket.socket()
    p["sock"].bind(("127.0.0.1", 0))
    p["sock"].listen()
    p["P"] = p["sock"].getsockname()[1]


def _mcap_and_stops(p):
    """{T}/a.mcap: synth-a exported as a robot log; {T}/stops.json: a stop list cut off."""
    assert main(["export-mcap", str(p["B"]), "synth-a", "--out", str(p["T"] / "a.mcap")]) == 0
    (p["T"] / "stops.json").write_text('[{"x": 1, "y": 2}')


def _mesh_root(p):
    """{T}/root: one mesh file (a generic scene)."""
    import trimesh

    (p["T"] / "root").mkdir()
    trimesh.creation.box((4, 3, 2.5)).export(p["T"] / "root" / "room.obj")


def _init_db(p):
    assert main(["annotate", "init", str(p["T"] / "db.sqlite"), "--pairs", str(p["B"] / "pairs.jsonl")]) == 0


CASES = [
    # 5: tracebacks before
    ("filter-config-missing", None, ["filter", "{B}", "--config", "{T}/missing.yaml"], 2,
     ["{T}/missing.yaml: --config file not found"], []),
    ("filter-config-not-yaml", _write("bad.yaml", "tiny:\n  min_width: [30\n"), ["filter", "{B}", "--config",
     "{T}/bad.yaml"], 2, ["{T}/bad.yaml:", "not valid YAML"], []),
    ("filter-config-not-a-mapping", _write("list.yaml", "- 1\n"), ["filter", "{B}", "--config", "{T}/list.yaml"], 2,
     ["{T}/list.yaml: expected a mapping"], []),
    ("annotate-import-missing", _init_db, ["annotate", "import", "{T}/db.sqlite", "{T}/missing.txt", "--format",
     "sosci"], 2, ["missing.txt"], []),
    ("preview-out-is-a-file", None, ["preview", "{B}", "--out", "{F}", "--quiet"], 2,
     ["{F}: --out: exists and is not a folder"], []),
    ("export-out-is-a-file", None, ["export", "{S}", "--out", "{F}"], 2, ["{F}: not a folder"], []),
    ("demo-scenes-out-is-a-file", None, ["demo-scenes", "{F}", "--hm3d", "1", "--mp3d", "0"], 2,
     ["{F}/hm3d", "not a folder (it, or a folder above it, is a file)"], []),
    ("scan-out-is-a-file", _mesh_root, ["scan", "{T}/root", "--out", "{F}", "--quiet"], 2,
     ["{F}: --out: exists and is not a folder"], ["NotADirectoryError", "generic-room"]),
    ("scan-out-under-a-file", _mesh_root, ["scan", "{T}/root", "--out", "{F}/b", "--quiet"], 2,
     ["{F}: --out: exists and is not a folder"], ["NotADirectoryError", "generic-room"]),
    ("ingest-out-is-a-file", None, ["ingest", "photos", "{T}", "--out", "{F}", "--env", "e"], 2,
     ["{F}: --out: exists and is not a folder"], []),
    ("ingest-photos-no-threads", None, ["ingest", "photos", "{T}", "--out", "{T}/o", "--env", "e", "--threads", "0"],
     2, ["--threads: 0: a number of threads is -1 (all) or at least 1"], ["Traceback"]),
    ("ingest-photos-negative-mapping-threads", None, ["ingest", "photos", "{T}", "--out", "{T}/o", "--env", "e",
     "--mapping-threads", "-3"], 2, ["--mapping-threads: -3: a number of threads is -1 (all) or at least 1"],
     ["Traceback"]),
    ("export-colmap-out-is-a-file", None, ["export-colmap", "{B}", "synth-a", "--out", "{F}"], 2,
     ["{F}: --out: exists and is not a folder"], []),
    ("stats-png-under-a-file", None, ["stats", "{D}", "--png", "{F}/x.png"], 2, ["{F}: exists already"], []),
    ("eval-save-under-a-file", None, ["eval", "{D}", "--baseline", "random", "--save-predictions", "{F}/p.jsonl"], 2,
     ["{F}: exists already"], []),
    ("annotate-serve-port-in-use", _port_in_use, ["annotate", "serve", "{T}/db.sqlite", "--port", "{P}"], 2,
     ["--host 127.0.0.1 --port {P}: cannot listen there: Address already in use"], ["serving on", "uvicorn"]),
    # 7: coco-json says what matched
    ("coco-json-nothing-matches", _coco(["elsewhere/photo_1.jpg", "photo_2.jpg"]),
     ["detect", "{B}", "--detector", "coco-json", "--options", "results={T}/coco.json", "--env", "synth-a"], 0,
     ["synth-a: coco-json: ", "-> 0 detections", "no result image of {T}/coco.json matches a view of this "
      "environment (2 images, e.g. 'elsewhere/photo_1.jpg'", "matches a view by its path under BUILD"], []),
    ("coco-json-some-match", _coco(["scenes/synth-a/images/synth-a_v000.jpg", "photo_2.jpg"]),
     ["detect", "{B}", "--detector", "coco-json", "--options", "results={T}/coco.json", "--env", "synth-a"], 0,
     ["1 of the 2 result images of {T}/coco.json matched views (1 did not", "views without a result image"], []),
    # 9: one --set behaviour (several items after one flag): the config check names both keys
    ("build-set-several", _write("c.yaml", "seed: 1\n"), ["build", "{T}/c.yaml", "--out", "{T}/o", "--set", "a=1",
     "b=2", "--quiet"], 2, ["key 'a': Extra inputs are not permitted", "key 'b'"], ["usage:"]),
    # 10: pair --env E counts E's pairs; a failed E prints no totals
    ("pair-one-env", None, ["pair", "{B}", "--env", "synth-a"], 0,
     ["synth-a: ", "from 1 environment(s); pairs.jsonl has", "from all 2 environments", "target classes"], []),
    ("pair-failed-env", _corrupt_candidates, ["pair", "{B}", "--env", "synth-b"], 2,
     ["synth-b: error: {B}/scenes/synth-b/candidates.jsonl:1: not valid JSON"], ["target classes", "pairs:"]),
    # 11: the smaller messages
    ("detect-missing-extra", "needs-extra", ["detect", "{B}", "--detector", "needs-extra", "--env", "synth-a"], 1,
     ["synth-a: error: the needs-extra detector needs the 'imaginary' extra", "pip install 'ltrrie[imaginary]'"],
     ["detections:"]),
    ("detect-auto-without-instance-images", _views_without_instances,
     ["detect", "{B}", "--env", "synth-a", "--options", "model={T}/no-weights"], 2,
     ["synth-a: error: owlv2: ", "detector auto took it although the scene has labels: semantic needs instance "
      "images, and 3 of 3 views have none (rendered by filament"], []),
    ("eval-json-error-column", _write("p.jsonl", '{"instruction_id": 1 "mode"}\n{\n'), ["eval", "{D}", "{T}/p.jsonl"],
     2, ["{T}/p.jsonl:1: not valid JSON (Expecting ',' delimiter at column 22)"], []),
    ("eval-json-line-cut-off", _write("p.jsonl", '{"instruction_id": \n'), ["eval", "{D}", "{T}/p.jsonl"], 2,
     ["{T}/p.jsonl:1: not valid JSON (Expecting value at the end of the line: cut off?)"], []),
    # JSON errors in the one wording (core.io.json_error): where on the line the parser stopped, or cut off
    ("reverie-bboxes-json-error", _write("boxes.json", '{"a_b": {"1": {"name": "x",}}}'),
     ["detect", "{B}", "--detector", "reverie-bboxes", "--options", "file={T}/boxes.json", "--env", "synth-a"], 2,
     ["{T}/boxes.json:1: not valid JSON (Expecting property name enclosed in double quotes at column 28)"], []),
    ("ingest-stops-json-cut-off", _mcap_and_stops, ["ingest", "mcap", "{T}/a.mcap", "--out", "{T}/r", "--env", "r",
     "--stops", "{T}/stops.json", "--quiet"], 2,
     ["{T}/stops.json:1: not valid JSON (Expecting ',' delimiter at the end of the file: cut off?)"], []),
    ("scan-unknown-source", None, ["scan", "{T}", "--out", "{T}/o", "--source", "bogus"], 2,
     ["--source: unknown scene source 'bogus'; known scene sources: "], ["Value error"]),
    ("build-without-scenes", _write("c.yaml", "seed: 1\n"), ["build", "{T}/c.yaml", "--out", "{T}/o", "--quiet"], 0,
     ["0 environments ok", "{T}/c.yaml: no environments: the config has no `scenes:`, `robot:` or `demo:` entry"],
     []),
    ("build-scene-root-missing", _write("c.yaml", "scenes: [{root: here}]\n"),
     ["build", "{T}/c.yaml", "--out", "{T}/o", "--set", "scenes.0.root=/nonexistent/x", "--quiet"], 1,
     ["config scenes.0: error in discover: /nonexistent/x: scene root not found"], ["None"]),
]


@pytest.mark.parametrize("setup,argv,rc,has,lacks", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input(built, tmp_path, capsys, monkeypatch, setup, argv, rc, has, lacks):
    paths = {"B": tmp_path / "build", "S": built["S"], "D": built["D"], "T": tmp_path / "t", "F": tmp_path / "t" / "file"}
    shutil.copytree(built["B"], paths["B"])
    paths["T"].mkdir()
    paths["F"].write_text("a file\n")
    if setup == "needs-extra":
        install_plugin(tmp_path / "plugin", "ltrrie.detectors", "needs-extra", "ltrrie_needs_extra", "NeedsExtra",
                       NEEDS_EXTRA, monkeypatch)
    elif setup is not None:
        setup(paths)
    capsys.readouterr()

    def fill(text):
        for key, path in paths.items():
            text = text.replace("{" + key + "}", str(path))
        return text

    got = main([fill(a) for a in argv])
    out, err = capsys.readouterr()
    both = out + err
    assert got == rc, both
    assert "Traceback" not in both
    for text in has:
        assert fill(text) in both, both
    for text in lacks:
        assert fill(text) not in both, both


@pytest.mark.parametrize("argv,dest", [
    (["build", "c.yaml", "--out", "o"], "overrides"), (["filter", "B"], "set"),
    (["annotate", "init", "DB", "--pairs", "p.jsonl"], "set"), (["detect", "B"], "options"),
    (["render", "B"], "options")])
def test_every_key_value_flag_takes_several_items_and_repeats(argv, dest):
    """`--set a=1 b=2 --set c=3` (and `--options`) means the same on every command (README: [--set KEY=VALUE ...])."""
    flag = "--options" if dest == "options" else "--set"
    args = build_parser().parse_args([*argv, flag, "a=1", "b=2", flag, "c=3"])
    assert getattr(args, dest) == ["a=1", "b=2", "c=3"]
