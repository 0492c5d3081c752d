"""Where a build's environments come from: demo homes generated into BUILD/raw/demo, and scanned scene roots."""
from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

from ltrrie.run.config import BuildConfig, canonical_hash
from ltrrie.core.io import read_json, replace_dir, write_json

DEMO_MARKER = ".ltrrie-demo.json"


def ensure_demo(cfg: BuildConfig, build: Path, log=print) -> Path | None:
    """Generate the config's demo homes once (regenerated only when the demo settings change)."""
    if cfg.demo is None:
        return None
    from ltrrie.synth import demo

    settings = cfg.demo.model_dump()
    settings["seed"] = cfg.seed if cfg.demo.seed is None else cfg.demo.seed
    want = canonical_hash(settings)
    root = build / "raw" / "demo"
    marker = root / DEMO_MARKER
    if marker.exists() and read_json(marker).get("hash") == want:
        return root
    tmp = build / "raw" / ".demo-tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    log(f"generating demo homes: {settings}")
    demo.generate(tmp, hm3d=settings["hm3d"], mp3d=settings["mp3d"], seed=settings["seed"], size=settings["size"])
    write_json(tmp / DEMO_MARKER, {"hash": want, "settings": settings})
    return replace_dir(tmp, root)


def ref_to_dict(ref) -> dict:
    return {"env_id": ref.env_id, "source": ref.source, "path": str(ref.path),
            "files": {k: str(v) for k, v in (ref.files or {}).items()}, "split_hint": ref.split_hint}


def discover(cfg: BuildConfig, build: Path, log=print) -> tuple[list[dict], list[dict]]:
    """All scene references of the build (sorted by env id) and the roots/scenes that could not be read."""
    from ltrrie.sources import discover as discover_root

    roots: list[tuple[str, str, str, list[str], int | None, dict, bool]] = []  # (config entry, root, ...)
    demo_root = ensure_demo(cfg, build, log)
    if demo_root is not None:
        roots.append(("demo", str(demo_root), "auto", [], None, {}, True))
    for i, s in enumerate(cfg.scenes):
        roots.append((f"scenes.{i}", s.root, s.source, s.only, s.limit, {"connectivity": s.connectivity},
                      s.semantics))
    refs: dict[str, dict] = {}
    problems: list[dict] = []
    for r in cfg.robot:
        ref = robot_ref(r)
        if isinstance(ref, str):
            problems.append({"env_id": r.env, "status": "error", "stage": "discover", "error": ref})
        elif ref["env_id"] in refs:
            problems.append({"env_id": r.env, "status": "error", "stage": "discover",
                             "error": f"{r.path}: environment name {r.env!r} is used twice"})
        else:
            refs[ref["env_id"]] = ref
    for entry, root, source, only, limit, options, semantics in roots:
        if not Path(root).exists():  # a problem of the config's entry, not of an environment
            problems.append({"env_id": None, "entry": entry, "status": "error", "stage": "discover",
                             "error": f"{root}: scene root not found"})
            continue
        found = sorted((ref_to_dict(r) for r in discover_root(Path(root), source=source, **options)), key=lambda r: r["env_id"])
        if not found:
            problems.append({"env_id": None, "entry": entry, "status": "error", "stage": "discover",
                             "error": f"{root}: no scenes found (source {source})"})
        if only:
            found = [r for r in found if r["env_id"] in set(only)]
        if limit:
            found = found[:limit]
        if not semantics:
            for r in found:
                r["semantics"] = False
        for r in found:
            if r["env_id"] in refs:
                problems.append({"env_id": r["env_id"], "status": "error", "stage": "discover",
                                 "error": f"{r['path']}: env id also found at {refs[r['env_id']]['path']}"})
                continue
            refs[r["env_id"]] = r
    return [refs[k] for k in sorted(refs)], problems


def robot_ref(r) -> dict | str:
    """The reference of a robot source (its input files fingerprinted like a scene's), or why it can't be read."""
    from ltrrie.sources.robot.writer import check_env_name
    from ltrrie.core.errors import InputError

    try:
        check_env_name(r.env)
    except InputError as e:
        return str(e)
    paths = [Path(p) for p in ([r.path] if isinstance(r.path, str) else r.path)]  # a list: split bag files
    if not paths:
        return f"{r.env}: {r.kind} source: path is an empty list"
    files = {}
    for i, path in enumerate(paths):
        if not path.exists():
            return f"{path}: {r.kind} source not found"
        role = "input" if len(paths) == 1 else f"input{i}"
        files[role] = str(path)
        if path.is_dir():  # a photo folder, a model, a ROS 2 bag: every file in it counts
            del files[role]
            files.update({f"{role}/{p.relative_to(path)}": str(p) for p in sorted(path.rglob("*")) if p.is_file()})
    path = paths[0]
    if r.images:
        files.update({f"images/{p.relative_to(r.images)}": str(p) for p in sorted(Path(r.images).rglob("*"))
                      if p.is_file()})
    return {"env_id": r.env, "source": "robot", "path": str(path), "files": files, "split_hint": None,
            "robot": r.model_dump(mode="json")}


def fingerprint(ref: dict) -> str:
    """Changes when a source file of the scene changes (name, size, modification time)."""
    h = hashlib.sha256()
    for role, path in sorted(ref["files"].items()):
        p = Path(path)
        st = p.stat() if p.exists() else None
        h.update(f"{role}={p.name}:{st.st_size if st else -1}:{st.st_mtime_ns if st else -1};".encode())
    return h.hexdigest()[:16]


def scan_into(ref: dict, build: Path) -> None:
    """Load one scene and write BUILD/scenes/<env>/scene.json (the scan stage for one environment); a robot
    source is ingested instead (scene.json, views.jsonl, images/, depth/, ingest_report.json)."""
    from ltrrie.run.stages import ingested

    if ingested(ref):
        ingest_into(ref, build)
        return
    from ltrrie.stages.scan import scan_ref_dict

    scan_ref_dict(ref, build)


def ingest_into(ref: dict, build: Path) -> None:
    """Ingest a robot source into BUILD/scenes/<env>/ with its ingester (:data:`ltrrie.sources.robot.INGESTERS`)."""
    from ltrrie.sources.robot import INGESTERS

    r = ref["robot"]
    ingester = INGESTERS.create(r["kind"], r["options"])
    ingester.ingest(r["path"], build, r["env"], images=r["images"], overwrite=True, quiet=True)
