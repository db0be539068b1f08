"""Image fidelity: PBVR images against the reference renderer (Kawamura et al. 2010, Fig. 6, 7, 9).

Datasets (``--datasets``): ``bluntfin``, the built-in NASA Blunt Fin split into 224,874
tetrahedra, field ``density``; ``post``, the NASA LOx post (/work/shared/data/plot3d_lox_post)
split into 616,050 tetrahedra, field ``energy``. Both use the default transfer function
(viridis, opacity ramp 0 -> 0.1 over the field's full range, unit distance = bounding-box
diagonal / 100), the default particle size (one pixel at the mesh centre in the default view of
the ``--size`` image) and the default camera orbited by azimuth 30, elevation 20. The reference
image is ``pbvr.reference`` with the same options; the error is the paper's mean RGB distance
over active pixels (``pbvr.metrics.mean_rgb_distance``).

- Fig. 6, error vs repetition level: for each sampler (poisson, metropolis, uniform) and each
  of ``--error-seeds`` seeds, ONE particle set of L_R = 256 members is sampled and its prefixes
  of 1, 4, 16, 64, 256 members are rendered (``members=k``: the level of detail). The sub-pixel
  average (poisson, L_R = 1, ``subpixel = L_S``) at L_S = 1, 2, 4, 8, 16 is plotted at
  L_R = L_S^2. Figures are means over the seeds (every seed's value is in the JSON).
- Fig. 7, fluctuation vs repetition level: for each sampler, ``--seeds`` particle sets of 64
  members (seeds 1000, 1001, ...), prefixes of 1, 4, 16, 64 members. With the paper's method:
  the average image of the seeds, the deviation image ``|one image - average|`` (per-pixel
  Euclidean RGB distance), its mean over the active pixels. "first" is the deviation image of
  the first seed (the paper's "one of the twenty"); "all" is the mean of the deviation images of
  every seed (the same quantity with less noise). A power law ``a L_R^b`` is fitted by least
  squares to log(deviation) against log(L_R); eq. 24 predicts b = -0.5.
- Fig. 9, close-ups: the square window (a quarter of the image height) where the reference image
  has the largest summed gradient magnitude of its luminance, counting only pixels at least 3
  pixels inside the active region (the silhouette against the background is not structure of
  the field): for the Blunt Fin, the shock in front of the fin's leading edge. The crop of the
  reference is shown next to the crops of metropolis, uniform and poisson at the same L_R
  (``--closeup-level``, default 64; seed 0 of the Fig. 6 sets), all with the same display gain
  (1 / the brightest reference value in the window), with the amplified difference to the
  reference below; each crop's error to the reference crop (no gain) is the mean over the
  Fig. 6 seeds.

    .venv/bin/python bench/fidelity.py            # full run
    .venv/bin/python bench/fidelity.py --quick    # smoke run (96 x 96, 5 seeds, 1 error seed)

Writes bench/results/fidelity/fidelity.json (every number, machine, date, command, options),
bench/results/fidelity/fidelity.md (the tables) and per dataset fig6-NAME.png, fig7-NAME.png and
fig9-NAME.png (a quick run writes fidelity-quick.* and quick-fig*.png instead).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402

import pbvr  # noqa: E402
from pbvr import metrics  # noqa: E402
from pbvr.transfer import parse_size  # noqa: E402

NAME = "fidelity"
OUT_DIR = common.RESULTS_DIR / NAME
THREADS = 2
SAMPLERS = ("poisson", "metropolis", "uniform")
ERROR_LEVELS = (1, 4, 16, 64, 256)
SUBPIXEL_LEVELS = (1, 2, 4, 8, 16)
FLUCT_LEVELS = (1, 4, 16, 64)
AZIMUTH, ELEVATION = 30.0, 20.0
FLUCT_SEED0 = 1000
POST_GRID = common.POST_GRID


def load_dataset(name: str):
    """(mesh, field, transfer function, description) of a dataset."""
    if name == "bluntfin":
        mesh = pbvr.sample_mesh(tetrahedra=True)
        return mesh, "density", pbvr.TransferFunction(), "NASA Blunt Fin, tetrahedra, density"
    if name == "post":
        mesh = pbvr.read(POST_GRID, tetrahedra=True)
        return mesh, "energy", pbvr.TransferFunction(), "NASA LOx post, tetrahedra, energy"
    raise SystemExit(f"unknown dataset {name!r}: use bluntfin or post")


def err(a, b) -> float:
    return metrics.mean_rgb_distance(a, b)


def fit_power_law(levels, values) -> dict:
    """Least-squares fit of log(value) = log(a) + b log(L); b, a and R^2 of the fit."""
    x = np.log(np.asarray(levels, dtype=np.float64))
    y = np.log(np.asarray(values, dtype=np.float64))
    b, loga = np.polyfit(x, y, 1)
    pred = loga + b * x
    ss_res = float(np.sum((y - pred) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return {"exponent": float(b), "prefactor": float(math.exp(loga)),
            "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0}


def closeup_window(ref: np.ndarray, side: int, margin: int = 3) -> dict:
    """The side x side window of largest summed luminance-gradient magnitude in ``ref``,
    counting only pixels at least ``margin`` pixels inside the active region (so the
    silhouette of the volume against the background does not count as structure)."""
    lum = ref @ np.array([0.2126, 0.7152, 0.0722])
    gy, gx = np.gradient(lum)
    g = np.hypot(gx, gy)
    inside = metrics.active_pixels(ref, ref)
    for _ in range(margin):
        e = inside.copy()
        e[1:] &= inside[:-1]
        e[:-1] &= inside[1:]
        e[:, 1:] &= inside[:, :-1]
        e[:, :-1] &= inside[:, 1:]
        inside = e
    g = np.where(inside, g, 0.0)
    h, w = g.shape
    side = min(side, h, w)
    c = np.zeros((h + 1, w + 1))
    c[1:, 1:] = g.cumsum(0).cumsum(1)
    sums = c[side:, side:] - c[:-side, side:] - c[side:, :-side] + c[:-side, :-side]
    y0, x0 = np.unravel_index(int(np.argmax(sums)), sums.shape)
    return {"x0": int(x0), "y0": int(y0), "side": int(side),
            "gradient_sum": float(sums[y0, x0]), "gradient_sum_image": float(g.sum())}


def crop(img, win):
    return img[win["y0"]:win["y0"] + win["side"], win["x0"]:win["x0"] + win["side"]]


# --------------------------------------------------------------------------------------------
# Experiments

def run_dataset(name: str, args, size, log) -> tuple:
    t_start = time.perf_counter()
    mesh, field, tf, description = load_dataset(name)
    cam = pbvr.Camera.default(mesh).orbit(AZIMUTH, ELEVATION)
    kw = dict(size=size, threads=args.threads)
    t0 = time.perf_counter()
    ref, ref_stats = pbvr.reference(mesh, field, tf, camera=cam, return_stats=True, **kw)
    t_ref = time.perf_counter() - t0
    log(f"{name}: {mesh.n_cells:,} cells, reference {t_ref:.1f} s")
    win = closeup_window(ref, max(16, size[1] // 4))
    ref_crop = crop(ref, win)
    active = int(metrics.active_pixels(ref, ref).sum())

    # Fig. 6 (and the close-ups of Fig. 9, from the same particle sets)
    fig6 = {s: {"errors": {str(L): [] for L in ERROR_LEVELS},
                "closeup_errors": {str(L): [] for L in ERROR_LEVELS},
                "particles": [], "sample_s": []} for s in SAMPLERS}
    closeups = {}
    for seed in range(args.error_seeds):
        for s in SAMPLERS:
            t0 = time.perf_counter()
            p = pbvr.sample(mesh, field, tf, repetitions=max(ERROR_LEVELS), sampler=s, seed=seed,
                            **kw)
            fig6[s]["sample_s"].append(time.perf_counter() - t0)
            fig6[s]["particles"].append(int(len(p.positions)))
            for L in ERROR_LEVELS:
                img = pbvr.render(p, tf, camera=cam, members=L, **kw)
                fig6[s]["errors"][str(L)].append(err(img, ref))
                fig6[s]["closeup_errors"][str(L)].append(err(crop(img, win), ref_crop))
                if seed == 0 and L == args.closeup_level:
                    closeups[s] = crop(img, win).copy()
            del p
    sub = {"errors": {str(LS): [] for LS in SUBPIXEL_LEVELS}, "particles": {}}
    for seed in range(args.error_seeds):
        for LS in SUBPIXEL_LEVELS:
            p = pbvr.sample(mesh, field, tf, repetitions=1, subpixel=LS, sampler="poisson",
                            seed=seed, **kw)
            img = pbvr.render(p, tf, camera=cam, **kw)
            sub["errors"][str(LS)].append(err(img, ref))
            sub["particles"].setdefault(str(LS), []).append(int(len(p.positions)))
            del p
    for s in SAMPLERS:
        d = fig6[s]
        d["mean_error"] = {L: float(np.mean(v)) for L, v in d["errors"].items()}
        d["mean_closeup_error"] = {L: float(np.mean(v)) for L, v in d["closeup_errors"].items()}
        d["error_fit"] = fit_power_law(ERROR_LEVELS, [d["mean_error"][str(L)]
                                                      for L in ERROR_LEVELS])
    sub["mean_error"] = {L: float(np.mean(v)) for L, v in sub["errors"].items()}
    log(f"{name}: fig. 6 done ({time.perf_counter() - t_start:.0f} s)")

    # Fig. 7
    fig7 = {}
    for s in SAMPLERS:
        stacks = {L: np.empty((args.seeds,) + ref.shape, dtype=np.float32) for L in FLUCT_LEVELS}
        for i in range(args.seeds):
            p = pbvr.sample(mesh, field, tf, repetitions=max(FLUCT_LEVELS), sampler=s,
                            seed=FLUCT_SEED0 + i, **kw)
            for L in FLUCT_LEVELS:
                stacks[L][i] = pbvr.render(p, tf, camera=cam, members=L, **kw)
            del p
        first, every = {}, {}
        for L in FLUCT_LEVELS:
            avg = stacks[L].mean(axis=0)
            devs = [err(stacks[L][i], avg) for i in range(args.seeds)]
            first[str(L)] = devs[0]
            every[str(L)] = float(np.mean(devs))
        del stacks
        tail = [L for L in FLUCT_LEVELS if L >= 4]
        fig7[s] = {"deviation_first": first, "deviation_all": every,
                   "fit_first": fit_power_law(FLUCT_LEVELS, [first[str(L)] for L in FLUCT_LEVELS]),
                   "fit_all": fit_power_law(FLUCT_LEVELS, [every[str(L)] for L in FLUCT_LEVELS]),
                   "fit_first_from_4": fit_power_law(tail, [first[str(L)] for L in tail]),
                   "fit_all_from_4": fit_power_law(tail, [every[str(L)] for L in tail])}
    log(f"{name}: fig. 7 done ({time.perf_counter() - t_start:.0f} s)")

    result = {
        "description": description, "field": field, "cells": int(mesh.n_cells),
        "camera": {"azimuth": AZIMUTH, "elevation": ELEVATION,
                   "json": cam.to_json()},
        "transfer_function": repr(tf),
        "particle_size": ref_stats.get("particle_size"),
        "unit_distance": ref_stats.get("unit_distance"),
        "scalar_range": ref_stats.get("scalar_range"),
        "reference_s": t_ref, "reference_active_pixels": active,
        "fig6": {"levels": list(ERROR_LEVELS), "seeds": list(range(args.error_seeds)),
                 "ensemble": fig6,
                 "subpixel": {"levels": list(SUBPIXEL_LEVELS),
                              "plotted_at_LR": [LS * LS for LS in SUBPIXEL_LEVELS], **sub}},
        "fig7": {"levels": list(FLUCT_LEVELS),
                 "seeds": list(range(FLUCT_SEED0, FLUCT_SEED0 + args.seeds)), **fig7},
        "fig9": {"window": win, "level": args.closeup_level,
                 "errors": {s: fig6[s]["mean_closeup_error"].get(str(args.closeup_level))
                            for s in SAMPLERS}},
        "seconds": time.perf_counter() - t_start,
    }
    return result, ref, ref_crop, closeups


# --------------------------------------------------------------------------------------------
# Plots

def plot_fig6(path, name, res):
    import matplotlib.pyplot as plt
    f6 = res["fig6"]
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    marks = {"poisson": "o-", "metropolis": "s-", "uniform": "^-"}
    for s in SAMPLERS:
        ys = [f6["ensemble"][s]["mean_error"][str(L)] for L in ERROR_LEVELS]
        ax.loglog(ERROR_LEVELS, ys, marks[s], label=f"ensemble, {s}")
    ys = [f6["subpixel"]["mean_error"][str(LS)] for LS in SUBPIXEL_LEVELS]
    ax.loglog(f6["subpixel"]["plotted_at_LR"], ys, "kx--", label="sub-pixel, poisson ($L_R=L_S^2$)")
    ax.set_xlabel("repetition level $L_R$")
    ax.set_ylabel("mean RGB distance to reference")
    ax.set_title(f"Fig. 6: error vs repetition level ({name})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig7(path, name, res):
    import matplotlib.pyplot as plt
    f7 = res["fig7"]
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    marks = {"poisson": "o", "metropolis": "s", "uniform": "^"}
    xs = np.array(FLUCT_LEVELS, dtype=float)
    for s in SAMPLERS:
        ys = [f7[s]["deviation_first"][str(L)] for L in FLUCT_LEVELS]
        fit = f7[s]["fit_first"]
        line = ax.loglog(xs, ys, marks[s], label=f"{s}: b = {fit['exponent']:.3f}")[0]
        ax.loglog(xs, fit["prefactor"] * xs ** fit["exponent"], "-", color=line.get_color(),
                  alpha=0.7)
    y1 = f7["poisson"]["deviation_first"]["1"]
    ax.loglog(xs, y1 * xs ** -0.5, "k:", label="$L_R^{-1/2}$")
    ax.set_xlabel("repetition level $L_R$")
    ax.set_ylabel("mean of the deviation image")
    ax.set_title(f"Fig. 7: fluctuation, {len(f7['seeds'])} seeds ({name})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig9(path, name, res, ref, ref_crop, closeups):
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle
    win = res["fig9"]["window"]
    level = res["fig9"]["level"]
    order = ("metropolis", "uniform", "poisson")
    gain = 1.0 / max(float(ref_crop.max()), 1e-6)  # same display gain for every close-up
    fig, axes = plt.subplots(2, 4, figsize=(12, 7.2))
    axes[0, 0].imshow(np.clip(ref, 0, 1))
    axes[0, 0].add_patch(Rectangle((win["x0"] - 0.5, win["y0"] - 0.5), win["side"], win["side"],
                                   fill=False, edgecolor="red", linewidth=1.2))
    axes[0, 0].set_title("reference (window in red)", fontsize=9)
    axes[1, 0].imshow(np.clip(gain * ref_crop, 0, 1), interpolation="nearest")
    axes[1, 0].set_title(f"reference close-up (x {gain:.2g})", fontsize=9)
    for j, s in enumerate(order, start=1):
        c = closeups.get(s)
        if c is None:
            axes[0, j].set_visible(False)
            axes[1, j].set_visible(False)
            continue
        e = res["fig9"]["errors"][s]
        axes[0, j].imshow(np.clip(gain * c, 0, 1), interpolation="nearest")
        axes[0, j].set_title(f"{s}, $L_R$ = {level} (x {gain:.2g})\nerror {e:.4f}", fontsize=9)
        axes[1, j].imshow(np.clip(4.0 * gain * np.abs(c - ref_crop), 0, 1),
                          interpolation="nearest")
        axes[1, j].set_title(f"{4 * gain:.2g} x |{s} - reference|", fontsize=9)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"Fig. 9: close-ups ({name}), window {win['side']} px at "
                 f"({win['x0']}, {win['y0']})")
    fig.tight_layout(h_pad=2.0)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------------------------
# Report

def markdown(data) -> str:
    o = data["options"]
    out = ["# Image fidelity (Kawamura et al. 2010, Fig. 6, 7, 9)", "",
           common.machine_markdown(data["machine"]),
           f"- date: {data['date']}; command `{data['command']['line']}`",
           f"- image {o['size'][0]} x {o['size'][1]}, {o['threads']} threads; camera: default "
           f"view orbited azimuth {AZIMUTH:g}, elevation {ELEVATION:g}; default transfer function "
           f"(viridis, opacity 0 -> 0.1, unit distance = diagonal / 100), particle size = one pixel",
           f"- error: mean RGB distance over active pixels (RGB in [0, 1]) to `pbvr.reference`; "
           f"Fig. 6 means over {o['error_seeds']} seed(s); Fig. 7 over {o['seeds']} seeds",
           f"- run time: {data['seconds']:.0f} s", ""]
    for name, r in data["datasets"].items():
        f6, f7, f9 = r["fig6"], r["fig7"], r["fig9"]
        ens = f6["ensemble"]
        out += [f"## {name}: {r['description']} ({r['cells']:,} cells)", "",
                f"Reference: {r['reference_s']:.1f} s, {r['reference_active_pixels']:,} active "
                f"pixels. Particles at L_R = 256: " + ", ".join(
                    f"{s} {int(np.mean(ens[s]['particles'])):,}" for s in SAMPLERS) + ".", "",
                "### Fig. 6: error to the reference vs L_R (ensemble average)", ""]
        rows = [[str(L)] + [ens[s]["mean_error"][str(L)] for s in SAMPLERS] for L in ERROR_LEVELS]
        rows.append(["fitted exponent"] + [ens[s]["error_fit"]["exponent"] for s in SAMPLERS])
        out += [common.markdown_table(["L_R"] + list(SAMPLERS), rows), "",
                "### Sub-pixel vs ensemble average (poisson), L_R = L_S^2", ""]
        rows = []
        for LS in SUBPIXEL_LEVELS:
            e_sub = f6["subpixel"]["mean_error"][str(LS)]
            e_ens = ens["poisson"]["mean_error"][str(LS * LS)]
            rows.append([str(LS), str(LS * LS), e_sub, e_ens, e_sub / e_ens])
        out += [common.markdown_table(["L_S", "L_R", "sub-pixel", "ensemble", "sub / ens"],
                                      rows), "",
                f"### Fig. 7: fluctuation (mean deviation image over active pixels, "
                f"{len(f7['seeds'])} seeds)", "",
                "`first`: the deviation image of one seed (the paper's); `all`: mean over the "
                "deviation images of every seed.", ""]
        heads = ["L_R"] + [f"{s} {k}" for s in SAMPLERS for k in ("first", "all")]
        rows = [[str(L)] + [f7[s][f"deviation_{k}"][str(L)] for s in SAMPLERS
                            for k in ("first", "all")] for L in FLUCT_LEVELS]
        rows.append(["exponent"] + [f7[s][f"fit_{k}"]["exponent"] for s in SAMPLERS
                                    for k in ("first", "all")])
        rows.append(["R^2"] + [f7[s][f"fit_{k}"]["r2"] for s in SAMPLERS
                               for k in ("first", "all")])
        rows.append(["exponent, L_R >= 4"] + [f7[s][f"fit_{k}_from_4"]["exponent"]
                                              for s in SAMPLERS for k in ("first", "all")])
        w = f9["window"]
        out += [common.markdown_table(heads, rows), "",
                f"### Fig. 9: close-ups at L_R = {f9['level']}", "",
                f"Window {w['side']} x {w['side']} px at x = {w['x0']}, y = {w['y0']} (largest "
                f"summed luminance gradient of the reference; "
                f"{100 * w['gradient_sum'] / w['gradient_sum_image']:.0f}% of the image's in "
                f"{100 * w['side'] ** 2 / (o['size'][0] * o['size'][1]):.1f}% of its area).", ""]
        rows = [[s, f9["errors"][s], ens[s]["mean_error"][str(f9["level"])]]
                for s in ("metropolis", "uniform", "poisson")]
        out += [common.markdown_table(["sampler", "close-up error", "whole-image error"], rows),
                "", f"Plots: `{r['plots']['fig6']}`, `{r['plots']['fig7']}`, "
                    f"`{r['plots']['fig9']}`.", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default=None, help="image size WxH (default 192x192; quick 96x96)")
    ap.add_argument("--datasets", default="bluntfin,post", help="comma-separated: bluntfin,post")
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds for the fluctuation (default 20; quick 5)")
    ap.add_argument("--error-seeds", type=int, default=None,
                    help="seeds averaged for the error to the reference (default 3; quick 1)")
    ap.add_argument("--closeup-level", type=int, default=64, choices=ERROR_LEVELS,
                    help="repetition level of the close-ups (default 64)")
    ap.add_argument("--threads", type=int, default=THREADS, help=f"threads (default {THREADS})")
    ap.add_argument("--quick", action="store_true", help="smoke run: 96x96, 5 seeds, 1 error seed")
    args = ap.parse_args(argv)
    size = parse_size(args.size or ("96x96" if args.quick else "192x192"))
    args.seeds = args.seeds or (5 if args.quick else 20)
    args.error_seeds = args.error_seeds or (1 if args.quick else 3)
    if args.seeds < 2:
        ap.error("--seeds must be at least 2")
    datasets = [d.strip() for d in args.datasets.split(",") if d.strip()]
    prefix = "quick-" if args.quick else ""
    stem = NAME + ("-quick" if args.quick else "")

    warnings.simplefilter("ignore", pbvr.PbvrWarning)
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", flush=True)

    results = {}
    for name in datasets:
        res, ref, ref_crop, closeups = run_dataset(name, args, size, log)
        plots = {k: f"{prefix}{k}-{name}.png" for k in ("fig6", "fig7", "fig9")}
        plot_fig6(OUT_DIR / plots["fig6"], name, res)
        plot_fig7(OUT_DIR / plots["fig7"], name, res)
        plot_fig9(OUT_DIR / plots["fig9"], name, res, ref, ref_crop, closeups)
        res["plots"] = plots
        results[name] = res
    data = {"name": NAME, "date": common.utc_now(), "machine": common.machine(),
            "command": common.command(),
            "options": {"size": list(size), "datasets": datasets, "seeds": args.seeds,
                        "error_seeds": args.error_seeds, "closeup_level": args.closeup_level,
                        "threads": args.threads, "quick": args.quick,
                        "error_levels": list(ERROR_LEVELS),
                        "subpixel_levels": list(SUBPIXEL_LEVELS),
                        "fluctuation_levels": list(FLUCT_LEVELS),
                        "fluctuation_seed0": FLUCT_SEED0},
            "datasets": results, "seconds": time.perf_counter() - t0,
            "peak_rss_bytes": common.peak_rss_bytes()}
    md = markdown(data)
    json_path, md_path = common.write_results(f"{NAME}/{stem}", data, md)
    log(f"wrote {json_path} and {md_path}")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
