"""The export driver: `export(BUILD, DATASET, formats)` collects the records (:mod:`.dataset`), runs each format's
writer into a hidden temporary folder beside DATASET and renames it into place at the end, after ``export.json``
(the manifest that stats and eval look for) is written, so a half-written DATASET never looks like a finished one."""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Optional

from pydantic import BaseModel, ConfigDict, Field

from ltrrie import __version__
from ltrrie.core.errors import InputError
from ltrrie.core.io import default_file_mode, read_json, replace_dir, write_json
from ltrrie.dataset.export import EXPORTERS, dataset_card
from ltrrie.dataset.export.dataset import MANIFEST, DatasetRecords, collect


def _place_images(data: DatasetRecords, out: Path) -> str:
    """Hard-link the images into out/images; copy where linking is not possible or the BUILD file's mode is
    narrower than a new file's (a link shares the mode: the dataset stays readable as the umask allows)."""
    want = default_file_mode()
    methods = set()
    for e in data.images.values():
        dst = out / e.path
        dst.parent.mkdir(parents=True, exist_ok=True)
        if (e.src.stat().st_mode & 0o777) == want:
            try:
                os.link(e.src, dst)
                methods.add("hardlink")
                continue
            except OSError:
                pass
        shutil.copyfile(e.src, dst)
        os.chmod(dst, want)
        methods.add("copy")
    return "+".join(sorted(methods)) or "none"


def write_manifest(data: DatasetRecords, out: Path, formats: list[str], files: dict, image_method: str) -> None:
    write_json(out / MANIFEST, {
        "dataset": "ltrrie", "ltrrie_version": __version__, "formats": formats, "counts": data.counts(),
        "split_seed": data.split_doc.get("seed"), "split_exact": data.split_doc.get("exact"),
        "images": image_method, "files": files, "exported_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    })


class ExportOptions(BaseModel):
    """The options of ``ltrrie export`` (its flags)."""

    model_config = ConfigDict(extra="forbid")
    formats: str = Field("jsonl", description="comma-separated exporters (jsonl, lab, hf, webdataset, croissant, or "
                         "a plug-in of the ltrrie.exporters entry points) or all; jsonl is always written")


def parse_formats(text: Optional[str]) -> list[str]:
    """``"hf,lab"`` -> the formats in the exporters' order, jsonl always first; ``all``: every known exporter."""
    known = EXPORTERS.ordered()
    if not text:
        return ["jsonl"]
    wanted = [f.strip() for f in text.split(",") if f.strip()]
    if "all" in wanted:
        wanted = list(known)
    unknown = sorted(set(wanted) - set(known))
    if unknown:
        raise InputError("--formats", f"unknown format(s) {unknown}; known: {', '.join(known)} (or all)")
    # jsonl is always written: stats, eval and the other formats' images rely on it
    return [f for f in known if f in wanted or f == "jsonl"]


def export(build, out, formats: list[str], quiet: bool = True) -> dict:
    """Write DATASET atomically (temporary folder + rename); returns the manifest."""
    out = Path(out).absolute()
    if out.exists() and any(out.iterdir()) and not (out / MANIFEST).exists():
        raise InputError(out, f"exists, is not empty and holds no {MANIFEST}: not replacing a folder that is not an "
                         "ltrrie export (choose another --out)")
    data = collect(build)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        image_method = _place_images(data, tmp)
        files: dict[str, list[str]] = {}
        for fmt in formats:  # jsonl first: the others (croissant's checksums) read its files
            files[fmt] = EXPORTERS.get(fmt).write(data, tmp)
        files["card"] = dataset_card.write(data, tmp, formats)
        write_manifest(data, tmp, formats, files, image_method)
        replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return read_json(out / MANIFEST)
