"""A reader run in a child process, so that a reader that crashes on a damaged file (VTK's
EnSight reader dereferences counts it read from the file unchecked, and dies of a
segmentation fault on a cut or altered file) costs a one-line error, not the process.

:func:`isolated` forks (POSIX; where there is no ``fork``, or inside an MPI run, whose
libraries do not survive a fork, the work runs in this process), runs ``work()`` in the
child and sends its result back through a pipe, pickled (protocol 5: arrays are streamed, not
copied twice); warnings the child raised are raised again here, and its errors of pbvr's kinds
come back as themselves. A child that dies of a signal, or exits without a result, is a
:class:`~pbvr.errors.FormatError` naming the file; so is one that has not given its result
within its time (some readers loop for ever on a damaged file: VTK's EnSight reader on a
geometry file cut inside an ``nfaced`` section, or on a case file with a broken section name):
``timeout`` seconds, or ``PBVR_READ_TIMEOUT`` where it is set.
"""

from __future__ import annotations

import io
import os
import pickle
import select
import signal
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


class _Deadline(io.RawIOBase):
    """The read end of a pipe, read until a deadline (``time.monotonic()``)."""

    def __init__(self, fd: int, deadline: float):
        self.fd, self.deadline = fd, deadline

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        left = self.deadline - time.monotonic()
        if left <= 0 or not select.select([self.fd], [], [], left)[0]:
            raise TimeoutError
        data = os.read(self.fd, len(buffer))
        buffer[:len(data)] = data
        return len(data)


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
    pid = os.fork()
    if pid == 0:  # the child: never returns
        code = 0
        try:
            import faulthandler

            faulthandler.disable()  # a crash is reported by the parent, in one line
            os.close(read_end)
            with os.fdopen(write_end, "wb") as out:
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
                pickle.dump((result, messages), out, protocol=5)
        except BaseException:  # noqa: BLE001 - the parent reports a child without a result
            code = 1
        finally:
            os._exit(code)
    os.close(write_end)
    try:
        with io.BufferedReader(_Deadline(read_end, time.monotonic() + timeout), 1 << 20) as inp:
            try:
                payload = pickle.load(inp)
            except (EOFError, pickle.UnpicklingError, ValueError):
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
        try:
            os.close(read_end)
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
