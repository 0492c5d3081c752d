"""Name normalisation shared by the loader and the build script (no data files needed here)."""
from __future__ import annotations

import re
import unicodedata

_APOSTROPHES = re.compile(r"['\u2019\u2018`]")
_NON_WORD = re.compile(r"[^0-9a-z]+")
# letters NFKD does not take apart ("łamp" is a lamp, not an amp)
_TRANSLIT = str.maketrans({"ł": "l", "Ł": "l", "ø": "o", "Ø": "o", "đ": "d", "Đ": "d", "ß": "ss", "æ": "ae",
                           "Æ": "ae", "œ": "oe", "Œ": "oe", "ı": "i"})

#: Tokens that annotators append to say where an object is, not what it is ("cabinet /otherroom").
NOISE_TOKENS = frozenset({"otherroom", "outside", "w"})


def normalize(raw, sort_tokens: bool = False) -> str:
    """Lowercase, drop accents and apostrophes, turn every other punctuation run into one space, collapse spaces.

    ``"Kitchen  Cabinet, Lower"`` -> ``"kitchen cabinet lower"``; ``"KITCHEN-CABINET"`` -> ``"kitchen cabinet"``.
    With ``sort_tokens=True`` the words are also sorted, so word order does not matter:
    ``"cabinet kitchen"`` and ``"Kitchen Cabinet"`` both give ``"cabinet kitchen"``.
    """
    if raw is None:
        return ""
    s = unicodedata.normalize("NFKD", str(raw).translate(_TRANSLIT))
    s = "".join(c for c in s if not unicodedata.combining(c)).lower()
    s = _APOSTROPHES.sub("", s)
    s = _NON_WORD.sub(" ", s).strip()
    if sort_tokens:
        return " ".join(sorted(s.split()))
    return s


def compact(key: str) -> str:
    """``"trash can"`` and ``"trashcan"`` meet here (for a normalised key)."""
    return key.replace(" ", "")


def drop_noise(key: str) -> str:
    return " ".join(t for t in key.split() if t not in NOISE_TOKENS)


def singular(word: str) -> str:
    """English plural -> singular for the shapes that occur in object names (shelves, boxes, knives, pillows)."""
    if len(word) <= 3 or word.endswith(("ss", "us", "is")):
        return word
    if word.endswith("ies") and len(word) > 4:
        return word[:-3] + "y"
    if word.endswith("ves"):
        stem = word[:-3]
        return stem + ("fe" if stem.endswith(("kni", "wi", "li")) else "f")
    if word.endswith(("ches", "shes", "xes", "sses", "zes")):
        return word[:-2]
    if word.endswith("oes"):
        return word[:-2]
    if word.endswith("s"):
        return word[:-1]
    return word


def number_variants(key: str) -> list[str]:
    """Singular and plural variants of a normalised key, most likely first (last word, then every word)."""
    toks = key.split()
    if not toks:
        return []
    out: list[str] = []
    last = singular(toks[-1])
    if last != toks[-1]:
        out.append(" ".join(toks[:-1] + [last]))
    every = [singular(t) for t in toks]
    if every != toks:
        out.append(" ".join(every))
    if last == toks[-1]:
        out.append(" ".join(toks[:-1] + [toks[-1] + ("es" if toks[-1].endswith(("s", "x", "ch", "sh")) else "s")]))
    seen = set()
    return [v for v in out if v != key and not (v in seen or seen.add(v))]
