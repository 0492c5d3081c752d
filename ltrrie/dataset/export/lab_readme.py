"""lab/README.md (what is in the lab tree and which of the lab's steps fill the rest) and lab/finish.py."""
from __future__ import annotations

import re
from pathlib import Path


def finish_script() -> str:
    return (Path(__file__).with_name("lab_finish.py")).read_text(encoding="utf-8")


STEPS = """\
## Steps, in order (from the root of keio-smilab24/RelaX-Former, inside their container)

1. Put this tree in place: `ln -s /path/to/DATASET/lab/data data` (or copy it: `cp -al` keeps the image links).
2. Environment lists: their `src/main.py` evaluates the environment files named in `VAL_UNSEEN_ENVIRONMENT_HM3D`,
   `TEST_ENVIRONMENT_HM3D`, `VAL_UNSEEN_ENVIRONMENT_MP3D` and `TEST_ENVIRONMENT_MP3D` (class
   `TextImageRetrievalMain`): replace them with the lists of `environments.json` (`hm3d` / `ltrpo`, `val_unseen` /
   `test`). Their `create_dataset_per_env` (`--dataset`) has the paper's lists hard-coded in `envs_dict` and would
   rewrite the per-split files from the database without the evaluation's relevant images: do not run `--dataset`;
   step 7 does its work.
3. GPT outputs (optional, HM3D): `poetry run python src/save_openai_api_results.py` (needs `OPENAI_API_KEY`) reads
   `hm3d_database_no_gpt.json` and writes `hm3d_database.json` with `instruction_chatgpt`, `llm_data` and the ada
   embedding `.npy` at each record's `gpt3_embeddings` path. Without it the `NA` values stay: their loader then
   uses the raw instruction (dataloader.py `__getitem__`), and step 7 `--no-gpt` puts their no-API embedding
   (1,536 zeros, as their `main.py` `interpret_with_chat_gpt` does without the API) where no `.npy` exists.
4. Noun phrases and image features: `poetry run python src/create_dataset_for_switching_hm3d.py --np --full
   --full_2d --sam --clip --vit`, then `... --use_np_cached --full --llava`; the same with
   `src/create_dataset_for_switching.py` for MP3D (needs `src/sam/sam_vit_h_4b8939.pth`). `--np` writes
   `*_database_np.json`; the features go to the `full_image_feature_path` / `_2d` paths and their LLaVA variant.
5. GPT-4V image embeddings: their `src/save_gpt4v_embeddings.py` (edit its absolute paths) saves them at the
   `gpt4v_embeddings` paths of `*_id2path.json` (their `edit_gpt4v_embedding_path.py` rule). Their model needs them.
6. Pseudo labels (optional): their `--pseudo_gt_with_llava` looks HM3D images up under `data/hm3d/ver.3` and
   `ver.4` only, and for MP3D splits each image id on `_` into environment, waypoint and view
   (`image_{env}_{pano}_idNN`: the skybox panoramas' views; a view rendered from the mesh, `image_{env}_{img}`,
   has no waypoint part there and stops it); without it every record gets `pseudo_gt: []` (no semi-positives) in
   step 7.
7. `python /path/to/DATASET/lab/finish.py [--no-gpt]`: copies `noun_phrases` (step 4), the GPT fields (step 3) and
   `pseudo_gt` into the per-split files by (instruction_id, mode), sets `gpt4v_embeddings`, and stacks
   `eval_features_{split}_{env}_full / _full_2d / _llava / _gpt4v_embeddings.npy` in `bboxId_list` order.
8. Train and test as their README says: `./scripts/train.sh -i NAME`, `poetry run python src/main.py test
   --infer_model_path MODEL`. Their scorer is `ltrrie eval DATASET PREDICTIONS --protocol lab` on the same rankings.

Their loader tokenizes `"<target> " + instruction` with CLIP without truncation: an instruction longer than 77 CLIP
tokens raises there.
"""


