"""``ltrrie scan``: find every scene under a root, load it, write ``BUILD/scenes/<env_id>/scene.json`` and one
line per scene in ``BUILD/scan_report.jsonl``.

A scene that fails (missing or truncated file, bad line, undecodable texture, NaN vertices, empty mesh) is
reported with its file, line and reason; the other scenes still load. Floors: MP3D from the .house levels,
the others from :func:`ltrrie.geometry.floors.detect_floors`.
"""
from __future__ import annotations

import time
import traceback
from pathlib import Path

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import write_json, write_jsonl
from ltrrie.sources.base import LoadedScene, SceneRef, settle_textures
from ltrrie.sources.registry import SOURCES, discover, forget_loaded, remember_loaded

FLOOR_TOLERANCE = 0.05  # an object's bottom may sit this far below its floor's surface


def _vocabulary_tables() -> None:
    """Build the vocabulary's lookup tables now (~20 ms, once per process; every scene's objects need them):
    the build's forkserver imports this module before it forks the workers, so each environment's worker starts
    with them instead of building them again in its scan."""
    from ltrrie import vocab

    vocab.lookup("chair")


_vocabulary_tables()


def _floors(loaded: LoadedScene, warnings: list) -> list:
    """detect_floors (it uses the .house levels of MP3D, refined by the geometry); without it, the loader's."""
    try:
        from ltrrie.geometry.floors import detect_floors
    except ImportError:
        warnings.append("ltrrie.geometry.floors.detect_floors is not available: floors only from .house files")
        return loaded.record.floors
    return list(detect_floors(loaded))


def assign_floors(record) -> None:
    """Give every object without a floor_index the floor whose band holds its bottom (objects resting on a
    floor have their bottom a little above or below it)."""
    if not record.floors:
        return
    from ltrrie.geometry.floors import floor_of_height

    for o in record.objects:
        if o.floor_index is None:
            o.floor_index = floor_of_height(record.floors, o.aabb[0][2] + FLOOR_TOLERANCE)


def write_scene(ref: SceneRef, out, semantics: bool = True) -> tuple:
    """Load one scene, add floors (and objects' floor_index), write BUILD/scenes/<env>/scene.json atomically.
    ``semantics`` False: as if it had no object labels (:mod:`ltrrie.sources.unlabeled`). The loaded scene is
    kept for the stages after (:func:`ltrrie.sources.load_scene`).
    Returns (record, warnings); errors propagate (InputError names file, line and reason)."""
    forget_loaded()  # one scene in memory at a time
    # The colour textures decode in background threads meanwhile (only the renderer needs them): mostly while the
    # floors' first ray cast builds the acceleration structure, which holds the GIL but leaves the decoders,
    # which release it, running. A texture that does not decode still fails the scan, with the same error.
    if not semantics:
        from ltrrie.sources.unlabeled import hide_semantics, without_semantic_files

        ref.files = without_semantic_files(dict(ref.files))
        loaded = hide_semantics(ref.load(defer_textures=True))
    else:
        try:
            loaded = ref.load(defer_textures=True)
        except InputError as e:
            raise _with_unlabelled_hint(e, ref) from None
    remember_loaded(loaded)  # the later stages of this worker load it from memory (ltrrie.sources.load_scene)
    try:
        rec = loaded.record
        warnings = list(loaded.extras.get("warnings", []))
        rec.floors = _floors(loaded, warnings) or rec.floors  # no geometry to find floors in: the loader's own
        assign_floors(rec)
    except BaseException:
        _settle(loaded)  # a texture that does not decode is the error (it was found first before)
        raise
    _settle(loaded)
    write_json(layout.env_dir(out, ref.env_id) / layout.SCENE_JSON, rec.to_dict())
    return rec, warnings


def _with_unlabelled_hint(e: InputError, ref: SceneRef) -> InputError:
    """An error in one of the scene's label files (a semantic mesh or its table) says how to use the scene without
    its labels, as the unlabelled scenes are."""
    from ltrrie.sources.unlabeled import SEMANTIC_ROLES

    labels = {str(Path(p)) for role, p in (ref.files or {}).items() if role in SEMANTIC_ROLES and p}
    if str(Path(e.path)) not in labels:
        return e
    return InputError(e.path, f"{e.reason}; to use the scene without its labels: `ltrrie scan --no-semantics` "
                              f"(build config: `scenes[].semantics: false`)", e.line)


