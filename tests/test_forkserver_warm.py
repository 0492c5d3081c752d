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
