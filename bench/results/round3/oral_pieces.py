import time, pbvr, statistics
ms = [pbvr.read(f"/work/large/oral_{i:02d}.vtu") for i in (3, 7, 11)]
tf = pbvr.TransferFunction(opacity="0:0,1:0.85")
ts = []
for r in range(2):
    t0 = time.perf_counter()
    n = sum(len(pbvr.sample(m, "density", tf, repetitions=100, threads=2, size=(512, 512))) for m in ms)
    ts.append(time.perf_counter() - t0)
print(f"{n} particles from 3 pieces: {min(ts):.2f} / {max(ts):.2f} s")
