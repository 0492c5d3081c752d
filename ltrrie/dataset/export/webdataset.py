"""WebDataset export: DATASET/webdataset/{split}-NNNNNN.tar, one sample per instruction: ``KEY.jpg`` (target image),
``KEY.receptacle.jpg`` and ``KEY.json`` (the JSONL record). KEY is the instruction id with dots replaced (WebDataset
splits a member name at its first dot). Members are sorted by key with fixed owner and time, so the same dataset
gives byte-identical shards."""
from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

from ltrrie.dataset.export.dataset import DatasetRecords

DIR = "webdataset"
CARD_LINE = "`webdataset/`: tar shards (`KEY.jpg` target, `KEY.receptacle.jpg`, `KEY.json`)."
SAMPLES_PER_SHARD = 1000


def key_of(instruction_id: str) -> str:
    return instruction_id.replace(".", "_")


def _add(tar: tarfile.TarFile, name: str, payload: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(payload)
    info.mtime = 0
    info.mode = 0o644
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    tar.addfile(info, io.BytesIO(payload))


def write(data: DatasetRecords, out: Path, samples_per_shard: int = SAMPLES_PER_SHARD) -> list[str]:
    files = []
    (out / DIR).mkdir(parents=True, exist_ok=True)
    for split, recs in data.records.items():
        recs = sorted(recs, key=lambda r: key_of(r["instruction_id"]))
        for i in range(0, len(recs), samples_per_shard):
            name = f"{DIR}/{split}-{i // samples_per_shard:06d}.tar"
            with tarfile.open(out / name, "w", format=tarfile.PAX_FORMAT) as tar:
                for r in recs[i:i + samples_per_shard]:
                    key = key_of(r["instruction_id"])
                    t = data.images[r["target"]["image_id"]]
                    rc = data.images[r["receptacle"]["image_id"]]
                    t_ext = t.src.suffix.lower().lstrip(".") or "jpg"
                    r_ext = rc.src.suffix.lower().lstrip(".") or "jpg"
                    _add(tar, f"{key}.{'jpg' if t_ext == 'jpeg' else t_ext}", t.src.read_bytes())
                    _add(tar, f"{key}.receptacle.{'jpg' if r_ext == 'jpeg' else r_ext}", rc.src.read_bytes())
                    _add(tar, f"{key}.json", json.dumps(r, ensure_ascii=False, sort_keys=True).encode("utf-8"))
            files.append(name)
    return files
