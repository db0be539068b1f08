# one process: median sampling pass (TETRA box), coarse and full post frames; prints JSON
import sys, time, statistics as st, json
sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
import numpy as np, pbvr, cells
mesh = cells.build_box("TETRA", 0.04, pbvr, np)
tf = pbvr.TransferFunction(cells.COLORMAP, cells.OPACITY)
def timed(f, n):
    f(); t = []
    for _ in range(n):
        t0 = time.perf_counter(); f(); t.append(time.perf_counter() - t0)
    return st.median(t)
keep = [None]
def samp():
    keep[0] = pbvr.sample(mesh, "f", tf, repetitions=16, particle_size=0.0058, threads=2)
out = {"sample": timed(samp, 15)}
p = pbvr.load_particles("/tmp/prof/post.pbvr")
tf2 = pbvr.TransferFunction()
cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
out["coarse"] = timed(lambda: pbvr.render(p, tf2, camera=cam, size=(512, 512), threads=2, members=2), 200)
out["full"] = timed(lambda: pbvr.render(p, tf2, camera=cam, size=(512, 512), threads=2), 10)
print(json.dumps(out))
