"""``owlv2``: open-vocabulary detection with OWLv2 (``transformers``), prompted with the vocabulary's class names.

Weights come from a local folder or the local Hugging Face cache only (``local_files_only=True``): nothing is
downloaded at run time. Needs the ``owlv2`` extra (torch, transformers).

Box conversion: the OWLv2 processor pads each image at the bottom and right to a square of side max(W, H) before
resizing, so the predicted boxes (centre x, centre y, width, height, relative to that square) become pixels of the
original image by multiplying by max(W, H), then clipping to the image.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
from pydantic import Field

from ltrrie.core.errors import LtrrieError, require
from ltrrie.core.options import PATH, PATH_OR_ID
from ltrrie.core.records import Detection, Scene
from ltrrie.stages.detect.base import Detector, DetectorOptions, ViewData


class Owlv2Options(DetectorOptions):
    model: str = Field("google/owlv2-base-patch16-ensemble", json_schema_extra=PATH_OR_ID,
                       description="a local folder (save_pretrained layout) or a model id in the local HF cache")
    cache_dir: Optional[str] = Field(None, json_schema_extra=PATH, description="HF cache folder (default: the usual one)")
    classes: Optional[list[str]] = Field(None, description="names to prompt (each mapped to the vocabulary); "
                                         "default: every vocabulary class")
    prompt: str = Field("a photo of a {}", description="prompt template; {} is the class name")
    threshold: float = Field(0.2, ge=0, le=1, description="minimum score")
    nms_iou: float = Field(0.5, gt=0, le=1, description="per-class non-maximum suppression IoU")
    max_per_image: int = Field(50, ge=1)
    batch_size: int = Field(4, ge=1)
    device: str = Field("auto", description="auto (cuda when available), cpu, cuda, cuda:1, ...")


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression, highest score first."""
    order = np.argsort(-scores, kind="stable")
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    keep = []
    while len(order):
        i = order[0]
        keep.append(i)
        rest = order[1:]
        xx0 = np.maximum(boxes[i, 0], boxes[rest, 0])
        yy0 = np.maximum(boxes[i, 1], boxes[rest, 1])
        xx1 = np.minimum(boxes[i, 2], boxes[rest, 2])
        yy1 = np.minimum(boxes[i, 3], boxes[rest, 3])
        inter = np.clip(xx1 - xx0, 0, None) * np.clip(yy1 - yy0, 0, None)
        order = rest[inter / np.maximum(area[i] + area[rest] - inter, 1e-9) <= iou]
    return np.array(keep, dtype=int)


def boxes_to_pixels(pred_boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 4) centre-size boxes relative to the padded square -> xyxy pixels of the W x H original, clipped."""
    side = float(max(width, height))
    cx, cy, w, h = (pred_boxes[:, k] * side for k in range(4))
    out = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, width)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, height)
    return out


def resolve_classes(names: Optional[list[str]]) -> list[tuple[str, str, str]]:
    """(prompt name, vocabulary class, role) per query; names that map to no class are an error."""
    from ltrrie import vocab

    if names is None:
        return [(c, c, vocab.role(c)) for c in vocab.targets() + vocab.receptacles()]
    out, bad = [], []
    for n in names:
        cls, role = vocab.lookup(n)
        if cls is None:
            bad.append(n)
        else:
            out.append((n, cls, role))
    if bad:
        raise LtrrieError(f"owlv2: classes not in the vocabulary: {bad}")
    return out


class Owlv2Detector(Detector):
    name = "owlv2"
    Options = Owlv2Options

    def setup(self) -> None:
        self.queries = resolve_classes(self.options.classes)
        self._model = None

    def load(self):
        if self._model is None:
            torch = require("torch", "owlv2", "the owlv2 detector")
            transformers = require("transformers", "owlv2", "the owlv2 detector")
            o = self.options
            try:
                processor = transformers.Owlv2Processor.from_pretrained(o.model, cache_dir=o.cache_dir,
                                                                        local_files_only=True)
                model = transformers.Owlv2ForObjectDetection.from_pretrained(o.model, cache_dir=o.cache_dir,
                                                                             local_files_only=True)
            except (OSError, ValueError) as e:
                raise LtrrieError(
                    f"owlv2: weights '{o.model}' are not on this machine (nothing is downloaded at run time): save "
                    f"them with save_pretrained into a folder and pass --options model=FOLDER, or fill the local "
                    f"Hugging Face cache first ({type(e).__name__}: {str(e).splitlines()[0][:200]})") from None
            device = o.device if o.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
            self._torch, self._processor = torch, processor
            self._model = model.to(device).eval()
            self._device = device
        return self._model

    def detect(self, views: list[ViewData], scene: Scene) -> list[Detection]:
        model = self.load()
        torch = self._torch
        o = self.options
        texts = [o.prompt.format(q[0]) for q in self.queries]
        out: list[Detection] = []
        for k in range(0, len(views), o.batch_size):
            batch = views[k:k + o.batch_size]
            inputs = self._processor(text=[texts] * len(batch), images=[v.rgb() for v in batch], truncation=True,
                                     return_tensors="pt")
            inputs = {name: t.to(self._device) for name, t in inputs.items()}
            with torch.no_grad():
                res = model(**inputs)
            logits = torch.sigmoid(res.logits).float().cpu().numpy()  # (B, patches, queries)
            pred = res.pred_boxes.float().cpu().numpy()  # (B, patches, 4)
            for b, view in enumerate(batch):
                out.extend(self._view_detections(view, logits[b], pred[b], scene.env_id))
        return out

    def _view_detections(self, view: ViewData, scores: np.ndarray, pred: np.ndarray, env_id: str):
        o = self.options
        W, H = view.size
        best = scores.argmax(axis=1)
        score = scores[np.arange(len(best)), best]
        sel = np.nonzero(score >= o.threshold)[0]
        boxes = boxes_to_pixels(pred[sel], W, H)
        ok = (boxes[:, 2] - boxes[:, 0] >= 1) & (boxes[:, 3] - boxes[:, 1] >= 1)  # at least a pixel inside the image
        sel, boxes = sel[ok], boxes[ok]
        keep_all = []
        for q in np.unique(best[sel]):
            m = np.nonzero(best[sel] == q)[0]
            keep_all.extend(m[nms(boxes[m], score[sel][m], o.nms_iou)])
        keep_all = sorted(keep_all, key=lambda i: (-score[sel][i], i))[: o.max_per_image]
        dets = []
        for i in keep_all:
            _, cls, role = self.queries[int(best[sel][i])]
            x0, y0, x1, y1 = (round(float(c), 2) for c in boxes[i])
            dets.append(Detection(view_id=view.view_id, env_id=env_id, class_=cls, role=role, bbox=[x0, y0, x1, y1],
                                  score=round(float(score[sel][i]), 4), detector=self.name))
        return dets
