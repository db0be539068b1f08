"""Outputs written whole or not at all.

Every file pbvr writes (images, ``.npy`` arrays, statistics, frames, particle files, PLY
point clouds, meshes) is written to a temporary file beside its target, named
``.NAME.HOST.PID.tmp``, and renamed over the target once complete: a reader, a full disk or a
``kill -9`` never leaves a partial file under the target's name. A write that fails removes
its temporary; one whose process was killed leaves it, and the next pbvr run that checks or
writes the same target removes it (its PID gone from this host; a temporary of another host,
as on a shared file system, is left to that host; the older ``.NAME.PID.tmp`` names count as
this host's).
"""

from __future__ import annotations

import os
import socket
from contextlib import contextmanager
from pathlib import Path

from .errors import OptionError

SUFFIX = ".tmp"


def _host() -> str:
    return socket.gethostname().replace(".", "-") or "localhost"


def temporary_name(path) -> Path:
    """The temporary file beside ``path`` that this process writes it through."""
    path = Path(path)
    return path.with_name(f".{path.name}.{_host()}.{os.getpid()}{SUFFIX}")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process (EPERM), or a PID this cannot test: kept
        return True
    return True


def stale_temporaries(path) -> list:
    """The temporaries of ``path`` left by pbvr processes of this host that are gone."""
    path = Path(path)
    prefix = f".{path.name}."
    host = _host()
    out = []
    try:
        with os.scandir(path.parent if str(path.parent) else ".") as entries:
            for e in entries:
                if not (e.name.startswith(prefix) and e.name.endswith(SUFFIX)):
                    continue
                middle = e.name[len(prefix):-len(SUFFIX)]
                where, _, pid = middle.rpartition(".")
                if pid.isdigit() and where in ("", host) and not _alive(int(pid)) \
                        and e.is_file(follow_symlinks=False):
                    out.append(Path(e.path))
    except OSError:
        return []
    return out


def remove_stale(path) -> list:
    """Remove :func:`stale_temporaries` of ``path``; the paths removed."""
    removed = []
    for tmp in stale_temporaries(path):
        try:
            tmp.unlink()
            removed.append(tmp)
        except OSError:
            pass
    return removed


def discard(path) -> None:
    """Remove ``path`` if it is there (quietly)."""
    try:
        path = Path(path)
        path.unlink()
    except OSError:
        pass


@contextmanager
def replacing(path):
    """``with replacing(path) as tmp:`` write ``tmp``; when the block ends it is renamed over
    ``path``. If the block or the rename fails, ``tmp`` is removed and ``path`` is as it was
    (an ``OSError`` becomes a one-line :class:`OptionError` naming ``path``)."""
    path = Path(path)
    remove_stale(path)
    tmp = temporary_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as e:
        discard(tmp)
        raise OptionError(f"{path}: cannot write ({e.strerror or e})") from None
    except BaseException:
        discard(tmp)
        raise


def write_file(path, write) -> Path:
    """``write(f)`` into a binary file opened on the temporary of ``path``, then renamed into
    place (:func:`replacing`)."""
    path = Path(path)
    with replacing(path) as tmp:
        with open(tmp, "wb") as f:
            write(f)
    return path
