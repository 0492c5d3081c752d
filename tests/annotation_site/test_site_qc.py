"""QC flags: computed from the data and shown, never applied by themselves."""
from __future__ import annotations

from annotation_site import qc
from annotation_site.studies import DEFAULTS

Q = DEFAULTS["qc"]


def test_local_flags():
    assert qc.local_flags("Please carry the red mug on the desk to the kitchen table", 30, Q) == []
    assert qc.local_flags("cup to table", 3, Q) == ["too_fast", "too_short"]
    assert "not_english" in qc.local_flags("Bitte bring die rote Tasse auf den Küchentisch neben dem Fenster", 30, Q)
    assert "not_english" in qc.local_flags("请把桌子上的红色杯子拿到厨房的桌子上去谢谢", 30, Q)
    assert "not_english" in qc.local_flags("asdf qwer zxcv uiop hjkl", 30, Q)


def test_english_score_orders():
    assert qc.english_score("Take the book from the shelf to the bed") == 1.0
    assert qc.english_score("Lleva el libro de la estantería a la cama") < 0.5


def test_duplicates_within_annotator_and_across_study():
    base = "Please carry the small green bottle beside the sink to the white cabinet near the door"
    items = [
        qc.Item("a1", 1, base, 20),
        qc.Item("a2", 1, base.upper() + "!", 20),  # exact after normalisation
        qc.Item("a3", 1, base.replace("small", "tiny"), 20),  # near duplicate
        qc.Item("a4", 1, "Bring the striped pillow from the sofa to the bed in the guest room", 3),
        qc.Item("b1", 2, base, 20),  # another annotator, the same text
        qc.Item("c1", 3, "Move the blue vase on the counter to the round table by the window please", 20),
    ]
    res = qc.compute(items, Q)
    f = res.annotation_flags
    assert {"duplicate_own", "duplicate_study"} <= set(f["a1"]) and "duplicate_own" in f["a2"]
    assert "near_duplicate_own" in f["a3"] and "duplicate_study" in f["b1"]
    assert f["c1"] == [] and "too_fast" in f["a4"]
    assert "repeats" in res.annotator_flags[1] and res.annotator_flags[3] == []
    assert res.annotator_stats[1]["annotations"] == 4


def test_fast_annotator_and_sticky_flags():
    items = [qc.Item(f"x{i}", 9, f"Carry the object number {i} near the lamp to the shelf over there", 2.0)
             for i in range(4)] + [qc.Item("g", 9, "short", 30, ("gold_failed",))]
    res = qc.compute(items, Q)
    assert "too_fast" in res.annotator_flags[9] and "gold_failed" in res.annotator_flags[9]
    assert "gold_failed" in res.annotation_flags["g"]


def test_near_duplicates_scale():
    import random
    import time

    rng = random.Random(1)
    words = "the a red blue cup mug table shelf near by window lamp sofa bed to carry put bring small big".split()
    texts = {str(i): " ".join(rng.choice(words) for _ in range(12)) for i in range(3000)}
    texts["dup"] = texts["5"] + " now"
    t = time.perf_counter()
    pairs = qc.near_duplicate_pairs(texts, 0.8)
    assert ("5", "dup") in pairs
    assert time.perf_counter() - t < 20


def _template_texts(n, seed):
    """Instructions from one template (as crowds write them): most 4-grams shared, Jaccard 0.5-0.9 between many."""
    import random

    rng = random.Random(seed)
    objs = "cup mug bottle vase book towel lamp plant remote bowl".split()
    places = "table shelf desk sofa bed counter cabinet chair".split()
    out = {}
    for i in range(n):
        o, p, q = rng.choice(objs), rng.choice(places), rng.choice(places)
        text = f"Please carry the {o} on the {p} to the {q}"
        if rng.random() < 0.5:
            text += rng.choice([" please", " thanks", " now", " carefully", f" number {rng.randrange(50)}"])
        out[f"t{i}"] = text
    return out


