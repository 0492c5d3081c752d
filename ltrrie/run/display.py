"""Live progress of a build (environments done / failed / remaining, views per second, ETA), a final summary
table, and an optional JSON-lines event log for batch systems."""
from __future__ import annotations

import json
import sys
import time

from rich.console import Console
from rich.live import Live
from rich.table import Table


class BuildDisplay:
    def __init__(self, quiet: bool = False, log_json: str | None = None):
        self.quiet = quiet
        self.console = Console(stderr=True)
        self.live = None
        self.log = open(log_json, "a", encoding="utf-8") if log_json else None
        self.t0 = time.time()
        self.total = self.done_n = self.failed_n = self.skipped_n = self.views = 0
        self.running: set = set()

    def _event(self, kind: str, **fields):
        if self.log:
            self.log.write(json.dumps({"t": round(time.time(), 3), "event": kind, **fields}) + "\n")
            self.log.flush()

    def begin(self, total, skipped, workers, threads, executor):
        self.total, self.t0 = total, time.time()
        self._event("begin", environments=total, up_to_date=skipped, workers=workers, threads=threads, executor=executor)
        if not self.quiet:
            self.live = Live(self._render(), console=self.console, refresh_per_second=4, transient=False)
            self.live.start()

    def started(self, task):
        self.running.add(task["env_id"])
        self._event("start", env_id=task["env_id"], first_stage=task["first_stage"])
        self._update()

    def retried(self, task, info):
        """A task's worker was lost; it runs again after ``info['delay_s']`` (the executor's Retry)."""
        self.running.discard(task["env_id"])
        self._event("retry", env_id=task["env_id"], **info)
        if not self.quiet:
            self.console.print(f"{task['env_id']}: worker lost ({info['lost']}); it runs again in "
                               f"{info['delay_s']:g} s (run {info['attempt']} of {info['attempts']})")
        self._update()

    def done(self, result):
        self.running.discard(result["env_id"])
        if result.get("skipped"):
            self.skipped_n += 1
        elif result.get("status") == "ok" and result.get("worked", True):
            self.done_n += 1
            self.views += int((result.get("counts") or {}).get("views", 0))
        else:
            self.failed_n += 1
        self._event("done", **{k: v for k, v in result.items() if k != "traceback"})
        self._update()

    def _render(self):
        elapsed = max(1e-6, time.time() - self.t0)
        finished = self.done_n + self.failed_n
        remaining = self.total - finished - self.skipped_n
        eta = (elapsed / finished * remaining) if finished else float("nan")
        t = Table.grid(padding=(0, 2))
        t.add_row("environments", f"{self.done_n} done", f"{self.failed_n} failed", f"{self.skipped_n} up to date",
                  f"{remaining} remaining")
        t.add_row("views", f"{self.views}", f"{self.views / elapsed:.1f} views/s", f"ETA {eta:.0f} s" if finished else "ETA ?",
                  f"running: {', '.join(sorted(self.running))[:60]}")
        return t

    def _update(self):
        if self.live is not None:
            self.live.update(self._render())

    def stop(self) -> None:
        """Stop the live display, its last state left on screen. Where stderr is not a terminal (a log file, a
        pipe) rich ends that state without a newline, and the next line written would join it: end it here."""
        if self.live is None or not self.live.is_started:
            return
        self.live.stop()
        if not self.console.is_terminal:
            self.console.line()

    def finish(self, rr):
        # what failed outside the environments (a source that could not be read, the merge, the report) counts too,
        # as in the build's closing line
        outside = sum(1 for p in getattr(rr, "problems", ()) if p.get("status") == "error")
        self.failed_n += outside
        self.total += outside
        if self.live is not None and self.live.is_started:
            self.live.update(self._render())
        self.stop()
        self._event("end", seconds=round(rr.seconds, 3), failed=len(rr.failed))
        if self.log:
            self.log.close()


def summary_table(rr) -> Table:
    t = Table(title="ltrrie build")
    for col in ("environment", "status", "floors", "viewpoints", "views", "detections", "dropped", "pairs", "s", "peak MB"):
        t.add_column(col)
    for r in rr.results:
        c = r.get("counts") or {}
        status = "up to date" if r.get("skipped") else r.get("status")
        if r.get("status") == "error":
            error = r.get("error", "") if r.get("disk_full") else r.get("error", "")[:80]  # the folder, whole
            status = f"[red]error in {r.get('stage')}[/red]: {error}"
        t.add_row(r["env_id"], status, *(str(c.get(k, "")) for k in ("floors", "viewpoints", "views", "detections")),
                  str(sum((c.get("dropped") or {}).values())) if c else "", str(c.get("pairs", "")),
                  str(r.get("seconds", "")), str(r.get("peak_rss_mb", "")))
    for p in rr.problems:
        t.add_row(label(p), f"[red]{p.get('error')}[/red]", *[""] * 8)
    return t


def label(result: dict) -> str:
    """An environment's id, or for a problem of the config itself (a scene root not found) its entry."""
    return result.get("env_id") or f"config {result.get('entry') or result.get('stage') or '?'}"


def print_summary(rr, stream=None) -> None:
    Console(file=stream or sys.stdout, width=160).print(summary_table(rr))
