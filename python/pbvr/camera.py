"""The camera, with VTK's conventions (so a ParaView/VTK camera means the same here).

Perspective: ``view_angle`` is the vertical field of view in degrees. Orthographic:
``parallel_scale`` is half the image height in world units. ``Camera.default(mesh)`` looks down
-z at the mesh centre from where its bounding sphere just fits a 30 degree view;
:meth:`Camera.orbit` applies VTK's Azimuth and Elevation about the focal point, then an exact
magnification (``tan(view_angle / 2)`` or ``parallel_scale`` divided by the zoom factor).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import _core
from .errors import OptionError


#: How a scene file (a viewer state, ``pbvr_scene``) gives its camera: a reader ``(data,
#: source) -> Camera`` that :mod:`pbvr.scene`, a layer above, registers when it is imported
#: (``import pbvr`` does), so that this module never imports it.
SCENE_CAMERA_READERS: list = []


@dataclass(frozen=True)
class Camera:
    position: tuple
    focal_point: tuple
    view_up: tuple = (0.0, 1.0, 0.0)
    view_angle: float = 30.0
    parallel_scale: float = 1.0
    parallel_projection: bool = False

    @classmethod
    def _from_core(cls, d: dict) -> "Camera":
        """From the core's named fields (vectors as tuples)."""
        return cls(tuple(d["position"]), tuple(d["focal_point"]), tuple(d["view_up"]),
                   float(d["view_angle"]), float(d["parallel_scale"]),
                   bool(d["parallel_projection"]))

    @classmethod
    def default(cls, mesh, projection: str = "perspective") -> "Camera":
        """The default view of ``mesh`` (or of a ``(lower, upper)`` bounds pair)."""
        if projection not in ("perspective", "orthographic"):
            raise OptionError(f"unknown projection {projection!r}: use perspective or orthographic")
        lo, hi = mesh.bounds() if hasattr(mesh, "bounds") else mesh
        return cls._from_core(_core.camera_framing(tuple(map(float, lo)), tuple(map(float, hi)),
                                                   parallel=projection == "orthographic"))

    def orbit(self, azimuth: float = 0.0, elevation: float = 0.0, zoom: float = 1.0) -> "Camera":
        """VTK's Azimuth(azimuth) and Elevation(elevation), then magnify by ``zoom``."""
        a, e, z = float(azimuth), float(elevation), float(zoom)
        if not (np.isfinite(a) and np.isfinite(e)):
            raise OptionError(f"azimuth and elevation must be finite degrees, got {azimuth!r}, {elevation!r}")
        return Camera._from_core(_core.camera_orbit(self, azimuth=a, elevation=e, zoom=z))

    def with_projection(self, projection: str) -> "Camera":
        if projection not in ("perspective", "orthographic"):
            raise OptionError(f"unknown projection {projection!r}: use perspective or orthographic")
        return replace(self, parallel_projection=(projection == "orthographic"))

    def pixel_width(self, point, height: int) -> float:
        """World size of one pixel at ``point`` in an image ``height`` pixels high."""
        return _core.pixel_width(self, tuple(map(float, point)), height=int(height))

    @classmethod
    def from_json(cls, path) -> "Camera":
        """Read a VTK-style camera: ``position``, ``focal_point``, ``view_up``, and
        ``view_angle`` or ``parallel_scale`` with ``parallel_projection``. Unknown keys are errors.
        A scene or viewer state file (``pbvr_scene``: the viewer's State download) gives its
        camera."""
        data = read_json(path, "camera")
        if isinstance(data, dict) and "pbvr_scene" in data and SCENE_CAMERA_READERS:
            return SCENE_CAMERA_READERS[0](data, str(path))
        return cls.from_dict(data, str(path))

    @classmethod
    def from_dict(cls, data, source: str = "camera") -> "Camera":
        """A camera from its VTK-style fields (as :meth:`from_json` reads them); ``source``
        names it in errors. Unknown keys are errors."""
        if not isinstance(data, dict):
            raise OptionError(f"{source}: a camera is a JSON object")
        allowed = {"position", "focal_point", "view_up", "view_angle", "parallel_scale",
                   "parallel_projection"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise OptionError(f"{source}: unknown camera keys {unknown}; allowed: {sorted(allowed)}")
        for key in ("position", "focal_point"):
            if key not in data:
                raise OptionError(f"{source}: camera needs {key!r}")
        flag = data.get("parallel_projection", False)
        if not (isinstance(flag, bool) or (isinstance(flag, int) and flag in (0, 1))):
            # (VTK's GetParallelProjection() gives 0 or 1; a string "false" is refused, as
            # bool() would have made it true)
            raise OptionError(f"{source}: parallel_projection must be true or false (or 0 or 1), "
                              f"got {flag!r}")
        try:
            vec = {k: tuple(float(v) for v in data[k]) for k in ("position", "focal_point", "view_up")
                   if k in data}
            if any(len(v) != 3 for v in vec.values()):
                raise ValueError("vectors need 3 numbers")
            cam = cls(vec["position"], vec["focal_point"], vec.get("view_up", (0.0, 1.0, 0.0)),
                      float(data.get("view_angle", 30.0)), float(data.get("parallel_scale", 1.0)),
                      bool(data.get("parallel_projection", False)))
        except (TypeError, ValueError) as e:
            raise OptionError(f"{source}: bad camera values ({e})") from None
        try:
            cam.orbit()  # validates
        except OptionError as e:
            raise OptionError(f"{source}: {e}") from None
        return cam

    def to_json(self) -> str:
        return json.dumps({"position": list(self.position), "focal_point": list(self.focal_point),
                           "view_up": list(self.view_up), "view_angle": self.view_angle,
                           "parallel_scale": self.parallel_scale,
                           "parallel_projection": self.parallel_projection}, indent=2)


def read_json(path, what: str):
    """The JSON content of the file ``path``; a missing or malformed file is an OptionError
    naming it (``what``: "camera", "scene", ...)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise OptionError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise OptionError(f"{path}: not a JSON {what} file ({e})") from None
    except RecursionError:
        raise OptionError(f"{path}: not a {what} file (its JSON nests too deep)") from None


def bounds_centre(mesh) -> np.ndarray:
    lo, hi = mesh.bounds()
    return 0.5 * (np.asarray(lo) + np.asarray(hi))
