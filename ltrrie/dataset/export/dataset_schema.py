"""Typed forms of the dataset export's files, for schemas/ (``ltrrie schemas --write``) and for checking exports:
a line of DATASET/<split>.jsonl, a record of the lab tree's JSON lists (DATASET/lab/data/...), a line of
PREDICTIONS (eval)."""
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
    gallery_id: str = Field(description="the group of environments whose images are the query's gallery (the lab's "
                            "environment id: scene ids joined by '-'); galleries/<split>.json lists its members")
    sample_id: str
    pair_id: str
    annotator: Optional[str] = Field(None, description="the annotator's salted hash")
    target: ExportSide
    receptacle: ExportSide


class LabLLMData(Record):
    destination: str = Field(description="the receptacle their GPT step names; NA = no LLM output")
    modified_instruction: str = Field(description="'Carry {target} to {destination}'; NA = no LLM output")


class LabPseudoGT(Record):
    gt_img_id: str
    rank: int


class LabRecord(Record):
    """A record of lab/data/{hm3d/hm3d_dataset,ltrpo_dataset}/*.json (database and per-split files)."""
    instruction_id: str = Field(description="{env}_target_{img}_to_dest_{img}_{serial}: no '_' inside env or img; "
                                "serial = the SoSci respondent's RD01_01 where there is one")
    mode: Literal["<target>", "<destination>"]
    instruction: str
    gpt3_embeddings: "str | list[float]" = Field(description="path of the ada embedding .npy (their GPT step saves "
                                                 "it), or the embedding inline")
    gt_bbox_id: list[str] = Field(description='["image_{env}_{img}", ...] (MP3D panorama views: '
                                  '"image_{env}_{pano}_idNN", the lab\'s MP3D form): one in the database and train, '
                                  "every image of the group showing the instance in val_unseen / test (annotated "
                                  "first)")
    image_path: list[str] = Field(description="paths of the gt_bbox_id images, relative to their repository root "
                                  "(MP3D panorama views: data/EXTRACTED_IMGS_/{env}/{pano}/idNN.jpg)")
    environment: str = Field(description="the bare scene id (HM3D hash, MP3D scan): no '-' or '_'")
    full_image_feature_path: list[str]
    full_image_feature_path_2d: list[str]
    instruction_chatgpt: Optional[str] = Field(None, description="their GPT step's target; NA = no LLM output")
    llm_data: Optional[LabLLMData] = None
    other: dict = Field(description="this dataset's record: split, ids, targ / dest with label, bbox, instance_id")
    noun_phrases: Optional[list[str]] = Field(None, description="their --np step (finish.py copies it)")
    gpt4v_embeddings: Optional[str] = Field(None, description="path of the GPT-4V embedding .npy (finish.py)")
    pseudo_gt: Optional[list[LabPseudoGT]] = Field(None, description="their LLaVA pseudo labels; [] = none")


class PredictionLine(Record):
    instruction_id: str
    mode: Literal["target", "receptacle"]
    ranking: list[str] = Field(description="image ids of the query's gallery, best first (the lab protocol: all)")
    scores: Optional[list[float]] = Field(None, description="one score per ranked image, not increasing; equal "
                                          "scores are ties (the lab protocol places them as their calc_score does)")


def export_schemas() -> dict[str, dict]:
    out = {}
    for name, model in (("dataset_record", ExportRecord), ("lab_record", LabRecord), ("prediction", PredictionLine)):
        schema = model.model_json_schema(by_alias=True, mode="serialization")
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        schema["$id"] = f"https://ltrrie.dev/schemas/{name}.schema.json"
        out[name] = schema
    return out
