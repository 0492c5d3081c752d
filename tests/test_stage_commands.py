"""Each stage command goes on past a bad environment and says so in its exit code (ltrrie.cli._per_env):
2 when the bad environment's input is wrong (here a corrupt views.jsonl), as the CLI's codes say."""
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
