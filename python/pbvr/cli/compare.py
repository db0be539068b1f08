"""``pbvr compare A B``: the distances between two images (pbvr.metrics), one per line."""

from __future__ import annotations

from .. import metrics
from ..errors import OptionError
from ..transfer import parse_rgb



def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="print the distances between two images",
                       description="Print the mean RGB distance over the active pixels (where "
                                   "either image differs from the background; the paper's "
                                   "error), the RMSE and the PSNR of two images, .png or .npy, "
                                   "RGB in [0, 1].")
    p.add_argument("first", metavar="A", help="image: .png or .npy (HxWx3 float)")
    p.add_argument("second", metavar="B", help="image of the same size")
    p.add_argument("--background", default="0,0,0", metavar="R,G,B",
                   help="background colour that marks inactive pixels (default 0,0,0)")
    p.set_defaults(run=run)


def run(args) -> int:
    background = parse_rgb(args.background)
    a = metrics.load_image(args.first)
    b = metrics.load_image(args.second)
    if a.shape != b.shape:
        raise OptionError(f"{args.first} ({a.shape[1]}x{a.shape[0]}) and {args.second} "
                          f"({b.shape[1]}x{b.shape[0]}) differ in size")
    r = metrics.compare(a, b, background)
    print(f"mean_rgb_distance {r['mean_rgb_distance']:.6g} over {r['active_pixels']} active "
          f"pixels")
    print(f"rmse {r['rmse']:.6g}")
    print(f"psnr {r['psnr']:.4g} dB")
    return 0
