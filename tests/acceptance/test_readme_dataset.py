"""The README's dataset path, as a user types it: the blocks marked ``<!-- acceptance: paper STEP -->`` (Annotation
site; Split, export, statistics, evaluation) run as written, in order, in one folder, on a small demo build:
build -> annotate init + invite -> annotate serve (a real server process) -> annotate pairs + sosci-kit ->
annotate import --format sosci -> annotate export -> split --targets paper, --targets scaled -> export --formats all
+ stats -> eval (the random baseline saved, then --protocol query and --protocol lab on it, and the baseline under
the lab protocol).

Between two blocks the test does what a shell cannot, standing in for the crowd and the study owner:

- one worker enters by the first invite URL `annotate invite` printed and submits one task through the real form in
  Debian's chromium (Playwright, executable_path /usr/bin/chromium);
- to get annotations fast for the rest of the path, one worker submits a session's tasks (10) through the site's
  JSON API, and two SoSci respondents (30 items each, one more interview unfinished) come back in a data download
  written here as SoSci writes it (UTF-16, tab-separated, CRLF) from the kit's pool;
- the admin accepts each annotator's work through the admin JSON API (what /admin's per-annotator review does).

Each step's exit status is asserted (readme_blocks.run_block) and its output read back by its consumer: the export's
Parquet shards with ``datasets.load_dataset``, the tar shards with ``webdataset``, croissant.json with
``mlcroissant``, the lab tree as RelaX-Former's loaders read it (the checks of test_export_lab.py), ``stats`` and
both ``eval`` protocols against a recomputation from the files. The README's port 8000 is replaced by a free one.
"""
from __future__ import annotations

import collections
import glob
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path

import httpx
import pytest

import readme_blocks as rb
from ltrrie.core.io import read_jsonl as _read_jsonl

TESTS = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(TESTS))  # the lab checks of test_export_lab.py, run here on the README path's dataset
from test_export_lab import _expected_lab_scores  # noqa: E402
from test_export_lab import test_database_records_and_ids_survive_their_parsing as check_lab_database  # noqa: E402
from test_export_lab import test_path_rules_of_their_code_hold as check_lab_paths  # noqa: E402

PATH = "paper"
STUDY = "demo"
CHROMIUM = "/usr/bin/chromium"
BROWSER_TEXT = "Please carry the object in the red box over to the furniture in the green box on the right"
SPLITS = ("train", "val", "test")


@dataclass
class Walk:
    """What the path left: its folder, each step's command outputs, and what the stand-in crowd wrote."""
    cwd: Path
    ran: dict = field(default_factory=dict)  # step -> [rb.Ran]
    browser: dict = field(default_factory=dict)  # the form's annotation as the admin API shows it
    api_texts: list = field(default_factory=list)
    api_reselected: list = field(default_factory=list)
    sosci: dict = field(default_factory=dict)  # RD01_01 serial -> {pair_id: text}
    split_paper: dict = field(default_factory=dict)  # split.json after --targets paper
    served: tuple = ()  # the server's exit status, its output, its URL

    def out(self, step: str, i: int = 0) -> str:
        return self.ran[step][i].stdout


def _on_port(block: rb.Block, port: int) -> rb.Block:
    """The block with the README's port (in `--port 8000` and `127.0.0.1:8000`) replaced by ``port``."""
    swap = re.compile(r"(?<=--port )8000\b|(?<=127\.0\.0\.1:)8000\b")
    return replace(block, commands=[replace(c, text=swap.sub(str(port), c.text)) for c in block.commands])


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_up(proc: subprocess.Popen, url: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"`annotate serve` exited {proc.returncode}: {proc.stdout.read()[-3000:]}")
        try:
            if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            time.sleep(0.1)
    raise AssertionError(f"`annotate serve` did not answer on {url} within {timeout} s")


