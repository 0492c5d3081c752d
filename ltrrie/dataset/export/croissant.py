"""MLCommons Croissant 1.0 metadata: DATASET/croissant.json.

distribution: one FileObject per split JSONL (with sha256) and a FileSet of the images. recordSet: ``splits``
(cr:Split, the three names), one record set per split (``train``, ``val``, ``test``: the instruction and both
sides' image id, image path, class and instance id, the gallery_id, read from the JSONL columns, nested values through a jsonPath
transform) and ``images`` (path and content of every image file)."""
from __future__ import annotations

import hashlib
import time
from pathlib import Path

from ltrrie import __version__
from ltrrie.core.io import write_json
from ltrrie.dataset.split import SPLITS
from ltrrie.dataset.export.dataset import IMAGES, DatasetRecords

FILE = "croissant.json"
CARD_LINE = "`croissant.json`: MLCommons Croissant 1.0 metadata."
CONTEXT = {  # the standard Croissant 1.0 @context
    "@language": "en", "@vocab": "https://schema.org/", "citeAs": "cr:citeAs", "column": "cr:column",
    "conformsTo": "dct:conformsTo", "cr": "http://mlcommons.org/croissant/",
    "rai": "http://mlcommons.org/croissant/RAI/", "data": {"@id": "cr:data", "@type": "@json"},
    "dataType": {"@id": "cr:dataType", "@type": "@vocab"}, "dct": "http://purl.org/dc/terms/",
    "equivalentProperty": "cr:equivalentProperty", "examples": {"@id": "cr:examples", "@type": "@json"},
    "extract": "cr:extract", "field": "cr:field", "fileProperty": "cr:fileProperty", "fileObject": "cr:fileObject",
    "fileSet": "cr:fileSet", "format": "cr:format", "includes": "cr:includes", "isLiveDataset": "cr:isLiveDataset",
    "jsonPath": "cr:jsonPath", "key": "cr:key", "md5": "cr:md5", "parentField": "cr:parentField", "path": "cr:path",
    "recordSet": "cr:recordSet", "references": "cr:references", "regex": "cr:regex", "repeated": "cr:repeated",
    "replace": "cr:replace", "samplingRate": "cr:samplingRate", "sc": "https://schema.org/",
    "separator": "cr:separator", "source": "cr:source", "subField": "cr:subField", "transform": "cr:transform",
}
TOP_FIELDS = (("instruction_id", "sc:Text"), ("instruction", "sc:Text"), ("env_id", "sc:Text"),
              ("source", "sc:Text"), ("gallery_id", "sc:Text"), ("sample_id", "sc:Text"))
SIDE_FIELDS = (("image_id", "sc:Text"), ("image", "sc:Text"), ("class", "sc:Text"), ("instance_id", "sc:Integer"))


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _field(rs: str, name: str, dtype: str, file_id: str, column: str, json_path: str | None = None) -> dict:
    src = {"fileObject": {"@id": file_id}, "extract": {"column": column}}
    if json_path:
        src["transform"] = {"jsonPath": json_path}
    return {"@type": "cr:Field", "@id": f"{rs}/{name}", "name": name, "dataType": dtype, "source": src}


def metadata(data: DatasetRecords, out: Path) -> dict:
    dist = []
    record_sets = [{
        "@type": "cr:RecordSet", "@id": "splits", "name": "splits", "dataType": "cr:Split",
        "key": {"@id": "splits/name"},
        "field": [{"@type": "cr:Field", "@id": "splits/name", "name": "name", "dataType": "sc:Text"}],
        "data": [{"splits/name": s} for s in SPLITS],
    }]
    for split in SPLITS:
        fname = f"{split}.jsonl"
        dist.append({"@type": "cr:FileObject", "@id": fname, "name": fname, "contentUrl": fname,
                     "encodingFormat": "application/jsonlines", "sha256": sha256_of(out / fname)})
        if not data.records.get(split):
            continue  # an empty JSONL has no columns to read
        fields = [_field(split, n, t, fname, n) for n, t in TOP_FIELDS]
        fields.append({**_field(split, "split", "sc:Text", fname, "split"),
                       "references": {"field": {"@id": "splits/name"}}})
        for side in ("target", "receptacle"):
            fields += [_field(split, f"{side}_{n}", t, fname, side, n) for n, t in SIDE_FIELDS]
        record_sets.append({"@type": "cr:RecordSet", "@id": split, "name": split,
                            "description": f"the {split} instructions, one record each", "field": fields})
    exts = sorted({Path(e.path).suffix for e in data.images.values()}) or [".jpg"]
    mime = {".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".png": "image/png"}
    dist.append({"@type": "cr:FileSet", "@id": "image-files", "name": "image-files",
                 "encodingFormat": sorted({mime.get(x, "application/octet-stream") for x in exts})[0],
                 "includes": [f"{IMAGES}/**/*{x}" for x in exts]})
    record_sets.append({
        "@type": "cr:RecordSet", "@id": "images", "name": "images", "description": "every image of the dataset",
        "field": [
            {"@type": "cr:Field", "@id": "images/path", "name": "path", "dataType": "sc:Text",
             "source": {"fileSet": {"@id": "image-files"}, "extract": {"fileProperty": "filepath"}}},
            {"@type": "cr:Field", "@id": "images/content", "name": "content", "dataType": "sc:ImageObject",
             "source": {"fileSet": {"@id": "image-files"}, "extract": {"fileProperty": "content"}}},
        ]})
    counts = ", ".join(f"{s} {c['instructions']}" for s, c in data.counts().items())
    return {
        "@context": CONTEXT, "@type": "sc:Dataset", "name": "ltrrie-fetch-and-carry",
        "description": ("Carry instructions for pairs of images of the same home (target object, receptacle), split "
                        "by environment, for ranking images of target objects and receptacles "
                        f"(LTRRIE-FC style). Instructions: {counts}."),
        "conformsTo": "http://mlcommons.org/croissant/1.0",
        "license": "The terms of use of the source scans apply (HM3D, Matterport3D): see README.md",
        "version": "1.0.0", "datePublished": time.strftime("%Y-%m-%d", time.gmtime()),
        "citeAs": "ltrrie export (see README.md)",
        "creator": {"@type": "sc:Organization", "name": f"ltrrie {__version__}"},
        "distribution": dist, "recordSet": record_sets,
    }


def write(data: DatasetRecords, out: Path) -> list[str]:
    write_json(out / FILE, metadata(data, out))
    return [FILE]
