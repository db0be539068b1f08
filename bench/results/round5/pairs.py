"""What the paired-frame scripts share: the command line (SET.pbvr W H MEMBERS|all PAIRS), the
speed suite's view, and the A, B / B, A loop with the median of the per-pair ratios."""
import statistics
import sys
import time

import pbvr


def setup():
    """``(particles, size, members or None, pairs, transfer function, camera)`` from argv."""
    p = pbvr.load_particles(sys.argv[1])
    size = (int(sys.argv[2]), int(sys.argv[3]))
    members = None if sys.argv[4] == "all" else int(sys.argv[4])
    tf = pbvr.TransferFunction()
    cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
    return p, size, members, int(sys.argv[5]), tf, cam


def run(frame, pairs: int) -> str:
    """Time ``frame("0")`` and ``frame("1")`` in alternating order, ``pairs`` times: the
    medians and the median (quartiles) of B/A."""
    t = {"0": [], "1": []}
    for i in range(pairs):
        for v in ("01" if i % 2 == 0 else "10"):
            t0 = time.perf_counter()
            frame(v)
            t[v].append(time.perf_counter() - t0)
    r = [b / a for a, b in zip(t["0"], t["1"])]
    q1, _, q3 = statistics.quantiles(r, n=4)
    return "A %.3f ms  B %.3f ms  B/A median %.3f (pairs %d, q1 %.3f q3 %.3f)" % (
        statistics.median(t["0"]) * 1e3, statistics.median(t["1"]) * 1e3,
        statistics.median(r), pairs, q1, q3)