# CLIP's tokenizer (their loader's clip.tokenize, context 77 with its start and end tokens, no truncation) splits the
# lower-cased text into these pieces before byte-pair encoding, each one token at least: letters, one digit, a run of
# other non-space characters, and its contractions ('s 't 're 've 'm 'll 'd) first
_CLIP_PIECES = re.compile(r"'s|'t|'re|'ve|'m|'ll|'d|[^\W\d_]+|\d|(?:[^\s\w]|_)+")
CLIP_CONTEXT = 77


def clip_tokens_at_least(text: str) -> int:
    """A lower bound of the CLIP tokens of ``text``, the start and end tokens included."""
    import html

    return 2 + len(_CLIP_PIECES.findall(" ".join(html.unescape(html.unescape(text)).split()).lower()))


def too_long(tree) -> list[str]:
    """Warnings naming the instructions that CLIP's tokenizer certainly cannot take in their loader
    (``"<target> " + instruction`` longer than 77 tokens even counted at one token a piece)."""
    ids = sorted({r["instruction_id"] for rel, records in tree.files.items() if rel.endswith("_database.json")
                  for r in records if clip_tokens_at_least(f"{r['mode']} {r['instruction']}") > CLIP_CONTEXT})
    if not ids:
        return []
    return [f"{len(ids)} instruction(s) are longer than CLIP's {CLIP_CONTEXT} tokens (their loader's clip.tokenize "
            f"raises on them): {', '.join(ids[:5])}{', ...' if len(ids) > 5 else ''} (see ids.json for their "
            f"instruction ids in the jsonl export)"]


def empty_lists(tree) -> list[str]:
    """Warnings for each part (HM3D-FC, MP3D-FC) of the tree whose val_unseen or test environment list is empty: their
    ``evaluate`` returns the sums over ``len(environments)``, a ZeroDivisionError for an empty list (and their
    ``scripts/train.sh`` evaluates val_unseen after every epoch)."""
    names = {"hm3d": "HM3D-FC (hm3d)", "ltrpo": "MP3D-FC (ltrpo)"}
    out = []
    for part, lists in sorted(tree.environments.items()):
        for split in ("val_unseen", "test"):
            if not lists.get(split):
                out.append(f"{names.get(part, part)} has no {split} environment: their evaluate() divides by the "
                           f"number of environments (ZeroDivisionError on an empty list; train.sh evaluates "
                           f"val_unseen every epoch): give this source {split} environments (`ltrrie split`), or "
                           f"leave its evaluation out of their main.py")
    return out


