"""The render stage writes its view files without one fsync each and makes them durable together (one
``sync_files`` over all of them) before ``views.jsonl`` records them: a run killed or a machine lost before that
leaves no views.jsonl, so no view is recorded whose file may be lost."""
import os

from ltrrie.core import layout
from ltrrie.core.camera import Camera, write_recorded
from ltrrie.core.io import read_jsonl, write_jsonl
from ltrrie.core.records import View, Viewpoint
from ltrrie.synth import rooms

CAMERA = Camera(width=160, height=120, hfov_deg=90)


def _env(build, env_id: str, cams):
    """The synthetic box room with a viewpoint at each camera, ready to render."""
    env = rooms.write_env(build, env_id, cameras=cams, width=CAMERA.width, height=CAMERA.height,
                          hfov_deg=CAMERA.hfov_deg).env_dir
    write_jsonl(env / layout.VIEWPOINTS, [Viewpoint(viewpoint_id=f"vp{k}", env_id=env_id, floor_index=0,
                                                    position=list(c.position), floor_height=0.0, yaw_deg=c.yaw_deg)
                                          for k, c in enumerate(cams)])
    write_recorded(env, CAMERA)
    return env


def test_view_files_are_synced_once_before_views_jsonl(tmp_path, monkeypatch):
    from ltrrie.core import io
    from ltrrie.stages.render.stage import RenderOptions, render_env

    build = tmp_path / "build"
    cams = rooms.default_cameras()
    env = _env(build, "synth-sync", cams)
    events = []
    real_fsync, real_sync, real_write = os.fsync, io.sync_files, io.write_jsonl
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])

    def sync(folder, paths):
        paths = list(paths)
        assert all(p.is_file() for p in paths)  # every file is written before the one sync
        events.append(("sync", len(paths)))
        return real_sync(folder, paths)

    def write(path, records):
        events.append(("write", os.path.basename(path)))
        return real_write(path, records)

    monkeypatch.setattr(io, "sync_files", sync)
    monkeypatch.setattr(io, "write_jsonl", write)
    counts = render_env(build, "synth-sync", RenderOptions(backend="raycast"))
    n_files = sum(len(list((env / d).glob("*"))) for d in (layout.IMAGES_DIR, layout.DEPTH_DIR, layout.INSTANCES_DIR))
    assert counts["views"] == 3 * len(cams) and n_files == 3 * counts["views"]
    views_written = events.index(("write", layout.VIEWS))
    assert events[:views_written] == [("sync", n_files)]  # no per-file fsync; one sync of every file, then the record


def test_rendering_and_writing_take_turns(tmp_path, monkeypatch):
    """The writers encode a batch of VIEWS_PER_WRITE_THREAD * write_threads views while the renderer waits, and the
    renderer renders the next batch while the writers wait: no file is encoded or written during a ray cast, and no
    more than a batch of rendered views is held (batches of 4 here, for three turns of the 12 views; the default is
    16). The encoding runs on the writer threads, the files are created on the stage's own thread, in view order."""
    import threading
    import time

    from ltrrie.core import views as codec
    from ltrrie.stages.render import raycast, stage

    build = tmp_path / "build"
    cams = [rooms.Camera((0.2 * k - 1.0, 0.1 * k - 0.5, 1.0), 20.0 * k) for k in range(4)]
    _env(build, "synth-turns", cams)
    log = []  # (kind, start, end, thread, view id)
    lock = threading.Lock()
    real_render, real_encode, real_write = (raycast.RaycastBackend.render, codec.encode_view_files,
                                            codec.write_encoded)

    def logged(kind, real, view_id):
        def call(*a, **k):
            t = time.perf_counter()
            out = real(*a, **k)
            with lock:
                log.append((kind, t, time.perf_counter(), threading.get_ident(), view_id(a, out)))
            return out
        return call

    monkeypatch.setattr(raycast.RaycastBackend, "render", logged("render", real_render, lambda a, out: None))
    monkeypatch.setattr(codec, "encode_view_files", logged("encode", real_encode, lambda a, out: a[0]))
    monkeypatch.setattr(codec, "write_encoded", logged("write", real_write, lambda a, out: a[1].view_id))
    monkeypatch.setattr(stage, "VIEWS_PER_WRITE_THREAD", 4)
    counts = stage.render_env(build, "synth-turns", stage.RenderOptions(backend="raycast", write_threads=1))
    renders = [e for e in log if e[0] == "render"]
    encodes = [e for e in log if e[0] == "encode"]
    writes = [e for e in log if e[0] == "write"]
    assert counts["views"] == len(renders) == len(encodes) == len(writes) == 12
    for _, a0, a1, _, _ in renders:  # nothing encoded or written while a view renders
        assert not any(b0 < a1 and a0 < b1 for _, b0, b1, _, _ in encodes + writes)
    main = {e[3] for e in renders}
    assert {e[3] for e in writes} == main and not main & {e[3] for e in encodes}  # files by the stage's thread
    planned = [v.view_id for v in read_jsonl(layout.env_dir(build, "synth-turns") / layout.VIEWS, View)]
    assert [e[4] for e in writes] == [e[4] for e in encodes] == planned  # in view order
    # batches of 4 (write_threads 1): views 1-4 rendered, then encoded and written, then 5-8, ...
    order = [kind for kind, t0, *_ in sorted(log, key=lambda e: e[1])]
    turns = ["".join("r" if k == "render" else "w" for k in order[i:i + 12]) for i in range(0, len(order), 12)]
    assert turns == ["rrrr" + "w" * 8] * 3
