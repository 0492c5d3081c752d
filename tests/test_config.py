import pytest

from ltrrie.run.config import apply_overrides, load_config
from ltrrie.core.errors import InputError


def write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


def test_demo_config_loads():
    cfg = load_config("pipelines/demo.yaml")
    assert cfg.demo is not None and cfg.demo.hm3d >= 1 and cfg.demo.mp3d >= 1
    for name in ("hm3d", "mp3d"):
        assert load_config(f"pipelines/{name}.yaml").scenes[0].source == name


def test_unknown_key_is_named(tmp_path):
    with pytest.raises(InputError) as e:
        load_config(write(tmp_path, "seed: 1\nexecutor: {kind: local, wrokers: 2}\n"))
    assert "executor.wrokers" in str(e.value) and "c.yaml" in str(e.value)


def test_bad_stage_option_is_named(tmp_path):
    with pytest.raises(InputError) as e:
        load_config(write(tmp_path, "render: {no_such_option: 3}\n"))
    assert "render.no_such_option" in str(e.value)


def test_bad_yaml_names_file_and_line(tmp_path):
    with pytest.raises(InputError) as e:
        load_config(write(tmp_path, "seed: 1\nscenes: [\n"))
    assert "c.yaml" in str(e.value)


def test_overrides_and_relative_roots(tmp_path, monkeypatch):
    p = write(tmp_path, "scenes:\n  - {root: data/hm3d, source: hm3d}\n")
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    assert load_config(p).scenes[0].root == str((tmp_path / "data/hm3d").resolve())  # the file's: its folder
    cfg = load_config(p, ["scenes.0.root=other", "seed=7", "executor.workers=3"])
    assert cfg.seed == 7 and cfg.executor.workers == 3
    assert cfg.scenes[0].root == str((here / "other").resolve())  # the command line's: the current folder
    assert apply_overrides({}, ["a.0.b=1"]) == {"a": [{"b": 1}]}
    with pytest.raises(InputError):
        apply_overrides({}, ["novalue"])


def test_robot_pipeline_config_is_valid():
    cfg = load_config("pipelines/robot.yaml")
    assert cfg.robot[0].kind == "mcap" and cfg.robot[0].env == "lab-run1" and not cfg.scenes
    with pytest.raises(InputError) as e:
        load_config("pipelines/robot.yaml", ["robot.0.kind=bag"])
    assert "robot.0.kind" in str(e.value) and "known ingesters: colmap, mcap, photos" in str(e.value)
    with pytest.raises(InputError) as e:  # each ingester's own options: an option it does not have is named
        load_config("pipelines/robot.yaml", ["robot.0.options.scale=2"])
    assert "key 'robot.0'" in str(e.value) and "ingester 'mcap'" in str(e.value)
    assert "key 'options.scale': Extra inputs are not permitted" in str(e.value)
    cfg = load_config("pipelines/robot.yaml", ["robot.0.kind=photos", "robot.0.options={scale: 2}"])
    assert cfg.robot[0].options == {"scale": 2}


def test_one_camera_section_for_viewpoints_and_render(tmp_path):
    from ltrrie.run.runner import stage_hashes, stage_options

    cfg = load_config(write(tmp_path, "camera: {hfov_deg: 90, width: 320, height: 240}\n"))
    opts = stage_options(cfg)
    assert opts["viewpoints"]["camera"] == opts["render"]["camera"] == {
        "width": 320, "height": 240, "hfov_deg": 90.0, "above_floor": 1.0, "pitch_deg": 0.0}
    # a camera change reruns viewpoints and everything after it, not the scan
    ref = {"source": "generic", "env_id": "e", "files": {}}
    plain = load_config(write(tmp_path, "seed: 0\n"))
    base = stage_hashes(plain, ref, stage_options(plain))
    other = stage_hashes(cfg, ref, opts)
    assert base["scan"] == other["scan"]
    assert all(base[k] != other[k] for k in ("viewpoints", "render", "detect", "filter", "pair"))
    # the old per-stage camera keys are gone, and the camera is set in one place only
    for text, key in (("render: {width: 320}\n", "render.width"), ("render: {hfov_deg: 90}\n", "render.hfov_deg"),
                      ("viewpoints: {camera_height: 1.2}\n", "viewpoints.camera_height"),
                      ("viewpoints: {framing_hfov_deg: 90}\n", "viewpoints.framing_hfov_deg")):
        with pytest.raises(InputError, match=f"key '{key}': unknown option"):
            load_config(write(tmp_path, text))
    with pytest.raises(InputError, match="key 'viewpoints.camera': set it in the config's top-level 'camera:' section"):
        load_config(write(tmp_path, "viewpoints: {camera: {hfov_deg: 90}}\n"))
    with pytest.raises(InputError, match="camera.hfov"):
        load_config(write(tmp_path, "camera: {hfov: 90}\n"))


