"""``skybox``: the Matterport3DSimulator's discretized views of each panorama, from the scan's skybox photos
(scenes of the ``mp3d-panoramas`` source; conventions in :mod:`ltrrie.sources.formats.skybox`).

Each viewpoint (a connectivity panorama) gives the views its ``views`` option asks for: ``aimed`` (default, the
paper's three): the level view (elevation 0) whose heading is nearest the viewpoint's aim, and the level views two
heading steps (60 degrees) left and right of it; ``level``: the 12 level views; ``all``: the 36; ``view_indices``: the
listed indices. A viewpoint without an aim (nothing to aim at in sight) gives its 12 level views under
``aimed`` and is counted (``aim_fallback_level``). View ids are ``<pano>_idNN`` and ``lab_image_name`` is
``<scan>/<pano>/idNN.jpg``, the lab's ``EXTRACTED_IMGS_`` path; every view record carries ``view_index``,
``heading_deg``, ``elevation_deg``, the simulator's ``camera_to_world`` and intrinsics (640 x 480, vertical FOV 60
degrees, unless the options say otherwise).

Colour: one bilinear cube-map lookup per pixel in the panorama's faces (:mod:`.skybox_lookup`, compiled). Instance
ids and depth where the scan has its segmentation mesh: ray cast from the same camera (the photos and the mesh share
the world frame), ids by default (``instances: auto``), depth on request (``depth_from_mesh: true``); a view without
depth writes no depth file.
"""
from __future__ import annotations

from typing import Literal, Optional

import numpy as np
from pydantic import Field, field_validator

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.records import Intrinsics, View, Viewpoint
from ltrrie.sources.formats import skybox as sb
from ltrrie.stages.render.base import Backend, BackendOptions, RenderResult
from ltrrie.stages.render.skybox_lookup import lookup

AIM_STEPS = (0, -2, 2)  # the aimed view, 60 degrees left (heading - 60), 60 degrees right (heading + 60)


class SkyboxOptions(BackendOptions):
    views: Literal["aimed", "level", "all"] = Field(
        "aimed", description="aimed: the level view nearest the viewpoint's aim and the level views 60 degrees left "
        "and right (the paper's three); level: the 12 level views; all: the 36")
    view_indices: Optional[list[int]] = Field(
        None, description="exactly these view indices (0..35; heading (k mod 12) x 30, elevation (k div 12 - 1) x 30) "
        "of every viewpoint, instead of `views`")
    width: int = Field(sb.VIEW_WIDTH, ge=8, le=8192, description="view width (the simulator's R2R/REVERIE setting)")
    height: int = Field(sb.VIEW_HEIGHT, ge=8, le=8192, description="view height")
    vfov_deg: float = Field(sb.VIEW_VFOV_DEG, gt=1, lt=179, description="vertical field of view (degrees)")
    skybox: Literal["auto", "faces", "small"] = Field(
        "auto", description="auto: the six _sami faces where all are there, else the _skybox_small strip; faces or "
        "small: only that kind")
    instances: Literal["auto", "mesh", "none"] = Field(
        "auto", description="instance ids by ray casting the segmentation mesh: auto where the scan has one, mesh: "
        "required, none: not rendered")
    depth_from_mesh: bool = Field(False, description="depth by ray casting the segmentation mesh (needs it)")

    @field_validator("view_indices")
    @classmethod
    def _indices(cls, v):
        if v is not None:
            bad = [k for k in v if not 0 <= k < sb.VIEW_COUNT]
            if bad or not v or len(set(v)) != len(v):
                raise ValueError(f"view indices must be distinct, in 0..{sb.VIEW_COUNT - 1}, got {v}")
        return v

    def intrinsics(self) -> dict:
        return sb.view_intrinsics(self.width, self.height, self.vfov_deg)


