"""Reading and sampling piece after piece, with and without reusing freed memory.

Five pieces of the Oral-size mesh (tools/make_large.py oral DIR), each read (``read_vtu``) and
sampled at L_R = 100 and dropped, in a fresh process per mode: ``keep`` (what the command line
does: ``pbvr.memory.keep_freed_memory``) and ``fresh`` (``PBVR_KEEP_FREED_MEMORY=0``: every
large block a fresh mapping). Medians over the pieces, modes interleaved over two rounds.

    .venv/bin/python bench/pieces.py --data /work/large   # writes bench/results/pieces.{json,md}
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "pieces"
PIECES = range(3, 8)
OPACITY = "0:0,1:0.85"


def child(args) -> int:
    import pbvr
    from pbvr.io.vtu import read_vtu
    from pbvr.memory import keep_freed_memory

    on = keep_freed_memory()
    tf = pbvr.TransferFunction("viridis", OPACITY)
    kw = dict(scalar_range=(0.192627, 4.97746), particle_size=0.0437, unit_distance=0.2466,
              repetitions=100, warn_skipped=False)
    read, sample = [], []
    for i in PIECES:
        t0 = time.perf_counter()
        mesh = read_vtu(Path(args.data) / f"oral_{i:02d}.vtu")
        t1 = time.perf_counter()
        particles = pbvr.sample(mesh, "density", tf, **kw)
        read.append(t1 - t0)
        sample.append(time.perf_counter() - t1)
        del mesh, particles
    Path(args.out).write_text(json.dumps({"keep": on, "read_s": read, "sample_s": sample}))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=str(common.LARGE_DATA))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out")
    args = ap.parse_args(argv)
    if args.child:
        return child(args)
    common.import_pbvr(NAME)
    if not all((Path(args.data) / f"oral_{i:02d}.vtu").is_file() for i in PIECES):
        print(f"pieces: needs {args.data}/oral_*.vtu (tools/make_large.py oral)", file=sys.stderr)
        return 1
    runs = {"keep": [], "fresh": []}
    for _ in range(2):
        for mode in ("fresh", "keep"):
            env = dict(os.environ, PBVR_KEEP_FREED_MEMORY="1" if mode == "keep" else "0")
            with tempfile.TemporaryDirectory() as tmp:
                out = Path(tmp) / "row.json"
                subprocess.run([sys.executable, __file__, "--child", "--data", args.data,
                                "--out", str(out)], check=True, env=env, timeout=900)
                runs[mode].append(json.loads(out.read_text()))
    med = {m: {k: statistics.median(v for r in rs for v in r[k]) for k in ("read_s", "sample_s")}
           for m, rs in runs.items()}
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "pieces": list(PIECES), "opacity": OPACITY,
            "runs": runs, "median": med}
    f = common.fmt
    rows = [[m, f(med[m]["read_s"]), f(med[m]["sample_s"])] for m in ("fresh", "keep")]
    md = "\n".join([
        f"# Piece after piece, with and without reusing freed memory ({data['date']})", "",
        common.machine_markdown(data["machine"]), "",
        f"Command: `{data['command']['line']}`; Oral pieces {PIECES.start}..{PIECES.stop - 1} "
        f"(4.5 M hexahedra each), read and sampled at L_R = 100 with `--opacity {OPACITY}`; "
        "medians over 2 rounds x 5 pieces, seconds.", "",
        common.markdown_table(["memory", "read a piece", "sample a piece"], rows), ""])
    common.write_results(NAME, data, md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
