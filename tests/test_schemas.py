from ltrrie import schemas
from ltrrie.cli import main


def test_checked_in_schemas_match_records():
    assert schemas.diff() == [], "run `ltrrie schemas --write` and commit schemas/"


def test_schema_check_fails_on_stale_file(tmp_path):
    schemas.write(tmp_path)
    assert schemas.diff(tmp_path) == []
    (tmp_path / "view.schema.json").write_text("{}")
    assert schemas.diff(tmp_path) == ["stale view.schema.json"]


def test_scene_schema_has_contract_fields():
    import json

    s = json.loads(schemas.generate()["scene_object.schema.json"])
    assert {"instance_id", "raw_category", "class", "role", "aabb"} <= set(s["properties"])


def test_cli_help_lists_commands(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    assert "schemas" in out
