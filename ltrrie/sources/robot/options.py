"""The options of the built-in robot ingesters, one model each: ``ltrrie ingest KIND``'s flags and a build config's
``robot[].options`` both come from it, defaults and help texts included. Kept apart from the readers (MCAP,
pycolmap, OpenCV) so the command line builds its flags without importing them."""
from __future__ import annotations

from typing import Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ltrrie.core.options import PATH


class IngesterOptions(BaseModel):
    """An ingester's own settings (none here); each ingester's ``Options`` subclasses it."""

    model_config = ConfigDict(extra="forbid")


class McapIngestOptions(IngesterOptions):
    """A robot log (MCAP; ROS 1 bag, ROS 2 bag): topics, frames, and which frames are kept (keyframes)."""

    image_topic: Optional[str] = Field(None, description="colour image topic; unset: the one camera's Image or "
                                       "CompressedImage topic (raw before /compressed; among several, HSR's head "
                                       "camera)")
    camera_info_topic: Optional[str] = Field(None, description="CameraInfo topic; unset: camera_info beside the "
                                             "image topic, else found by type in its namespace")
    depth_topic: Optional[str] = Field(None, description="registered depth image topic (16UC1 mm or 32FC1 m); unset: "
                                       "the depth image topic of the colour camera's sensor (registered, raw first), "
                                       "if any; '' (--no-depth): none")
    frame: Optional[str] = Field(None, description="world frame of the poses; unset: map, else odom, else the tf "
                                 "tree's root")
    camera_frame: Optional[str] = Field(None, description="camera (optical) frame, when the image headers name the "
                                        "wrong one")
    blur_threshold: float = Field(30.0, ge=0, description="drop frames whose variance of Laplacian is below this "
                                  "(0: keep blurred frames)")
    min_translation: float = Field(0.3, ge=0, description="keep a frame only if it moved this far (metres) from the "
                                   "last kept one ...")
    min_rotation: float = Field(15.0, ge=0, description="... or turned this much (degrees). 0 and 0 keep every sharp "
                                "frame")
    stops: Optional[str] = Field(None, json_schema_extra=PATH, description="keep only frames at these stop points: a file of JSON [{id, x, "
                                 "y, yaw_deg: [..]}] or lines 'x y [yaw_deg ...]' in the world frame")
    stop_radius: float = Field(0.3, gt=0, description="metres from a stop point")
    stop_yaw_tolerance: float = Field(10.0, gt=0, description="degrees from a stop's yaw")


class PhotosOptions(IngesterOptions):
    """A folder of overlapping photos, posed with pycolmap on the CPU."""

    scale: Optional[float] = Field(None, gt=0, description="metres per model unit; unset: scale unknown, recorded in "
                                   "the views")
    matcher: Literal["auto", "exhaustive", "sequential"] = Field(
        "auto", description="feature matching (auto: exhaustive up to 120 photos, else sequential)")
    camera_model: str = Field("SIMPLE_RADIAL", description="COLMAP camera model to estimate (undistorted to PINHOLE "
                              "after)")
    upright: bool = Field(True, description="turn the mean camera up to +Z (--no-upright: keep COLMAP's orientation)")
    threads: int = Field(-1, description="CPU threads of feature extraction and matching (-1: all; the result is the "
                         "same with any number)")
    mapping_threads: int = Field(1, description="CPU threads of COLMAP's mapping (-1: all): more are faster on large "
                                 "folders, but then which photos register, and their poses, vary run to run")
    max_features: int = Field(8192, ge=1, description="SIFT features per photo")
    verbose: bool = Field(False, description="show COLMAP's own log")

    @field_validator("threads", "mapping_threads")
    @classmethod
    def _threads(cls, v: int) -> int:
        if v == 0 or v < -1:
            raise ValueError(f"{v}: a number of threads is -1 (all) or at least 1")
        return v


class ColmapOptions(IngesterOptions):
    """An existing COLMAP reconstruction and its images."""

    scale: Optional[float] = Field(None, gt=0, description="metres per model unit; unset: from an export-colmap "
                                   "marker, else unknown")