def test_every_path_one_rule(tmp_path, monkeypatch):
    """Scene roots, connectivity, robot paths and images, ingester and detector files: relative to the config file's
    folder when written there, to the current folder when given with --set (a key or a section above it)."""
    conf = tmp_path / "conf"
    conf.mkdir()
    (conf / "det.json").write_text("[]")
    p = conf / "c.yaml"
    p.write_text("scenes:\n  - {root: scans, connectivity: conn}\n"
                 "robot:\n"
                 "  - {kind: mcap, path: logs/a.mcap, env: a, options: {stops: stops.json}}\n"
                 "  - {kind: rosbag, path: [b_0.bag, b_1.bag], env: b}\n"
                 "  - {kind: colmap, path: sparse/0, images: images, env: c}\n"
                 "detect: {detector: auto, unlabeled: coco-json, unlabeled_options: {results: det.json}, "
                 "options: {}}\n")
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)

    def paths(cfg):
        return [cfg.scenes[0].root, cfg.scenes[0].connectivity, cfg.robot[0].path, cfg.robot[0].options["stops"],
                *cfg.robot[1].path, cfg.robot[2].path, cfg.robot[2].images, cfg.detect["unlabeled_options"]["results"]]

    names = ["scans", "conn", "logs/a.mcap", "stops.json", "b_0.bag", "b_1.bag", "sparse/0", "images", "det.json"]
    assert paths(load_config(p)) == [str(conf / n) for n in names]
    cfg = load_config(p, ["scenes.0.root=scans", "scenes.0.connectivity=conn", "robot.0.path=logs/a.mcap",
                          "robot.0.options.stops=stops.json", "robot.1.path=[b_0.bag, b_1.bag]",
                          "robot.2={kind: colmap, path: sparse/0, images: images, env: c}",
                          "detect.unlabeled_options.results=det.json"])
    assert paths(cfg) == [str(here / n) for n in names]
    cfg = load_config(p, ["robot.1.path.1=b_1.bag", "detect.unlabeled_options={results: /abs/r.json}"])
    assert cfg.robot[1].path == [str(conf / "b_0.bag"), str(here / "b_1.bag")]
    assert cfg.detect["unlabeled_options"]["results"] == "/abs/r.json"
    # detector auto: `options` are the unlabeled detector's; owlv2's model is a folder where one is, else an id
    (conf / "owl").mkdir()
    cfg = load_config(p, ["detect.unlabeled_options=null", "detect.unlabeled=owlv2", "detect.options={model: owl}"])
    assert cfg.detect["options"]["model"] == "owl"  # given here, and ./owl is no folder: a model id
    p.write_text("detect: {detector: owlv2, options: {model: owl, cache_dir: hf}}\n")
    assert load_config(p).detect["options"] == {"model": str(conf / "owl"), "cache_dir": str(conf / "hf")}
    p.write_text("detect: {detector: owlv2, options: {model: google/owlv2-base-patch16-ensemble}}\n")
    assert load_config(p).detect["options"]["model"] == "google/owlv2-base-patch16-ensemble"
