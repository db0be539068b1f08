"""How compact on screen are runs of consecutive particles of one member (the sampler's
Morton cell order)? For runs of K particles of every 8th member: the share of particles in
runs that fall in one 32 x 32 tile, and in at most 2 x 2 tiles; and the median screen step
between consecutive particles. The speed suite's orthographic view (azimuth 30, elevation
20), an orthographic projection computed here from the camera's basis.

    .venv/bin/pbvr sample /work/shared/data/plot3d_lox_post/postxyz.bin --tetrahedra \\
        --field energy --projection orthographic --repetitions 144 -o post.pbvr
    .venv/bin/python bench/results/round4/brick_coherence.py post.pbvr
"""
import sys

import numpy as np

import pbvr

p = pbvr.load_particles(sys.argv[1])
cam = pbvr.Camera.default(p.options["bounds"], "orthographic").orbit(30, 20, 1.0)
pos = p.positions.astype(np.float64)
f, e, up = np.array(cam.focal_point), np.array(cam.position), np.array(cam.view_up)
d = (f - e) / np.linalg.norm(f - e)
r = np.cross(d, up)
r /= np.linalg.norm(r)
u = np.cross(r, d)
offs = p.member_offsets
for w, h in ((512, 512), (1920, 1080)):
    s = cam.parallel_scale
    x = (pos - f) @ r / (2 * s) * h + w / 2
    y = (pos - f) @ u / (2 * s) * h + h / 2
    tx, ty = np.floor(x / 32).astype(np.int64), np.floor(y / 32).astype(np.int64)
    a, b = int(offs[0]), int(offs[1])
    step = np.median(np.hypot(np.diff(x[a:b]), np.diff(y[a:b])))
    rows = []
    for k in (8, 16, 32, 64, 128):
        one = two = n = 0
        for m in range(0, len(offs) - 1, 8):
            a, b = int(offs[m]), int(offs[m + 1])
            nn = (b - a) // k * k
            X, Y = tx[a:a + nn].reshape(-1, k), ty[a:a + nn].reshape(-1, k)
            sx, sy = X.max(1) - X.min(1), Y.max(1) - Y.min(1)
            one += ((sx == 0) & (sy == 0)).sum() * k
            two += ((sx <= 1) & (sy <= 1)).sum() * k
            n += nn
        rows.append(f"K={k}: one tile {one / n:.2f}, <= 2x2 {two / n:.2f}")
    print(f"{w} x {h}: median step {step:.1f} px; " + "; ".join(rows))
