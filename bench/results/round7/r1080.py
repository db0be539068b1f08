import sys, time, statistics as st, pbvr
p = pbvr.load_particles(sys.argv[1]); n = int(sys.argv[2])
tf = pbvr.TransferFunction()
cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
kw = dict(camera=cam, size=(1920, 1080), threads=2)
pbvr.render(p, tf, **kw)
t = []
for _ in range(n):
    t0 = time.perf_counter(); pbvr.render(p, tf, **kw); t.append(time.perf_counter() - t0)
m = st.median(t); print(f"{len(p):,} particles, {m*1e3:.1f} ms, {len(p)/m/1e6:.0f} M/s")
r = pbvr.Renderer.shared(2)
