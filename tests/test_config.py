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


def test_overrides_and_relative_roots(tmp_path):
    p = write(tmp_path, "scenes:\n  - {root: data/hm3d, source: hm3d}\n")
    cfg = load_config(p, ["scenes.0.root=other", "seed=7", "executor.workers=3"])
    assert cfg.seed == 7 and cfg.executor.workers == 3
    assert cfg.scenes[0].root == str((tmp_path / "other").resolve())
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
