"""Level of detail: 1, 4 and 32 members
One renderer's film grows member by member (`pbvr.Renderer.add`): the image after 1, 4 and
32 ensemble members, side by side. The last is the bits of `pbvr.render` of all 32."""

import sys

import numpy as np

import pbvr

mesh = pbvr.sample_mesh(tetrahedra=False)
tf = pbvr.TransferFunction("viridis", "0:0,0.1:0,0.3:0.1,1:0.5")
size = (240, 200)
camera = pbvr.Camera.default(mesh).orbit(azimuth=-40, elevation=25, zoom=1.2)
renderer = pbvr.Renderer(tf, camera=camera, size=size)
panels, done = [], 0
for members in (1, 4, 32):
    renderer.add(pbvr.sample(mesh, "density", tf, repetitions=32, members=range(done, members),
                             size=size, warn_skipped=False))
    done = members
    panels.append(pbvr.annotate.label(renderer.image(), f"{members} member(s)"))
pbvr.save_image(sys.argv[1], np.concatenate(panels, axis=1), force=True)
