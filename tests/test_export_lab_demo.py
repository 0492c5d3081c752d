"""The lab tree of a real demo build (HM3D- and MP3D-format demo homes through scan, render, detect, filter and
pair: real scene hashes, real view ids such as ``f0-0066_l60``), with annotations for its pairs, split into the
paper's structure (an HM3D gallery of two scenes in test): the same checks as test_export_lab.py."""
import json
from pathlib import Path

import pytest

from ltrrie.cli import main
from ltrrie.core.io import read_jsonl
from test_export_lab import (test_database_records_and_ids_survive_their_parsing,
                             test_finish_fills_the_files_and_stacks_the_eval_features,
                             test_lab_protocol_equals_their_scorer_on_the_same_tied_scores,
                             test_path_rules_of_their_code_hold,
                             test_per_split_files_are_what_create_dataset_per_env_makes_with_the_expansion,
                             test_query_protocol_ranks_the_whole_group)

RUN_HERE_TOO = (test_database_records_and_ids_survive_their_parsing, test_path_rules_of_their_code_hold,
                test_per_split_files_are_what_create_dataset_per_env_makes_with_the_expansion,
                test_finish_fills_the_files_and_stacks_the_eval_features,
                test_lab_protocol_equals_their_scorer_on_the_same_tied_scores, test_query_protocol_ranks_the_whole_group)
ROOT = Path(__file__).resolve().parent.parent
TEXTS = ["Carry the {t} to the {r}.", "Please pick up the {t} and put it on the {r} near the wall",
         "Bring the {t} over to the {r} in the other room, please?"]
TARGETS = {"val": {"sources": {"hm3d": {"environments": 1}, "mp3d": {"environments": 1}}},
           "test": {"sources": {"hm3d": {"environments": 2, "groups": 1}, "mp3d": {"environments": 1}}}}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("labdemo")
    build = root / "build"
    assert main(["build", str(ROOT / "pipelines/demo.yaml"), "--out", str(build), "--quiet", "--workers", "2",
                 "--set", "viewpoints.per_floor=3", "--set", "demo.hm3d=4", "--set", "demo.mp3d=3",
                 "--set", "camera.width=320", "--set", "camera.height=240"]) == 0  # the lab tree needs no more
    pairs = read_jsonl(build / "pairs.jsonl")
    envs = {p["env_id"] for p in pairs}
    assert sum(e.startswith("hm3d-") for e in envs) == 4 and sum(e.startswith("mp3d-") for e in envs) == 3
    lines = []
    for i, p in enumerate(pairs):
        for k in range(2):
            lines.append({"annotation_id": f"a{i:04d}{k}", "pair_id": p["pair_id"], "env_id": p["env_id"],
                          "instruction": TEXTS[(i + k) % 3].format(t=p["target"]["class"], r=p["receptacle"]["class"]),
                          "target_bbox": p["target"]["bbox"], "receptacle_bbox": p["receptacle"]["bbox"],
                          "annotator": f"anno{(i + k) % 5}", "seconds": 20.0, "qc_flags": []})
    ann = root / "annotations.jsonl"
    ann.write_text("".join(json.dumps(x) + "\n" for x in lines))
    (root / "t.json").write_text(json.dumps(TARGETS))
    assert main(["split", str(build), "--annotations", str(ann), "--targets", str(root / "t.json")]) == 0
    out = root / "ds"
    assert main(["export", str(build), "--out", str(out), "--formats", "jsonl,lab"]) == 0
    return out


def test_demo_ids_are_the_scene_hashes_and_cleaned_view_ids(exported):
    lab = exported / "lab"
    envs = json.loads((lab / "environments.json").read_text())
    (group,) = envs["hm3d"]["test"]
    assert len(group.split("-")) == 2 and all(len(x) == 11 for x in group.split("-"))  # two HM3D hashes
    ids = json.loads((lab / "ids.json").read_text())
    for gid, image_id in ids["images"].items():
        env, img = gid.split("_")[1:]
        env_id, view_id = image_id.split("_", 1)[0], image_id.split("_", 1)[1]
        assert env == env_id.split("-")[-1]
        assert img == view_id.replace("-", "").replace("_", "")
