"""Typed records of every stage. ``schemas/`` is generated from these (``ltrrie schemas --write``).

Field names here are the public contract (scene.json, views.jsonl, detections.jsonl, candidates.jsonl,
dropped.jsonl, pairs.jsonl, annotations, samples). Add fields freely; never rename.
Frames and pixel conventions: see :mod:`ltrrie.core.frames`.
"""
from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, model_serializer

from ltrrie.core.frames import CAMERA_FRAME, PIXEL_CONVENTION, WORLD_FRAME

Source = Literal["hm3d", "mp3d", "generic", "robot"]
Role = Literal["target", "receptacle"]
Vec3 = list[float]
AABB = list[list[float]]  # [[xmin, ymin, zmin], [xmax, ymax, zmax]]
BBox = list[float]  # [x0, y0, x1, y1] pixels, x1/y1 exclusive
Matrix4 = list[list[float]]  # 4x4 row-major
AimSource = Literal["labels", "geometry"]
InstanceSource = Literal["scene", "associated"]


class Record(BaseModel):
    model_config = ConfigDict(populate_by_name=True, extra="forbid")

    def to_dict(self) -> dict:
        return self.model_dump(mode="json", by_alias=True)

    def to_json(self) -> str:
        return self.model_dump_json(by_alias=True)


class OrientedBox(Record):
    center: Vec3
    axes: list[Vec3] = Field(description="three unit axes (rows)")
    half_extents: Vec3


class SceneObject(Record):
    instance_id: int = Field(description="id in the instance images; HM3D: semantic.txt id; MP3D: .house O index + 1")
    raw_category: str
    class_: Optional[str] = Field(None, alias="class", description="vocabulary class, null when none")
    role: Optional[Role] = Field(None, description="target, receptacle, or null (other)")
    aabb: AABB
    obb: Optional[OrientedBox] = None
    region_id: Optional[int] = None
    floor_index: Optional[int] = None


class Floor(Record):
    index: int
    height: float = Field(description="z of the walkable floor surface, metres (world frame)")
    z_min: Optional[float] = Field(None, description="lower bound of the storey band")
    z_max: Optional[float] = Field(None, description="upper bound of the storey band")
    source: Literal["house", "geometry", "given"] = "geometry"
    area_m2: Optional[float] = None
    label: Optional[str] = None


class Scene(Record):
    env_id: str
    source: Source
    scene_id: str = Field(description="HM3D hash, MP3D scan id, or file stem")
    split_hint: Optional[str] = Field(None, description="split folder or standard split the scene came from")
    floors: list[Floor] = []
    bounds: Optional[AABB] = None
    triangle_count: int = 0
    has_semantics: bool = False
    objects: list[SceneObject] = []
    files: dict[str, str] = Field(default_factory=dict, description="source files by role (absolute or as given)")
    reader: Optional[str] = Field(None, description="the scene source plug-in that reads `files` again, where it is "
                                  "not `source` (mp3d-panoramas: MP3D scans seen through their skybox panoramas)")
    unmapped_raw_categories: list[str] = Field(default_factory=list)
    semantics_hidden: bool = Field(False, description="loaded as if it had no object labels (`ltrrie scan "
                                   "--no-semantics`, config scenes[].semantics: false): no objects, no instance ids")
    world_frame: str = WORLD_FRAME
    ltrrie_version: Optional[str] = None


class Viewpoint(Record):
    viewpoint_id: str
    env_id: str
    floor_index: int
    position: Vec3 = Field(description="camera centre in world coordinates")
    floor_height: float
    yaw_deg: float = Field(description="heading of the aimed (offset 0) view, from +X towards +Y")
    pitch_deg: float = 0.0
    aimed_instance_id: Optional[int] = None
    aimed_distance: Optional[float] = None
    grid_index: Optional[list[int]] = None
    aim_source: Optional[AimSource] = Field(None, description="what was aimed at: a labelled object of the scene "
                                            "(aimed_instance_id) or a geometric segment (aimed_segment_id)")
    aimed_segment_id: Optional[str] = Field(None, description="the aimed segment of segments.jsonl (aim_source "
                                            "geometry)")
    aimed_box: Optional[AABB] = Field(None, description="3D box of what was aimed at (world frame)")


