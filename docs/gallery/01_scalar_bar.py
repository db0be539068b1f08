"""The Blunt Fin with a scalar bar, axes and a title
The built-in NASA Blunt Fin sample (density), the turbo colour map with an opacity ramp that
hides the free stream, annotated as `pbvr render --colorbar --axes --title` does it."""

import sys

import pbvr

mesh = pbvr.sample_mesh(tetrahedra=False)
tf = pbvr.TransferFunction("turbo", "0:0,0.06:0,0.12:0.05,0.4:0.15,1:0.6")
size = (480, 360)
particles = pbvr.sample(mesh, "density", tf, scalar_range=(0.9, 3.0), repetitions=16,
                        size=size, warn_skipped=False)
camera = pbvr.Camera.default(mesh).orbit(azimuth=-50, elevation=35, zoom=1.1)
image = pbvr.render(particles, tf, camera=camera, size=size)
image = pbvr.annotate.colorbar(image, tf, "density", particles.scalar_range)
image = pbvr.annotate.axes(image, camera)
image = pbvr.annotate.title(image, "Blunt Fin: density")
pbvr.save_image(sys.argv[1], image, force=True)
