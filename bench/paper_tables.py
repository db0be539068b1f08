"""The paper's tables: the paper's Tables 1, 2 and 5 on this machine, frame cost against mesh size next
to VTK's unstructured volume mappers, and pbvr's error to the reference beside VTK's.

Workload (the speed issue's): 512 x 512, transfer function viridis with the opacity ramp
0 -> 0.1 over the field's range, opacity unit distance = bounding-box diagonal / 100 (pbvr's
defaults), particle size one pixel, Poisson sampler, seed 0, shading on for pbvr's timings.
Camera: the default *orthographic* view orbited by azimuth 30, elevation 20 (VTK's ray caster
integrates along rays and pbvr's reference along view depth: the two agree for parallel rays
only, docs/CONVENTIONS.md item 3, so the error comparison needs a parallel projection; speed
does not depend on it).

Meshes: the NASA Blunt Fin and the LOx post, each hexahedron split into 6 tetrahedra (224,874
and 616,050 tets; the paper's Table 1 counts), fields ``density`` and ``energy`` (the post's density is constant); and the post refined by
splitting every tetrahedron into 8 (edge midpoints, field interpolated linearly, so the
field and the particles are the same), once and twice (4.9 M and 39.4 M tets).

Sections:

- ``table1``: tets, nodes, particles at L_R = 144, sampling time, frame time and fps (all
  members), particle memory, peak RSS.
- ``table2`` (Blunt Fin): sub-pixel levels L_S = 2..14 against repetition levels L_R = L_S^2:
  particles, particle memory, frame-buffer bytes (pbvr's; and the L_S-times-larger buffer the
  paper's sub-pixel method needs), fps.
- ``table5``: coarse (L_R = 2) and fine (L_R = 100) fps, and one member.
- ``scaling``: the post at refinement 0, 1, 2: pbvr sampling time, frame time at L_R = 4 and
  144; VTK's vtkUnstructuredGridVolumeRayCastMapper and vtkProjectedTetrahedraMapper frame
  times in the same run (a child interpreter with ``vtk``, ``--vtk-python``; VTK is an optional
  benchmark dependency). VTK's frame time is the median of two renders after the first (the
  first builds VTK's acceleration structures; it is reported apart). Opacity is passed to VTK as
  ``-ln(1 - alpha)`` per unit distance dt, as bench/vtk_crosscheck.py explains.
- ``error``: the mean RGB distance (paper's error, ``pbvr.metrics``) to ``pbvr.reference``
  (shading off, the same camera) of pbvr at L_R = 2, 4, 16, 64, 144 and of VTK's two mappers,
  beside their frame times, on the Blunt Fin and the post.

    .venv/bin/python bench/paper_tables.py           # everything (about 20 minutes)
    .venv/bin/python bench/paper_tables.py --quick   # small: no refinement, fewer repeats
    .venv/bin/python bench/paper_tables.py --refine 1 # refine the post once only

Writes bench/results/paper_tables.json and bench/results/paper_tables.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

NAME = "paper_tables"
POST_GRID = common.POST_GRID
DEFAULT_VTK_PYTHON = "/tmp/vtkenv/bin/python"
AZIMUTH, ELEVATION = 30.0, 20.0
SIZE = (512, 512)
ERROR_LEVELS = (2, 4, 16, 64, 144)

#: target key -> (direction, value, what)
TARGETS = {
    "sampling_rate_tets": (">=", 30e6, "sampling, linear tets, particles/s"),
    "render_rate": (">=", 150e6, "rendering, all members, particles/s"),
    "one_member_1M_ms": ("<=", 10.0, "one member of 1 M particles, ms"),
    "post_144_vs_vtk": (">=", 5.0, "post L_R = 144 frame, times faster than VTK's fastest"),
    "post_4_vs_vtk": (">=", 100.0, "post L_R = 4 frame, times faster than VTK's fastest"),
    "refined_144_ratio": ("<=", 1.5, "39 M-tet post L_R = 144 frame / unrefined post's"),
}

VTK_CHILD = r'''
import json, sys, time
import numpy as np
import vtk
from vtk.util import numpy_support

work = sys.argv[1]
sys.path.insert(0, sys.argv[3])
import vtk_scene

cfg = json.load(open(f"{work}/config.json"))
out = {"vtk_version": vtk.vtkVersion.GetVTKVersion(), "mappers": {}}
t0 = time.perf_counter()
points = np.load(f"{work}/points.npy")
tets = np.load(f"{work}/tets.npy")
scalar = np.load(f"{work}/scalar.npy")
grid = vtk.vtkUnstructuredGrid()
pts = vtk.vtkPoints()
pts.SetData(numpy_support.numpy_to_vtk(points, deep=1))
grid.SetPoints(pts)
n = tets.shape[0]
cells = vtk.vtkCellArray()
offsets = numpy_support.numpy_to_vtkIdTypeArray(np.arange(0, 4 * n + 1, 4, dtype=np.int64), deep=1)
conn = numpy_support.numpy_to_vtkIdTypeArray(tets.reshape(-1).astype(np.int64), deep=1)
cells.SetData(offsets, conn)
grid.SetCells(vtk.VTK_TETRA, cells)
arr = numpy_support.numpy_to_vtk(scalar, deep=1)
arr.SetName("s")
grid.GetPointData().SetScalars(arr)
del points, tets
out["build_s"] = time.perf_counter() - t0
out["cells"] = grid.GetNumberOfCells()
prop = vtk_scene.volume_property(cfg)


def run(mapper, label):
    r = vtk_scene.render(mapper, prop, cfg, f"{work}/{label}.npy", turns=(0.5, -0.5))
    out["mappers"][label] = {"first_render_s": r["first_render_s"], "frame_s": r["frame_s"]}


label = sys.argv[2]
if label == "raycast":
    mapper = vtk.vtkUnstructuredGridVolumeRayCastMapper()
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetImageSampleDistance(1.0)
else:
    mapper = vtk.vtkProjectedTetrahedraMapper()
mapper.SetInputData(grid)
run(mapper, label)
json.dump(out, open(f"{work}/vtk_{label}.json", "w"), indent=2)
'''


# --------------------------------------------------------------------------------------------
# Meshes

def field_of(mesh) -> str:
    """The field rendered: ``energy`` on the LOx post (its density is constant), else
    ``density``, as in bench/fidelity.py."""
    return "energy" if "lox_post" in mesh.source else "density"


def refine_tetrahedra(pbvr, mesh, field: str):
    """Every tetrahedron split into 8 (Bey's red refinement: 4 corner tetrahedra and the
    octahedron cut along one diagonal), edge midpoints shared between neighbours, the field
    interpolated linearly at the midpoints (exact for the linear field of a tetrahedron), and
    every new tetrahedron positively oriented."""
    tets = mesh.connectivity.reshape(-1, 4)
    pts = mesh.points
    s = mesh.point_data[field]
    pairs = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
    a = tets[:, pairs[:, 0]].reshape(-1)
    b = tets[:, pairs[:, 1]].reshape(-1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n0 = np.int64(pts.shape[0])
    key = lo * n0 + hi
    uniq, inverse = np.unique(key, return_inverse=True)
    del key
    e_lo, e_hi = uniq // n0, uniq % n0
    mid = n0 + inverse.reshape(-1, 6)  # point index of each tet's 6 edge midpoints
    new_pts = np.concatenate([pts, 0.5 * (pts[e_lo] + pts[e_hi])])
    new_s = np.concatenate([s, 0.5 * (s[e_lo] + s[e_hi])])
    del uniq, inverse, e_lo, e_hi, a, b, lo, hi
    v0, v1, v2, v3 = (tets[:, i] for i in range(4))
    m01, m02, m03, m12, m13, m23 = (mid[:, i] for i in range(6))
    children = [
        (v0, m01, m02, m03), (m01, v1, m12, m13), (m02, m12, v2, m23), (m03, m13, m23, v3),
        (m01, m02, m03, m13), (m01, m02, m12, m13), (m02, m03, m13, m23), (m02, m12, m13, m23),
    ]
    out = np.stack([np.stack(c, axis=1) for c in children], axis=1).reshape(-1, 4)
    del children, mid
    p = new_pts
    d1 = p[out[:, 1]] - p[out[:, 0]]
    d2 = p[out[:, 2]] - p[out[:, 0]]
    d3 = p[out[:, 3]] - p[out[:, 0]]
    neg = np.einsum("ij,ij->i", d1, np.cross(d2, d3)) < 0
    del d1, d2, d3
    out[neg, 1], out[neg, 2] = out[neg, 2].copy(), out[neg, 1].copy()
    n = out.shape[0]
    return pbvr.Mesh(points=new_pts, cell_types=np.full(n, int(pbvr.CellType.TETRA), dtype=np.uint8),
                     offsets=np.arange(0, 4 * n + 1, 4, dtype=np.int64),
                     connectivity=out.reshape(-1), point_data={field: new_s},
                     source=f"{mesh.source} refined x8")


# --------------------------------------------------------------------------------------------
# Measurements

def camera_for(pbvr, mesh):
    return pbvr.Camera.default(mesh, "orthographic").orbit(AZIMUTH, ELEVATION)


def sample(pbvr, mesh, tf, reps, threads, subpixel=1):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pbvr.sample(mesh, field_of(mesh), tf, repetitions=reps, subpixel=subpixel, size=SIZE,
                           projection="orthographic", threads=threads)


def frame(pbvr, particles, tf, cam, threads, repeats, members=None, shading=True):
    return common.timed(lambda: pbvr.render(particles, tf, camera=cam, size=SIZE, members=members,
                                            threads=threads, shading=shading), repeats)


def vtk_run(args, mesh, tf, cam, lohi, dt, work: Path, timeout: float,
            mappers=("raycast", "projected_tetrahedra")) -> dict:
    """VTK's ``mappers`` (by default both) on ``mesh`` in a child interpreter; their images land
    in ``work``."""
    tets = mesh.connectivity.reshape(-1, 4)
    np.save(work / "points.npy", np.ascontiguousarray(mesh.points, dtype=np.float64))
    np.save(work / "tets.npy", tets)
    np.save(work / "scalar.npy", np.ascontiguousarray(mesh.point_data[field_of(mesh)], dtype=np.float64))
    cfg = {"scalar_range": list(lohi), "colour_table": tf.colour_table.tolist(),
           "opacity_table": tf.opacity_table.tolist(), "unit_distance": dt, "size": list(SIZE),
           "camera": {"position": list(cam.position), "focal_point": list(cam.focal_point),
                      "view_up": list(cam.view_up), "view_angle": cam.view_angle,
                      "parallel_scale": cam.parallel_scale,
                      "parallel_projection": bool(cam.parallel_projection)}}
    (work / "config.json").write_text(json.dumps(cfg))
    (work / "child.py").write_text(VTK_CHILD)
    res = {"mappers": {}}
    for label in mappers:
        # One child per mapper, each with its own time limit.
        t0 = time.perf_counter()
        try:
            proc = subprocess.run([args.vtk_python, str(work / "child.py"), str(work), label,
                                   str(Path(__file__).resolve().parent)],
                                  capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            res[f"{label}_error"] = f"did not finish within {timeout:.0f} s"
            continue
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["failed"]
            res[f"{label}_error"] = f"exit {proc.returncode}: {tail[0]}"
            continue
        out = json.loads((work / f"vtk_{label}.json").read_text())
        m = out["mappers"][label]
        m["frame_median_s"] = float(np.median(m["frame_s"]))
        m["child_wall_s"] = time.perf_counter() - t0
        m["build_s"] = out["build_s"]
        res["mappers"][label] = m
        res["vtk_version"] = out["vtk_version"]
    return res


def tile_frame_bytes(level: int, threads: int) -> int:
    """pbvr's frame memory at sub-pixel level ``level``: the sums (32 bytes per output pixel)
    and, per thread, one tile's Z-buffer, touched list and 32-bit sums. The tile size follows
    ``Grid::new`` in crates/pbvr-core/src/render/tiles.rs."""
    out = 32 // level if level < 8 else max(1, 64 // level)
    side = out * level
    return SIZE[0] * SIZE[1] * 32 + threads * (side * side * (16 + 2) + out * out * 16)


def table2(pbvr, mesh, tf, th, reps, quick):
    """Sub-pixel levels L_S = 2..14 against repetition levels L_R = L_S^2."""
    cam = camera_for(pbvr, mesh)
    rows = []
    for L in range(2, 7 if quick else 15):
        sub = sample(pbvr, mesh, tf, 1, th, subpixel=L)
        fs = frame(pbvr, sub, tf, cam, th, max(2, reps // 2))
        ens = sample(pbvr, mesh, tf, L * L, th)
        fe = frame(pbvr, ens, tf, cam, th, max(2, reps // 2))
        w, h = SIZE
        rows.append({
            "level": L, "subpixel_particles": len(sub), "ensemble_particles": len(ens),
            "subpixel_particle_bytes": len(sub) * 20, "ensemble_particle_bytes": len(ens) * 20,
            "pbvr_frame_bytes": tile_frame_bytes(L, th),
            "full_subpixel_buffer_bytes": (w * L) * (h * L) * 8,
            "subpixel_fps": 1 / fs.median, "ensemble_fps": 1 / fe.median,
            "subpixel_frame": fs.as_dict(), "ensemble_frame": fe.as_dict()})
        say(f"Table 2 L={L}: sub-pixel {len(sub):,} particles {fs.median*1e3:.1f} ms, "
            f"L_R={L*L} {len(ens):,} particles {fe.median*1e3:.1f} ms")
        del sub, ens
    return rows


def say(*a):
    print(*a, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="no refinement, fewer repeats, Table 2 to L_S = 6")
    ap.add_argument("--refine", type=int, default=2, help="refinements of the post (0-2, default 2)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--vtk-python", default=DEFAULT_VTK_PYTHON)
    ap.add_argument("--vtk-timeout", type=float, default=900.0, help="seconds per VTK mapper run")
    ap.add_argument("--no-vtk", action="store_true")
    ap.add_argument("--table2-only", action="store_true",
                    help="only Table 2, written to bench/results/paper_tables-table2.json and .md")
    args = ap.parse_args(argv)
    pbvr = common.import_pbvr(NAME)
    from pbvr import metrics
    if args.quick:
        args.refine, args.repeats = 0, 2
    reps, th = args.repeats, args.threads
    if args.table2_only:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mesh = pbvr.sample_mesh(tetrahedra=True)
        t0 = time.perf_counter()
        data = {"benchmark": f"{NAME}-table2", "date": common.utc_now(), "machine": common.machine(),
                "command": common.command(), "size": SIZE, "threads": th, "repeats": max(2, reps // 2),
                "table2": table2(pbvr, mesh, pbvr.TransferFunction(), th, reps, args.quick)}
        data["wall_s"] = time.perf_counter() - t0
        md = "\n".join([f"# The paper's tables, Table 2 only ({data['date']})", "", common.machine_markdown(data["machine"]),
                         "", f"Command: `{data['command']['line']}`; {th} threads, 512 x 512, medians of "
                         f"{data['repeats']} timed calls after a warm-up.", "", table2_markdown(data["table2"])])
        common.write_results(f"{NAME}-table2", data, md)
        say(f"wrote bench/results/{NAME}-table2.json and .md")
        return 0
    vtk_version = None if args.no_vtk else common.vtk_version(args.vtk_python)
    if not args.no_vtk and vtk_version is None:
        say(f"VTK not found at {args.vtk_python}: VTK columns are skipped "
            f"(make one with: python3 -m venv /tmp/vtkenv && /tmp/vtkenv/bin/pip install vtk numpy)")
    tf = pbvr.TransferFunction()
    data = {"benchmark": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(), "size": SIZE, "threads": th, "repeats": reps,
            "camera": f"orthographic default, azimuth {AZIMUTH}, elevation {ELEVATION}",
            "vtk_version": vtk_version, "table1": [], "table2": [], "table5": [], "scaling": [],
            "error": []}
    t_start = time.perf_counter()
    meshes = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        meshes["Blunt Fin"] = pbvr.sample_mesh(tetrahedra=True)
        meshes["LOx post"] = pbvr.read(POST_GRID, tetrahedra=True)

    # Table 1, Table 5, one member; particle sets kept for the error section.
    sets = {}
    for name, mesh in meshes.items():
        cam = camera_for(pbvr, mesh)
        ts = common.timed(lambda: sample(pbvr, mesh, tf, 144, th), reps)
        p = ts.result
        sets[name] = p
        n = len(p)
        f144 = frame(pbvr, p, tf, cam, th, reps)
        f100 = frame(pbvr, p, tf, cam, th, reps, members=100)
        f4 = frame(pbvr, p, tf, cam, th, reps, members=4)
        f2 = frame(pbvr, p, tf, cam, th, reps, members=2)
        f1 = frame(pbvr, p, tf, cam, th, reps, members=1)
        per_member = n / 144
        row = {"mesh": name, "tets": mesh.n_cells, "nodes": mesh.n_points, "particles": n,
               "particle_bytes": p.nbytes if hasattr(p, "nbytes") else n * 20,
               "sampling": ts.as_dict(), "sampling_rate": n / ts.median,
               "frame_144": f144.as_dict(), "fps_144": 1 / f144.median,
               "render_rate": n / f144.median, "peak_rss_bytes": common.peak_rss_bytes()}
        data["table1"].append(row)
        data["table5"].append({"mesh": name, "fps_2": 1 / f2.median, "fps_4": 1 / f4.median,
                               "fps_100": 1 / f100.median, "one_member_s": f1.median,
                               "one_member_particles": int(per_member),
                               "frame_2": f2.as_dict(), "frame_4": f4.as_dict(),
                               "frame_100": f100.as_dict(), "frame_1": f1.as_dict()})
        say(f"{name}: {mesh.n_cells:,} tets, {n:,} particles, sampling {ts.median*1e3:.0f} ms "
            f"({n/ts.median/1e6:.1f} M/s), L_R=144 frame {f144.median*1e3:.1f} ms "
            f"({n/f144.median/1e6:.0f} M/s), L_R=2 {f2.median*1e3:.2f} ms, one member {f1.median*1e3:.2f} ms")

    # One member of about 1 M particles: the first 36 members of the Blunt Fin set as one.
    p = sets["Blunt Fin"]
    k = 36
    end = int(p.member_offsets[k])
    one = pbvr.ParticleSet(p.positions[:end], p.scalars[:end], p.normal_codes[:end],
                           np.array([0, end], dtype=np.int64), p.sigma, p.scalar_range, p.stats, p.options)
    cam = camera_for(pbvr, meshes["Blunt Fin"])
    f = frame(pbvr, one, tf, cam, th, reps)
    data["one_member_1M"] = {"particles": end, "frame": f.as_dict()}
    say(f"one member of {end:,} particles: {f.median*1e3:.2f} ms")

    # Table 2: sub-pixel levels against repetition levels (Blunt Fin).
    data["table2"] = table2(pbvr, meshes["Blunt Fin"], tf, th, reps, args.quick)

    # Scaling with the mesh, and VTK in the same run.
    work_root = Path(tempfile.mkdtemp(prefix="pbvr-paper-tables-"))
    post = meshes["LOx post"]
    levels = [post]
    for _ in range(args.refine):
        t0 = time.perf_counter()
        levels.append(refine_tetrahedra(pbvr, levels[-1], field_of(post)))
        say(f"refined: {levels[-1].n_cells:,} tets in {time.perf_counter() - t0:.0f} s")
    vtk_images = {}
    for r, mesh in enumerate(levels):
        cam = camera_for(pbvr, mesh)
        ts = common.timed(lambda: sample(pbvr, mesh, tf, 144, th), 1 if r else 2)
        p = ts.result
        f144 = frame(pbvr, p, tf, cam, th, reps)
        f4 = frame(pbvr, p, tf, cam, th, reps, members=4)
        row = {"refinement": r, "tets": mesh.n_cells, "nodes": mesh.n_points, "particles": len(p),
               "sampling": ts.as_dict(), "frame_144": f144.as_dict(), "frame_4": f4.as_dict()}
        say(f"post x8^{r}: {mesh.n_cells:,} tets, sampling {ts.median:.2f} s, L_R=144 "
            f"{f144.median*1e3:.1f} ms, L_R=4 {f4.median*1e3:.2f} ms")
        del p, ts
        if vtk_version:
            work = work_root / f"post{r}"
            work.mkdir()
            lohi = mesh.point_data[field_of(mesh)].min(), mesh.point_data[field_of(mesh)].max()
            dt = pbvr.api.default_unit_distance(mesh)
            res = vtk_run(args, mesh, tf, cam, (float(lohi[0]), float(lohi[1])), dt, work, args.vtk_timeout)
            row["vtk"] = res
            for label in ("raycast", "projected_tetrahedra"):
                if r == 0 and (work / f"{label}.npy").exists():
                    vtk_images[label] = np.load(work / f"{label}.npy")
                for big in ("points.npy", "tets.npy", "scalar.npy", f"{label}.npy"):
                    (work / big).unlink(missing_ok=True)
            say("  VTK: " + ", ".join(f"{k} {v['frame_median_s']:.2f} s (first {v['first_render_s']:.2f} s)"
                                      for k, v in res["mappers"].items())
                + "".join(f"; {k}: {v}" for k, v in res.items() if k.endswith("_error")))
        data["scaling"].append(row)
    del levels

    # Error to the reference beside speed (shading off, as VTK's).
    for name, mesh in meshes.items():
        cam = camera_for(pbvr, mesh)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = pbvr.reference(mesh, field_of(mesh), tf, camera=cam, size=SIZE, shading=False,
                                 projection="orthographic", threads=th)
        ref_s = time.perf_counter() - t0
        p = sets[name]
        entry = {"mesh": name, "reference_s": ref_s, "pbvr": [], "vtk": {}}
        for L in ERROR_LEVELS:
            img = pbvr.render(p, tf, camera=cam, size=SIZE, members=L, threads=th, shading=False)
            f = frame(pbvr, p, tf, cam, th, max(2, reps // 2), members=L, shading=False)
            entry["pbvr"].append({"L_R": L, "error": float(metrics.mean_rgb_distance(img, ref)),
                                  "frame_s": f.median})
        images, vt = {}, None
        if name == "LOx post":
            images = vtk_images
            vt = next((row["vtk"] for row in data["scaling"] if row["refinement"] == 0 and "vtk" in row), None)
        elif vtk_version:
            work = work_root / "bluntfin"
            work.mkdir()
            lohi = mesh.point_data[field_of(mesh)].min(), mesh.point_data[field_of(mesh)].max()
            vt = vtk_run(args, mesh, tf, cam, (float(lohi[0]), float(lohi[1])),
                         pbvr.api.default_unit_distance(mesh), work, args.vtk_timeout)
            entry["vtk_run"] = vt
            images = {k: np.load(work / f"{k}.npy") for k in vt["mappers"]}
        for label, img in images.items():
            entry["vtk"][label] = {"error": float(metrics.mean_rgb_distance(img, ref)),
                                   "frame_s": vt["mappers"][label]["frame_median_s"] if vt else None}
        data["error"].append(entry)
        say(f"error {name}: " + ", ".join(f"L_R={e['L_R']} {e['error']:.4f}" for e in entry["pbvr"])
            + "".join(f", VTK {k} {v['error']:.4f}" for k, v in entry["vtk"].items()))
    data["wall_s"] = time.perf_counter() - t_start
    data["targets"] = evaluate(data)
    common.write_results(NAME, data, markdown(data))
    say(f"wrote bench/results/{NAME}.json and .md in {data['wall_s']:.0f} s")
    return 0


def evaluate(data) -> dict:
    """Each target: measured value, target, ratio (>= 1 means met), met."""
    t1 = {r["mesh"]: r for r in data["table1"]}
    scal = {r["refinement"]: r for r in data["scaling"]}
    got = {"sampling_rate_tets": t1["Blunt Fin"]["sampling_rate"],
           "render_rate": t1["Blunt Fin"]["render_rate"],
           "one_member_1M_ms": data["one_member_1M"]["frame"]["median_s"] * 1e3 * 1e6 / data["one_member_1M"]["particles"]}
    v0 = scal.get(0, {}).get("vtk", {}).get("mappers")
    if v0:
        fastest = min(m["frame_median_s"] for m in v0.values())
        got["post_144_vs_vtk"] = fastest / scal[0]["frame_144"]["median_s"]
        got["post_4_vs_vtk"] = fastest / scal[0]["frame_4"]["median_s"]
    if 2 in scal:
        got["refined_144_ratio"] = scal[2]["frame_144"]["median_s"] / scal[0]["frame_144"]["median_s"]
    out = {}
    for key, (op, target, what) in TARGETS.items():
        if key not in got:
            out[key] = {"what": what, "target": target, "measured": None, "met": None}
            continue
        v = got[key]
        ratio = v / target if op == ">=" else target / v
        out[key] = {"what": what, "op": op, "target": target, "measured": v, "ratio": ratio, "met": ratio >= 1}
    return out


def table2_markdown(table) -> str:
    f = common.fmt
    rows = [[r["level"], r["level"] ** 2, f(r["subpixel_particles"]), f(r["ensemble_particles"]),
             f(r["subpixel_particle_bytes"] / 1e6), f(r["pbvr_frame_bytes"] / 1e6),
             f(r["full_subpixel_buffer_bytes"] / 1e6), f(r["subpixel_fps"]), f(r["ensemble_fps"])]
            for r in table]
    return "\n".join([
        "## Table 2 (Blunt Fin: sub-pixel level L_S against repetition level L_R = L_S^2)", "",
        common.markdown_table(["L_S", "L_R", "particles (sub-pixel)", "particles (ensemble)",
                               "particle MB (sub-pixel)", "pbvr frame MB (both)",
                               "full sub-pixel buffer MB", "fps sub-pixel", "fps ensemble"], rows), "",
        "pbvr draws both with the tiled rasteriser: the sub-pixel frame buffer is never allocated "
        "whole (`pbvr frame MB`: the sums, 32 bytes per output pixel, and per thread one tile's "
        "Z-buffer); `full sub-pixel buffer MB` is what an L_S-times-larger depth + RGBA8 buffer "
        "would take."])


def markdown(data) -> str:
    f = common.fmt
    lines = [f"# The paper's tables ({data['date']})", "", common.machine_markdown(data["machine"]), "",
             f"Command: `{data['command']['line']}`; {data['threads']} threads, 512 x 512, "
             f"{data['camera']}; medians of {data['repeats']} timed calls after a warm-up; "
             f"VTK {data['vtk_version'] or 'not run'}.", "", "## Targets", ""]
    rows = []
    for key, t in data["targets"].items():
        rows.append([t["what"], f(t.get("measured")), f"{t.get('op', '')} {f(t['target'])}",
                     f(t.get("ratio")), {True: "met", False: "**missed**", None: "not measured"}[t["met"]]])
    lines += [common.markdown_table(["target", "measured", "target", "ratio", ""], rows), "",
              "(one member: ms per 1 M particles, from a member of the size given below.)", "",
              "## Table 1 (L_R = 144)", ""]
    rows = [[r["mesh"], f(r["tets"]), f(r["nodes"]), f(r["particles"]), f(r["sampling"]["median_s"] * 1e3),
             f(r["sampling_rate"] / 1e6), f(r["fps_144"]), f(r["render_rate"] / 1e6),
             f(r["particle_bytes"] / 1e6), f(r["peak_rss_bytes"] / 1e6)] for r in data["table1"]]
    lines += [common.markdown_table(["mesh", "tets", "nodes", "particles", "sampling ms", "M particles/s",
                                     "fps", "render M particles/s", "particle MB", "peak RSS MB"], rows), ""]
    o = data["one_member_1M"]
    lines += [f"One member of {o['particles']:,} particles: {f(o['frame']['median_s'] * 1e3)} ms.", "",
              "## Table 5 (coarse and fine)", ""]
    rows = [[r["mesh"], f(r["fps_2"]), f(r["fps_4"]), f(r["fps_100"]),
             f"{f(r['one_member_s'] * 1e3)} ({f(r['one_member_particles'])} particles)"] for r in data["table5"]]
    lines += [common.markdown_table(["mesh", "fps L_R = 2", "fps L_R = 4", "fps L_R = 100", "one member, ms"], rows), "",
              table2_markdown(data["table2"]), "", "## Scaling with the mesh (LOx post refined)", ""]
    rows = []
    for r in data["scaling"]:
        v = r.get("vtk", {})
        m = v.get("mappers", {})
        def vt(label):
            if label in m:
                return f"{f(m[label]['frame_median_s'])} (first {f(m[label]['first_render_s'])})"
            return v.get(f"{label}_error", "-")
        rows.append([r["refinement"], f(r["tets"]), f(r["particles"]), f(r["sampling"]["median_s"]),
                     f(r["frame_4"]["median_s"] * 1e3), f(r["frame_144"]["median_s"] * 1e3),
                     vt("raycast"), vt("projected_tetrahedra")])
    lines += [common.markdown_table(["x8 refinements", "tets", "particles", "pbvr sampling s",
                                     "pbvr frame L_R = 4, ms", "pbvr frame L_R = 144, ms",
                                     "VTK ray cast frame s", "VTK projected tetrahedra frame s"], rows), "",
              "## Error to the reference beside speed (shading off)", ""]
    for e in data["error"]:
        rows = [[f"pbvr L_R = {p['L_R']}", f(p["error"]), f(p["frame_s"] * 1e3)] for p in e["pbvr"]]
        rows += [[f"VTK {k}", f(v["error"]), f(v["frame_s"] * 1e3 if v["frame_s"] else None)] for k, v in e["vtk"].items()]
        lines += [f"{e['mesh']} (reference: {f(e['reference_s'])} s)", "",
                  common.markdown_table(["image", "mean RGB distance to the reference", "frame ms"], rows), ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
