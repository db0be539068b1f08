"""A reader run in a child process, so that a reader that crashes on a damaged file (VTK's
EnSight reader dereferences counts it read from the file unchecked, and dies of a
segmentation fault on a cut or altered file) costs a one-line error, not the process.

:func:`isolated` forks (POSIX; where there is no ``fork``, or inside an MPI run, whose
libraries do not survive a fork, the work runs in this process), runs ``work()`` in the
child and sends its result back through a pipe, pickled (protocol 5); warnings the child
raised are raised again here, and its errors of pbvr's kinds come back as themselves. The
arrays travel out of band: written by the child into a file in memory (Linux's memfd) that
this process maps (no copy here), or, without one, through the pipe
into buffers of their sizes. A child that dies of a signal, or exits without a result, is a
:class:`~pbvr.errors.FormatError` naming the file; so is one that has not given its result
within its time (some readers loop for ever on a damaged file: VTK's EnSight reader on a
geometry file cut inside an ``nfaced`` section, or on a case file with a broken section name):
``timeout`` seconds, or ``PBVR_READ_TIMEOUT`` where it is set.
"""

from __future__ import annotations

import os
import pickle
import select
import signal
import struct
import sys
import time
import warnings

from ..errors import FormatError, PbvrError


def _can_fork() -> bool:
    if not hasattr(os, "fork") or os.environ.get("PBVR_READ_IN_PROCESS"):
        return False
    mpi = sys.modules.get("mpi4py.MPI")
    try:
        return not (mpi is not None and mpi.Is_initialized())
    except Exception:  # noqa: BLE001 - an MPI that cannot say: do not fork under it
        return False


def _widen(fd: int) -> None:
    """The pipe's buffer made as large as the system lets (fewer wake-ups per megabyte)."""
    try:
        import fcntl

        with open("/proc/sys/fs/pipe-max-size") as f:
            size = int(f.read())
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, min(size, 1 << 20))
    except (ImportError, AttributeError, OSError, ValueError):
        pass


#: Alignment of the buffers in the shared file.
_ALIGN = 64


def _write_all(fd: int, part) -> None:
    part = memoryview(part).cast("B")
    while part.nbytes:
        part = part[os.write(fd, part):]


