"""replace_dir swaps a finished folder in: a process killed at any instant leaves the old complete folder or the
new one, never none (issue 24: a stage command's swap could lose the environment's folder)."""
from __future__ import annotations

import os

import pytest

from ltrrie.core import io


def _folder(path, text):
    path.mkdir(parents=True)
    (path / "a.txt").write_text(text)
    return path


def test_swap_in_one_step_where_the_system_can(tmp_path):
    final, tmp = _folder(tmp_path / "final", "old"), _folder(tmp_path / "tmp", "new")
    assert io._exchange(tmp, final)  # Linux: renameat2(RENAME_EXCHANGE)
    assert (final / "a.txt").read_text() == "new" and (tmp / "a.txt").read_text() == "old"
    io.replace_dir(_folder(tmp_path / "tmp2", "newer"), final)
    assert (final / "a.txt").read_text() == "newer" and not (tmp_path / "tmp2").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["final", "tmp"]  # nothing parked


def test_a_kill_between_the_two_renames_is_undone(tmp_path, monkeypatch):
    """Where the swap is not possible (other systems, some network filesystems) the old folder is parked and the
    new one renamed in: a kill between the two leaves no folder, and restore_parked puts the old one back."""
    final, tmp = _folder(tmp_path / "scenes" / "env", "old"), _folder(tmp_path / "work" / "env", "new")
    park = tmp_path / "work"
    monkeypatch.setattr(io, "_exchange", lambda a, b: False)
    real = os.replace
    calls = []

    def killed_after_first(a, b):
        calls.append((a, b))
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        return real(a, b)

    monkeypatch.setattr(io.os, "replace", killed_after_first)
    with pytest.raises(KeyboardInterrupt):
        io.replace_dir(tmp, final, park=park)
    monkeypatch.setattr(io.os, "replace", real)
    assert not final.exists()  # the instant a reader would see nothing
    assert io.restore_parked(final, park=park)
    assert (final / "a.txt").read_text() == "old"
    assert not io.restore_parked(final, park=park)  # nothing left to restore
    assert [p.name for p in park.iterdir()] == ["env"]