def test_near_duplicates_are_exact_on_template_instructions():
    """Every pair the brute force finds (4-gram Jaccard >= t), and no other, at several thresholds."""
    texts = _template_texts(400, seed=3)
    sh = {k: qc.shingles(v) for k, v in texts.items()}
    ids = sorted(texts)
    for t in (0.5, 0.8, 0.95):
        brute = {(a, b) for x, a in enumerate(ids) for b in ids[x + 1:] if qc.jaccard(sh[a], sh[b]) >= t}
        assert set(qc.near_duplicate_pairs(texts, t)) == brute, t
        assert brute  # the case is not empty


def test_the_compiled_join_equals_the_brute_force_on_random_sets():
    """similar_sets (the compiled join, whose merges stop once a pair cannot reach the threshold) against every pair
    compared, on random sets of small vocabularies (many ties at the threshold) and at thresholds whose boundary
    Jaccards (2/3, 3/4, 4/5) occur exactly."""
    import random

    rng = random.Random(7)
    for trial in range(300):
        sets = []
        for _ in range(rng.randint(0, 40)):
            pop = rng.randint(2, 20)
            sets.append(frozenset(rng.sample(range(pop), rng.randint(0, min(10, pop)))))
        t = rng.choice([0.01, 0.2, 0.5, 2 / 3, 0.75, 0.8, 1.0])
        brute = [(i, j) for i in range(len(sets)) for j in range(i + 1, len(sets))
                 if sets[i] and sets[j] and len(sets[i] & sets[j]) / len(sets[i] | sets[j]) >= t]
        assert qc.similar_sets(sets, t) == brute, (trial, t)


def test_study_qc_flags_equal_the_pairwise_definition():
    texts = _template_texts(300, seed=4)
    items = [qc.Item(k, int(k[1:]) % 7, v, 30.0) for k, v in texts.items()]
    res = qc.compute(items, Q)
    sh = {it.id: qc.shingles(it.text) for it in items}
    for it in items:
        own = study = False
        for o in items:
            if o.id == it.id or qc.norm_hash(o.text) == qc.norm_hash(it.text):
                continue  # the same text is an exact duplicate, not a near one
            if qc.jaccard(sh[it.id], sh[o.id]) >= Q["near_duplicate"]:
                own, study = own or o.annotator == it.annotator, study or o.annotator != it.annotator
        got = res.annotation_flags[it.id]
        assert ("near_duplicate_own" in got) == own and ("near_duplicate_study" in got) == study, it


def test_near_duplicates_scale_on_template_instructions():
    import time

    texts = _template_texts(20000, seed=5)
    t = time.perf_counter()
    items = [qc.Item(k, int(k[1:]) % 50, v, 30.0) for k, v in texts.items()]
    qc.compute(items, Q)
    # comparing every pair would be 2e8 Jaccards (tens of minutes); the join takes a few seconds
    assert time.perf_counter() - t < 60


def test_gold_check():
    expect = {"target_instance_id": 4, "receptacle_instance_id": None, "words": [["cup", "mug"], ["table"]]}
    assert not qc.gold_failed(expect, "Put the mug on the table", 4, 9)
    assert qc.gold_failed(expect, "Put the mug on the shelf", 4, 9)
    assert qc.gold_failed(expect, "Put the mug on the table", 5, 9)


def test_bidi_controls_are_flagged():
    """Issue 25.9: a right-to-left override (U+202E) and its kin are flagged; plain right-to-left text is not."""
    base = "Please carry the red mug on the desk to the kitchen table"
    for c in ("\u202e", "\u202b", "\u2067", "\u200f", "\u061c"):
        assert "bidi_control" in qc.local_flags(base + c + " now", 30, Q), hex(ord(c))
    assert "bidi_control" not in qc.local_flags(base + " שולחן", 30, Q)