def _wrap180(a: float) -> float:
    a = (a + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


def indices_for(vp: Viewpoint, opts: SkyboxOptions) -> tuple[list[int], bool]:
    """The view indices of a viewpoint, and whether ``aimed`` fell back to the level views (no aim)."""
    if opts.view_indices is not None:
        return list(opts.view_indices), False
    if opts.views == "all":
        return list(range(sb.VIEW_COUNT)), False
    level = [sb.view_index(h, 0) for h in range(sb.HEADING_COUNT)]
    if opts.views == "level":
        return level, False
    if vp.aimed_instance_id is None and vp.aimed_segment_id is None:
        return level, True
    step = sb.nearest_heading_step(vp.yaw_deg)
    return [sb.view_index(step + s, 0) for s in AIM_STEPS], False


def plan_views(viewpoints: list[Viewpoint], opts: SkyboxOptions, scan: str, backend: str = "skybox"):
    """(view records without pixels, counts) of the viewpoints, in viewpoint order."""
    K = opts.intrinsics()
    views, fallback = [], 0
    for vp in viewpoints:
        ks, fell_back = indices_for(vp, opts)
        fallback += int(fell_back)
        # yaw offsets are from the aimed view
        ref_yaw = sb.yaw_of_heading(sb.nearest_heading_step(vp.yaw_deg) * sb.STEP_DEG)
        for k in ks:
            h, e = sb.view_heading_elevation(k)
            T = sb.view_camera_to_world(h, e, vp.position)
            vid = f"{vp.viewpoint_id}_id{k:02d}"
            views.append(View(
                view_id=vid, env_id=vp.env_id, viewpoint_id=vp.viewpoint_id,
                yaw_offset_deg=round(_wrap180(sb.yaw_of_heading(h) - ref_yaw), 6),
                aimed_instance_id=vp.aimed_instance_id, intrinsics=Intrinsics(**K),
                camera_to_world=[[float(x) for x in row] for row in T], width=opts.width, height=opts.height,
                image=f"{layout.IMAGES_DIR}/{vid}.jpg", floor_index=vp.floor_index, renderer=backend,
                view_index=k, heading_deg=h, elevation_deg=e,
                lab_image_name=f"{scan}/{vp.viewpoint_id}/{sb.lab_image_name(k)}"))
    return views, {"aim_fallback_level": fallback}


class SkyboxBackend(Backend):
    """Built once per environment from a LoadedScene of the ``mp3d-panoramas`` source."""

    name = "skybox"
    Options = SkyboxOptions
    plans_views = True

    def setup(self) -> None:
        loaded = self.loaded
        panos = loaded.extras.get("panoramas")
        if panos is None:
            raise InputError(loaded.record.files.get("connectivity", loaded.record.env_id),
                             f"the skybox renderer needs a scan of the mp3d-panoramas source; "
                             f"{loaded.record.env_id} was read by {loaded.record.reader or loaded.record.source}")
        self.panoramas = {p.pano.image_id: p for p in panos}
        self.scan = loaded.record.scene_id
        o = self.options
        has_mesh = len(loaded.color.faces) > 0  # the segmentation mesh
        has_ids = loaded.semantic is not None  # ... and its segments' objects (the .house)
        if (o.instances == "mesh" and not has_ids) or (o.depth_from_mesh and not has_mesh):
            need = "instances: mesh" if o.instances == "mesh" and not has_ids else "depth_from_mesh"
            raise InputError(loaded.record.files.get("connectivity", self.scan),
                             f"{need} needs the segmentation mesh house_segmentations/{self.scan}.ply"
                             f"{' and the .house file' if need != 'depth_from_mesh' else ''}, which the scan does "
                             f"not have")
        self.renders_instances = has_ids and o.instances != "none"
        self._mesh = None
        if self.renders_instances or o.depth_from_mesh:
            from ltrrie.stages.render.raycast import RaycastBackend

            self._mesh = RaycastBackend(loaded)  # the colour mesh of these scenes is the segmentation mesh
        self._faces_of: Optional[str] = None
        self._faces: Optional[np.ndarray] = None
        self._out: Optional[np.ndarray] = None

    def plan(self, viewpoints: list[Viewpoint]):
        """(views, counts) of the viewpoints (:func:`plan_views`)."""
        unknown = [vp.viewpoint_id for vp in viewpoints if vp.viewpoint_id not in self.panoramas]
        if unknown:
            raise InputError(self.loaded.record.files.get("connectivity", self.scan),
                             f"viewpoint(s) {unknown[:3]} are not panoramas of {self.scan} with a skybox "
                             f"(viewpoints.jsonl from another scan, or written before the skyboxes changed?)")
        return plan_views(viewpoints, self.options, self.scan, self.name)

    def faces(self, pano: str) -> np.ndarray:
        """The (6, N, N, 3) faces of a panorama (the last one read is kept: views come grouped by viewpoint)."""
        if self._faces_of != pano:
            src = self.panoramas[pano]
            self._faces = sb.read_skybox(src.skybox, self.options.skybox)
            self._faces_of = pano
        return self._faces

    def pose(self, pano: str) -> np.ndarray:
        return self.panoramas[pano].pano.pose

    def render_view(self, view: View) -> RenderResult:
        K = view.intrinsics.model_dump()
        T = np.asarray(view.camera_to_world, dtype=np.float64)
        faces = self.faces(view.viewpoint_id)
        H, W = int(K["height"]), int(K["width"])
        rgb = lookup(faces, self.pose(view.viewpoint_id), T, K, out=np.empty((H, W, 3), np.uint8))
        depth, ids, misses = None, None, 0
        if self._mesh is not None:
            r = self._mesh.render(K, T, rgb=False, instances=self.renders_instances)
            ids = r.instances
            misses = r.no_hit_pixels
            if self.options.depth_from_mesh:
                depth = r.depth
        return RenderResult(rgb=rgb, depth=depth, instances=ids, no_hit_pixels=int(misses) if depth is not None else 0)

    def render(self, intrinsics: dict, camera_to_world) -> RenderResult:
        """A view at any pose at the position of one of the panoramas (the nearest, within 1 cm)."""
        T = np.asarray(camera_to_world, dtype=np.float64)
        pano = min(self.panoramas, key=lambda p: float(np.linalg.norm(self.pose(p)[:3, 3] - T[:3, 3])))
        if np.linalg.norm(self.pose(pano)[:3, 3] - T[:3, 3]) > 0.01:
            raise InputError(self.scan, f"no panorama at {T[:3, 3].round(3).tolist()}: a skybox view is seen from "
                                        f"its panorama's position")
        view = View(view_id="x", env_id=self.loaded.record.env_id, viewpoint_id=pano, yaw_offset_deg=0.0,
                    intrinsics=Intrinsics(**intrinsics), camera_to_world=T.tolist(), width=int(intrinsics["width"]),
                    height=int(intrinsics["height"]), image="x")
        return self.render_view(view)

