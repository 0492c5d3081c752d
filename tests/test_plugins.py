"""One registry kind for every plug-in kind: a plug-in of each kind installed as a real distribution (a dist-info
folder with entry_points.txt on sys.path, as pip leaves it) is listed without being imported and found by name; an
unknown name lists the known ones; a plug-in's settings are checked against its own Options model."""
from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from ltrrie.core.errors import InputError
from ltrrie.core.plugins import Registry, UnknownPlugin
from ltrrie.dataset.export import EXPORTERS
from ltrrie.sources import SOURCES
from ltrrie.sources.robot import INGESTERS
from ltrrie.stages.detect import DETECTORS
from ltrrie.stages.render import RENDERERS

MODULE = "ltrrie_testplug"
KINDS = {  # registry, entry-point group, plug-in name, attribute of the test module
    "source": (SOURCES, "ltrrie.sources", "toy-source", "ToySource"),
    "renderer": (RENDERERS, "ltrrie.renderers", "toy-renderer", "ToyRenderer"),
    "detector": (DETECTORS, "ltrrie.detectors", "toy-detector", "ToyDetector"),
    "exporter": (EXPORTERS, "ltrrie.exporters", "toy-exporter", "ToyExporter"),
    "ingester": (INGESTERS, "ltrrie.ingesters", "toy-ingester", "ToyIngester"),
}
PLUGIN_CODE = textwrap.dedent('''
    import numpy as np
    from pydantic import Field

    from ltrrie.core.records import Detection
    from ltrrie.stages.detect.base import Detector, DetectorOptions
    from ltrrie.sources.robot.ingester import Ingester
    from ltrrie.sources.robot.options import IngesterOptions
    from ltrrie.sources.robot.writer import EnvWriter
    from ltrrie.stages.render.base import Backend, BackendOptions, RenderResult


    class ToySource:
        NAME = "toy-source"

        @staticmethod
        def discover(root):
            return iter(())

        @staticmethod
        def ref_from_files(env_id, files, split_hint=None):
            raise NotImplementedError


    class ToyRendererOptions(BackendOptions):
        grey: int = Field(128, ge=0, le=255, description="the colour of every pixel")


    class ToyRenderer(Backend):
        name = "toy-renderer"
        Options = ToyRendererOptions

        def render(self, intrinsics, camera_to_world):
            W, H = int(intrinsics["width"]), int(intrinsics["height"])
            return RenderResult(np.full((H, W, 3), self.options.grey, np.uint8), np.ones((H, W), np.float32),
                                None, 0)


    class ToyDetectorOptions(DetectorOptions):
        score: float = 0.5


    class ToyDetector(Detector):
        name = "toy-detector"
        Options = ToyDetectorOptions

        def detect(self, views, scene):
            return [Detection(view_id=v.view_id, class_="cup", role="target", bbox=[0, 0, 5, 5],
                              score=self.options.score) for v in views]


    class ToyExporter:
        CARD_LINE = "`toy.txt`: one instruction id per line."

        @staticmethod
        def write(data, out):
            ids = [r["instruction_id"] for r in data.all_records()]
            (out / "toy.txt").write_text("".join(i + "\\n" for i in ids))
            return ["toy.txt"]


    class ToyIngesterOptions(IngesterOptions):
        grey: int = 90
        views: int = Field(2, ge=1)


    class ToyIngester(Ingester):
        """Views of a grey wall, as many as asked for."""

        name = "toy-ingester"
        Options = ToyIngesterOptions

        def ingest(self, source, build, env_id, images=None, overwrite=False, quiet=True):
            intr = {"width": 8, "height": 6, "fx": 8.0, "fy": 8.0, "cx": 4.0, "cy": 3.0}
            with EnvWriter(build, env_id, overwrite=overwrite) as w:
                for _ in range(self.options.views):
                    w.add_view(np.full((6, 8, 3), self.options.grey, np.uint8), intr, np.eye(4), renderer="toy")
                return w.finish(scene_id="toy", files={"input": str(source)}, world_frame="toy",
                                report={"views": self.options.views})


    class NoRefSource:
        NAME = "broken"

        @staticmethod
        def discover(root):
            return iter(())
''')


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """The test module and a dist-info declaring one plug-in of each kind, on sys.path; fresh registry caches."""
    dist = tmp_path / f"{MODULE}-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {MODULE}\nVersion: 0.1\n")
    lines = []
    for _kind, (_reg, group, name, attr) in KINDS.items():
        lines += [f"[{group}]", f"{name} = {MODULE}:{attr}"]
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    (tmp_path / f"{MODULE}.py").write_text(PLUGIN_CODE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, MODULE, raising=False)
    for reg, *_ in KINDS.values():
        monkeypatch.setattr(reg, "_loaded", {})
    yield tmp_path
    sys.modules.pop(MODULE, None)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_entry_point_plugin_of_each_kind_is_found(installed, kind):
    reg, group, name, attr = KINDS[kind]
    assert reg.group == group
    assert name in reg.names() and name in reg.ordered()
    assert MODULE not in sys.modules  # listed without importing it
    plugin = reg.get(name)
    assert plugin.__name__ == attr and MODULE in sys.modules
    assert reg.get(name) is plugin  # loaded once


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_unknown_name_lists_the_known_ones(installed, kind):
    reg, _group, name, _attr = KINDS[kind]
    with pytest.raises(UnknownPlugin) as e:
        reg.get("no-such-plugin")
    msg = str(e.value)
    assert f"unknown {reg.kind} 'no-such-plugin'" in msg
    for known in list(reg.builtin) + [name]:
        assert known in msg


