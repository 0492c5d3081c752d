"""finish.py: complete an ltrrie lab/ tree with the outputs of the lab's own steps (RelaX-Former).

ltrrie's export writes the lab's per-split files with the gallery groups and the evaluation's relevant images, but
not what their steps compute with external models. Run this after them, from their repository root (where data/
is), with python 3 and numpy:

    python lab/finish.py [--root .] [--no-features] [--no-gpt]

For HM3D (data/hm3d/hm3d_dataset) and MP3D (data/ltrpo_dataset) it
- copies into every {hm3d,ltrpo}_{split}_{env}.json record, by (instruction_id, mode): ``noun_phrases`` from
  *_database_np.json (their ``--np`` step, required), ``instruction_chatgpt``, ``llm_data``, ``gpt3_embeddings``
  and ``pseudo_gt`` from *_database.json (their GPT / pseudo-label steps, where run; ``pseudo_gt`` else ``[]``),
  and ``gpt4v_embeddings`` by their edit_gpt4v_embedding_path.py rule; with ``--no-gpt``, ``gpt3_embeddings``
  that have no .npy become 1,536 zeros inline (what their main.py uses without the OpenAI API);
- stacks, for every val_unseen / test env of environments.json, the features of its bboxId_list, in that order,
  into eval_features_{split}_{env}_full.npy, _full_2d.npy, _llava.npy and _gpt4v_embeddings.npy (what their
  ``--dataset`` step does, without rewriting the per-split files from their hard-coded environment lists).

It stops with a message naming the first missing file. This file is written by ltrrie; it is not the lab's code.
"""
import argparse
import json
import os
import sys

PARTS = (("hm3d", "data/hm3d/hm3d_dataset", "data/hm3d/eval_features"),
         ("ltrpo", "data/ltrpo_dataset", "data/eval_features"))
COPIED = ("instruction_chatgpt", "llm_data", "gpt3_embeddings")
GPT3_DIM = 1536


class Missing(Exception):
    pass


def _load(path, what):
    if not os.path.exists(path):
        raise Missing(f"{path} not found: {what}")
    with open(path, "r", encoding="utf-8") as f:
        return json.load(f)


def _save(path, obj):
    tmp = f"{path}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=2, ensure_ascii=False)
    os.replace(tmp, path)


def gpt4v_path(name, record):
    if name == "hm3d":
        return record["full_image_feature_path"][0].replace("image_features", "gpt4v_embeddings")
    return record["image_path"][0].replace("EXTRACTED_IMGS_", "gpt4v_embeddings").replace(".jpg", ".npy")


def fill_records(root, name, dataset_dir, envs, no_gpt=False):
    database = _load(os.path.join(root, dataset_dir, f"{name}_database.json"), "the ltrrie export's database")
    np_db = _load(os.path.join(root, dataset_dir, f"{name}_database_np.json"),
                  f"run their create_dataset_for_switching{'_hm3d' if name == 'hm3d' else ''}.py --np first")
    by_key = {(r["instruction_id"], r["mode"]): r for r in database}
    phrases = {(r["instruction_id"], r["mode"]): r.get("noun_phrases") for r in np_db}
    n = 0
    for split, names in (("train", ["train"]), ("val_unseen", envs["val_unseen"]), ("test", envs["test"])):
        for env in names:
            path = os.path.join(root, dataset_dir, f"{name}_{split}_{env}.json")
            records = _load(path, "the ltrrie export's per-split file")
            for r in records:
                key = (r["instruction_id"], r["mode"])
                if phrases.get(key) is None:
                    raise Missing(f"{path}: {key[0]} {key[1]} has no noun_phrases in {name}_database_np.json "
                                  "(rerun their --np step on this database)")
                r["noun_phrases"] = phrases[key]
                src = by_key.get(key, {})
                for k in COPIED:
                    if k in src:
                        r[k] = src[k]
                r["pseudo_gt"] = src.get("pseudo_gt", r.get("pseudo_gt", []))
                emb = r.get("gpt3_embeddings")
                if no_gpt and isinstance(emb, str) and not os.path.exists(os.path.join(root, emb)):
                    r["gpt3_embeddings"] = [0.0] * GPT3_DIM  # their main.py's value without the OpenAI API
                r["gpt4v_embeddings"] = gpt4v_path(name, r)
                n += 1
            _save(path, records)
    return n


def stack_features(root, name, dataset_dir, eval_dir, envs):
    import numpy as np

    n = 0
    for split in ("val_unseen", "test"):
        id2path = _load(os.path.join(root, dataset_dir, f"{name}_{split}_id2path.json"), "the ltrrie export")
        for env in envs[split]:
            base = os.path.join(root, eval_dir, f"eval_features_{split}_{env}")
            ids = _load(f"{base}_bbox_list.json", "the ltrrie export")["bboxId_list"]
            stacks = {"full": [], "full_2d": [], "llava": [], "gpt4v_embeddings": []}
            for bbox_id in ids:
                p = id2path[bbox_id]
                llava = p["full_image_feature_path"].replace("features", "llava_features_latent_full_bit")
                for key, path, step in (
                        ("full", p["full_image_feature_path"], "their --full --clip --sam --vit step"),
                        ("full_2d", p["full_image_feature_path_2d"], "their --full_2d step"),
                        ("llava", llava, "their --full --llava step"),
                        ("gpt4v_embeddings", p["gpt4v_embeddings"], "their save_gpt4v_embeddings.py")):
                    full = os.path.join(root, path)
                    if not os.path.exists(full):
                        raise Missing(f"{full} not found: made by {step}")
                    stacks[key].append(np.load(full, allow_pickle=True))
            for key, arrays in stacks.items():
                np.save(f"{base}_{key}.npy", np.array(arrays))
            n += 1
    return n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=".", help="their repository root, holding data/ (default: here)")
    ap.add_argument("--no-features", action="store_true", help="only fill the per-split files")
    ap.add_argument("--no-gpt", action="store_true", help="where no gpt3_embeddings .npy exists, write 1,536 zeros "
                    "inline (their main.py's embedding without the OpenAI API)")
    args = ap.parse_args(argv)
    here = os.path.dirname(os.path.abspath(__file__))
    envs_path = os.path.join(here, "environments.json")
    if not os.path.exists(envs_path):
        envs_path = os.path.join(args.root, "environments.json")
    try:
        environments = _load(envs_path, "environments.json of the ltrrie export")
        for name, dataset_dir, eval_dir in PARTS:
            if name not in environments:
                continue
            n = fill_records(args.root, name, dataset_dir, environments[name], args.no_gpt)
            print(f"{name}: filled {n} records")
            if not args.no_features:
                k = stack_features(args.root, name, dataset_dir, eval_dir, environments[name])
                print(f"{name}: stacked the eval features of {k} environment files")
    except Missing as e:
        print(f"finish.py: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