def readme(tree, image_methods: list[str], warnings: list[str] = ()) -> str:
    """lab/README.md; ``warnings``: what stops their code (:func:`empty_lists`, :func:`too_long`), listed under the
    counts."""
    lines = ["# lab/: this dataset for the DM2RM lab's code (RelaX-Former)", "",
             "`data/` here is their repository's `data/` folder: every path in these files is relative to their "
             "repository root. Written by ltrrie's `export --formats lab`; the facts about their code are in "
             "ltrrie's README (\"Training with the lab's code\").", "",
             "## What is here", "",
             "| file | what |", "|---|---|",
             "| `data/hm3d/hm3d_dataset/hm3d_database.json`, `data/ltrpo_dataset/ltrpo_database.json` | every split, "
             "two records per instruction (`<target>`, `<destination>`), the fields of their "
             "`create_database_json.py`, `instruction_chatgpt` and `llm_data` = `NA` (no LLM output) |",
             "| `data/hm3d/hm3d_dataset/hm3d_database_no_gpt.json` | the same without the NA fields (the input of "
             "their `save_openai_api_results.py`) |",
             "| `{hm3d,ltrpo}_{train_train,val_unseen_ENV,test_ENV}.json` | what their `create_dataset_per_env` "
             "writes: one file per split and gallery group (ENV = scene ids joined by `-`); in val_unseen / test "
             "`gt_bbox_id` lists every image of the group showing the instance, the annotated one first, with "
             "`image_path` and the feature paths aligned; in train one |",
             "| `eval_features_{split}_ENV_bbox_list.json` (HM3D `data/hm3d/eval_features/`, MP3D "
             "`data/eval_features/`) | `bboxId_list`: the gallery of the group (every image), sorted |",
             "| `{hm3d,ltrpo}_{split}_id2path.json` | image id -> image, feature, GPT-4V embedding paths |",
             "| `data/hm3d/ltrrie/{split}/{env}/raw/{img}.jpg`, `data/EXTRACTED_IMGS_/{env}/{img}.jpg` | the images |",
             "| `data/EXTRACTED_IMGS_/{env}/{pano}/idNN.jpg` | MP3D views of the skybox panoramas, in the lab's own "
             "layout (the simulator's view `idNN` of waypoint `{pano}`): id `image_{env}_{pano}_idNN`, features "
             "`data/image_features/{env}/{pano}/idNN.npy` (their `image_features` <-> `EXTRACTED_IMGS_`, `npy` <-> "
             "`jpg` replaces map one to the other) |",
             "| `ids.json` | lab image id -> `image_id`, lab instruction id -> `instruction_id` of the jsonl export |",
             "| `environments.json` | the environment files of val_unseen and test (for their `main.py`) |",
             "| `finish.py` | step 7 below (ltrrie's, not theirs) |", "",
             "## Not here (their steps compute them with external models)", "",
             "| field or file | filled by |", "|---|---|",
             "| `noun_phrases` | `--np` (Stanford parser), copied by `finish.py` |",
             "| `instruction_chatgpt`, `llm_data` (`NA` here), `gpt3_embeddings` `.npy` | "
             "`save_openai_api_results.py` (GPT) |",
             "| `gpt4v_embeddings` `.npy` | `save_gpt4v_embeddings.py` (GPT-4V descriptions, embedded) |",
             "| `pseudo_gt` | `--pseudo_gt_with_llava` (LLaVA); `[]` = none |",
             "| `image_features/`, `image_features_2d/`, `image_llava_features_latent_full_bit/` | `--full --clip "
             "--sam --vit`, `--full_2d`, `--full --llava` (CLIP ViT-L/14, SAM ViT-H, ViT-B/16, CLIP RN50x4, "
             "LLaVA-NeXT) |",
             "| `eval_features_*_{full,full_2d,llava,gpt4v_embeddings}.npy` | `--dataset`, or `finish.py` |", "",
             "## Counts", ""]
    names = {"hm3d": "HM3D-FC (hm3d)", "ltrpo": "MP3D-FC (ltrpo)"}
    for part, counts in tree.counts.items():
        for split, c in counts.items():
            lines.append(f"- {names[part]} {split}: {c['files']} file(s), {c['records']} records, "
                         f"{c['images']} images")
    mp3d = [e for e in tree.data.images.values() if e.source == "mp3d"]
    if mp3d:
        n = len(tree.lab_view)
        lines.append(f"- MP3D images: {n} views of panoramas at `data/EXTRACTED_IMGS_/{{env}}/{{pano}}/idNN.jpg` (the "
                     f"lab's names), {len(mp3d) - n} other views at `data/EXTRACTED_IMGS_/{{env}}/{{img}}.jpg`")
    for src, n in sorted(tree.left_out.items()):
        lines.append(f"- not in this tree: {n} instructions of source {src} (their code reads HM3D-FC and MP3D-FC "
                     "only; they are in the jsonl export)")
    lines.append(f"- images: {', '.join(image_methods) or 'none'} (hardlink = the BUILD's file, jpeg = re-encoded "
                 "at quality 95 from another format)")
    lines += [f"- **warning**: {w}" for w in warnings]
    lines += ["", STEPS]
    return "\n".join(lines)