def test_a_plugin_missing_a_required_function_is_refused(installed):
    (installed / f"{MODULE}-0.1.dist-info" / "entry_points.txt").write_text(
        f"[ltrrie.sources]\nbroken = {MODULE}:NoRefSource\n")
    with pytest.raises(UnknownPlugin, match=r"scene source 'broken' .* has no ref_from_files\(\)"):
        SOURCES.get("broken")


def test_a_plugin_that_fails_to_import_names_its_entry_point(installed):
    (installed / f"{MODULE}-0.1.dist-info" / "entry_points.txt").write_text(
        "[ltrrie.detectors]\nghost = ltrrie_no_such_module:Ghost\n")
    with pytest.raises(UnknownPlugin, match="detector 'ghost' .*ltrrie_no_such_module:Ghost.*failed to load"):
        DETECTORS.get("ghost")


def test_plugin_options_are_validated_by_its_own_model(installed):
    from ltrrie.synth.boxes import box_house

    r = RENDERERS.create("toy-renderer", {"grey": "200"}, box_house(1))
    assert r.options.grey == 200
    intr = {"width": 8, "height": 6, "fx": 8.0, "fy": 8.0, "cx": 4.0, "cy": 3.0}
    assert (r.render(intr, np.eye(4)).rgb == 200).all()
    with pytest.raises(InputError, match="key 'grey': Input should be less than or equal to 255"):
        RENDERERS.create("toy-renderer", {"grey": 300}, box_house(1))
    d = DETECTORS.create("toy-detector", {"score": 0.25})
    assert d.options.score == 0.25


