"""Each stage command goes on past a bad environment and says so in its exit code (ltrrie.cli._per_env):
2 when the bad environment's input is wrong (here a corrupt views.jsonl), as the CLI's codes say; every one runs
through the runner's executors (ltrrie.run.per_env) with the same --env / --workers / --quiet flags."""
import json

from ltrrie.cli import main
from ltrrie.synth import rooms as synthetic


def test_stage_commands_go_on_past_a_bad_environment(tmp_path, capsys):
    synthetic.write_env(tmp_path, "a-good")
    synthetic.write_env(tmp_path, "b-bad")
    (tmp_path / "scenes" / "b-bad" / "views.jsonl").write_text("{not json\n")
    good = tmp_path / "scenes" / "a-good"
    assert main(["detect", str(tmp_path), "--detector", "semantic"]) == 2
    err = capsys.readouterr().err
    assert "b-bad: error:" in err and "views.jsonl:1" in err
    assert (good / "detections.jsonl").read_text().strip()
    assert main(["filter", str(tmp_path)]) == 2
    assert (good / "candidates.jsonl").exists()
    assert main(["pair", str(tmp_path)]) == 2
    assert (good / "pairs.jsonl").exists()
    lines = (tmp_path / "pairs.jsonl").read_text().splitlines()
    assert all(json.loads(line)["env_id"] == "a-good" for line in lines)
    assert main(["detect", str(tmp_path), "--detector", "semantic", "--env", "a-good"]) == 0
    assert main(["detect", str(tmp_path), "--detector", "semantic", "--workers", "2", "--quiet"]) == 2
    assert main(["preview", str(tmp_path), "--workers", "2", "--quiet"]) == 2
    assert (tmp_path / "preview" / "a-good").is_dir() and "b-bad" in capsys.readouterr().err


STAGE_COMMANDS = ("viewpoints", "render", "detect", "filter", "pair", "preview")


def _generic_house(root):
    """A two-storey box house as a generic mesh with per-face labels, scanned into BUILD (real files, real scan)."""
    from ltrrie.synth.boxes import box_house, write_generic

    raw = root / "raw"
    write_generic(box_house(2), raw)
    build = root / "build"
    assert main(["scan", str(raw), "--out", str(build), "--quiet"]) == 0
    return build


def test_render_exits_2_on_a_corrupt_viewpoints_file_and_renders_the_other(tmp_path, capsys):
    import shutil

    build = _generic_house(tmp_path)
    assert main(["viewpoints", str(build), "--per-floor", "2", "--width", "64", "--height", "48", "--quiet"]) == 0
    good = build / "scenes" / "generic-house"
    bad = build / "scenes" / "generic-twin"
    shutil.copytree(good, bad)
    (bad / "scene.json").write_text((bad / "scene.json").read_text().replace('"generic-house"', '"generic-twin"'))
    (bad / "viewpoints.jsonl").write_text('{"viewpoint_id": "v0", "env_id": "generic-twin"\n')  # cut off
    capsys.readouterr()
    rc = main(["render", str(build), "--workers", "2", "--quiet"])  # the camera of camera.json: 64x48
    err = capsys.readouterr().err
    assert rc == 2
    assert "generic-twin: error:" in err and "viewpoints.jsonl:1" in err
    views = [json.loads(x) for x in (good / "views.jsonl").read_text().splitlines()]
    assert len(views) == 12 and all((good / v["image"]).exists() and v["width"] == 64 for v in views)
    assert not (bad / "views.jsonl").exists()


def test_stage_commands_share_the_env_workers_and_quiet_flags(tmp_path, capsys):
    import argparse

    from ltrrie.cli import build_parser
    from ltrrie.core import options
    from ltrrie.run.config import ExecutorConfig

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name in STAGE_COMMANDS:
        acts = {s: a for a in sub.choices[name]._actions for s in a.option_strings}
        w = acts["--workers"]
        assert (getattr(w, options.MODEL_ATTR), getattr(w, options.FIELD_ATTR), w.type) == (ExecutorConfig, "workers",
                                                                                            int), name
        assert acts["--env"].nargs == "+" and isinstance(acts["--quiet"], argparse._StoreTrueAction), name
        assert main([name, str(tmp_path), "--workers", "0"]) == 2, name  # ExecutorConfig: workers >= 1
        assert "--workers: Input should be greater than or equal to 1" in capsys.readouterr().err


def test_workers_get_cores_over_workers_threads():
    """The build's rule, in real worker processes: each of N workers gets cores // N threads (OMP_NUM_THREADS and
    the renderer's LTRRIE_THREADS)."""
    import os

    from ltrrie.run.executors import default_workers
    from ltrrie.run.per_env import exit_code, run_per_env

    for workers in (1, 2):
        results = run_per_env("probe", "os:getenv", lambda env_id: ("OMP_NUM_THREADS",), ["a", "b"], workers=workers,
                              quiet=True)
        assert [r["env_id"] for r in results] == ["a", "b"] and exit_code(results) == 0
        assert {r["counts"] for r in results} == {str(max(1, default_workers() // workers))}
    pids = {w: {r["counts"] for r in run_per_env("probe", "os:getpid", lambda env_id: (), ["a", "b"], workers=w,
                                                  quiet=True)} for w in (1, 2)}
    assert pids[1] == {os.getpid()} and os.getpid() not in pids[2]  # one worker: inline, in this process
    results = run_per_env("probe", "importlib:import_module", lambda env_id: ("json",), ["a", "b"], workers=2,
                          quiet=True)  # a module does not pickle: the worker says so instead of dying silently
    assert exit_code(results) == 1 and all("could not be sent back" in r["error"] for r in results)
    results = run_per_env("probe", "ltrrie.core.io:read_json", lambda env_id: (f"/nonexistent/{env_id}.json",),
                          ["a", "b"], workers=2, quiet=True)
    assert exit_code(results) == 2 and all("file not found" in r["error"] and r["bad_input"] for r in results)
    results = run_per_env("probe", "math:sqrt", lambda env_id: (-1 if env_id == "b" else 4,), ["a", "b"], quiet=True)
    assert exit_code(results) == 1 and results[0]["counts"] == 2.0 and "ValueError" in results[1]["error"]
