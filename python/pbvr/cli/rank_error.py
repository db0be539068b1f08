"""An error under MPI, told in one line.

A failing rank must end every rank (the others may be waiting for it in a collective), and
the user must read one line naming the rank where it failed, not one per rank. Every failing
rank reports to rank 0 (a message of its own tag, so that it never meets a collective's);
rank 0 gathers the reports for :data:`GATHER_SECONDS`, prints the line of the rank where the
error arose (the lowest such rank; a rank that only heard of another's error, as
``pbvr.distributed`` passes a failure to every rank, is not where it arose) and answers each
reporter. When every rank reported, all end cleanly with status 1 (no ``MPI_Abort`` and its
messages); else rank 0 aborts the job. A rank that rank 0 does not answer within
:data:`ANSWER_SECONDS` (rank 0 is elsewhere: the error is this rank's alone) prints its own
line and aborts the job.
"""

from __future__ import annotations

import sys
import time

#: The tags of the reports and answers (outside those pbvr's collectives use).
REPORT_TAG, ANSWER_TAG = 7301, 7302
#: How long rank 0 gathers reports, and how long a rank waits for rank 0's answer.
GATHER_SECONDS = 1.0
ANSWER_SECONDS = 3.0
#: Seconds between writing the line and aborting: mpiexec tears every rank down on an
#: abort and can drop what it has not forwarded yet.
ABORT_GRACE_SECONDS = 0.2


def arose_here(error) -> bool:
    """Whether ``error`` arose on this rank: an error with a ``rank`` attribute names where it
    arose (:func:`pbvr.distributed.agreed` sets it on every rank), any other arose here."""
    return getattr(error, "rank", None) is None


def line(rank: int, text: str) -> str:
    return f"pbvr: error: rank {rank}: {text}"


def _print(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _poll(test, seconds: float):
    """``test()`` until it gives something other than None or ``seconds`` pass."""
    deadline = time.monotonic() + seconds
    while True:
        got = test()
        if got is not None or time.monotonic() >= deadline:
            return got
        time.sleep(0.005)


def end_ranks(comm, error) -> int:
    """End this rank after ``error`` (see the module). Returns 1 where the rank ends
    cleanly; otherwise the job is aborted."""
    from mpi4py import MPI

    rank, size = comm.Get_rank(), comm.Get_size()
    report = (rank, getattr(error, "rank", None), arose_here(error), str(error))
    if size == 1:
        _print(line(rank, report[3]))
        return 1
    if rank != 0:
        request = comm.isend(report, dest=0, tag=REPORT_TAG)

        def answered():
            return comm.recv(source=0, tag=ANSWER_TAG) if comm.iprobe(source=0, tag=ANSWER_TAG) else None

        answer = _poll(answered, ANSWER_SECONDS)
        if answer == "exit":
            request.wait()
            return 1
        if answer is None:  # rank 0 is elsewhere: this rank's error alone
            _print(line(rank, report[3]))
            time.sleep(ABORT_GRACE_SECONDS)
        else:  # rank 0 printed and aborts the job; abort it anyway if it does not
            time.sleep(ANSWER_SECONDS)
        comm.Abort(1)
        return 1
    reports = {0: report}
    status = MPI.Status()

    def gathered():
        while comm.iprobe(source=MPI.ANY_SOURCE, tag=REPORT_TAG, status=status):
            got = comm.recv(source=status.Get_source(), tag=REPORT_TAG)
            reports[got[0]] = got
        return True if len(reports) == size else None

    everyone = _poll(gathered, GATHER_SECONDS) is not None
    named = [r for r in reports.values() if r[1] is not None]
    arisen = [r for r in reports.values() if r[2]]
    if named:
        where, text = named[0][1], named[0][3]
    elif arisen:
        where, text = min(arisen)[0], min(arisen)[3]
    else:
        where, text = 0, report[3]
    _print(line(where, text))
    answers = [comm.isend("exit" if everyone else "abort", dest=r, tag=ANSWER_TAG)
               for r in reports if r != 0]
    if everyone:
        MPI.Request.Waitall(answers)
        return 1
    time.sleep(ABORT_GRACE_SECONDS)
    comm.Abort(1)
    return 1
