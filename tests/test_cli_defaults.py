"""Each default once: every default `ltrrie <command> --help` shows is the options model's default. The flags of the
stage, ingest and dataset commands are generated from their options models (ltrrie.core.options.add_flags), so a
flag whose default or help text were written by hand is a failure here (a default in two places drifts)."""
import argparse
import re

import pytest

from ltrrie.cli import build_parser
from ltrrie.core import options

# Commands whose flags are not options of a pipeline step, with the reason.
EXEMPT = {
    "bench": "benchmark parameters (what to measure and how often), not options of a stage",
    "annotate": "server and study-admin parameters; the study settings are annotation_site.studies.DEFAULTS, "
                "checked against the flags' help below",
}
SKIP_ACTIONS = (argparse._HelpAction, argparse._SubParsersAction, argparse._VersionAction)


def leaf_commands(parser, path=()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
    for a in subs:
        for name, sp in a.choices.items():
            yield from leaf_commands(sp, path + (name,))


COMMANDS = [(" ".join(path), p) for path, p in leaf_commands(build_parser()) if path and path[0] not in EXEMPT]
SHOWN = re.compile(r"(?:^|\()default: (.*?)\)?$")


def _typed(action, text: str):
    """The value the shown default text gives when typed after the flag."""
    if isinstance(action, argparse.BooleanOptionalAction):
        return {"true": True, "false": False}[text]
    convert = action.type or str
    if action.nargs not in (None, "?"):
        return [convert(t) for t in text.split()]
    return convert(text)


def test_the_commands_are_found():
    names = {name for name, _ in COMMANDS}
    assert {"scan", "viewpoints", "render", "detect", "filter", "pair", "preview", "build", "split", "export", "stats",
            "eval", "demo-scenes", "ingest mcap", "ingest photos", "ingest colmap"} <= names


@pytest.mark.parametrize("name,parser", COMMANDS, ids=[name for name, _ in COMMANDS])
def test_every_default_shown_is_the_options_model_default(name, parser):
    page = " ".join(parser.format_help().split())
    problems = []
    for action in parser._actions:
        if isinstance(action, SKIP_ACTIONS):
            continue
        flag = "/".join(action.option_strings) or action.dest
        text = (action.help or "").replace("%%", "%")
        model = getattr(action, options.MODEL_ATTR, None)
        if model is None:  # written by hand: it may neither have nor state a default
            if re.search(r"\bdefault\b", text, re.I):
                problems.append(f"{flag}: hand-written help states a default: {text!r}")
            if not (action.required or action.default in (None, False, [], argparse.SUPPRESS)):
                problems.append(f"{flag}: hand-written default {action.default!r} (generate it from the options model)")
            continue
        field = getattr(action, options.FIELD_ATTR)
        want = options.default_of(model, field)
        shown = SHOWN.search(text)
        if want is ... or want is None or (isinstance(want, (list, dict)) and not want):
            if shown:
                problems.append(f"{flag}: shows a default {shown.group(1)!r}, {model.__name__}.{field} has none")
            continue
        if not shown:
            problems.append(f"{flag}: does not show {model.__name__}.{field}'s default {want!r}")
            continue
        got = _typed(action, shown.group(1))
        if isinstance(want, tuple):
            want = list(want)
        if got != want:
            problems.append(f"{flag}: shows {shown.group(1)!r} (= {got!r}), {model.__name__}.{field} is {want!r}")
        if f"(default: {shown.group(1)})" not in page and f"default: {shown.group(1)}" not in page:
            problems.append(f"{flag}: --help does not print {shown.group(1)!r}")
        if action.default is not argparse.SUPPRESS:
            problems.append(f"{flag}: an unset flag must leave the default to the model")
    assert not problems, f"ltrrie {name}:\n  " + "\n  ".join(problems)


def test_a_changed_model_default_changes_the_help():
    """The help follows the model (nothing restates it): change a default, rebuild the parser, see it."""
    from ltrrie.stages.pairing import PairOptions

    field = PairOptions.model_fields["per_env"]
    old = field.default
    try:
        field.default = old + 7
        sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
        page = " ".join(sub.choices["pair"].format_help().split())
        assert f"(default: {old + 7})" in page and f"(default: {old})" not in page
    finally:
        field.default = old


def test_annotate_init_states_the_study_defaults():
    """The study's settings have one home, annotation_site.studies.DEFAULTS; the init flags' help agrees with it."""
    pytest.importorskip("sqlalchemy")
    from annotation_site.studies import DEFAULTS

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    annotate = sub.choices["annotate"]
    init = next(a for a in annotate._actions if isinstance(a, argparse._SubParsersAction)).choices["init"]
    helps = {s: a.help or "" for a in init._actions for s in a.option_strings}
    for flag, want in (("--per-pair", DEFAULTS["per_pair"]), ("--tasks-per-session", DEFAULTS["tasks_per_session"]),
                       ("--lease-minutes", DEFAULTS["lease_seconds"] / 60)):
        shown = re.search(r"default:? (\d+(?:\.\d+)?)", helps[flag])
        assert shown and float(shown.group(1)) == want, (flag, helps[flag], want)


def test_per_pair_from_set_is_the_study_k(tmp_path):
    pytest.importorskip("sqlalchemy")
    from annotation_site import studies
    from annotation_site.db import Database, migrate

    db = Database(str(tmp_path / "site.db"))
    migrate(db)
    assert studies.init_study(db, "a", settings={"per_pair": 5}).per_pair == 5
    assert studies.init_study(db, "b").per_pair == studies.DEFAULTS["per_pair"]
    with db.read() as s:
        assert "per_pair" not in (studies.get_study(s, "a").config or {})
