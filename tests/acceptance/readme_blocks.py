"""The README's runnable command blocks, as acceptance tests.

A README block that a user can paste is marked with an HTML comment on the line before its fence::

    <!-- acceptance: PATH STEP -->
    ```sh
    ltrrie demo-scenes demo --hm3d 1 --mp3d 0
    ltrrie scan demo --out b
    ```

PATH names a user's path through the README (``hm3d-labelled``, ``mp3d-panoramas``, ``paper``, ...): its blocks,
in README order, run one after the other in one working folder. STEP names the block, so a test can do what a shell
cannot between two blocks (submit in a browser, check a file with its consumer's library). Each command line (a
trailing ``\\`` continues it; ``#`` starts a comment) runs in bash with the virtual environment's ``bin`` first on
PATH and must exit 0, unless the line ends with ``# exit N``. A marked block that is not ```sh, or a path or step
twice, is an error: the README itself is checked by the tests that read it.

Unmarked blocks are synopses (``ltrrie CMD ARG [--flag X] ...``): :func:`synopses` lists their ``ltrrie`` lines so
a test can check every flag they name against ``ltrrie CMD --help``.
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
MARK = re.compile(r"^<!--\s*acceptance:\s*(?P<path>[\w.-]+)\s+(?P<step>[\w.-]+)\s*-->\s*$")
EXIT = re.compile(r"#\s*exit\s+(\d+)\s*$")


@dataclass
class Command:
    line: int  # README line of the command's first line
    text: str  # the command, continuations joined, comment removed
    expect: int = 0


@dataclass
class Block:
    path: str
    step: str
    line: int  # README line of the fence
    commands: list[Command] = field(default_factory=list)


def _fences(text: str):
    """(start line, info string, body lines, the line before the fence) of every fenced block, 1-based lines."""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = re.match(r"^```(\S*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        start, info, body = i, m.group(1), []
        i += 1
        while i < len(lines) and not lines[i].startswith("```"):
            body.append(lines[i])
            i += 1
        yield start + 1, info, body, lines[start - 1] if start else ""
        i += 1


def _commands(body: list[str], first_line: int) -> list[Command]:
    out, buf, start = [], [], None
    for k, raw in enumerate(body):
        if start is None:
            if not raw.strip() or raw.lstrip().startswith("#"):
                continue
            start = first_line + k
        buf.append(raw)
        if raw.rstrip().endswith("\\"):
            continue
        text = "\n".join(buf)
        m = EXIT.search(text)
        expect = int(m.group(1)) if m else 0
        out.append(Command(start, _strip_comment(text), expect))
        buf, start = [], None
    if buf:
        raise ValueError(f"README.md:{start}: a command ends in a line continuation")
    return out


def _strip_comment(text: str) -> str:
    """The command without a trailing `# ...` comment (a # inside quotes stays)."""
    lex = shlex.shlex(text, posix=True, punctuation_chars=False)
    lex.whitespace_split = True
    lex.commenters = "#"
    try:
        list(lex)
    except ValueError:
        return text.rstrip()
    # shlex has no offsets: cut at the first '#' that starts a word outside quotes
    quote, prev = None, " "
    for i, ch in enumerate(text):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and prev.isspace():
            return text[:i].rstrip()
        prev = ch
    return text.rstrip()


def blocks(readme: Path = README) -> list[Block]:
    """Every marked block of the README, in order."""
    out, seen = [], set()
    for line, info, body, before in _fences(readme.read_text(encoding="utf-8")):
        m = MARK.match(before.strip())
        if not m:
            continue
        key = (m["path"], m["step"])
        if info != "sh":
            raise ValueError(f"README.md:{line}: acceptance block {key} must be a ```sh block, not ```{info}")
        if key in seen:
            raise ValueError(f"README.md:{line}: acceptance block {key} is marked twice")
        seen.add(key)
        out.append(Block(m["path"], m["step"], line, _commands(body, line + 1)))
    return out


def path_blocks(path: str, readme: Path = README) -> dict[str, Block]:
    """step -> block of one path, in README order."""
    found = {b.step: b for b in blocks(readme) if b.path == path}
    if not found:
        raise ValueError(f"README.md has no acceptance blocks for path {path!r}")
    return found


def paths(readme: Path = README) -> list[str]:
    return sorted({b.path for b in blocks(readme)})


def shell_env(extra: dict | None = None) -> dict:
    """The environment a README command runs in: this interpreter's bin folder (the venv's `ltrrie`) first."""
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.update(extra or {})
    return env


@dataclass
class Ran:
    command: Command
    rc: int
    stdout: str
    stderr: str


def run_block(block: Block, cwd: Path, env: dict | None = None, timeout: float = 600) -> list[Ran]:
    """Run a block's commands in ``cwd``; each must exit as the README says (0 unless `# exit N`). Returns what
    each printed. An unexpected exit status fails with the README line, the command and its output."""
    out = []
    for c in block.commands:
        p = subprocess.run(["bash", "-c", c.text], cwd=cwd, env=shell_env(env), capture_output=True, text=True,
                           timeout=timeout)
        r = Ran(c, p.returncode, p.stdout, p.stderr)
        out.append(r)
        if p.returncode != c.expect:
            raise AssertionError(
                f"README.md:{c.line} ({block.path} {block.step}): `{c.text}` exited {p.returncode}, the README "
                f"expects {c.expect}\n--- stdout (end)\n{p.stdout[-3000:]}\n--- stderr (end)\n{p.stderr[-3000:]}")
    return out


def start_command(command: Command, cwd: Path, env: dict | None = None) -> subprocess.Popen:
    """Start a long-running README command (a server) in the background; the caller stops it."""
    return subprocess.Popen(["bash", "-c", "exec " + command.text], cwd=cwd, env=shell_env(env),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def synopses(readme: Path = README) -> list[tuple[int, str]]:
    """(README line, synopsis) of every `ltrrie ...` line in the unmarked blocks (continuation lines that start
    with spaces and a `[` or `--` are joined to the line above). A block's `each also: [...]` line is added to each
    synopsis above it (`; detect and filter also [...]` after it: to those commands), and a `NAME: [...]` line
    (`CAMERA FLAGS: [--width W] ...`) to those that write `[NAME]`."""
    out: list[tuple[int, str]] = []
    for line, info, body, before in _fences(readme.read_text(encoding="utf-8")):
        if MARK.match(before.strip()) or info not in ("",):
            continue
        first = len(out)
        named: list[tuple[str, str]] = []  # ("[NAME]", its flags)
        for k, raw in enumerate(body):
            s = raw.strip()
            m = re.match(r"^([A-Z][A-Z ]+):\s*(\[.*)$", s)
            if s.startswith("ltrrie "):
                out.append((line + 1 + k, s.split("  #")[0].strip()))
            elif s.startswith("each also:"):
                each, *rest = s.removeprefix("each also:").split(";")
                for i in range(first, len(out)):
                    out[i] = (out[i][0], f"{out[i][1]} {each.strip()}")
                for part in rest:  # "detect and filter also [--flag]"
                    w = re.match(r"^\s*([\w-]+(?:(?:,| and) [\w-]+)*) also (\[.*)$", part)
                    cmds = re.split(r",\s*|\s+and\s+", w[1]) if w else []
                    for i in range(first, len(out)):
                        if out[i][1].split()[1] in cmds:
                            out[i] = (out[i][0], f"{out[i][1]} {w[2]}")
            elif m:
                named.append((f"[{m[1]}]", m[2]))
            elif len(out) > first and raw.startswith(" ") and s[:1] in ("[", "-"):
                out[-1] = (out[-1][0], out[-1][1] + " " + s)
        for i in range(first, len(out)):
            extra = [flags for which, flags in named if which in out[i][1]]
            out[i] = (out[i][0], " ".join([out[i][1], *extra]))
    return out
