"""Image distances for comparing PBVR images with the reference (or with each other).

- :func:`mean_rgb_distance`: the paper's error (Kawamura et al. 2010, section 6.2): the
  Euclidean distance between the two images' RGB vectors, averaged over the *active* pixels,
  those where either image differs from the background. RGB is in [0, 1] (so the largest
  distance is sqrt(3)); a pixel is active where its 8-bit value (``round(255 v)``) differs
  from the background's in some channel, so that float images and PNGs of the same image
  select the same pixels.
- :func:`rmse`: root-mean-square difference over every pixel and channel.
- :func:`psnr`: ``10 log10(peak^2 / MSE)`` in dB with peak 1 (infinite for equal images).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import OptionError

__all__ = ["active_pixels", "compare", "load_image", "mean_rgb_distance", "psnr", "rmse"]


def _pair(a, b):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    for name, im in (("first", a), ("second", b)):
        if im.ndim != 3 or im.shape[2] != 3:
            raise OptionError(f"the {name} image must have shape (H, W, 3), got {im.shape}")
    if a.shape != b.shape:
        raise OptionError(f"image sizes differ: {a.shape[1]}x{a.shape[0]} and "
                          f"{b.shape[1]}x{b.shape[0]}")
    return a, b


def _bytes(v):
    return np.rint(np.clip(v, 0.0, 1.0) * 255.0)


def active_pixels(a, b, background=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(H, W) bool: pixels where ``a`` or ``b`` differs from ``background`` in 8 bits."""
    a, b = _pair(a, b)
    bg = _bytes(np.asarray(background, dtype=np.float64).reshape(1, 1, 3))
    return np.any(_bytes(a) != bg, axis=2) | np.any(_bytes(b) != bg, axis=2)


def mean_rgb_distance(a, b, background=(0.0, 0.0, 0.0)) -> float:
    """Mean Euclidean RGB distance over the active pixels (0 if there are none)."""
    a, b = _pair(a, b)
    mask = active_pixels(a, b, background)
    if not mask.any():
        return 0.0
    return float(np.linalg.norm(a - b, axis=2)[mask].mean())


def rmse(a, b) -> float:
    a, b = _pair(a, b)
    return float(np.sqrt(np.mean((a - b) ** 2)))


def psnr(a, b, peak: float = 1.0) -> float:
    e = rmse(a, b)
    return float("inf") if e == 0.0 else float(20.0 * np.log10(peak / e))


def compare(a, b, background=(0.0, 0.0, 0.0)) -> dict:
    """All the distances: ``mean_rgb_distance``, ``rmse``, ``psnr`` and ``active_pixels``."""
    a, b = _pair(a, b)
    return {"mean_rgb_distance": mean_rgb_distance(a, b, background), "rmse": rmse(a, b),
            "psnr": psnr(a, b), "active_pixels": int(active_pixels(a, b, background).sum())}


def load_image(path) -> np.ndarray:
    """An image file as (H, W, 3) float64 in [0, 1]: PNG (8-bit, alpha dropped, grey expanded)
    or ``.npy`` (an (H, W, 3) float array, as ``pbvr render -o X.npy`` writes)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            image = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise OptionError(f"{path}: no such file") from None
        except (OSError, ValueError, EOFError) as e:
            raise OptionError(f"{path}: not a .npy array ({e or 'empty file'})") from None
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype.kind not in "fiu":
            raise OptionError(f"{path}: expected an (H, W, 3) numeric array, got "
                              f"{image.shape} {image.dtype}")
        if image.size == 0:
            raise OptionError(f"{path}: an image of no pixels ({image.shape})")
        image = image.astype(np.float64)
        if not np.isfinite(image).all():
            raise OptionError(f"{path}: holds NaN or infinite values")
        if image.min() < 0.0 or image.max() > 1.0:
            raise OptionError(f"{path}: values outside [0, 1] ({image.min():g} to "
                              f"{image.max():g}); an image's RGB lies in [0, 1]")
        return image
    if suffix != ".png":
        raise OptionError(f"{path}: images must be .png or .npy")
    from PIL import Image, UnidentifiedImageError
    try:
        with Image.open(path) as im:
            rgb = np.asarray(im.convert("RGB"), dtype=np.float64)
    except FileNotFoundError:
        raise OptionError(f"{path}: no such file") from None
    except (OSError, UnidentifiedImageError) as e:
        raise OptionError(f"{path}: not a readable PNG ({e})") from None
    return rgb / 255.0