class Segment(Record):
    """A thing standing on a floor, found from the geometry alone (segments.jsonl, ltrrie.geometry.segments)."""

    segment_id: str = Field(description="f<floor>-s<k>")
    env_id: str
    floor_index: int
    aabb: AABB = Field(description="x/y of its raster cells, z from the floor to its top (world frame)")
    top: float = Field(description="median height of its top surface (world z)")
    area_m2: float
    thickness: float = Field(description="width of its thickest part (m)")
    cells: int = Field(description="raster cells (5 cm by default)")


class Intrinsics(Record):
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


class View(Record):
    view_id: str
    env_id: str
    viewpoint_id: str
    yaw_offset_deg: float
    aimed_instance_id: Optional[int] = None
    intrinsics: Intrinsics
    camera_to_world: Matrix4
    width: int
    height: int
    image: str = Field(description="path relative to the environment folder")
    depth: Optional[str] = None
    instances: Optional[str] = None
    floor_index: Optional[int] = None
    renderer: Optional[str] = None
    no_hit_pixels: Optional[int] = None
    instances_encoding: Optional[str] = Field(None, description="how instances/<view>.png stores ids: 'uint16' (one 16-bit channel) or 'rgb24' (8-bit RGB, id = R * 65536 + G * 256 + B) when ids exceed 65535")
    timestamp_ns: Optional[int] = None
    view_index: Optional[int] = Field(None, description="skybox views: the Matterport3DSimulator's view index 0..35 "
                                      "(heading (k mod 12) x 30 degrees, elevation (k div 12 - 1) x 30 degrees)")
    heading_deg: Optional[float] = Field(None, description="skybox views: heading from world +y towards +x")
    elevation_deg: Optional[float] = Field(None, description="skybox views: elevation, positive up")
    lab_image_name: Optional[str] = Field(None, description="skybox views: the lab's image path "
                                          "<scan>/<viewpoint>/idNN.jpg (MultiRankIt's EXTRACTED_IMGS_)")
    scale_known: bool = True
    pixel_convention: str = PIXEL_CONVENTION
    camera_frame: str = CAMERA_FRAME


class Detection(Record):
    view_id: str
    env_id: Optional[str] = None
    class_: str = Field(alias="class")
    role: Role
    bbox: BBox
    score: float
    instance_id: Optional[int] = None
    visible_fraction: Optional[float] = None
    truncated: Optional[bool] = None
    detector: Optional[str] = None
    area_px: Optional[int] = None
    visible_method: Optional[Literal["mesh", "aabb", "depth", "points"]] = Field(
        None, description="how visible_fraction was measured: mesh = ray-cast projection of the instance's own "
        "triangles; aabb = estimate from the projected 3D box (an upper bound of the projection, so a lower bound); "
        "depth = the object's samples in the box against those in front of it (boxes-only detectors: it sees only "
        "occluders inside the box, so an upper bound); points = the same with the model points a photo observes "
        "(photo folders, COLMAP models)")
    instance_source: Optional[InstanceSource] = Field(
        None, description="where instance_id comes from: scene = the scene's labels (the detector's own id); "
        "associated = detections of the environment joined across views in 3D (instances.jsonl)")
    position: Optional[Vec3] = Field(None, description="world point of the object (metres; a photo model's units "
                                     "where its scale is unknown): lifted from the depth or the model points inside "
                                     "the box, or the centre of the scene object's box")
    world_box: Optional[AABB] = Field(None, description="3D extent of the points lifted from the box (world frame)")
    instance_note: Optional[str] = Field(None, description="why a kept detection has no instance (no depth, ...)")
    not_checked: Optional[list[str]] = Field(None, description="filters that could not be applied to it, with why "
                                             "(e.g. 'occluded: no depth and no visible fraction')")


class DroppedDetection(Detection):
    reason: str
    detail: Optional[str] = None


