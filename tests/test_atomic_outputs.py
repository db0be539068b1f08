"""Every output is written beside its target and renamed into place (pbvr.atomic): a write
that fails (a full disk, here a 64 KB tmpfs where this test may mount one, else an OSError
injected into the write) leaves no partial file and no temporary, and a file pbvr wrote
before is kept intact; a writer killed with SIGKILL leaves only its temporary, which the next
run for that target removes (its PID gone), while a live process's temporary and another
host's are left alone."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

import pbvr
from pbvr import atomic
from pbvr.errors import OptionError
from pbvr.output import save_image, write_stats
from pbvr.particle_file import export_ply, load_particles, save_particles

IMAGE = np.linspace(0.0, 1.0, 64 * 48 * 3, dtype=np.float32).reshape(48, 64, 3)


@pytest.fixture(scope="module")
def particles():
    return pbvr.sample(pbvr.sample_mesh(tetrahedra=False), "density", repetitions=2,
                       size=(48, 48))


def writers(particles):
    """(name, write(path, force), suffix, check(path)) of every output writer."""
    from pbvr.io.vtu import write_vtu

    mesh = pbvr.sample_mesh(tetrahedra=False)
    return [
        ("png", lambda p, force=False: save_image(p, IMAGE, force=force), ".png",
         lambda p: np.asarray(__import__("PIL.Image").Image.open(p)).shape == (48, 64, 3)),
        ("npy", lambda p, force=False: save_image(p, IMAGE, force=force), ".npy",
         lambda p: np.array_equal(np.load(p), IMAGE)),
        ("stats", lambda p, force=False: write_stats(p, {"a": list(range(5000))}), ".json",
         lambda p: json.loads(p.read_text())["a"][-1] == 4999),
        ("pbvr", lambda p, force=False: save_particles(p, particles, force=force), ".pbvr",
         lambda p: len(load_particles(p)) == len(particles)),
        ("ply", lambda p, force=False: export_ply(p, particles, force=force), ".ply",
         lambda p: p.read_bytes().startswith(b"ply")),
        ("vtu", lambda p, force=False: write_vtu(p, mesh), ".vtu",
         lambda p: pbvr.read(p).n_cells == mesh.n_cells),
    ]


def leftovers(directory: Path) -> list:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def failing_writes(monkeypatch, after_bytes: int):
    """Make every write into a temporary of pbvr fail with ENOSPC after ``after_bytes``."""
    import io

    real_open = open

    class Full(io.RawIOBase):
        def __init__(self, f):
            self.f, self.n = f, 0

        def writable(self):
            return True

        def write(self, b):
            b = bytes(b)
            if self.n + len(b) > after_bytes:
                self.f.write(b[:max(0, after_bytes - self.n)])
                self.n = after_bytes
                raise OSError(errno.ENOSPC, "No space left on device")
            self.n += len(b)
            return self.f.write(b)

        def seek(self, *a):
            return self.f.seek(*a)

        def tell(self):
            return self.f.tell()

        def truncate(self, *a):
            return self.f.truncate(*a)

        def close(self):
            self.f.close()
            super().close()

    def fake_open(file, mode="r", *a, **kw):
        f = real_open(file, mode, *a, **kw)
        if "w" in mode and str(file).endswith(atomic.SUFFIX):
            return io.BufferedWriter(Full(f)) if "b" in mode else f
        return f

    import builtins
    monkeypatch.setattr(builtins, "open", fake_open)


@pytest.mark.parametrize("index", range(6))
def test_a_failed_write_leaves_nothing_and_keeps_the_old_file(tmp_path, monkeypatch, particles, index):
    name, write, suffix, check = writers(particles)[index]
    target = tmp_path / f"out{suffix}"
    fresh = tmp_path / f"fresh{suffix}"
    write(target)  # a file pbvr wrote before
    assert check(target)
    before = target.read_bytes()
    failing_writes(monkeypatch, after_bytes=100)
    for path in (target, fresh):
        with pytest.raises(OptionError) as info:
            write(path, force=True)
        message = str(info.value)
        assert str(path) in message and "\n" not in message and "No space" in message, message
    monkeypatch.undo()
    assert target.read_bytes() == before and check(target)  # the old file, whole
    assert not fresh.exists() and leftovers(tmp_path) == []
    write(target)  # the rerun replaces it (it is still pbvr's)
    assert check(target)


def can_mount() -> bool:
    return sys.platform.startswith("linux") and os.geteuid() == 0


@pytest.mark.skipif(not can_mount(), reason="mounting a tmpfs needs root on Linux")
def test_a_full_disk_leaves_nothing(tmp_path, particles):
    mnt = tmp_path / "small"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        big = np.random.default_rng(3).random((256, 256, 3)).astype(np.float32)  # 786 KB
        many = pbvr.sample(pbvr.sample_mesh(tetrahedra=False), "density", repetitions=16,
                           size=(128, 128))
        assert len(many) * 16 > 64 << 10
        for path, write in ((mnt / "a.npy", lambda p: save_image(p, big)),
                            (mnt / "a.png", lambda p: save_image(p, big)),
                            (mnt / "a.pbvr", lambda p: save_particles(p, many)),
                            (mnt / "a.ply", lambda p: export_ply(p, many)),
                            (mnt / "a.json", lambda p: write_stats(p, {"x": list(range(40000))}))):
            with pytest.raises(OptionError, match="cannot write"):
                write(path)
            assert not path.exists() and leftovers(mnt) == [], os.listdir(mnt)
        save_image(mnt / "small.png", IMAGE)  # what fits is written
        assert (mnt / "small.png").stat().st_size > 0
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


KILLED = """
import os, signal, sys
from pbvr import atomic
def write(f):
    f.write(b"x" * 5000)
    f.flush()
    os.kill(os.getpid(), signal.SIGKILL)
atomic.write_file(sys.argv[1], write)
"""


def test_a_killed_writer_leaves_only_its_temporary_which_the_next_run_removes(tmp_path):
    target = tmp_path / "frame.png"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(target)], env=env)
    assert proc.wait(timeout=120) == -signal.SIGKILL
    assert not target.exists()
    (left,) = leftovers(tmp_path)
    assert left == atomic.temporary_name(target).name.replace(str(os.getpid()), str(proc.pid))
    # Temporaries of a live process (this one's parent) and of another host are kept.
    live = tmp_path / f".frame.png.{atomic._host()}.{os.getppid()}.tmp"
    live.write_bytes(b"live")
    other = tmp_path / f".frame.png.elsewhere-{uuid.uuid4().hex[:6]}.1.tmp"
    other.write_bytes(b"other")
    # The older form without a host, of a dead PID: this host's.
    old = tmp_path / f".frame.png.{dead_pid()}.tmp"
    old.write_bytes(b"old")
    save_image(target, IMAGE)
    assert sorted(leftovers(tmp_path)) == sorted([live.name, other.name])
    assert target.is_file()


def dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_the_cli_removes_a_stale_temporary_of_its_output(tmp_path, capfd):
    from pbvr.cli import main

    out = tmp_path / "out.npy"
    stale = tmp_path / f".out.npy.{atomic._host()}.{dead_pid()}.tmp"
    stale.write_bytes(b"\0" * 10000)
    status = main(["render", "-o", str(out), "-q", "--size", "32x24", "--repetitions", "1"])
    assert status == 0, capfd.readouterr().err
    assert not stale.exists() and np.load(out).shape == (24, 32, 3)
    assert leftovers(tmp_path) == []
