"""Where pbvr writes: the one rule that keeps users' files safe.

An output path must have the expected suffix and an existing directory; an existing file is
replaced only if pbvr wrote it (``written_by_pbvr(path)``) or the user said ``--force``. Every
output is written beside its target and renamed into place (:mod:`pbvr.atomic`); checking a
target removes what a killed pbvr process left of it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from .atomic import remove_stale, write_file
from .errors import OptionError

#: The Software tag of the PNG files pbvr writes (how it knows it may replace them).
PNG_SOFTWARE = "pbvr"


def check_output(path, suffixes: tuple, written_by_pbvr: Callable[[Path], bool], *,
                 what: str, force: bool = False) -> Path:
    """``path`` checked as an output of one of ``suffixes`` (``what`` names it in errors)."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise OptionError(f"{path}: {what} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise OptionError(f"{path}: is a directory")
    if path.exists() and not force and not written_by_pbvr(path):
        raise OptionError(f"{path}: exists and was not written by pbvr; use --force to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OptionError(f"{path}: directory {parent} does not exist")
    remove_stale(path)
    return path


#: The first key of every statistics file pbvr writes (``--stats``): how it knows it may
#: replace one.
STATS_KEY = "pbvr_stats"


def _stats_written_by_pbvr(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.read(64)
    except OSError:
        return False
    return head.lstrip().startswith(b"{") and f'"{STATS_KEY}"'.encode() in head


def _same_file(a: Path, b) -> bool:
    try:
        return Path(b).exists() and a.exists() and a.samefile(b)
    except OSError:
        return False


def check_stats_output(path, *, force: bool = False, inputs=()) -> Path:
    """``path`` checked as a ``--stats`` file: a ``.json`` in an existing directory, an
    existing file only one pbvr wrote (or ``force``), and never a file the run reads
    (``inputs``: a camera, a state file, a colour-map preset, the input...), even with
    ``force``."""
    path = check_output(path, (".json",), _stats_written_by_pbvr, what="--stats", force=force)
    for given in inputs:
        if given is not None and _same_file(path, given):
            raise OptionError(f"{path}: is an input of this run; name another file for --stats")
    return path


def write_stats(path, stats: dict) -> None:
    """Write ``stats`` as the JSON of a ``--stats`` file (with :data:`STATS_KEY` first)."""
    import json

    text = (json.dumps({STATS_KEY: 1, **stats}, indent=2) + "\n").encode()
    write_file(path, lambda f: f.write(text))


def to_uint8(image: np.ndarray) -> np.ndarray:
    return (np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def save_image(path, image: np.ndarray, *, force: bool = False) -> Path:
    """Write ``image`` as PNG (8-bit sRGB-encoded values as given) or ``.npy`` (float32).

    An existing file is replaced only if pbvr wrote it (a PNG tagged Software=pbvr, or a .npy)
    or ``force`` is set, so a user's file is never lost by a typo.
    """
    from PIL import Image, PngImagePlugin

    path = check_output(path, (".png", ".npy"), _image_written_by_pbvr, what="output", force=force)
    if path.suffix.lower() == ".npy":
        array = np.asarray(image, dtype=np.float32)
        return write_file(path, lambda f: np.save(f, array))
    info = PngImagePlugin.PngInfo()
    info.add_text("Software", PNG_SOFTWARE)
    picture = Image.fromarray(to_uint8(image), "RGB")
    return write_file(path, lambda f: picture.save(f, format="PNG", pnginfo=info))


def _image_written_by_pbvr(path: Path) -> bool:
    if path.suffix.lower() == ".npy":
        try:
            np.load(path, allow_pickle=False)
            return True
        except (OSError, ValueError):
            return False
    from PIL import Image
    try:
        with Image.open(path) as im:
            return im.format == "PNG" and im.info.get("Software") == PNG_SOFTWARE
    except OSError:
        return False
