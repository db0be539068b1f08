"""A PyVista dataset, and the particles back
PyVista's wavelet (a `pyvista.ImageData`) sampled as a pbvr mesh (converted on the way in);
`pbvr.to_pyvista` gives the particles back as a `pyvista.PolyData` with their scalars,
normals and members."""

import sys

import pyvista

import pbvr

grid = pyvista.Wavelet()
tf = pbvr.TransferFunction("plasma", "0:0,0.4:0,1:0.5")
size = (400, 320)
particles = pbvr.sample(grid, "RTData", tf, repetitions=16, size=size)
cloud = pbvr.to_pyvista(particles)  # PolyData: point arrays scalar, normals, member
camera = pbvr.Camera.default(pbvr.read(grid)).orbit(azimuth=35, elevation=25)
image = pbvr.render(particles, tf, camera=camera, size=size)
image = pbvr.annotate.colorbar(image, tf, "RTData", particles.scalar_range)
image = pbvr.annotate.label(image, f"{cloud.n_points:,} particles", "bottom-right")
pbvr.save_image(sys.argv[1], image, force=True)
