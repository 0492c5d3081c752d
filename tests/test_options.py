"""ltrrie.core.options: the one KEY=VALUE parser, the one formatter of validation errors, the model -> flags
generator."""
import argparse
from typing import Literal, Optional

import pytest
from pydantic import BaseModel, ConfigDict, Field

from ltrrie.core import options
from ltrrie.core.errors import InputError


class Inner(BaseModel):
    model_config = ConfigDict(extra="forbid")
    size: int = Field(3, ge=1, description="how many")
    name: str = "x"


class Opts(BaseModel):
    model_config = ConfigDict(extra="forbid")
    spacing: float = Field(0.5, gt=0, description="grid spacing (m)")
    per_floor: Optional[int] = Field(None, ge=1, description="points per floor; unset: all")
    aim: Literal["nearest", "nearest_framed"] = Field("nearest", description="which object")
    topdown: bool = Field(True, description="draw pictures")
    offsets: list[float] = Field(default_factory=lambda: [-60.0, 0.0, 60.0], description="yaw offsets")
    reference_size: tuple[int, int] = (640, 480)
    label: Optional[str] = None
    inner: Inner = Field(default_factory=Inner)


def test_values_json_then_yaml_flow_then_text():
    pv = options.parse_value
    assert pv("3") == 3 and pv("0.5") == 0.5 and pv("true") is True and pv("null") is None
    assert pv("[1, 2]") == [1, 2] and pv("[cup, book]") == ["cup", "book"] and pv("{a: 1}") == {"a": 1}
    assert pv("/data/hm3d") == "/data/hm3d" and pv("") == "" and pv("Carry: it") == "Carry: it"
    assert pv("a photo of a {}") == "a photo of a {}" and pv("[unclosed") == "[unclosed"


def test_assignments_nested_keys_and_list_indices():
    data = {"scenes": [{"root": "a"}]}
    options.apply_overrides(data, ["scenes.0.root=/x", "scenes.2.source=hm3d", "render.width=320", "seed=7"])
    assert data == {"scenes": [{"root": "/x"}, {}, {"source": "hm3d"}], "render": {"width": 320}, "seed": 7}
    assert options.apply_overrides({}, ["a.0.b=1"]) == {"a": [{"b": 1}]}
    with pytest.raises(InputError, match="expected KEY=VALUE"):
        options.apply_overrides({}, ["novalue"])
    with pytest.raises(InputError, match="must be a list index"):
        options.apply_overrides({"a": []}, ["a.b=1"])


def test_text_fields_keep_the_text_as_typed():
    got = options.parse_assignments(["label=123", "inner.name=007", "inner.size=4", "spacing=1"], model=Opts)
    assert got == {"label": "123", "inner.name": "007", "inner.size": 4, "spacing": 1}
    assert options.parse_assignments(["label=null"], model=Opts) == {"label": None}


def test_errors_name_every_key_under_the_prefix():
    with pytest.raises(InputError) as e:
        options.validate(Opts, {"spacing": -1, "inner": {"size": 0}, "bogus": 1}, "c.yaml", prefix="viewpoints")
    msg = str(e.value)
    assert msg.startswith("c.yaml: ")
    for key in ("viewpoints.spacing", "viewpoints.inner.size", "viewpoints.bogus"):
        assert f"key '{key}'" in msg
    with pytest.raises(InputError) as e:
        options.validate(Opts, {"spacing": -1, "aim": "x"}, "f", limit=1)
    assert "and 1 more" in str(e.value) and "aim" not in str(e.value)


def _parser():
    p = argparse.ArgumentParser()
    actions = options.add_flags(p, Opts, flags={"per_floor": "--per-floor-points"})
    return p, actions


def test_flags_are_generated_with_types_defaults_and_help():
    p, actions = _parser()
    assert {a.dest for a in actions} == {"spacing", "per_floor", "aim", "topdown", "offsets", "reference_size", "label"}
    helps = {a.dest: a.help for a in actions}
    assert helps["spacing"] == "grid spacing (m) (default: 0.5)"
    assert helps["offsets"].endswith("(default: -60 0 60)") and helps["topdown"].endswith("(default: true)")
    assert "default" not in helps["per_floor"] and "default" not in helps["label"]
    args = p.parse_args(["--spacing", "2", "--per-floor-points", "4", "--aim", "nearest_framed", "--no-topdown",
                         "--offsets", "0", "90", "--reference-size", "320", "240"])
    opts = options.from_args(args, Opts)
    assert (opts.spacing, opts.per_floor, opts.aim, opts.topdown, opts.offsets, opts.reference_size) == (
        2.0, 4, "nearest_framed", False, [0.0, 90.0], (320, 240))
    assert options.given(p.parse_args([]), Opts) == {}
    assert options.from_args(p.parse_args([]), Opts, {"spacing": 3}) == Opts(spacing=3)
    with pytest.raises(SystemExit):
        p.parse_args(["--aim", "farthest"])


def test_flag_errors_name_the_flag_and_config_errors_the_key():
    p, _ = _parser()
    with pytest.raises(InputError, match="--per-floor-points: Input should be greater than or equal to 1"):
        options.from_args(p.parse_args(["--per-floor-points", "0"]), Opts, flags={"per_floor": "--per-floor-points"})
    with pytest.raises(InputError, match="key 'inner.size'"):
        options.from_args(p.parse_args([]), Opts, {"inner": {"size": 0}})


def test_show_and_defaults():
    assert options.show(4 / 3) == repr(4 / 3) and options.show(0.3) == "0.3" and options.show(False) == "false"
    assert options.default_of(Opts, "offsets") == [-60.0, 0.0, 60.0] and options.default_of(Opts, "label") is None


def test_text_fields_inside_list_items():
    class Root(BaseModel):
        items: list[Inner] = []

    assert options.parse_assignments(["items.0.name=12", "items.0.size=2"], model=Root) == {
        "items.0.name": "12", "items.0.size": 2}


def test_given_reads_only_the_generated_flags():
    p = argparse.ArgumentParser()
    options.add_flags(p, Opts, ["spacing"])
    p.add_argument("--aim", default="hand-written")  # same name as a field, not generated from the model
    assert options.given(p.parse_args(["--spacing", "1"]), Opts) == {"spacing": 1.0}
    assert options.given(argparse.Namespace(spacing=3.0), Opts) == {}