def _settle(loaded: LoadedScene) -> None:
    """Wait for the colour textures' decodes; one that failed forgets the scene and raises its error."""
    try:
        settle_textures(loaded.color)
    except BaseException:
        forget_loaded()
        raise


def scan_ref_dict(ref: dict, out) -> None:
    """The scan stage of the build runner for one scene: ``ref`` as {env_id, source, path, files, split_hint}."""
    src = SOURCES.get(ref["source"])
    r = src.ref_from_files(ref["env_id"], dict(ref.get("files") or {}), ref.get("split_hint"))
    if ref.get("path"):
        r.path = Path(ref["path"])
    write_scene(r, out, semantics=ref.get("semantics", True))


def scan_one(ref: SceneRef, out, semantics: bool = True) -> dict:
    """One scene's report line; a failure is reported (file, line, reason), never raised."""
    t0 = time.perf_counter()
    line = {"env_id": ref.env_id, "source": ref.source, "path": str(ref.path), "status": "ok", "error": None,
            "triangles": 0, "objects": 0, "unmapped": [], "floors": 0, "warnings": []}
    try:
        rec, warnings = write_scene(ref, out, semantics)
        line.update(triangles=rec.triangle_count, objects=len(rec.objects), unmapped=rec.unmapped_raw_categories,
                    floors=len(rec.floors), has_semantics=rec.has_semantics, split_hint=rec.split_hint,
                    warnings=warnings)
    except InputError as e:
        line.update(status="error", error=e.to_dict(), bad_input=True)
    except Exception as e:  # a loader bug or an unforeseen file: report it with the scene, keep scanning
        line.update(status="error", error={"file": str(ref.path), "line": None,
                                           "reason": f"{type(e).__name__}: {e}",
                                           "traceback": traceback.format_exc(limit=4)}, bad_input=False)
    line["seconds"] = round(time.perf_counter() - t0, 3)
    return line


def scan_env(out, env_id: str, ref: SceneRef, semantics: bool = True) -> dict:
    """:func:`scan_one` as a stage function (``f(build, env_id, ...)``: ``ltrrie scan`` runs it in place, so a
    scene that fails leaves its folder as it was)."""
    return scan_one(ref, out, semantics)


def find_scenes(root, source: str = "auto", **source_options) -> tuple[list[SceneRef], list[dict]]:
    """The scenes under ``root``, one per env id, and an error report line for each further one of an env id
    (e.g. one MP3D scan in both layouts: the first found loads, the other is reported)."""
    refs = discover(root, source, **source_options)
    if not refs:
        tried = source if source != "auto" else ", ".join(SOURCES.names())
        raise InputError(root, f"no scenes found (sources tried: {tried})")
    seen: dict[str, SceneRef] = {}
    unique, duplicates = [], []
    for r in refs:
        if r.env_id in seen:
            duplicates.append({"env_id": r.env_id, "source": r.source, "path": str(r.path), "status": "error",
                               "error": {"file": str(r.path), "line": None,
                                         "reason": f"duplicate: {r.env_id} is also at {seen[r.env_id].path}, "
                                                   f"which was loaded"},
                               "bad_input": True, "triangles": 0, "objects": 0, "unmapped": []})
            continue
        seen[r.env_id] = r
        unique.append(r)
    return unique, duplicates


def scan(root, out, source: str = "auto", quiet: bool = True, semantics: bool = True, run=None,
         **source_options) -> list[dict]:
    """Scan ``root`` into the build folder ``out``; returns the report lines (also in scan_report.jsonl).
    ``semantics`` False loads the scenes as if they had no object labels (``--no-semantics``).
    ``run(refs, out, semantics)`` loads the scenes and returns their :func:`scan_one` lines (``ltrrie scan``: through
    the runner's executors); by default they load here, one after the other.
    ``source_options`` go to the sources that take them (``connectivity=DIR`` of mp3d-panoramas)."""
    from ltrrie.core.progress import progress

    unique, duplicates = find_scenes(root, source, **source_options)
    out = Path(out)
    if run is not None:
        report = list(run(unique, out, semantics))
    else:
        report = []
        with progress("scan", len(unique), quiet=quiet) as advance:
            for r in unique:
                report.append(scan_one(r, out, semantics))
                advance(1)
    report += duplicates
    write_jsonl(out / layout.SCAN_REPORT, report)
    return report
