# probe: TETRA box sampling, in process. usage: tet.py N [AB]
import sys, time, statistics, os
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
import numpy as np, pbvr, cells
mesh = cells.build_box("TETRA", 0.04, pbvr, np)
tf = pbvr.TransferFunction(cells.COLORMAP, cells.OPACITY)
dt = pbvr.default_unit_distance(mesh)
sigma = cells.size_for(pbvr, mesh, "f", tf, 16, 3e6, None, dt, 2)
def call():
    return pbvr.sample(mesh, "f", tf, repetitions=16, particle_size=sigma, unit_distance=dt, threads=2)
n = int(sys.argv[1]); ab = len(sys.argv) > 2
p = call(); print("particles", len(p))
t = {"0": [], "1": []}
for i in range(n):
    for v in (("01" if i % 2 == 0 else "10") if ab else "0"):
        os.environ["PBVR_AB"] = v
        t0 = time.perf_counter(); p = call(); t[v].append(time.perf_counter() - t0); del p
m0 = statistics.median(t["0"])
print("A %.1f ms %.1f M/s" % (m0*1e3, 3/m0))
if ab:
    r = [b / a for a, b in zip(t["0"], t["1"])]
    print("B %.1f ms  B/A median %.3f q1 %.3f q3 %.3f" % (statistics.median(t["1"])*1e3, statistics.median(r), *statistics.quantiles(r, n=4)[0:3:2]))