class Instance(Record):
    """One object of an environment made by associating its detections across views (instances.jsonl)."""

    instance_id: int
    env_id: str
    class_: str = Field(alias="class", description="the most frequent class of its detections (score-weighted)")
    role: Role
    position: Vec3 = Field(description="median of its detections' points (world frame)")
    world_box: AABB = Field(description="union of its detections' lifted extents (and of its segment's box)")
    segment_id: Optional[str] = Field(None, description="the geometric segment (segments.jsonl) a receptacle lies "
                                      "in, where the floor has segments")
    views: list[str]
    detections: int
    units_per_metre: Optional[float] = Field(
        None, description="world units per metre of position and world_box where the world's scale is unknown (a "
        "photo model without --scale): the filter's estimate (filter.instances.camera_height), which scaled its "
        "metric tolerances and scales the pairing's rest margins; absent: metres")

    @model_serializer(mode="wrap")
    def _metres_unsaid(self, handler):
        out = handler(self)  # metric worlds (all but unscaled photo models) write the records as they always were
        if out.get("units_per_metre") is None:
            out.pop("units_per_metre", None)
        return out


class CandidateBox(Record):
    bbox: BBox
    class_: Optional[str] = Field(None, alias="class")
    role: Optional[Role] = None
    instance_id: Optional[int] = None
    score: Optional[float] = None
    instance_source: Optional[InstanceSource] = None


class PairSide(Record):
    view_id: str
    image: str = Field(description="path relative to the build folder")
    bbox: BBox
    class_: str = Field(alias="class")
    instance_id: Optional[int] = None
    instance_source: Optional[InstanceSource] = None
    score: Optional[float] = None
    width: Optional[int] = None
    height: Optional[int] = None
    candidates: list[CandidateBox] = Field(default_factory=list, description="the image's other boxes")


class Pair(Record):
    pair_id: str
    env_id: str
    source: Source
    target: PairSide
    receptacle: PairSide


class Annotation(Record):
    annotation_id: str
    pair_id: str
    env_id: str
    study: Optional[str] = None
    instruction: str
    annotator_hash: str
    status: Literal["pending", "accepted", "rejected"] = "pending"
    target_bbox: BBox
    receptacle_bbox: BBox
    target_instance_id: Optional[int] = None
    receptacle_instance_id: Optional[int] = None
    target_reselected: bool = False
    receptacle_reselected: bool = False
    time_on_task_s: Optional[float] = None
    qc_flags: list[str] = Field(default_factory=list)
    created_at: Optional[str] = None
    annotator: Optional[str] = Field(None, description="the same salted hash as annotator_hash")
    seconds: Optional[float] = Field(None, description="server-side time on task (= time_on_task_s)")
    target_class: Optional[str] = Field(None, description="class of the box finally chosen; null for a drawn box")
    receptacle_class: Optional[str] = None
    reselected: Optional[bool] = Field(None, description="either box was re-selected (a candidate or a drawn box)")
    origin: Optional[str] = Field(None, description="where it was collected: site or sosci")
    respondent_serial: Optional[str] = Field(None, description="SoSci: the respondent's serial (RD01_01) of the "
                                             "interview; the {serial} of the lab export's instruction ids")


class SampleSide(Record):
    view_id: str
    image: str = Field(description="path relative to the build folder")
    bbox: BBox = Field(description="the box finally chosen by the annotator")
    class_: Optional[str] = Field(None, alias="class")
    instance_id: Optional[int] = None
    reselected: bool = Field(False, description="the annotator chose another box than the proposed one")


class Sample(Record):
    sample_id: str
    annotation_id: Optional[str] = None
    pair_id: str
    instruction: str
    env_id: str
    source: str
    split: Optional[Literal["train", "val", "test"]] = None
    target: SampleSide
    receptacle: SampleSide
    annotator_hash: Optional[str] = None
    study: Optional[str] = None
    time_on_task_s: Optional[float] = None
    qc_flags: list[str] = Field(default_factory=list)
    respondent_serial: Optional[str] = Field(None, description="the annotation's respondent_serial (SoSci RD01_01)")


# Records whose JSON Schema is written to schemas/<name>.schema.json
SCHEMA_RECORDS: dict[str, type[Record]] = {
    "scene": Scene,
    "scene_object": SceneObject,
    "floor": Floor,
    "viewpoint": Viewpoint,
    "segment": Segment,
    "view": View,
    "detection": Detection,
    "dropped_detection": DroppedDetection,
    "instance": Instance,
    "pair": Pair,
    "annotation": Annotation,
    "sample": Sample,
}
