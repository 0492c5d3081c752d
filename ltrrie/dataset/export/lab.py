"""DATASET/lab/: a drop-in ``data/`` folder for the DM2RM lab's training code (keio-smilab24/RelaX-Former).

Everything their scripts read, at the paths they read it (relative to their repository root, so ``lab/data`` is
their ``data``), for the HM3D-FC (``hm3d``) and MP3D-FC (``ltrpo``) parts; the facts and their sources are in
lab/README.md and in the README's "Training with the lab's code".

- ``data/hm3d/hm3d_dataset/hm3d_database.json``, ``data/ltrpo_dataset/ltrpo_database.json``: every split, two
  records per instruction (``<target>`` then ``<destination>``), the fields of their ``create_database_json.py``
  (``instruction_id`` ``{env}_target_{img}_to_dest_{img}_{serial}``, the serial a SoSci respondent's ``RD01_01``
  where the instruction has one, ``mode``, ``instruction``, ``gpt3_embeddings`` (where their GPT step saves it),
  ``gt_bbox_id`` ``["image_{env}_{img}"]``, ``image_path``, ``environment`` (the bare scene id),
  ``full_image_feature_path``, ``full_image_feature_path_2d``, ``other``: this dataset's record) and the
  "no LLM output" values their loader accepts: ``instruction_chatgpt`` and ``llm_data.destination`` /
  ``llm_data.modified_instruction`` ``NA``. ``hm3d_database_no_gpt.json``: the same without those (what their
  ``save_openai_api_results.py`` reads).
- what their ``create_dataset_per_env`` writes from it: ``{hm3d,ltrpo}_{split}_{env}.json`` for split ``train``
  (env ``train``), ``val_unseen`` and ``test`` (env = a gallery group: scene ids joined by ``-``), sorted by
  instruction_id; in val_unseen / test ``gt_bbox_id`` (and the aligned ``image_path`` and feature paths) lists every
  image of the group showing the same instance (this dataset's ``relevant_image_ids``, the annotated one first), in
  train exactly one. ``eval_features_{split}_{env}_bbox_list.json`` (``{"bboxId_list": [...]}``, the gallery:
  every image of the group, sorted; HM3D under ``data/hm3d/eval_features/``, MP3D under ``data/eval_features/``)
  and ``{hm3d,ltrpo}_{split}_id2path.json``.
- the images at the ``image_path`` given: HM3D ``data/hm3d/ltrrie/{split}/{env}/raw/{img}.jpg``, MP3D
  ``data/EXTRACTED_IMGS_/{env}/{img}.jpg`` (their MP3D code derives the image path from the feature path), linked
  (or copied) from the BUILD, re-encoded as JPEG (quality 95) where the BUILD image is not one. MP3D views of the
  panoramas (a ``lab_image_name`` ``<scan>/<pano>/idNN.jpg``: the ``skybox`` renderer) are where the lab's are:
  ``data/EXTRACTED_IMGS_/{env}/{pano}/idNN.jpg``, id ``image_{env}_{pano}_idNN`` (their env / waypoint / view
  split on ``_``), features ``data/image_features/{env}/{pano}/idNN.npy`` (and ``_2d``, the LLaVA and GPT-4V
  paths by their replaces); rendered MP3D meshes keep ``{env}/{img}``.
- ``ids.json``: ``{"images": {lab gt_bbox_id: image_id}, "instructions": {lab instruction_id: instruction_id}}``;
  ``environments.json``: the env lists of each split for their ``envs_dict`` and ``main.py``;
  ``finish.py``: fills the per-split files from their own steps' outputs and stacks the eval features; README.md.

Ids follow :mod:`ltrrie.dataset.lab_ids`. Instructions of other sources (robot logs, photos) are not in the tree:
their code reads HM3D-FC and MP3D-FC only; lab/README.md counts them.
"""
from __future__ import annotations

import json
import os
import shutil
from collections import defaultdict
from pathlib import Path

from ltrrie.core import layout
from ltrrie.core.errors import InputError
from ltrrie.core.io import atomic_write_text, default_file_mode, write_json
from ltrrie.dataset.export.dataset import DatasetRecords
from ltrrie.dataset.lab_ids import image_ids, instruction_serials, mp3d_view_name

