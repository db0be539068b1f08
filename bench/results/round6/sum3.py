import json, sys, statistics as st
rows = [l.split(" ", 1) for l in open(sys.argv[1])]
d = {}
for t, j in rows:
    v = json.loads(j) if j.strip().startswith("{") else dict(zip(["wall", "sampling", "render"], map(float, j.split())))
    d.setdefault(t, []).append(v)
names = list(d); base = names[0]
for k in d[base][0]:
    print(k, "  ".join("%s %.4g" % (n, st.median([r[k] for r in d[n]])) for n in names),
          " | ratios vs %s: " % base + "  ".join("%s %.3f" % (n, st.median([y[k] / x[k] for x, y in zip(d[base], d[n])])) for n in names[1:]))
