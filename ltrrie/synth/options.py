"""The options of the demo homes: which homes ``ltrrie.synth.demo.generate`` writes. The build config's ``demo:``
section (:class:`ltrrie.run.config.DemoSource`) and ``ltrrie demo-scenes``'s flags both come from these models.
Kept apart from the generators so the command line builds its flags without importing them."""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class DemoHomes(BaseModel):
    """How many homes of each layout, and how big."""

    model_config = ConfigDict(extra="forbid")
    hm3d: int = Field(2, ge=0, description="HM3D-layout homes")
    mp3d: int = Field(1, ge=0, description="MP3D-layout homes")
    size: Literal["small", "large"] = Field("small", description="small: fast test homes (512 px textures); large: "
                                            "about 1M triangles, 2048 px textures")


class DemoPanoramas(BaseModel):
    """The MP3D homes in the Matterport3DSimulator's layout (skybox panoramas) instead of habitat's."""

    model_config = ConfigDict(extra="forbid")
    mp3d_panoramas: bool = Field(False, description="write the MP3D homes as the simulator's skybox panoramas at "
                                 "connectivity viewpoints (for `scan --source mp3d-panoramas` and `render --backend "
                                 "skybox`) instead of the habitat layout")
    skybox_size: int = Field(1024, ge=8, description="--mp3d-panoramas: skybox face size in pixels (the release's)")
    panoramas_per_floor: int = Field(6, ge=1, description="--mp3d-panoramas: panoramas per storey, at least 2 m "
                                     "apart (one more per home is an excluded duplicate)")


class DemoLayout(BaseModel):
    """Which of Matterport3D's two mesh layouts the MP3D homes are written in."""

    model_config = ConfigDict(extra="forbid")
    mp3d_layout: Literal["habitat", "v1"] = Field(
        "habitat", description="habitat: OUT/mp3d/<scan>/ (<scan>.glb, .house, _semantic.ply); v1: the original "
        "release's OUT/mp3d/v1/scans/<scan>/ (matterport_mesh/<id>/<id>.obj with .mtl and JPEG textures, "
        "house_segmentations/<scan>.house and .ply); --mp3d-panoramas writes v1/scans/<scan>/ with skybox images "
        "instead of the mesh")
