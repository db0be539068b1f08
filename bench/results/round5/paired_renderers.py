# In-process paired renderers: two pbvr.Renderer objects made under PBVR_AB=0 and 1 (a temporary switch in Film::new picked wide or narrow sums), their frames alternating. Usage: paired_renderers.py SET.pbvr W H MEMBERS|all PAIRS
import os
import sys
from pbvr.renderer import Renderer
from pairs import run, setup
p, size, members, pairs, tf, cam = setup()
k = p.repetitions if members is None else members
rs = {}
for v in "01":
    os.environ["PBVR_AB"] = v
    rs[v] = Renderer(threads=2)


def frame(v):
    os.environ["PBVR_AB"] = v
    r = rs[v]
    r.reset(tf, camera=cam, size=size, background=(0, 0, 0), shading=True, projection="perspective", surfaces=())
    r.add(p, p.members[:k]); return r.image()


for v in "01": frame(v); frame(v)
print("%s %s %s: %s" % (sys.argv[1].split('/')[-1], size, sys.argv[4], run(frame, pairs)))
