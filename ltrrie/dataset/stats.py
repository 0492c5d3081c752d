"""Dataset statistics, the figures of the paper's dataset paragraph and more.

The counting rule is the lab's statistics script's (RelaX-Former ``show_dataset_statistics.py``), the source of the
paper's 2,491 / 103,263 / 15.69: a word is a whitespace token of the instruction after removing ``.`` and ``?``,
**not lowercased** (``instruction.replace(".", "").replace("?", "").split()``); ``vocabulary`` is the number of
distinct words, ``words`` the total, ``avg_words`` words per instruction (their samples = records / 2: one
instruction, two modes). ``images`` counts distinct images (target and receptacle images together: their distinct
image paths), ``environments`` distinct environment ids. ``vocabulary_lowercase`` is the vocabulary of the
lowercased words, an extra figure.
"""
from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Iterable

WORD_RULE = ("a word is a whitespace token of the instruction after removing '.' and '?', not lowercased (the lab's "
             "show_dataset_statistics.py, whose figures the paper gives); vocabulary_lowercase lowercases them")
# LTRRIE-FC in the DM2RM paper
PAPER = {"instructions": 6581, "images": 7148, "environments": 774, "vocabulary": 2491, "words": 103263,
         "avg_words": 15.69}
PAPER_SPLITS = {"train": {"instructions": 5814, "environments": 690}, "val": {"instructions": 354, "environments": 42},
                "test": {"instructions": 413, "environments": 42}}


def words_of(instruction: str) -> list[str]:
    return instruction.replace(".", "").replace("?", "").split()


def figures(records: Iterable[dict]) -> dict:
    records = list(records)
    vocab: set[str] = set()
    vocab_lower: set[str] = set()
    n_words = 0
    images: set[str] = set()
    envs: set[str] = set()
    for r in records:
        w = words_of(r["instruction"])
        vocab.update(w)
        vocab_lower.update(x.lower() for x in w)
        n_words += len(w)
        images.add(r["target"]["image_id"])
        images.add(r["receptacle"]["image_id"])
        envs.add(r["env_id"])
    return {"instructions": len(records), "images": len(images), "environments": len(envs),
            "vocabulary": len(vocab), "words": n_words,
            "avg_words": round(n_words / len(records), 2) if records else 0.0,
            "vocabulary_lowercase": len(vocab_lower)}


def galleries(records: list[dict]) -> dict:
    """The galleries (``gallery_id``: the group of environments searched together) of these records: how many,
    and their sizes in images (min / mean / max)."""
    images: dict[str, set] = {}
    for r in records:
        g = images.setdefault(r.get("gallery_id") or r["env_id"], set())
        g.update((r["target"]["image_id"], r["receptacle"]["image_id"]))
    sizes = sorted(len(v) for v in images.values())
    return {"count": len(sizes), "images_min": sizes[0] if sizes else 0, "images_max": sizes[-1] if sizes else 0,
            "images_mean": round(sum(sizes) / len(sizes), 1) if sizes else 0.0}


def compute(records_by_split: dict[str, list[dict]]) -> dict:
    all_recs = [r for recs in records_by_split.values() for r in recs]
    out = figures(all_recs)
    out["splits"] = {}
    for split, recs in records_by_split.items():
        d = figures(recs)
        d["sources"] = {src: figures([r for r in recs if r["source"] == src])
                        for src in sorted({r["source"] for r in recs})}
        d["galleries"] = galleries(recs)
        out["splits"][split] = d
    out["sources"] = {src: figures([r for r in all_recs if r["source"] == src])
                      for src in sorted({r["source"] for r in all_recs})}
    out["target_classes"] = dict(Counter(r["target"]["class"] or "(none)" for r in all_recs).most_common())
    out["receptacle_classes"] = dict(Counter(r["receptacle"]["class"] or "(none)" for r in all_recs).most_common())
    lengths = Counter(len(words_of(r["instruction"])) for r in all_recs)
    out["instruction_lengths"] = {str(k): lengths[k] for k in sorted(lengths)}
    out["word_rule"] = WORD_RULE
    out["paper"] = {**PAPER, "splits": PAPER_SPLITS}
    return out


def histogram_png(lengths: dict[str, int], path, title: str = "instruction length (words)") -> Path:
    """A bar chart of instruction lengths: matplotlib when installed, else drawn with PIL."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    xs = [int(k) for k in lengths]
    ys = [lengths[k] for k in lengths]
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.5), dpi=100)
        ax.bar(xs, ys, width=0.85, color="#3b6ea5")
        ax.set_xlabel("words per instruction")
        ax.set_ylabel("instructions")
        ax.set_title(title)
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
        return path
    except ImportError:
        pass
    from PIL import Image, ImageDraw

    w, h, m = 700, 350, 40
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    if xs:
        lo, hi, top = min(xs), max(xs), max(ys)
        bw = (w - 2 * m) / (hi - lo + 1)
        for x, y in zip(xs, ys):
            x0 = m + (x - lo) * bw
            d.rectangle([x0 + 1, h - m - (h - 2 * m) * y / top, x0 + bw - 1, h - m], fill=(59, 110, 165))
        d.text((m, h - m + 8), f"{lo}", fill="black")
        d.text((w - m - 20, h - m + 8), f"{hi}", fill="black")
        d.text((4, m - 20), f"max {top}", fill="black")
    d.line([m, h - m, w - m, h - m], fill="black")
    d.text((w // 2 - 80, 8), title, fill="black")
    img.save(path)
    return path


def format_table(s: dict) -> str:
    keys = ("instructions", "images", "environments", "vocabulary", "words", "avg_words")
    lines = [f"{'':<14}{'this dataset':>14}{'paper':>10}"]
    for k in keys:
        lines.append(f"{k:<14}{s[k]:>14}{PAPER[k]:>10}")
    lines.append(f"{'vocabulary_lowercase':<14}{s['vocabulary_lowercase']:>8}{'-':>10}")
    lines.append("")
    lines.append(f"{'split':<8}{'source':<8}{'instr.':>8}{'images':>8}{'envs':>6}"
                 f"{'paper instr.':>14}{'paper envs':>12}")
    for split, d in s["splits"].items():
        p = PAPER_SPLITS.get(split, {})
        lines.append(f"{split:<8}{'all':<8}{d['instructions']:>8}{d['images']:>8}{d['environments']:>6}"
                     f"{p.get('instructions', ''):>14}{p.get('environments', ''):>12}")
        for src, sd in d["sources"].items():
            lines.append(f"{'':<8}{src:<8}{sd['instructions']:>8}{sd['images']:>8}{sd['environments']:>6}")
        g = d["galleries"]
        if g["count"]:
            word = "gallery" if g["count"] == 1 else "galleries"
            lines.append(f"{'':<8}{g['count']} {word} of {g['images_min']}-{g['images_max']} images "
                         f"(mean {g['images_mean']})")
    for key, name in (("target_classes", "target classes"), ("receptacle_classes", "receptacle classes")):
        top = list(s[key].items())[:10]
        lines.append("")
        lines.append(f"{name} ({len(s[key])}), most frequent: " + ", ".join(f"{c} {n}" for c, n in top))
    lines.append("")
    lines.append(f"word rule: {WORD_RULE}")
    return "\n".join(lines)