def test_a_renderer_given_an_option_it_does_not_have_is_an_error_naming_it(tmp_path):
    from ltrrie.run.config import load_config
    from ltrrie.stages.render.stage import RenderOptions
    from ltrrie.synth.boxes import box_house

    # texture_filter is raycast's option; filament has none of that name
    assert RenderOptions(backend="raycast", options={"texture_filter": "bilinear"}).options == {
        "texture_filter": "bilinear"}
    with pytest.raises(InputError) as e:
        RenderOptions(backend="filament", options={"texture_filter": "bilinear"})
    msg = str(e.value)
    assert "renderer 'filament'" in msg and "key 'texture_filter': Extra inputs are not permitted" in msg
    assert "attempts, max_edge_m, start_timeout_s, timeout_s" in msg  # the options it has
    with pytest.raises(InputError, match="key 'texture_filter'"):
        RENDERERS.create("filament", {"texture_filter": "bilinear"}, box_house(1))
    cfg = tmp_path / "c.yaml"
    cfg.write_text("render:\n  backend: filament\n  options: {texture_filter: bilinear}\n")
    with pytest.raises(InputError, match="renderer 'filament'.*key 'texture_filter'"):
        load_config(cfg)
    cfg.write_text("render:\n  backend: raycast\n  options: {texture_filter: trilinear}\n")
    with pytest.raises(InputError, match="renderer 'raycast'.*key 'texture_filter'"):
        load_config(cfg)


def test_registry_create_without_an_options_model_passes_the_settings():
    class Plain:
        def __init__(self, x, y=0):
            self.x, self.y = x, y

    import types

    mod = types.ModuleType("ltrrie_plain_plugin")
    mod.Plain = Plain
    sys.modules[mod.__name__] = mod
    try:
        reg = Registry("widget", "ltrrie.test-widgets", {"plain": "ltrrie_plain_plugin:Plain"})
        w = reg.create("plain", {"y": 2}, 1)
        assert (w.x, w.y) == (1, 2)
        assert reg.names() == ["plain"] and reg.ordered() == ["plain"]
    finally:
        del sys.modules[mod.__name__]


def test_an_exporter_plugin_writes_its_format_into_the_dataset(installed, tmp_path):
    import json

    from dataset_fixtures import make_build, small_targets
    from ltrrie.cli import main
    from ltrrie.dataset.export.driver import export, parse_formats

    fb = make_build(tmp_path / "b")
    (tmp_path / "targets.json").write_text(json.dumps(small_targets(fb)))
    assert main(["split", str(fb.build), "--annotations", str(fb.annotations), "--targets",
                 str(tmp_path / "targets.json")]) == 0
    assert parse_formats("toy-exporter") == ["jsonl", "toy-exporter"]
    assert "toy-exporter" in parse_formats("all")
    with pytest.raises(InputError, match="unknown format.*known: jsonl, lab, hf, webdataset, croissant, toy-exporter"):
        parse_formats("toy")
    manifest = export(fb.build, tmp_path / "ds", parse_formats("toy-exporter"))
    assert manifest["formats"] == ["jsonl", "toy-exporter"] and manifest["files"]["toy-exporter"] == ["toy.txt"]
    ids = (tmp_path / "ds" / "toy.txt").read_text().split()
    assert ids and len(ids) == sum(1 for split in ("train", "val", "test")
                                   for _ in (tmp_path / "ds" / f"{split}.jsonl").read_text().splitlines())
    assert "- `toy.txt`: one instruction id per line." in (tmp_path / "ds" / "README.md").read_text()


def test_an_ingester_plugin_runs_from_a_build_config(installed, tmp_path):
    from ltrrie.core import layout
    from ltrrie.core.io import read_jsonl
    from ltrrie.run.config import load_config
    from ltrrie.run.sources import ingest_into, robot_ref

    log = tmp_path / "capture.bin"
    log.write_bytes(b"whatever the plug-in reads")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"robot:\n  - {{kind: toy-ingester, path: {log}, env: toy, options: {{views: 3}}}}\n")
    ref = robot_ref(load_config(cfg).robot[0])
    ingest_into(ref, tmp_path / "b")
    views = read_jsonl(layout.env_dir(tmp_path / "b", "toy") / layout.VIEWS)
    assert len(views) == 3 and {v["renderer"] for v in views} == {"toy"}
    cfg.write_text(f"robot:\n  - {{kind: toy-ingester, path: {log}, env: toy, options: {{views: 0}}}}\n")
    with pytest.raises(InputError, match="robot.0.*ingester 'toy-ingester'.*key 'options.views'"):
        load_config(cfg)
