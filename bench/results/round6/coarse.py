import sys, time, statistics as st
import pbvr
from pbvr.renderer import Renderer
p = pbvr.load_particles(sys.argv[1]); N = int(sys.argv[2]) if len(sys.argv) > 2 else 400
tf = pbvr.TransferFunction()
cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
kw = dict(camera=cam, size=(512, 512), threads=2, members=2)
for _ in range(20): pbvr.render(p, tf, **kw)
r = Renderer.shared(2)
T = {"render": [], "reset": [], "add": [], "image": [], "image_u8": []}
sub = p.members[:2]
for i in range(N):
    t0 = time.perf_counter(); pbvr.render(p, tf, **kw); T["render"].append(time.perf_counter() - t0)
    t0 = time.perf_counter(); r.reset(tf, camera=cam, size=(512, 512), projection="perspective", background=(0.0,0.0,0.0), shading=True); t1 = time.perf_counter()
    r.add(p, sub); t2 = time.perf_counter(); r.image(); t3 = time.perf_counter(); r.image_uint8(); t4 = time.perf_counter()
    T["reset"].append(t1 - t0); T["add"].append(t2 - t1); T["image"].append(t3 - t2); T["image_u8"].append(t4 - t3)
print("  ".join("%s %.3f" % (k, st.median(v) * 1e3) for k, v in T.items()), "ms")
