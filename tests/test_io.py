import os
import stat

from ltrrie.core.io import atomic_write_text, iter_jsonl
from ltrrie.core.errors import InputError
import pytest


def test_atomic_write_gives_normal_file_mode(tmp_path):
    p = tmp_path / "a.txt"
    atomic_write_text(p, "x")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    assert not [q for q in tmp_path.iterdir() if q.name.endswith(".tmp")]


def test_jsonl_error_names_file_and_line(tmp_path):
    p = tmp_path / "x.jsonl"
    p.write_text('{"a": 1}\n\n{bad\n')
    with pytest.raises(InputError) as e:
        list(iter_jsonl(p))
    assert str(e.value).startswith(f"{p}:3:")