DIR = "lab"
CARD_LINE = ("`lab/`: a `data/` folder for the lab's training code (RelaX-Former): database and per-split JSON "
             "(two records per instruction, `<target>` and `<destination>` modes), gallery id lists, the images, "
             "`ids.json` (lab id -> this dataset's id); `lab/README.md` says which of their steps to run.")
NA = "NA"
MODES = (("<target>", "target", "targ"), ("<destination>", "receptacle", "dest"))
LAB_SPLIT = {"train": "train", "val": "val_unseen", "test": "test"}


class Part:
    """Where one dataset (hm3d / ltrpo) keeps its files; paths relative to lab/ (= their repository root)."""

    def __init__(self, name: str):
        self.name = name
        self.hm3d = name == "hm3d"
        base = "data/hm3d" if self.hm3d else "data"
        self.dataset_dir = "data/hm3d/hm3d_dataset" if self.hm3d else "data/ltrpo_dataset"
        self.eval_dir = f"{base}/eval_features"
        self.features = f"{base}/image_features"
        self.features_2d = f"{base}/image_features_2d"
        self.gpt3 = f"{base}/gpt3_embeddings"

    def image_path(self, lab_split: str, env: str, img: str) -> str:
        if self.hm3d:
            return f"data/hm3d/ltrrie/{lab_split}/{env}/raw/{img}.jpg"
        return f"data/EXTRACTED_IMGS_/{env}/{img}.jpg"

    def gpt4v(self, image_path: str, feature_path: str) -> str:
        """Their edit_gpt4v_embedding_path.py rule."""
        if self.hm3d:
            return feature_path.replace("image_features", "gpt4v_embeddings")
        return image_path.replace("EXTRACTED_IMGS_", "gpt4v_embeddings").replace(".jpg", ".npy")

    def file(self, lab_split: str, env: str) -> str:
        return f"{self.dataset_dir}/{self.name}_{lab_split}_{env}.json"

    def bbox_list(self, lab_split: str, env: str) -> str:
        return f"{self.eval_dir}/eval_features_{lab_split}_{env}_bbox_list.json"


PARTS = {"hm3d": Part("hm3d"), "mp3d": Part("ltrpo")}


