# Renderer.image_uint8 against to_uint8(Renderer.image()) for a 2-member film. Usage: uint8_image.py SET.pbvr
import sys
import time, statistics, pbvr
from pbvr.output import to_uint8
p = pbvr.load_particles(sys.argv[1])
tf = pbvr.TransferFunction()
cam = pbvr.Camera.default(p.options['bounds'], 'orthographic').orbit(30, 20, 1.0)
for size in [(512,512),(1920,1080)]:
    r = pbvr.Renderer(tf, camera=cam, size=size, threads=2).add(p, range(0, 2))
    for f,name in [(lambda: to_uint8(r.image()), 'to_uint8(image())'), (r.image_uint8, 'image_uint8()'), (r.image, 'image()')]:
        f(); t=[]
        for _ in range(100):
            t0=time.perf_counter(); f(); t.append(time.perf_counter()-t0)
        print(size, name, '%.3f ms' % (statistics.median(t)*1e3))