def _send(fd: int, payload, shared=None) -> None:
    """``payload`` pickled with its large buffers out of band: the count of parts and their
    sizes (8-byte little-endian), the pickle, then each buffer's bytes through the pipe, or,
    with ``shared`` (a memory file both processes hold), written there at offsets aligned to
    :data:`_ALIGN` bytes (a size of 0 in the pipe's count says so)."""
    buffers: list = []
    head = pickle.dumps(payload, protocol=5, buffer_callback=buffers.append)
    raws = [b.raw() for b in buffers]
    if shared is not None and raws:
        at = 0
        for raw in raws:
            os.lseek(shared, at, os.SEEK_SET)
            _write_all(shared, raw)
            at += -(-raw.nbytes // _ALIGN) * _ALIGN
        os.ftruncate(shared, at)
        sizes = [0, len(head)] + [r.nbytes for r in raws]
        _write_all(fd, struct.pack(f"<{len(sizes) + 1}Q", len(sizes), *sizes))
        _write_all(fd, head)
        return
    parts = [memoryview(head)] + raws
    sizes = [len(parts)] + [p.nbytes for p in parts]
    for part in [memoryview(struct.pack(f"<{len(sizes)}Q", *sizes))] + parts:
        _write_all(fd, part)


def _fill(fd: int, buffer, deadline: float) -> None:
    """``buffer`` filled from ``fd`` before ``deadline`` (``time.monotonic()``);
    :class:`TimeoutError` past it, :class:`EOFError` where the writer stopped first."""
    view = memoryview(buffer).cast("B")
    while view.nbytes:
        left = deadline - time.monotonic()
        if left <= 0 or not select.select([fd], [], [], left)[0]:
            raise TimeoutError
        n = os.readv(fd, [view])
        if n == 0:
            raise EOFError
        view = view[n:]


def _receive(fd: int, deadline: float, shared=None):
    """What :func:`_send` sent (the buffers written to ``shared`` mapped from it, not
    copied)."""
    count = bytearray(8)
    _fill(fd, count, deadline)
    n = struct.unpack("<Q", count)[0]
    if not 1 <= n <= 1 << 24:
        raise ValueError(n)
    sizes = bytearray(8 * n)
    _fill(fd, sizes, deadline)
    sizes = struct.unpack(f"<{n}Q", sizes)
    if sizes[0] == 0:  # the buffers are in the shared file
        if shared is None:
            raise ValueError("no shared file")
        head = bytearray(sizes[1])
        _fill(fd, head, deadline)
        import mmap

        total = sum(-(-k // _ALIGN) * _ALIGN for k in sizes[2:])
        if os.fstat(shared).st_size < total:
            raise ValueError("a short shared file")
        whole = memoryview(mmap.mmap(shared, total)) if total else memoryview(b"")
        views, at = [], 0
        for k in sizes[2:]:
            views.append(whole[at:at + k])
            at += -(-k // _ALIGN) * _ALIGN
        return pickle.loads(head, buffers=views)
    parts = []
    for size in sizes:
        part = bytearray(size)
        _fill(fd, part, deadline)
        parts.append(part)
    return pickle.loads(parts[0], buffers=parts[1:])


def _memory_file():
    """A file in memory (Linux's memfd) the child writes its arrays to, or None."""
    try:
        return os.memfd_create("pbvr-read", os.MFD_CLOEXEC)
    except (AttributeError, OSError):
        return None


def read_timeout(default: float) -> float:
    """``PBVR_READ_TIMEOUT`` (seconds) where it is set, else ``default``."""
    text = os.environ.get("PBVR_READ_TIMEOUT")
    try:
        value = float(text) if text else default
    except ValueError:
        value = default
    return value if value > 0 else default


def isolated(work, path, what: str, timeout: float = 600.0):
    """``work()`` run in a child process (see the module's description); ``what`` names the
    reader in the error of a child that crashed; ``timeout``: the seconds it has."""
    if not _can_fork():
        return work()
    timeout = read_timeout(timeout)
    sys.stdout.flush()
    sys.stderr.flush()
    read_end, write_end = os.pipe()
    _widen(write_end)
    shared = _memory_file()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 0
        try:
            import faulthandler

            faulthandler.disable()  # a crash is reported by the parent, in one line
            os.close(read_end)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                try:
                    result = ("ok", work())
                except PbvrError as e:
                    result = ("error", e)
                except Exception as e:  # noqa: BLE001 - reported in one line
                    result = ("error", FormatError(f"{path}: {what} failed "
                                                   f"({type(e).__name__}: {e})"))
            messages = [(str(w.message), w.category) for w in caught]
            _send(write_end, (result, messages), shared)
        except BaseException:  # noqa: BLE001 - the parent reports a child without a result
            code = 1
        finally:
            os._exit(code)
    os.close(write_end)
    try:
        try:
            payload = _receive(read_end, time.monotonic() + timeout, shared)
        except (EOFError, pickle.UnpicklingError, ValueError, struct.error):
            payload = None
    except TimeoutError:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise FormatError(f"{path}: {what} did not finish in {timeout:g} s: it loops on a "
                          f"damaged file (PBVR_READ_TIMEOUT=SECONDS gives it longer)") from None
    except BaseException:  # interrupted here (Ctrl-C, an alarm): the child goes too
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise
    finally:
        for fd in (read_end, shared):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
    _, status = os.waitpid(pid, 0)
    if payload is None:
        if os.WIFSIGNALED(status):
            sig = os.WTERMSIG(status)
            try:
                name = signal.Signals(sig).name
            except ValueError:
                name = f"signal {sig}"
            raise FormatError(f"{path}: {what} crashed on this file ({name}): it is damaged or "
                              f"not what its name says")
        raise FormatError(f"{path}: {what} ended without a result (exit status "
                          f"{os.WEXITSTATUS(status)})")
    (kind, value), messages = payload
    for message, category in messages:
        warnings.warn(message, category, stacklevel=3)
    if kind == "error":
        raise value
    return value