def _browser_submit(invite_url: str) -> None:
    """One worker: the invite URL, the instructions page, one task written and submitted through the form."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(invite_url)
            page.locator("button.primary").click()
            page.wait_for_url(re.compile(r".*/task/[0-9a-f]{32}$"))
            first = page.url
            assert page.locator("figure[data-side=target] rect.chosen").count() == 1
            page.locator("#instruction").fill(BROWSER_TEXT)
            page.locator("#submit").click()
            page.wait_for_url(lambda u: u != first and "/task/" in u)  # stored: the next task is shown
            assert not errors, errors
        finally:
            browser.close()


def _api_worker(base: str) -> tuple[list[str], list[str]]:
    """One worker over the JSON API: a session, then claim and submit until its quota is done. Returns its texts
    and the one whose target box it re-selected (none where no task had another box)."""
    texts, reselected = [], []
    with httpx.Client(base_url=base, timeout=10) as c:
        r = c.post("/api/v1/sessions", json={"study": STUDY, "platform": "api", "worker_id": "api-worker-1"})
        assert r.status_code == 201, r.text
        c.headers["Authorization"] = "Bearer " + r.json()["token"]
        while True:
            claim = c.post("/api/v1/tasks/claim").json()
            if claim["task"] is None:
                assert claim["done"] and claim["reason"] == "quota" and claim["completion_code"], claim
                return texts, reselected
            task = claim["task"]
            text = (f"Pick up the {task['target']['class']} and put it on the {task['receptacle']['class']}, "
                    f"task number {len(texts) + 1} of this worker")
            body = {"submission_key": f"api-{task['task_id']}", "instruction": text}
            if not reselected and task["target"]["candidates"]:
                body["target_candidate"] = task["target"]["candidates"][-1]["index"]  # another box re-selected
                reselected.append(text)
            r = c.post(f"/api/v1/tasks/{task['task_id']}/submit", json=body)
            assert r.status_code == 201, r.text
            texts.append(text)


def _sosci_download(path: Path, pool: list[str], seq_pair: dict, pairs: dict) -> dict:
    """A SoSci data download of two finished respondents (30 items each, the kit's pool) and one unfinished, as
    SoSci writes it: UTF-16 with a byte-order mark, tab-separated, CRLF; item nn on page nn + 1 (TIMEnnn)."""
    items = min(30, len(pool))
    header = (["CASE", "SERIAL", "REF", "QUESTNNR", "MODE", "STARTED"] + [f"BX{i:02d}_01" for i in range(1, items + 1)]
              + [f"IV01_{i:02d}" for i in range(1, items + 1)] + ["RD01_01"]
              + [f"TIME{i:03d}" for i in range(1, items + 3)] + ["TIME_SUM", "FINISHED"])
    rows, texts = [], {}
    for case, (serial, finished) in enumerate([("101", "1"), ("102", "1"), ("103", "0")], start=1):
        start = (case - 1) * (len(pool) - items) // 2
        shown = [pool[(start + k) % len(pool)] for k in range(items)]
        row = {"CASE": str(case), "QUESTNNR": "base", "MODE": "interview", "STARTED": "2024-05-01 10:00:00",
               "RD01_01": serial, "TIME_SUM": str(20 * items + 40), "FINISHED": finished,
               **{f"TIME{i:03d}": "20" for i in range(1, items + 3)}}
        mine = {}
        for nn, name in enumerate(shown, start=1):
            p = pairs[seq_pair[int(name.split(".")[0])]]
            text = (f"Respondent {serial} says: bring the {p['target']['class']} over to the "
                    f"{p['receptacle']['class']} (item {nn})")
            row[f"BX{nn:02d}_01"], row[f"IV01_{nn:02d}"] = text, name
            mine[p["pair_id"]] = text
        rows.append(row)
        if finished == "1":
            texts[serial] = mine
    lines = ["\t".join(header)] + ["\t".join(r.get(h, "") for h in header) for r in rows]
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode("utf-16"))
    return texts


def _accept_all(base: str, password: str) -> int:
    with httpx.Client(base_url=base, timeout=10, headers={"Authorization": "Bearer " + password}) as c:
        people = c.get(f"/api/v1/admin/studies/{STUDY}/annotators").json()
        for a in people:
            r = c.post(f"/api/v1/admin/studies/{STUDY}/annotators/{a['annotator']}/review",
                       json={"status": "accepted"})
            assert r.status_code == 200, r.text
        return sum(a["annotations"] for a in people)


@pytest.fixture(scope="module")
def walk(tmp_path_factory) -> Walk:
    if not Path(CHROMIUM).exists():
        msg = f"no chromium at {CHROMIUM} (the Makefile installs Debian's chromium)"
        pytest.fail("CI=true but " + msg) if os.environ.get("CI", "").lower() == "true" else pytest.skip(msg)
    w = Walk(tmp_path_factory.mktemp("readme-paper"))
    (w.cwd / "pipelines").symlink_to(rb.ROOT / "pipelines")  # the README's commands run in the repository
    blocks = rb.path_blocks(PATH)
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    assert list(blocks) == ["build", "init", "serve", "sosci", "sosci-import", "export", "split-paper",
                            "split-scaled", "dataset", "eval"]

    def run(step):
        w.ran[step] = rb.run_block(_on_port(blocks[step], port), w.cwd)

    run("build")
    run("init")
    (serve,) = _on_port(blocks["serve"], port).commands
    server = rb.start_command(serve, w.cwd)
    try:
        _wait_up(server, base)
        invites = (w.cwd / "invites.txt").read_text().split()
        assert len(invites) == 3 and all(u.startswith(base + "/i/") for u in invites)
        _browser_submit(invites[0])
        w.api_texts, w.api_reselected = _api_worker(base)
        run("sosci")
        seq_pair = {int(line.split("\t")[0]): line.split("\t")[2] for line in w.out("sosci").splitlines()}
        pairs = {p["pair_id"]: p for p in _read_jsonl(w.cwd / "demo-build/pairs.jsonl")}
        pool = (w.cwd / "sosci-kit/pool.txt").read_text().split()
        w.sosci = _sosci_download(w.cwd / "sosci-data.txt", pool, seq_pair, pairs)
        run("sosci-import")
        password = re.search(r"--admin-password (\S+)", blocks["init"].commands[0].text).group(1)
        with httpx.Client(base_url=base, headers={"Authorization": "Bearer " + password}) as c:
            mine = [a for a in c.get(f"/api/v1/admin/studies/{STUDY}/annotations", params={"limit": 1000}).json()
                    if a["instruction"] == BROWSER_TEXT]
        assert len(mine) == 1, mine
        w.browser = mine[0]
        w.browser["accepted_total"] = _accept_all(base, password)
    finally:
        server.terminate()  # what Ctrl+C or a service manager's stop does
        try:
            out, _ = server.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            server.kill()
            out, _ = server.communicate(timeout=5)
        w.served = (server.returncode, out, base)
    run("export")
    run("split-paper")
    w.split_paper = json.loads((w.cwd / "demo-build/split.json").read_text())
    run("split-scaled")
    run("dataset")
    run("eval")
    return w


def _records(w: Walk) -> dict:
    return {s: _read_jsonl(w.cwd / "demo-dataset" / f"{s}.jsonl") for s in SPLITS}


# -- the annotation site ------------------------------------------------------------------------------------------
def test_site_steps_store_every_submit_and_export_them(walk):
    w = walk
    init = json.loads(w.out("init"))
    pairs = _read_jsonl(w.cwd / "demo-build/pairs.jsonl")
    assert init["study"] == STUDY and init["pairs_added"] == len(pairs) and init["tasks_added"] == 2 * len(pairs)
    ann = _read_jsonl(w.cwd / "annotations.jsonl")
    assert len(ann) == w.browser["accepted_total"] == 1 + 10 + sum(len(t) for t in w.sosci.values())
    assert all(a["status"] == "accepted" for a in ann)
    by_text = {a["instruction"]: a for a in ann}
    assert len(by_text) == len(ann)
    pair_of = {p["pair_id"]: p for p in pairs}
    b = by_text[BROWSER_TEXT]  # the form's submit, with the boxes the pair showed
    assert b["annotation_id"] == w.browser["annotation_id"] and not b["reselected"]
    assert b["target_bbox"] == pair_of[b["pair_id"]]["target"]["bbox"]
    assert b["respondent_serial"] is None and b["seconds"] is not None
    api = [by_text[t] for t in w.api_texts]
    assert len(api) == 10 and len({a["annotator"] for a in api}) == 1
    assert [a["instruction"] for a in api if a["reselected"]] == w.api_reselected
    for serial, texts in w.sosci.items():  # the two finished interviews, under their serials; not the third
        got = {a["pair_id"]: a["instruction"] for a in ann if a["respondent_serial"] == serial}
        assert got == texts
    assert {a["respondent_serial"] for a in ann} == {None, *w.sosci}
    imported = json.loads(w.out("sosci-import"))
    assert imported["added"] == sum(len(t) for t in w.sosci.values()) and imported["unfinished"] == 1
    assert "CASE 3" in w.ran["sosci-import"][0].stderr
    rc, out, base = w.served
    # stopped by SIGTERM after a graceful shutdown (uvicorn re-raises the signal it caught), not by our SIGKILL
    assert rc in (0, -signal.SIGTERM) and f"serving on {base}/" in out, (rc, out[-2000:])
    assert "Traceback" not in out


def test_sosci_kit_has_a_picture_per_pair(walk):
    from PIL import Image

    kit = walk.cwd / "sosci-kit"
    numbered = walk.out("sosci").splitlines()
    pool = (kit / "pool.txt").read_text().split()
    assert pool == [f"{i:05d}.jpg" for i in range(1, len(numbered) + 1)]
    assert [line.split("\t")[1] for line in numbered] == [f"BX{i:02d}_01" for i in range(1, len(numbered) + 1)]
    with Image.open(kit / "images" / pool[0]) as im:
        assert im.format == "JPEG" and im.width > im.height  # the two images side by side
    assert "RD01_01" in (kit / "questionnaire.md").read_text()


# -- split ----------------------------------------------------------------------------------------------------------
def test_paper_targets_on_a_build_smaller_than_the_papers_take_its_shares_and_say_so(walk):
    """The demo build is far smaller than the paper's split: `--targets paper` keeps the paper's shares (the scaled
    targets) instead of a "closest" split with an empty train or val, and the report says so."""
    doc = walk.split_paper
    fb = doc["report"]["fallback"]
    assert fb["requested"] == "paper" and fb["used"] == "scaled" and fb["paper_samples"] == 6581
    assert fb["environments"] == len(doc["lab_environments"]) < fb["paper_environments"] == 774
    printed = walk.out("split-paper")
    assert printed.splitlines()[0].startswith("--targets paper: the build has")
    for s in SPLITS:  # no empty split, as the closest miss of the paper's totals would give
        assert doc["splits"][s]["environments"], s
    envs = [e for s in SPLITS for e in doc["splits"][s]["environments"]]
    assert len(envs) == len(set(envs))  # never one environment in two splits
    assert doc["targets"]["val"]["environments"] == doc["targets"]["test"]["environments"] == 1  # scaled


def test_scaled_targets_hold_and_samples_follow_the_split(walk):
    doc = json.loads((walk.cwd / "demo-build/split.json").read_text())
    assert doc["exact"] is True and "all targets hit exactly" in walk.out("split-scaled")
    assert len(doc["splits"]["val"]["environments"]) == len(doc["splits"]["test"]["environments"]) == 1
    split_of = {e: s for s in SPLITS for e in doc["splits"][s]["environments"]}
    samples = _read_jsonl(walk.cwd / "demo-build/samples.jsonl")
    assert len(samples) == len(_read_jsonl(walk.cwd / "annotations.jsonl"))
    assert all(s["split"] == split_of[s["env_id"]] for s in samples)
    recs = _records(walk)
    assert sum(len(r) for r in recs.values()) == len(samples)
    assert {r["env_id"] for r in recs["test"]} == set(doc["splits"]["test"]["environments"])


# -- export, read by each format's consumer -------------------------------------------------------------------------
def test_hf_parquet_loads_with_datasets(walk, monkeypatch, tmp_path):
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf-home"))
    import datasets

    ds = datasets.load_dataset(str(walk.cwd / "demo-dataset"), cache_dir=str(tmp_path / "cache"))
    recs = _records(walk)
    assert set(ds) == set(SPLITS)
    for split, rs in recs.items():
        assert ds[split].num_rows == len(rs)
        assert sorted(ds[split]["instruction"]) == sorted(r["instruction"] for r in rs)
    where = next(s for s, rs in recs.items() if any(r["instruction"] == BROWSER_TEXT for r in rs))
    row = next(r for r in ds[where] if r["instruction"] == BROWSER_TEXT)
    want = next(r for r in recs[where] if r["instruction"] == BROWSER_TEXT)
    assert row["target"]["relevant_image_ids"] == want["target"]["relevant_image_ids"]
    assert row["gallery_id"] == want["gallery_id"] and row["target_image"].size == (320, 240)


def test_webdataset_shards_read_with_webdataset(walk):
    import webdataset as wds

    for split, rs in _records(walk).items():
        shards = sorted(glob.glob(str(walk.cwd / "demo-dataset" / "webdataset" / f"{split}-*.tar")))
        got = list(wds.WebDataset(shards, shardshuffle=False).decode("pil"))
        by_id = {r["instruction_id"]: r for r in rs}
        assert sorted(s["json"]["instruction_id"] for s in got) == sorted(by_id)
        for s in got[:3]:
            assert s["json"] == by_id[s["json"]["instruction_id"]]
            assert s["jpg"].size == s["receptacle.jpg"].size == (320, 240)


def test_croissant_reads_with_mlcroissant(walk):
    import mlcroissant as mlc

    out = walk.cwd / "demo-dataset"
    meta = json.loads((out / "croissant.json").read_text())
    for d in meta["distribution"]:
        if d["@type"] == "cr:FileObject":
            assert d["sha256"] == hashlib.sha256((out / d["contentUrl"]).read_bytes()).hexdigest()
    ds = mlc.Dataset(jsonld=str(out / "croissant.json"))
    for split, rs in _records(walk).items():
        rows = list(ds.records(record_set=split))
        assert sorted(r[f"{split}/instruction_id"].decode() for r in rows) == sorted(r["instruction_id"] for r in rs)


def test_lab_tree_reads_as_their_loaders_read_it(walk):
    ds = walk.cwd / "demo-dataset"
    check_lab_database(ds)
    check_lab_paths(ds)
    lab = ds / "lab" / "data"
    serials = {i["instruction_id"].rsplit("_", 1)[1]
               for part in ("hm3d/hm3d_dataset/hm3d_database.json", "ltrpo_dataset/ltrpo_database.json")
               for i in json.loads((lab / part).read_text())}
    assert set(walk.sosci) <= serials  # a SoSci text's id ends with its respondent's RD01_01


# -- stats and eval ------------------------------------------------------------------------------------------------
def test_stats_count_as_the_lab_counts(walk):
    from PIL import Image

    texts = [r["instruction"] for rs in _records(walk).values() for r in rs]
    words = [t.replace(".", "").replace("?", "").split() for t in texts]
    printed = {line.split()[0]: line.split()[1:] for line in walk.out("dataset", 1).splitlines()[:8] if line.strip()}
    assert printed["instructions"] == [str(len(texts)), "6581"]
    assert printed["words"][0] == str(sum(map(len, words)))
    assert printed["vocabulary"][0] == str(len({x for ws in words for x in ws}))
    assert re.search(r"^\s+1 gallery of \d+-\d+ images", walk.out("dataset", 1), re.M)  # val, test: one each
    png = re.search(r"histogram of instruction lengths: (\S+)", walk.out("dataset", 1)).group(1)
    assert png == "demo-dataset/stats/instruction_lengths.png"
    with Image.open(walk.cwd / png) as im:
        assert im.format == "PNG"


def _queries(walk):
    """(instruction_id, mode) -> relevant image ids of the test split, and the gallery of each."""
    out = {}
    for r in _records(walk)["test"]:
        for mode in ("target", "receptacle"):
            out[(r["instruction_id"], mode)] = (set(r[mode]["relevant_image_ids"]), r["gallery_id"])
    return out


def test_query_protocol_recomputed_from_the_rankings(walk):
    preds = {(p["instruction_id"], p["mode"]): p["ranking"] for p in _read_jsonl(walk.cwd / "random.jsonl")}
    queries = _queries(walk)
    assert set(preds) == set(queries)
    gallery = json.loads((walk.cwd / "demo-dataset/galleries/test.json").read_text())["images"]
    sums = collections.defaultdict(lambda: collections.defaultdict(Fraction))
    for key, (rel, gid) in queries.items():
        ranking = preds[key]
        assert sorted(ranking) == sorted(i for i, g in gallery.items() if g["gallery_id"] == gid)  # whole gallery
        first = next(k for k, i in enumerate(ranking, 1) if i in rel)
        m = sums[key[1]]
        m["mrr"] += Fraction(1, first)
        m["mrr@10"] += Fraction(1, first) if first <= 10 else 0
        for k in (5, 10, 20):
            m[f"recall@{k}"] += Fraction(len(rel & set(ranking[:k])), len(rel))
    n = len(queries) // 2
    got = json.loads(walk.out("eval", 1))
    saved = walk.out("eval", 0)  # the baseline's own table: the same numbers, in percent
    for mode in ("target", "receptacle"):
        for metric, total in sums[mode].items():
            assert got[mode][metric] == pytest.approx(float(total / n), abs=1e-12), (mode, metric)
        assert f"{100 * got[mode]['mrr']:.1f}%" in saved
    for metric in got["mean"]:
        assert got["mean"][metric] == pytest.approx((got["target"][metric] + got["receptacle"][metric]) / 2)


def test_lab_protocol_recomputed_from_the_lab_files(walk):
    ds = walk.cwd / "demo-dataset"
    ids = json.loads((ds / "lab/ids.json").read_text())
    lab_image = {v: k for k, v in ids["images"].items()}
    lab_instruction = {v: k for k, v in ids["instructions"].items()}
    scores = {}  # the saved rankings as their scores: no ties
    for p in _read_jsonl(walk.cwd / "random.jsonl"):
        mode = "<target>" if p["mode"] == "target" else "<destination>"
        scores[(lab_instruction[p["instruction_id"]], mode)] = {
            lab_image[i]: float(len(p["ranking"]) - k) for k, i in enumerate(p["ranking"])}
    got = json.loads(walk.out("eval", 2))
    assert got["protocol"] == "lab" and got["split"] == "test"
    envs = json.loads((ds / "lab/environments.json").read_text())
    for src, part in (("hm3d", "hm3d"), ("mp3d", "ltrpo")):
        if not envs[part]["test"]:  # no gallery of this source in test (a demo build's scaled split)
            assert all(v is None for v in got[src].values()), got
            continue
        exact, _ = _expected_lab_scores(ds / "lab", part, "test", scores)
        assert got[src] == {m: float(v) for m, v in exact.items()}, src
    assert any(envs[p]["test"] for p in ("hm3d", "ltrpo"))
    assert json.loads(walk.out("eval", 3)) == got  # --baseline random --protocol lab: the same rankings
