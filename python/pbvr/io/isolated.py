"""A reader run in a child process, so that a reader that crashes on a damaged file (VTK's
EnSight reader dereferences counts it read from the file unchecked, and dies of a
segmentation fault on a cut or altered file) costs a one-line error, not the process.

:func:`isolated` forks (POSIX; where there is no ``fork``, or inside an MPI run, whose
libraries do not survive a fork, the work runs in this process), runs ``work()`` in the
child and sends its result back through a pipe, pickled (protocol 5: arrays are streamed, not
copied twice); warnings the child raised are raised again here, and its errors of pbvr's kinds
come back as themselves. A child that dies of a signal, or exits without a result, is a
:class:`~pbvr.errors.FormatError` naming the file.
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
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


def isolated(work, path, what: str):
    """``work()`` run in a child process (see the module's description); ``what`` names the
    reader in the error of a child that crashed."""
    if not _can_fork():
        return work()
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
        with os.fdopen(read_end, "rb") as inp:
            try:
                payload = pickle.load(inp)
            except (EOFError, pickle.UnpicklingError, ValueError):
                payload = None
    finally:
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
