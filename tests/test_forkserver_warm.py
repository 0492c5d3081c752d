"""The build starts the local executor's forkserver before it discovers its environments (its preload imports run
meanwhile); the workers it then starts are that forkserver's children. Run in a fresh interpreter, where no
forkserver runs yet."""
import os
import subprocess
import sys

import pytest

SCRIPT = r'''
import multiprocessing as mp, os
from multiprocessing import forkserver
from ltrrie.run.executors import PRELOAD, warm_forkserver

def thp_enabled():
    status = open("/proc/self/status").read()
    return status.split("THP_enabled:")[1].split()[0] if "THP_enabled:" in status else None

def parent_pid(conn):
    conn.send((os.getppid(), thp_enabled()))

if __name__ == "__main__":
    assert forkserver._forkserver._forkserver_pid is None
    assert thp_enabled() in ("0", "1", None)
    warm_forkserver()
    server = forkserver._forkserver._forkserver_pid
    assert server and os.waitpid(server, os.WNOHANG) == (0, 0), server  # started and running
    assert forkserver._forkserver._preload_modules == PRELOAD
    warm_forkserver()  # again: the same server
    assert forkserver._forkserver._forkserver_pid == server
    ctx = mp.get_context("forkserver")
    a, b = ctx.Pipe(duplex=False)
    p = ctx.Process(target=parent_pid, args=(b,))
    p.start()
    ppid, thp = a.recv()
    assert ppid == server
    want = thp_enabled() if os.environ.get("LTRRIE_THP") == "1" else "0"  # kept: this process's (inherited) one
    assert thp in (want, None), thp  # None: a kernel without the field (before 5.0)
    p.join(30)
    assert p.exitcode == 0
    print("ok")
'''


@pytest.mark.parametrize("keep_thp", [False, True])
def test_warm_forkserver_starts_the_server_the_workers_fork_from(tmp_path, keep_thp):
    script = tmp_path / "warm.py"
    script.write_text(SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "LTRRIE_THP"}
    if keep_thp:
        env["LTRRIE_THP"] = "1"
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


KERNELS = r'''
import multiprocessing as mp, sys
from ltrrie.run.executors import warm_forkserver

def loaded(conn):
    import numpy as np
    from ltrrie.stages.render import kernels

    kernel = sys.modules["ltrrie.core._depth_kernel"].depth_to_mm
    from ltrrie.core.arrays import compiled
    from ltrrie.geometry.floors import _upward_faces_kernel  # compiled at first use (arrays.kernel)
    n = min(len(kernel.overloads), len(compiled(_upward_faces_kernel).overloads))
    # a parallel kernel runs in the worker (numba's OpenMP pool was not started before the fork, which it forbids)
    kernels.set_threads(2)
    out = np.empty((4, 6, 6), np.float32)
    kernels.pinhole_rays(3.0, 3.0, 3.0, 2.0, np.eye(4), out)
    conn.send(n)

if __name__ == "__main__":
    warm_forkserver()
    ctx = mp.get_context("forkserver")
    a, b = ctx.Pipe(duplex=False)
    p = ctx.Process(target=loaded, args=(b,))
    p.start()
    b.close()  # a worker that dies closes the pipe: recv raises instead of waiting
    print(a.recv())
    p.join(30)
'''


@pytest.mark.parametrize("preload", [True, False])
def test_workers_start_with_the_cached_kernels_loaded(tmp_path, preload):
    """The forkserver loads the kernels numba has cached on disk (worker_setup.load_cached_kernels), module-level
    ones and those compiled at first use alike, so a worker has them before its first call; LTRRIE_PRELOAD_KERNELS=0
    leaves them to the first call."""
    fill = ("import numpy as np\nfrom ltrrie.core._depth_kernel import depth_to_mm\n"
            "depth_to_mm(np.ones((2, 2), np.float32), 1000.0, np.empty((2, 2), np.uint16))\n"
            "from ltrrie.geometry.floors import _upward_faces\n"
            "_upward_faces(np.zeros((3, 3)), np.array([[0, 1, 2]]), 0.9)\n")
    subprocess.run([sys.executable, "-c", fill], check=True, timeout=120)  # its cache has an entry, at least
    script = tmp_path / "kernels.py"
    script.write_text(KERNELS)
    env = {k: v for k, v in os.environ.items() if k != "LTRRIE_PRELOAD_KERNELS"}
    if not preload:
        env["LTRRIE_PRELOAD_KERNELS"] = "0"
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    n = int(out.stdout.strip())
    assert n >= 1 if preload else n == 0
