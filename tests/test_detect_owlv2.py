"""`owlv2` plumbing end to end on a tiny randomly initialised OWLv2 saved into tmp_path and loaded through the
detector's own local-only loading code: shapes, box conversion to pixels of the original (non-square) image,
class mapping to the vocabulary, thresholds. The weights are random, so nothing here is about accuracy."""
import json

import numpy as np
import pytest

from ltrrie.stages.detect import DETECTORS, DetectOptions, detect_env, load_env_views
from ltrrie.synth import rooms as synthetic
from ltrrie.stages.detect.owlv2 import boxes_to_pixels, nms
from ltrrie.core.errors import LtrrieError, MissingExtra, require

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")


def _bytes_to_unicode():
    bs = list(range(ord("!"), ord("~") + 1)) + list(range(ord("\xa1"), ord("\xac") + 1)) + \
        list(range(ord("\xae"), ord("\xff") + 1))
    cs, n = bs[:], 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    return [chr(c) for c in cs]


@pytest.fixture(scope="module")
def tiny_owlv2(tmp_path_factory):
    """A byte-level CLIP tokenizer with no merges, a 64x64 image processor and a 1-layer OWLv2, saved locally."""
    d = tmp_path_factory.mktemp("owlv2")
    chars = _bytes_to_unicode()
    vocab = {c: i for i, c in enumerate(chars)}
    vocab.update({c + "</w>": len(chars) + i for i, c in enumerate(chars)})
    vocab["<|startoftext|>"] = len(vocab)
    vocab["<|endoftext|>"] = len(vocab)
    (d / "vocab.json").write_text(json.dumps(vocab))
    (d / "merges.txt").write_text("#version: 0.2\n")
    tok = transformers.CLIPTokenizer(str(d / "vocab.json"), str(d / "merges.txt"), model_max_length=32)
    processor = transformers.Owlv2Processor(image_processor=transformers.Owlv2ImageProcessor(
        size={"height": 64, "width": 64}), tokenizer=tok)
    eos = vocab["<|endoftext|>"]
    cfg = transformers.Owlv2Config(
        text_config=dict(vocab_size=len(vocab), hidden_size=32, intermediate_size=37, num_hidden_layers=1,
                         num_attention_heads=4, max_position_embeddings=32, bos_token_id=eos - 1,
                         eos_token_id=eos, pad_token_id=eos),
        vision_config=dict(hidden_size=32, intermediate_size=37, num_hidden_layers=1, num_attention_heads=4,
                           image_size=64, patch_size=16),
        projection_dim=32)
    torch.manual_seed(0)
    model = transformers.Owlv2ForObjectDetection(cfg).eval()
    out = d / "tiny-owlv2"
    model.save_pretrained(out)
    processor.save_pretrained(out)
    return out


def test_boxes_to_pixels_undoes_square_padding():
    # 320x240 image padded to 320x320: a box centred at (0.5, 0.25) of size (0.5, 0.25) of the square
    got = boxes_to_pixels(np.array([[0.5, 0.25, 0.5, 0.25], [0.9, 0.9, 0.4, 0.4]]), 320, 240)
    assert got[0].tolist() == [80.0, 40.0, 240.0, 120.0]
    assert got[1].tolist() == [224.0, 224.0, 320.0, 240.0]  # clipped to the image (the padding is cut off)


def test_nms():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [20, 20, 30, 30]], float)
    assert nms(boxes, np.array([0.9, 0.8, 0.7]), 0.5).tolist() == [0, 2]


def test_tiny_owlv2_end_to_end(tiny_owlv2, tmp_path):
    env = synthetic.write_env(tmp_path, "e0", width=320, height=240)
    opts = DetectOptions(detector="owlv2", options={"model": str(tiny_owlv2), "classes": ["coffee cup", "couch"],
                                                    "threshold": 0.0, "max_per_image": 5, "batch_size": 2})
    s = detect_env(tmp_path, "e0", opts)
    dets = [json.loads(x) for x in (env.env_dir / "detections.jsonl").read_text().splitlines()]
    assert s["detector"] == "owlv2" and s["views"] == 3
    assert 0 < len(dets) <= 3 * 5
    for d in dets:
        x0, y0, x1, y1 = d["bbox"]
        assert 0 <= x0 < x1 <= 320 and 0 <= y0 < y1 <= 240
        assert (d["class"], d["role"]) in {("cup", "target"), ("sofa", "receptacle")}  # via the aliases
        assert 0 <= d["score"] <= 1 and d["detector"] == "owlv2" and d["instance_id"] is None

    # the same boxes as transformers' own post-processing (which scales by max(W, H) for OWLv2's padding)
    det = DETECTORS.create("owlv2", opts.options)
    det.load()
    scene, views, _ = load_env_views(tmp_path, "e0")
    texts = [det.options.prompt.format(q[0]) for q in det.queries]
    inputs = det._processor(text=[texts], images=[views[0].rgb()], truncation=True, return_tensors="pt")
    with torch.no_grad():
        res = det._model(**inputs)
    ref = det._processor.image_processor.post_process_object_detection(res, threshold=0.0, target_sizes=[(240, 320)])
    ours = boxes_to_pixels(res.pred_boxes[0].numpy(), 320, 240)
    ref_boxes = ref[0]["boxes"].numpy()
    inside = (ref_boxes[:, 2] <= 320) & (ref_boxes[:, 3] <= 240) & (ref_boxes[:, 0] >= 0) & (ref_boxes[:, 1] >= 0)
    np.testing.assert_allclose(ours[inside], ref_boxes[inside], atol=1e-3)

    # a threshold above every score keeps nothing
    s = detect_env(tmp_path, "e0", DetectOptions(detector="owlv2", options={**opts.options, "threshold": 1.0}))
    assert s["detections"] == 0


def test_weights_never_downloaded(tmp_path):
    det = DETECTORS.create("owlv2", {"model": str(tmp_path / "no-such-model"), "classes": ["cup"]})
    with pytest.raises(LtrrieError, match="nothing is downloaded"):
        det.load()
    det = DETECTORS.create("owlv2", {"model": "someone/not-in-the-local-cache", "classes": ["cup"],
                                    "cache_dir": str(tmp_path)})
    with pytest.raises(LtrrieError, match="not on this machine"):
        det.load()


def test_classes_must_map_to_the_vocabulary():
    with pytest.raises(LtrrieError, match="spaceship"):
        DETECTORS.create("owlv2", {"classes": ["cup", "spaceship"]})
    det = DETECTORS.create("owlv2", {})
    assert len(det.queries) == 169


def test_missing_extra_is_named():
    with pytest.raises(MissingExtra, match="owlv2"):
        require("surely_not_installed_module_xyz", "owlv2", "the owlv2 detector")
