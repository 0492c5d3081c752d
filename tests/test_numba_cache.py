"""A read-only install with no writable home: numba could cache its kernels nowhere and refused to import them
("cannot cache function ...: no locator available"); ltrrie then points NUMBA_CACHE_DIR at a temporary folder."""
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from fault_fixtures import Tmpfs

from ltrrie.core import numba_cache as _numba_cache

REPO = Path(__file__).resolve().parents[1]


def test_a_writable_place_or_the_users_choice_is_left_alone(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert _numba_cache.ensure(tmp_path) is None and os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert _numba_cache.ensure(tmp_path) is None  # the package's folder can be written: numba caches beside it
    assert "NUMBA_CACHE_DIR" not in os.environ


def test_a_read_only_install_with_a_read_only_home_imports_and_runs_its_kernels(tmp_path):
    site, home = Tmpfs(tmp_path / "site", 64 << 20), Tmpfs(tmp_path / "home", 1 << 20)
    try:
        for pkg in ("ltrrie", "annotation_site"):
            shutil.copytree(REPO / pkg, site.path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
        for disk in (site, home):
            subprocess.run(["mount", "-o", "remount,ro", str(disk.path)], check=True)
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        env.update(HOME=str(home.path), XDG_CACHE_HOME=str(home.path))
        code = (f"import sys; sys.path.insert(0, {str(site.path)!r}); import os\n"
                "import annotation_site.qc as qc, ltrrie.stages.render.kernels as k\n"
                f"assert qc.__file__.startswith({str(site.path)!r}) and k.__file__.startswith({str(site.path)!r})\n"
                "print(os.environ['NUMBA_CACHE_DIR'])\n"
                "print(qc.similar_sets([frozenset('abcd'), frozenset('abce'), frozenset('xy')], 0.5))\n")
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stderr[-2000:]
        folder, pairs = r.stdout.split("\n")[:2]
        assert Path(folder).parent == Path(tempfile.gettempdir()) and "ltrrie-numba-cache" in folder
        assert pairs == "[(0, 1)]"
        # and the same without the fallback: numba's own refusal (so the test shows what it guards against)
        env["NUMBA_CACHE_DIR"] = ""
        bare = code.replace("import annotation_site.qc as qc", "import os; os.environ.pop('NUMBA_CACHE_DIR'); "
                            "sys.modules['ltrrie.core.numba_cache'] = type(sys)('stub'); "
                            "sys.modules['ltrrie.core.numba_cache'].ensure = lambda *a: None; "
                            "import annotation_site.qc as qc")
        r = subprocess.run([sys.executable, "-c", bare], env=env, capture_output=True, text=True, timeout=240)
        assert r.returncode != 0 and "no locator available" in r.stderr, r.stderr[-2000:]
    finally:
        site.unmount()
        home.unmount()
