"""BUILD/report.json and a readable BUILD/report.html (top-down maps and sample pairs as pictures)."""
from __future__ import annotations

import html
import json
import platform
import time
from pathlib import Path

from ltrrie import __version__
from ltrrie.core import layout
from ltrrie.core.io import atomic_write_text, write_json


def _totals(results: list[dict]) -> dict:
    keys = ("floors", "viewpoints", "views", "detections", "candidates", "pairs")
    tot = {k: 0 for k in keys}
    dropped: dict = {}
    for r in results:
        c = r.get("counts") or {}
        for k in keys:
            tot[k] += int(c.get(k, 0) or 0)
        for reason, n in (c.get("dropped") or {}).items():
            dropped[reason] = dropped.get(reason, 0) + n
    tot["dropped"] = dict(sorted(dropped.items()))
    return tot


def write_report(build: Path, cfg, rr, *, executor: str, workers: int, threads: int) -> dict:
    envs = rr.results
    failed = rr.failed
    views = sum(int((r.get("counts") or {}).get("views", 0)) for r in envs if not r.get("skipped"))
    report = {
        "ltrrie_version": __version__,
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "host": platform.node(),
        "executor": executor, "workers": workers, "threads_per_worker": threads,
        "seed": cfg.seed,
        "seconds": round(rr.seconds, 3),
        "environments": {"total": len(envs), "ok": sum(r.get("status") == "ok" for r in envs),
                         "failed": len(failed), "skipped_up_to_date": sum(bool(r.get("skipped")) for r in envs)},
        "views_rendered_this_run": views,
        "totals": _totals([r for r in envs if r.get("status") == "ok"]),
        "per_environment": envs,
        "problems": rr.problems,
    }
    write_json(build / "report.json", report)
    atomic_write_text(build / "report.html", render_html(build, report))
    return report


def _img(src: str, alt: str, width: int = 320) -> str:
    return f'<img src="{html.escape(src)}" alt="{html.escape(alt)}" width="{width}" loading="lazy">'


def _shares(counts: dict | None, names: dict) -> str:
    """"geometry 20" / "labels 12, geometry 3" from a count dict (names: key -> shown name)."""
    return ", ".join(f"{names.get(k, k)} {n}" for k, n in sorted((counts or {}).items(), key=lambda kv: -kv[1]))


def render_html(build: Path, report: dict) -> str:
    rows = []
    for r in report["per_environment"]:
        c = r.get("counts") or {}
        status = r.get("status")
        if r.get("skipped"):
            status = "ok (up to date)"
        err = html.escape(r.get("error", "")) if r.get("status") == "error" else ""
        drops = ", ".join(f"{k}: {v}" for k, v in (c.get("dropped") or {}).items())
        aim = _shares(c.get("aim"), {"labels": "labels", "geometry": "geometry"})
        if c.get("segments"):
            aim += f" ({c['segments']} segments)"
        detector = ", ".join(sorted(c.get("detector") or {}))
        instances = _shares(c.get("instances"), {"scene": "scene labels", "associated": "associated in 3D",
                                                  "none": "none"})
        if c.get("associated_instances"):
            instances += f" ({c['associated_instances']} instances)"
        rows.append(
            f"<tr class='{html.escape(r.get('status', ''))}'><td>{html.escape(r['env_id'])}</td><td>{html.escape(str(status))}</td>"
            f"<td>{c.get('floors', '')}</td><td>{c.get('viewpoints', '')}</td><td>{c.get('views', '')}</td>"
            f"<td>{html.escape(aim)}</td><td>{c.get('detections', '')}</td><td>{html.escape(detector)}</td>"
            f"<td>{html.escape(instances)}</td><td>{html.escape(drops)}</td><td>{c.get('pairs', '')}</td>"
            f"<td>{r.get('seconds', '')}</td><td>{r.get('peak_rss_mb', '')}</td><td>{html.escape(r.get('stage', '') if err else '')} {err}</td></tr>")
    pictures = []
    for r in report["per_environment"]:
        if r.get("status") != "ok":
            continue
        env = layout.env_dir(build, r["env_id"])
        maps = sorted(env.glob("topdown_floor*.png"))
        pair_html = ""
        pairs_path = env / layout.PAIRS
        if pairs_path.exists():
            for line in pairs_path.read_text().splitlines()[:2]:
                p = json.loads(line)
                pair_html += ("<div class='pair'>" + _img(p["target"]["image"], "target") + _img(p["receptacle"]["image"], "receptacle")
                              + f"<br>{html.escape(p['target']['class'])} &rarr; {html.escape(p['receptacle']['class'])}</div>")
        previews = sorted((build / "preview" / r["env_id"]).glob("pairs*.png"))[:1]
        if previews:  # the preview sheet already shows the pairs with their red and green boxes
            pair_html = ""
        pictures.append(
            f"<section><h3>{html.escape(r['env_id'])}</h3>"
            + "".join(_img(str(m.relative_to(build)), m.name, 360) for m in maps)
            + "".join(_img(str(m.relative_to(build)), m.name, 640) for m in previews)
            + pair_html + "</section>")
    t = report["totals"]
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>ltrrie build report</title>
<style>body{{font-family:sans-serif;margin:2em}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:3px 6px}}
tr.error{{background:#fdd}}.pair{{display:inline-block;margin:4px}}section{{margin-bottom:2em}}</style></head><body>
<h1>ltrrie build report</h1>
<p>{report['environments']['ok']} of {report['environments']['total']} environments ok, {report['environments']['failed']} failed,
{report['environments']['skipped_up_to_date']} up to date; {report['seconds']} s with {report['workers']} {report['executor']} workers.
Totals: {t['views']} views, {t['detections']} detections, {t['candidates']} kept, {t['pairs']} pairs; drops {html.escape(json.dumps(t['dropped']))}.</p>
<table><tr><th>environment</th><th>status</th><th>floors</th><th>viewpoints</th><th>views</th><th>aim</th><th>detections</th>
<th>detector</th><th>instances of the kept boxes</th><th>dropped</th>
<th>pairs</th><th>seconds</th><th>peak MB</th><th>error</th></tr>{''.join(rows)}</table>
{''.join(f"<p class='error'>{html.escape(json.dumps(p))}</p>" for p in report['problems'])}
<p>All views with kept and dropped boxes: <a href="preview/index.html">preview/index.html</a></p>
<h2>Top-down maps and sample pairs</h2>{''.join(pictures)}</body></html>
"""
