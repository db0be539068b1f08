"""Clipping with the boundary drawn in
A clip plane keeps the half x >= 2 (the particles outside are never made) while the mesh's
boundary, a translucent surface, is drawn into every member with the particles."""

import sys

import pbvr
from pbvr import surfaces

mesh = pbvr.sample_mesh(tetrahedra=False)
tf = pbvr.TransferFunction("coolwarm", "0:0,0.2:0.02,1:0.4")
size = (480, 360)
clip = pbvr.Clip(planes=[((2.0, 0.0, 0.0), (1.0, 0.0, 0.0))])
particles = pbvr.sample(mesh, "density", tf, repetitions=16, size=size, clip=clip,
                        warn_skipped=False)
wall = surfaces.boundary(mesh).with_style(alpha=0.15, colour=(0.8, 0.8, 0.8))
camera = pbvr.Camera.default(mesh).orbit(azimuth=30, elevation=25, zoom=1.1)
image = pbvr.render(particles, tf, camera=camera, size=size, surfaces=[wall])
image = pbvr.annotate.colorbar(image, tf, "density", particles.scalar_range, "bottom")
pbvr.save_image(sys.argv[1], image, force=True)