def _scene(build: Path, env_id: str) -> dict:
    try:
        return json.loads((layout.env_dir(build, env_id) / layout.SCENE_JSON).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


class LabTree:
    """The lab tree of one export, in memory: files (path -> JSON), images (lab path -> ImageEntry), id maps."""

    def __init__(self, data: DatasetRecords):
        self.data = data
        self.files: dict[str, object] = {}
        self.images: dict[str, object] = {}
        self.ids = {"images": {}, "instructions": {}}
        self.environments: dict[str, dict[str, list[str]]] = {}
        self.left_out: dict[str, int] = defaultdict(int)
        self.counts: dict[str, dict] = {}
        env_views: dict[str, set] = defaultdict(set)
        for e in data.images.values():
            env_views[e.env_id].add(e.view_id)
        self.lab_img = {env: image_ids(views) for env, views in env_views.items()}
        self.lab_view = self._lab_views()
        self.lab_env = data.lab_env
        self.scenes = {env: _scene(data.build, env) for env in env_views}
        self.serials = instruction_serials((r["instruction_id"], data.respondent_serial.get(r["sample_id"]))
                                           for r in data.all_records())
        self._build()

    def _lab_views(self) -> dict[str, tuple[str, str]]:
        """image_id -> (waypoint, view) of the MP3D images named as the lab's (views with a lab_image_name)."""
        out: dict[str, tuple[str, str]] = {}
        taken: dict[tuple, str] = {}
        for image_id, e in sorted(self.data.images.items()):
            if e.source != "mp3d" or not e.lab_image_name:
                continue
            name = mp3d_view_name(e.lab_image_name)
            views = layout.env_dir(self.data.build, e.env_id) / layout.VIEWS
            if name is None:
                raise InputError(views, f"view {e.view_id}: lab_image_name {e.lab_image_name!r} is not "
                                 "<scan>/<pano>/idNN.jpg")
            if (e.env_id, name) in taken:
                raise InputError(views, f"views {taken[(e.env_id, name)]} and {e.view_id} have the same lab image "
                                 f"name {e.lab_image_name}")
            taken[(e.env_id, name)] = e.view_id
            out[image_id] = name
        return out

    # ids and paths of one image
    def _name(self, image_id: str) -> tuple[str, str, str]:
        """(env, id part, path part): ``{img}`` twice, or the lab's MP3D ``{pano}_{idNN}`` and ``{pano}/{idNN}``."""
        e = self.data.images[image_id]
        env = self.lab_env[e.env_id]
        if image_id in self.lab_view:
            waypoint, view = self.lab_view[image_id]
            return env, f"{waypoint}_{view}", f"{waypoint}/{view}"
        img = self.lab_img[e.env_id][e.view_id]
        return env, img, img

    def gt_id(self, image_id: str) -> str:
        env, key, _ = self._name(image_id)
        return f"image_{env}_{key}"

    def paths(self, part: Part, image_id: str) -> dict:
        env, _, rel = self._name(image_id)
        image = part.image_path(LAB_SPLIT[self.data.images[image_id].split], env, rel)
        feat = f"{part.features}/{env}/{rel}.npy"
        return {"img_path": image, "full_image_feature_path": feat,
                "full_image_feature_path_2d": f"{part.features_2d}/{env}/{rel}.npy",
                "gpt4v_embeddings": part.gpt4v(image, feat)}

    def _records(self, part: Part, rec: dict) -> list[dict]:
        env = self.lab_env[rec["env_id"]]
        t_img = self.lab_img[rec["env_id"]][rec["target"]["view_id"]]
        r_img = self.lab_img[rec["env_id"]][rec["receptacle"]["view_id"]]
        serial = self.serials[rec["instruction_id"]]
        iid = f"{env}_target_{t_img}_to_dest_{r_img}_{serial}"
        if iid in self.ids["instructions"]:
            raise InputError(self.data.build, f"lab instruction id {iid} names two instructions")
        self.ids["instructions"][iid] = rec["instruction_id"]

        def side(s: dict) -> dict:
            return {"label": s["class"], "bbox": s["bbox"], "instance_id": s["instance_id"],
                    "image_id": s["image_id"], "gt_bbox_id": self.gt_id(s["image_id"]),
                    "image_path": self.paths(part, s["image_id"])["img_path"], "reselected": s["reselected"]}

        other = {"split": rec["split"], "original_split": self.scenes.get(rec["env_id"], {}).get("split_hint"),
                 "source": rec["source"], "env_id": rec["env_id"], "gallery_id": rec.get("gallery_id"),
                 "instruction_id": rec["instruction_id"], "sample_id": rec["sample_id"], "pair_id": rec["pair_id"],
                 "annotator": rec["annotator"], "respondent_serial": self.data.respondent_serial.get(rec["sample_id"]),
                 "targ": side(rec["target"]), "dest": side(rec["receptacle"])}
        out = []
        for mode, key, _ in MODES:
            p = self.paths(part, rec[key]["image_id"])
            out.append({
                "instruction_id": iid, "mode": mode, "instruction": rec["instruction"],
                "gpt3_embeddings": f"{part.gpt3}/{env}/target_{t_img}_to_dest_{r_img}_{serial}.npy",
                "gt_bbox_id": [self.gt_id(rec[key]["image_id"])], "image_path": [p["img_path"]],
                "environment": env, "full_image_feature_path": [p["full_image_feature_path"]],
                "full_image_feature_path_2d": [p["full_image_feature_path_2d"]],
                "instruction_chatgpt": NA, "llm_data": {"destination": NA, "modified_instruction": NA},
                "other": other,
            })
        return out

    def _expanded(self, part: Part, item: dict, rec: dict, key: str) -> dict:
        """A val/test record: every image of the group showing the instance, the annotated one first."""
        side = rec[key]
        rel = [side["image_id"]] + [i for i in side["relevant_image_ids"] if i != side["image_id"]]
        ps = [self.paths(part, i) for i in rel]
        return {**item, "gt_bbox_id": [self.gt_id(i) for i in rel], "image_path": [p["img_path"] for p in ps],
                "full_image_feature_path": [p["full_image_feature_path"] for p in ps],
                "full_image_feature_path_2d": [p["full_image_feature_path_2d"] for p in ps]}

    def _build(self) -> None:
        data = self.data
        for source, part in PARTS.items():
            database: list[dict] = []
            per_file: dict[tuple[str, str], list[dict]] = defaultdict(list)
            for split in ("train", "val", "test"):
                lab_split = LAB_SPLIT[split]
                for rec in data.records.get(split, []):
                    if rec["source"] != source:
                        continue
                    items = self._records(part, rec)
                    database += items
                    env = "train" if split == "train" else rec["gallery_id"]
                    if split != "train":
                        items = [self._expanded(part, it, rec, key) for it, (_, key, _) in zip(items, MODES)]
                    per_file[(lab_split, env)] += items
            if not database:
                continue
            database.sort(key=lambda r: r["instruction_id"])  # stable: <target> before <destination>
            self.files[f"{part.dataset_dir}/{part.name}_database.json"] = database
            if part.hm3d:
                self.files[f"{part.dataset_dir}/hm3d_database_no_gpt.json"] = [
                    {k: v for k, v in r.items() if k not in ("instruction_chatgpt", "llm_data")} for r in database]
            envs = {"train": ["train"], "val_unseen": [], "test": []}
            for split in ("val", "test"):
                envs[LAB_SPLIT[split]] = [g for g, d in data.groups(split).items() if d["source"] == source]
            self.environments[part.name] = {"val_unseen": envs["val_unseen"], "test": envs["test"]}
            counts = {}
            for lab_split, names in envs.items():
                id2path: dict[str, dict] = {}
                for env in names:
                    items = sorted(per_file.get((lab_split, env), []), key=lambda r: r["instruction_id"])
                    if len(part.file(lab_split, env)) > 240:
                        raise InputError(part.file(lab_split, env), "a group's environment id makes the file name "
                                         "too long: give fewer environments per group (--targets groups)")
                    self.files[part.file(lab_split, env)] = items
                    if lab_split == "train":
                        images = sorted({i for r in data.records["train"] if r["source"] == source
                                         for i in (r["target"]["image_id"], r["receptacle"]["image_id"])})
                    else:
                        members = set(data.groups({"val_unseen": "val", "test": "test"}[lab_split])[env]
                                      ["environments"])
                        images = sorted(i for i, e in data.images.items() if e.env_id in members)
                        self.files[part.bbox_list(lab_split, env)] = {
                            "bboxId_list": sorted(self.gt_id(i) for i in images)}
                    for i in images:
                        gid = self.gt_id(i)
                        id2path[gid] = {**self.paths(part, i), "pseudo_gt": []}
                        self.ids["images"][gid] = i
                        self.images[self.paths(part, i)["img_path"]] = data.images[i]
                    counts.setdefault(lab_split, {"files": 0, "records": 0, "images": 0})
                    counts[lab_split]["files"] += 1
                    counts[lab_split]["records"] += len(items)
                    counts[lab_split]["images"] += len(images)
                self.files[f"{part.dataset_dir}/{part.name}_{lab_split}_id2path.json"] = dict(sorted(id2path.items()))
            self.counts[part.name] = counts
        for recs in data.records.values():
            for r in recs:
                if r["source"] not in PARTS:
                    self.left_out[r["source"]] += 1


def _place_image(e, dst: Path) -> str:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if e.src.suffix.lower() not in (".jpg", ".jpeg"):
        from PIL import Image

        with Image.open(e.src) as im:
            im.convert("RGB").save(dst, "JPEG", quality=95)
        os.chmod(dst, default_file_mode())
        return "jpeg"
    if (e.src.stat().st_mode & 0o777) == default_file_mode():
        try:
            os.link(e.src, dst)
            return "hardlink"
        except OSError:
            pass
    shutil.copyfile(e.src, dst)
    os.chmod(dst, default_file_mode())
    return "copy"


def write(data: DatasetRecords, out: Path) -> list[str]:
    import sys

    from ltrrie.dataset.export import lab_readme

    tree = LabTree(data)
    warnings = lab_readme.empty_lists(tree) + lab_readme.too_long(tree)
    for w in warnings:
        print(f"lab export: warning: {w}", file=sys.stderr)
    root = out / DIR
    files = []
    for rel, obj in sorted(tree.files.items()):
        write_json(root / rel, obj, indent=2)
        files.append(f"{DIR}/{rel}")
    methods = set()
    for rel, e in sorted(tree.images.items()):
        methods.add(_place_image(e, root / rel))
    write_json(root / "ids.json", {k: dict(sorted(v.items())) for k, v in tree.ids.items()})
    write_json(root / "environments.json", tree.environments)
    atomic_write_text(root / "finish.py", lab_readme.finish_script())
    atomic_write_text(root / "README.md", lab_readme.readme(tree, sorted(methods), warnings))
    files += [f"{DIR}/ids.json", f"{DIR}/environments.json", f"{DIR}/finish.py", f"{DIR}/README.md"]
    return files
