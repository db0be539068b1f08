# In-process paired frames: a temporary switch in the core (PBVR_AB=0/1, read per call) picks one of two code paths; frames alternate A, B / B, A. Usage: paired_frames.py SET.pbvr W H MEMBERS|all PAIRS
import os
import pbvr
from pairs import run, setup
p, size, members, pairs, tf, cam = setup()
kw = dict(camera=cam, size=size, threads=2, members=members)


def frame(v):
    os.environ["PBVR_AB"] = v
    pbvr.render(p, tf, **kw)


for v in "01": frame(v)
print(run(frame, pairs))
