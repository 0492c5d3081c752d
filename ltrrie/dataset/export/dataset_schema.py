"""Typed forms of the dataset export's files, for schemas/ (``ltrrie schemas --write``) and for checking exports:
a line of DATASET/<split>.jsonl, an item of DATASET/lab/<split>_<group>.json, a line of PREDICTIONS (eval)."""
from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field

from ltrrie.core.records import BBox, Record


class ExportSide(Record):
    image_id: str = Field(description="{env_id}_{view_id}")
    image: str = Field(description="path inside DATASET")
    view_id: str
    bbox: BBox = Field(description="[x0, y0, x1, y1] pixels, x1/y1 exclusive")
    class_: Optional[str] = Field(None, alias="class")
    instance_id: Optional[int] = None
    reselected: bool = False
    width: Optional[int] = None
    height: Optional[int] = None
    relevant_image_ids: list[str] = Field(description="gallery images showing the same instance; has image_id")


class ExportRecord(Record):
    instruction_id: str = Field(description="{env}_target_{img}_to_dest_{img}_{serial}")
    instruction: str
    env_id: str
    source: str
    split: Literal["train", "val", "test"]
    sample_id: str
    pair_id: str
    annotator: Optional[str] = Field(None, description="the annotator's salted hash")
    target: ExportSide
    receptacle: ExportSide


class LabRecord(Record):
    instruction_id: str
    mode: Literal["<target>", "<destination>"]
    instruction: str
    gt_bbox_id: list[str] = Field(description='["image_{env}_{img}", ...]: the relevant images, annotated one first')
    image_path: list[str] = Field(description="paths of the gt_bbox_id images, relative to DATASET")
    environment: str
    other: dict


class PredictionLine(Record):
    instruction_id: str
    mode: Literal["target", "receptacle"]
    ranking: list[str] = Field(description="image ids of the query's gallery, best first")


def export_schemas() -> dict[str, dict]:
    out = {}
    for name, model in (("dataset_record", ExportRecord), ("lab_record", LabRecord), ("prediction", PredictionLine)):
        schema = model.model_json_schema(by_alias=True, mode="serialization")
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        schema["$id"] = f"https://ltrrie.dev/schemas/{name}.schema.json"
        out[name] = schema
    return out
