"""Hugging Face export: DATASET/hf/{split}-NNNNN-of-NNNNN.parquet with both images embedded, the way the
``datasets`` Image feature stores them (a struct of ``bytes`` and ``path``), and the features in the Parquet schema
metadata (key ``huggingface``), so the shards load with their Image columns on their own too. The dataset card's
YAML header (configs / data_files, dataset_info features and splits) is written by :mod:`.dataset_card` from
``data.info["hf"]``; ``datasets.load_dataset(DATASET)`` reads it."""
from __future__ import annotations

import json
from pathlib import Path

from ltrrie.core.errors import require
from ltrrie.dataset.export.dataset import DatasetRecords

DIR = "hf"
CARD_LINE = "`hf/`: Parquet shards with both images embedded; `datasets.load_dataset(\"<this folder>\")`."
ROWS_PER_SHARD = 500
STRING_COLUMNS = ("instruction_id", "instruction", "env_id", "source", "split", "gallery_id", "sample_id", "pair_id",
                  "annotator")
SIDE_FIELDS = (("image_id", "string"), ("image", "string"), ("view_id", "string"), ("bbox", ["float64"]),
               ("class", "string"), ("instance_id", "int64"), ("reselected", "bool"), ("width", "int64"),
               ("height", "int64"), ("relevant_image_ids", ["string"]))


def _value(dtype):
    if isinstance(dtype, list):
        return [_value(dtype[0])]
    return {"dtype": dtype, "_type": "Value"}


def features_dict() -> dict:
    """The ``datasets.Features`` of a row, in its to_dict() form (lists as one-element lists: every version reads)."""
    f = {c: _value("string") for c in STRING_COLUMNS}
    f["target_image"] = {"_type": "Image"}
    f["receptacle_image"] = {"_type": "Image"}
    for side in ("target", "receptacle"):
        f[side] = {name: _value(dt) for name, dt in SIDE_FIELDS}
    return f


def features_yaml() -> list:
    """The same features as the dataset card's ``dataset_info.features`` YAML list."""
    def item(name, dt):
        if isinstance(dt, list):
            return {"name": name, "list": dt[0]}
        return {"name": name, "dtype": dt}

    out = [item(c, "string") for c in STRING_COLUMNS]
    out += [{"name": "target_image", "dtype": "image"}, {"name": "receptacle_image", "dtype": "image"}]
    for side in ("target", "receptacle"):
        out.append({"name": side, "struct": [item(n, dt) for n, dt in SIDE_FIELDS]})
    return out


def _schema(pa):
    def arrow(dt):
        if isinstance(dt, list):
            return pa.list_(arrow(dt[0]))
        return {"string": pa.string(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}[dt]

    image = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    side = pa.struct([(n, arrow(dt)) for n, dt in SIDE_FIELDS])
    fields = [(c, pa.string()) for c in STRING_COLUMNS]
    fields += [("target_image", image), ("receptacle_image", image), ("target", side), ("receptacle", side)]
    meta = {"huggingface": json.dumps({"info": {"features": features_dict()}})}
    return pa.schema(fields, metadata=meta)


def _row(rec: dict, data: DatasetRecords) -> dict:
    row = {c: rec.get(c) for c in STRING_COLUMNS}
    for side in ("target", "receptacle"):
        e = data.images[rec[side]["image_id"]]
        row[f"{side}_image"] = {"bytes": e.src.read_bytes(), "path": e.path}
        row[side] = {n: rec[side].get(n) for n, _ in SIDE_FIELDS}
    return row


def write(data: DatasetRecords, out: Path, rows_per_shard: int = ROWS_PER_SHARD) -> list[str]:
    pa = require("pyarrow", "export", "the hf export")
    pq = require("pyarrow.parquet", "export", "the hf export")
    schema = _schema(pa)
    files = []
    splits = {}  # split -> (rows, arrow bytes)
    parquet_bytes = 0
    for split, recs in data.records.items():
        if not recs:
            continue
        nbytes = 0
        n_shards = max(1, -(-len(recs) // rows_per_shard))
        for i in range(n_shards):
            chunk = recs[i * rows_per_shard:(i + 1) * rows_per_shard]
            table = pa.Table.from_pylist([_row(r, data) for r in chunk], schema=schema)
            name = f"{DIR}/{split}-{i:05d}-of-{n_shards:05d}.parquet"
            (out / DIR).mkdir(parents=True, exist_ok=True)
            pq.write_table(table, out / name, compression="zstd")
            nbytes += table.nbytes
            parquet_bytes += (out / name).stat().st_size
            files.append(name)
        splits[split] = (len(recs), nbytes)
    data.info["hf"] = {
        "configs": [{"config_name": "default",
                     "data_files": [{"split": s, "path": f"{DIR}/{s}-*.parquet"} for s in splits]}],
        "dataset_info": {"features": features_yaml(),
                         "splits": [{"name": s, "num_bytes": b, "num_examples": n} for s, (n, b) in splits.items()],
                         "download_size": parquet_bytes, "dataset_size": sum(b for _, b in splits.values())},
    }
    return files
