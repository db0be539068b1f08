# In-process paired frames: a temporary switch in the core (PBVR_AB=0/1, read per call) picks one of two code paths; frames alternate A, B / B, A. Usage: paired_frames.py SET.pbvr W H MEMBERS|all PAIRS
import sys, os, time, statistics
import pbvr
p = pbvr.load_particles(sys.argv[1])
size = (int(sys.argv[2]), int(sys.argv[3]))
members = None if sys.argv[4] == "all" else int(sys.argv[4])
pairs = int(sys.argv[5])
tf = pbvr.TransferFunction()
cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
kw = dict(camera=cam, size=size, threads=2, members=members)
for v in "01": os.environ["PBVR_AB"] = v; pbvr.render(p, tf, **kw)
t = {"0": [], "1": []}
for i in range(pairs):
    for v in ("01" if i % 2 == 0 else "10"):
        os.environ["PBVR_AB"] = v
        t0 = time.perf_counter(); pbvr.render(p, tf, **kw); t[v].append(time.perf_counter() - t0)
r = [b / a for a, b in zip(t["0"], t["1"])]
print("A %.3f ms  B %.3f ms  B/A median %.3f (pairs %d, q1 %.3f q3 %.3f)" % (statistics.median(t["0"])*1e3, statistics.median(t["1"])*1e3, statistics.median(r), pairs, *statistics.quantiles(r, n=4)[0:3:2]))
