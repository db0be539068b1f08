import sys, time, statistics as st
import pbvr
from pbvr.renderer import Renderer
p = pbvr.load_particles(sys.argv[1]); members = int(sys.argv[2]); pairs = int(sys.argv[3])
tf = pbvr.TransferFunction()
cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
rs = {}
for name in ("tiled", "direct"):
    r = Renderer(tf, camera=cam, size=(512, 512), threads=2)
    r.add(p, p.members[:members]); r._core.set_raster(name); rs[name] = r
import numpy as np
a = rs["tiled"]; b = rs["direct"]
for r in (a, b):
    r.reset(tf, camera=cam, size=(512, 512), background=(0.0,0.0,0.0), shading=True, projection="orthographic"); r.add(p, p.members[:members])
assert np.array_equal(a.image(), b.image())
T = {"tiled": [], "direct": []}
ratios = []
for i in range(pairs):
    order = ("tiled", "direct") if i % 2 == 0 else ("direct", "tiled")
    got = {}
    for name in order:
        r = rs[name]
        t0 = time.perf_counter(); r.reset(tf, camera=cam, size=(512, 512), background=(0.0,0.0,0.0), shading=True, projection="orthographic"); r.add(p, p.members[:members]); got[name] = time.perf_counter() - t0
    for k, v in got.items(): T[k].append(v)
    ratios.append(got["direct"] / got["tiled"])
q = st.quantiles(ratios, n=4)
print(f"members {members}: tiled {st.median(T['tiled'])*1e3:.2f} ms, direct {st.median(T['direct'])*1e3:.2f} ms, direct/tiled {st.median(ratios):.3f} ({q[0]:.3f}-{q[2]:.3f})")
