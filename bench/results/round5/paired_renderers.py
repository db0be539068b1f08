# In-process paired renderers: two pbvr.Renderer objects made under PBVR_AB=0 and 1 (a temporary switch in Film::new picked wide or narrow sums), their frames alternating. Usage: paired_renderers.py SET.pbvr W H MEMBERS|all PAIRS
import sys, os, time, statistics
import pbvr
from pbvr.renderer import Renderer
p = pbvr.load_particles(sys.argv[1])
size = (int(sys.argv[2]), int(sys.argv[3]))
members = None if sys.argv[4] == "all" else int(sys.argv[4])
pairs = int(sys.argv[5])
tf = pbvr.TransferFunction()
cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
k = p.repetitions if members is None else members
rs = {}
for v in "01":
    os.environ["PBVR_AB"] = v
    rs[v] = Renderer(threads=2)
def frame(v):
    os.environ["PBVR_AB"] = v
    r = rs[v]
    r.reset(tf, camera=cam, size=size, background=(0, 0, 0), shading=True, projection="perspective", surfaces=())
    r.add(p, p.members[:k]); return r.image()
for v in "01": frame(v); frame(v)
t = {"0": [], "1": []}
for i in range(pairs):
    for v in ("01" if i % 2 == 0 else "10"):
        t0 = time.perf_counter(); frame(v); t[v].append(time.perf_counter() - t0)
r = [b / a for a, b in zip(t["0"], t["1"])]
print("%s %s %s: A %.3f ms  B %.3f ms  B/A median %.3f (pairs %d, q1 %.3f q3 %.3f)" % (sys.argv[1].split('/')[-1], size, sys.argv[4], statistics.median(t["0"])*1e3, statistics.median(t["1"])*1e3, statistics.median(r), pairs, *statistics.quantiles(r, n=4)[0:3:2]))
