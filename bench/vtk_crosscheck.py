"""Cross-check of pbvr's reference renderer against VTK's unstructured-grid volume renderers.

Dataset: the built-in NASA Blunt Fin split into tetrahedra (``pbvr.sample_mesh(tetrahedra=True)``,
field ``density``), the default transfer function (viridis, opacity ramp 0 -> 0.1 over the
field's range, opacity unit distance dt = bounding-box diagonal / 100), shading off, black
background, ``--size`` image (default 256 x 256).

Camera: the default *orthographic* view (``pbvr.Camera.default(mesh, "orthographic")``). pbvr's
reference integrates optical depth over view depth (docs/CONVENTIONS.md items 3 and 13), VTK's
ray casters over ray length; the two agree only for parallel rays, so the cross-check uses a
parallel projection (vtkCamera ParallelProjectionOn, ParallelScale = pbvr's parallel_scale).

Three images:

- ``reference``: ``pbvr.reference(mesh, "density", tf, camera=cam, size=..., shading=False,
  projection="orthographic")``, the expectation of the PBVR image (item 13). Its footprint mean
  (the particle size sigma, K x K lines) is part of PBVR's optical model; here sigma is one pixel
  (the default for the orthographic view at this size), so it is the same integral as one ray
  per pixel up to a one-pixel box blur.
- ``vtk``: vtkUnstructuredGridVolumeRayCastMapper (Bunyk ray caster), offscreen, with
  vtkUnstructuredGridLinearRayIntegrator (``--integrator linear``, exact integration of
  piecewise-linear colour and attenuation) or VTK's default vtkUnstructuredGridPartialPreIntegration
  (``--integrator partial``, the same integral through a lookup table);
  ImageSampleDistance 1 and AutoAdjustSampleDistances off (one ray per pixel, no coarsening).
- ``pbvr``: ``pbvr.render(pbvr.sample(...))`` at L_R = ``--repetitions`` (default 64), Poisson
  sampler, seed 0, the same camera, particle size and unit distance.

Optionally (on by default, ``--no-projected-tetrahedra`` to skip) a fourth image from
vtkProjectedTetrahedraMapper (Shirley-Tuchman cell projection, an approximation that averages
colour and attenuation over each tetrahedron's thickness).

Transfer function passed to VTK: pbvr's tables have N = 1024 entries at
``s_i = smin + i / (N - 1) (smax - smin)``; pbvr's extinction ``tau = -ln(1 - alpha) / dt`` and
colour are linear between entries (item 2). VTK's unstructured integrators read the scalar
opacity ``o(s)`` as an attenuation coefficient ``o(s) / unit_distance`` (per world unit; see
vtkUnstructuredGridPartialPreIntegration / vtkUnstructuredGridLinearRayIntegrator, which divide
the vtkPiecewiseFunction value by vtkVolumeProperty::GetScalarOpacityUnitDistance), linear
between control points, and integrate emission ``c(s) tau(s) T`` with colour ``c`` linear
between control points. So VTK gets: a vtkColorTransferFunction (RGB space) with one point per
table entry ``(s_i, colour_table[i])``, a vtkPiecewiseFunction with one point per entry
``(s_i, -ln(1 - opacity_table[i]))``, and ScalarOpacityUnitDistance = dt. Then VTK's attenuation
is ``-ln(1 - alpha_i) / dt = tau_i`` at every entry and linear in between, the same function as
pbvr's. (Passing ``alpha_i`` itself would give ``alpha / dt`` instead of ``-ln(1 - alpha) / dt``,
5% too little at alpha = 0.1.) Shading off, linear interpolation.

The VTK side runs in a separate interpreter (``--vtk-python``, default /tmp/vtkenv/bin/python;
VTK is not a pbvr dependency): this script writes the mesh (.vtu, via meshio), the tables and the
camera (JSON) to a temporary directory, runs a child script there, and reads its float image
(.npy; 8-bit window contents, rows flipped so row 0 is at the top). Without that interpreter it
prints how to make one and writes a result saying the cross-check was skipped.

Errors: ``pbvr.metrics.compare`` for every pair (the paper's mean Euclidean RGB distance over
active pixels, RMSE and PSNR over all pixels). VTK's image is 8-bit, so its RMSE has a floor of
about 1 / (255 sqrt 12) = 1.1e-3 per channel against a float image.

    .venv/bin/python bench/vtk_crosscheck.py
    .venv/bin/python bench/vtk_crosscheck.py --vtk-python VENV/bin/python --size 128x128

Writes bench/results/vtk_crosscheck.json, vtk_crosscheck.md and vtk_crosscheck.png (the images
side by side).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

import pbvr  # noqa: E402
from pbvr import metrics  # noqa: E402
from pbvr.transfer import parse_size  # noqa: E402

NAME = "vtk_crosscheck"
DEFAULT_VTK_PYTHON = "/tmp/vtkenv/bin/python"
FIELD = "density"
SUPERSAMPLE = 4  # the reference's default K x K footprint lines

CHILD = r'''
import json, sys
import vtk

work = sys.argv[1]
sys.path.insert(0, sys.argv[2])
import vtk_scene

cfg = json.load(open(f"{work}/config.json"))
out = {"vtk_version": vtk.vtkVersion.GetVTKVersion(), "images": {}}

reader = vtk.vtkXMLUnstructuredGridReader()
reader.SetFileName(f"{work}/mesh.vtu")
reader.Update()
grid = reader.GetOutput()
grid.GetPointData().SetActiveScalars(cfg["field"])
out["cells"] = grid.GetNumberOfCells()
out["points"] = grid.GetNumberOfPoints()
prop = vtk_scene.volume_property(cfg)
out["unit_distance_passed"] = prop.GetScalarOpacityUnitDistance()


def render(mapper, label):
    r = vtk_scene.render(mapper, prop, cfg, f"{work}/{label}.npy")
    out["images"][label] = {"render_s": r["first_render_s"], "window_class": r["window_class"],
                            "clipping_range": r["clipping_range"]}


rc = vtk.vtkUnstructuredGridVolumeRayCastMapper()
rc.SetAutoAdjustSampleDistances(0)
rc.SetImageSampleDistance(1.0)
if cfg["integrator"] == "linear":
    rc.SetRayIntegrator(vtk.vtkUnstructuredGridLinearRayIntegrator())
elif cfg["integrator"] == "partial":
    rc.SetRayIntegrator(vtk.vtkUnstructuredGridPartialPreIntegration())
rc.SetInputData(grid)
render(rc, "vtk_raycast")
out["raycast_options"] = {
    "mapper": rc.GetClassName(),
    "ray_cast_function": rc.GetRayCastFunction().GetClassName() if rc.GetRayCastFunction() else None,
    "ray_integrator": rc.GetRayIntegrator().GetClassName() if rc.GetRayIntegrator() else None,
    "image_sample_distance": rc.GetImageSampleDistance(),
    "auto_adjust_sample_distances": rc.GetAutoAdjustSampleDistances(),
    "number_of_threads": rc.GetNumberOfThreads() if hasattr(rc, "GetNumberOfThreads") else None,
}
if cfg["projected_tetrahedra"]:
    try:
        pt = vtk.vtkProjectedTetrahedraMapper()
        pt.SetInputData(grid)
        render(pt, "vtk_projected_tetrahedra")
        out["projected_tetrahedra_options"] = {"mapper": pt.GetClassName()}
    except Exception as e:  # a GL context without the needed features
        out["projected_tetrahedra_error"] = str(e)
json.dump(out, open(f"{work}/vtk_out.json", "w"), indent=2)
'''


def skipped(args, why: str, how: str) -> int:
    print(how)
    data = {"benchmark": NAME, "skipped": True, "reason": why, "date": common.utc_now(),
            "command": common.command(), "machine": common.machine(),
            "options": {"vtk_python": args.vtk_python}}
    md = (f"## VTK cross-check\n\nSkipped: {why}\n\n{how}\n\n" + common.machine_markdown(
        data["machine"]) + f"\n- date: {data['date']}\n- command: `{data['command']['line']}`\n")
    common.write_results(NAME, data, md)
    return 0


def write_vtu(path: Path, mesh, field: str) -> None:
    import meshio
    tets = mesh.connectivity.reshape(-1, 4)
    if not np.all(mesh.cell_types == 10):
        raise SystemExit("the cross-check mesh must be all tetrahedra")
    m = meshio.Mesh(mesh.points, [("tetra", tets)],
                    point_data={field: np.asarray(mesh.point_data[field], dtype=np.float64)})
    meshio.write(str(path), m, file_format="vtu", binary=True)


def save_strip(path: Path, images, labels) -> None:
    from PIL import Image, ImageDraw
    h, w, _ = images[0].shape
    gap, label_h = 4, 16
    strip = Image.new("RGB", (len(images) * w + (len(images) - 1) * gap, h + label_h),
                      (255, 255, 255))
    draw = ImageDraw.Draw(strip)
    for k, (im, label) in enumerate(zip(images, labels)):
        x = k * (w + gap)
        strip.paste(Image.fromarray(pbvr.api.to_uint8(im)), (x, label_h))
        draw.text((x + 2, 2), label, fill=(0, 0, 0))
    strip.save(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vtk-python", default=DEFAULT_VTK_PYTHON,
                    help="an interpreter with the vtk package (default %(default)s)")
    ap.add_argument("--size", default="256x256", help="image WxH (default %(default)s)")
    ap.add_argument("--repetitions", type=int, default=64, help="PBVR's L_R (default 64)")
    ap.add_argument("--integrator", choices=("linear", "partial"), default="linear",
                    help="VTK ray integrator (default %(default)s)")
    ap.add_argument("--no-projected-tetrahedra", action="store_true",
                    help="skip vtkProjectedTetrahedraMapper")
    ap.add_argument("--threads", type=int, default=0, help="pbvr threads (0: all cores)")
    ap.add_argument("--keep", metavar="DIR", help="also write the exchange files and the four "
                    "images (.npy) to DIR")
    ap.add_argument("--timeout", type=float, default=1800.0, help="VTK child time limit, s")
    args = ap.parse_args(argv)
    width, height = parse_size(args.size)

    how = (f"VTK cross-check skipped: no VTK interpreter at {args.vtk_python}; make one with "
           f"`python3 -m venv VENV && VENV/bin/pip install vtk` and pass --vtk-python VENV/bin/python")
    if not Path(args.vtk_python).exists():
        return skipped(args, f"no VTK interpreter at {args.vtk_python}", how)
    if common.vtk_version(args.vtk_python) is None:
        return skipped(args, f"{args.vtk_python} cannot import vtk", how)

    mesh = pbvr.sample_mesh(tetrahedra=True)
    tf = pbvr.TransferFunction()
    cam = pbvr.Camera.default(mesh, "orthographic")
    dt = pbvr.api.default_unit_distance(mesh)
    sigma = pbvr.api.default_particle_size(mesh, (width, height), "orthographic")
    scalar = np.asarray(mesh.point_data[FIELD], dtype=np.float64)
    lo, hi = float(scalar.min()), float(scalar.max())
    size = (width, height)
    timings = {}

    t0 = time.perf_counter()
    ref = pbvr.reference(mesh, FIELD, tf, camera=cam, size=size, shading=False,
                         projection="orthographic", supersample=SUPERSAMPLE,
                         threads=args.threads)
    timings["pbvr_reference_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    particles = pbvr.sample(mesh, FIELD, tf, repetitions=args.repetitions, size=size,
                            projection="orthographic", threads=args.threads)
    pb = pbvr.render(particles, tf, camera=cam, size=size, shading=False,
                     projection="orthographic", threads=args.threads)
    timings["pbvr_sample_render_s"] = time.perf_counter() - t0

    config = {
        "field": FIELD, "scalar_range": [lo, hi], "unit_distance": dt, "size": [width, height],
        "colour_table": tf.colour_table.astype(np.float64).tolist(),
        "opacity_table": tf.opacity_table.astype(np.float64).tolist(),
        "camera": json.loads(cam.to_json()), "integrator": args.integrator,
        "projected_tetrahedra": not args.no_projected_tetrahedra, "threads": args.threads,
    }
    with tempfile.TemporaryDirectory(prefix="pbvr-vtk-") as tmp:
        work = Path(tmp)
        write_vtu(work / "mesh.vtu", mesh, FIELD)
        (work / "config.json").write_text(json.dumps(config))
        (work / "child.py").write_text(CHILD)
        t0 = time.perf_counter()
        proc = subprocess.run([args.vtk_python, str(work / "child.py"), str(work), str(Path(__file__).resolve().parent)],
                              capture_output=True, text=True, timeout=args.timeout)
        timings["vtk_child_s"] = time.perf_counter() - t0
        if proc.returncode != 0 or not (work / "vtk_out.json").exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            msg = "the VTK child failed (offscreen OpenGL unavailable?): " + " | ".join(tail)
            print(msg)
            return skipped(args, msg, msg)
        vtk_out = json.loads((work / "vtk_out.json").read_text())
        vtk_images = {label: np.load(work / f"{label}.npy") for label in vtk_out["images"]}
        if args.keep:
            import shutil
            keep = Path(args.keep)
            shutil.copytree(work, keep, dirs_exist_ok=True)
            np.save(keep / "reference.npy", ref)
            np.save(keep / "pbvr.npy", pb)
        child_log = [line for line in (proc.stderr + proc.stdout).splitlines() if line.strip()]

    images = {"reference": ref, "pbvr": pb, **vtk_images}
    names = list(images)
    pairs = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            pairs[f"{a} vs {b}"] = metrics.compare(images[a], images[b])
    # brightness summary: the mean image value over pixels active in the reference
    ref_active = metrics.active_pixels(ref, ref)
    means = {k: float(v[ref_active].mean()) for k, v in images.items()}

    png = common.RESULTS_DIR / f"{NAME}.png"
    common.RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    labels = {"reference": "pbvr reference", "pbvr": f"pbvr PBVR L_R={args.repetitions}",
              "vtk_raycast": f"VTK ray cast ({args.integrator})",
              "vtk_projected_tetrahedra": "VTK projected tetra"}
    save_strip(png, [images[k] for k in names], [labels[k] for k in names])

    options = {
        "dataset": "NASA Blunt Fin (built-in), tetrahedra, field density",
        "cells": int(mesh.n_cells), "points": int(mesh.n_points), "size": [width, height],
        "scalar_range": [lo, hi], "colormap": "viridis", "opacity": "0:0,1:0.1",
        "table_entries": tf.resolution, "unit_distance_dt": dt, "particle_size_sigma": sigma,
        "shading": False, "background": [0, 0, 0],
        "camera": json.loads(cam.to_json()),
        "pbvr_reference": {"supersample": SUPERSAMPLE, "step": "default (min(dt, h) / 4)"},
        "pbvr_render": {"repetitions": args.repetitions, "sampler": "poisson", "seed": 0},
        "vtk": {
            "python": args.vtk_python,
            "color_transfer_function": f"vtkColorTransferFunction, RGB space, {tf.resolution} "
                                       "points (s_i, colour_table[i])",
            "scalar_opacity": f"vtkPiecewiseFunction, {tf.resolution} points "
                              "(s_i, -ln(1 - opacity_table[i]))",
            "scalar_opacity_unit_distance": vtk_out.get("unit_distance_passed"),
            "attenuation_at_entries": "-ln(1 - alpha_i) / dt (= pbvr's tau_i)",
            "shade": False, "interpolation": "linear",
            "raycast": vtk_out.get("raycast_options"),
            "projected_tetrahedra": vtk_out.get("projected_tetrahedra_options"),
            "camera": "SetPosition/SetFocalPoint/SetViewUp/SetViewAngle, ParallelProjectionOn, "
                      "SetParallelScale, ResetCameraClippingRange",
            "offscreen": "vtkRenderWindow SetOffScreenRendering(1), multisamples 0",
            "readback": "vtkWindowToImageFilter RGB back buffer, 8-bit, rows flipped",
        },
    }
    data = {"benchmark": NAME, "skipped": False, "date": common.utc_now(),
            "command": common.command(), "machine": common.machine(),
            "vtk_version": vtk_out["vtk_version"], "options": options,
            "errors": pairs, "mean_value_over_reference_active_pixels": means,
            "timings_s": timings, "vtk": vtk_out, "vtk_log_tail": child_log[-10:],
            "png": str(png.relative_to(common.REPO))}

    rows = [[k, v["mean_rgb_distance"], v["rmse"], v["psnr"], v["active_pixels"]]
            for k, v in pairs.items()]
    md = "\n".join([
        "## VTK cross-check (Blunt Fin tetrahedra, orthographic, shading off)", "",
        common.machine_markdown(data["machine"]),
        f"- VTK {vtk_out['vtk_version']} ({args.vtk_python}), offscreen window "
        f"{next(iter(vtk_out['images'].values()))['window_class']}",
        f"- date: {data['date']}", f"- command: `{data['command']['line']}`", "",
        f"{mesh.n_cells:,} tetrahedra, {width} x {height}, viridis, opacity 0:0,1:0.1 over "
        f"[{lo:.4g}, {hi:.4g}], dt = {dt:.5g} (diagonal / 100), sigma = {sigma:.5g}, "
        f"orthographic camera, parallel_scale = {cam.parallel_scale:.5g}.", "",
        f"VTK: vtkUnstructuredGridVolumeRayCastMapper "
        f"({(vtk_out.get('raycast_options') or {}).get('ray_cast_function')}, "
        f"{(vtk_out.get('raycast_options') or {}).get('ray_integrator')}), image sample "
        f"distance 1, auto-adjust off"
        + ("; vtkProjectedTetrahedraMapper" if "vtk_projected_tetrahedra" in vtk_images else "")
        + f". Scalar opacity points (s_i, -ln(1 - alpha_i)) for the {tf.resolution} table "
        f"entries with ScalarOpacityUnitDistance = dt, so VTK's attenuation (opacity / unit "
        f"distance) equals pbvr's tau_i = -ln(1 - alpha_i) / dt at every entry, linear between; "
        f"colour points (s_i, colour_table[i]) in RGB space.", "",
        common.markdown_table(["pair", "mean RGB distance", "RMSE", "PSNR (dB)", "active px"],
                              rows), "",
        "Mean image value over the reference's active pixels: " + ", ".join(
            f"{k} {v:.4f}" for k, v in means.items()) + ". For an 8-bit readback, a window "
        "that truncates instead of rounding reads 0.5 / 255 = 0.0020 lower per channel on "
        f"average; reference - vtk_raycast = {means['reference'] - means['vtk_raycast']:.4f}.",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.2f}" for k, v in timings.items()) + ".", "",
        f"Images: `{data['png']}` ({', '.join(labels[k] for k in names)}).",
    ])
    common.write_results(NAME, data, md)
    for k, v in pairs.items():
        print(f"{k:40s} mean RGB {v['mean_rgb_distance']:.5f}  RMSE {v['rmse']:.5f}  "
              f"PSNR {v['psnr']:.2f} dB")
    print("means over reference-active pixels:", {k: round(v, 5) for k, v in means.items()})
    print("timings:", {k: round(v, 2) for k, v in timings.items()})
    return 0


if __name__ == "__main__":
    sys.exit(main())
