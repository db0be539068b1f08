"""Surfaces drawn in the same ensemble as the volume (the paper's Fig. 8).

A :class:`Surface` is a triangle mesh with an opacity ``alpha`` and a colour: a fixed RGB, or
(``colour=None``) the transfer function's colour map of its per-vertex ``scalars``. It is an
opacity step on every ray that crosses it (docs/CONVENTIONS.md item 22): the renderer draws
it per pixel into every member, the reference renderer crosses it on the pixel's ray.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Surface:
    #: (n, 3) float64 world coordinates of the vertices.
    positions: np.ndarray
    #: (m, 3) uint32 vertex indices of the triangles.
    triangles: np.ndarray
    #: (n, 3) float32 per-vertex normals, or None (each triangle shaded with its plane's normal).
    normals: np.ndarray | None = None
    #: (n,) float32 per-vertex scalars (the field, or the colour field), or None.
    scalars: np.ndarray | None = None
    #: Opacity in [0, 1].
    alpha: float = 1.0
    #: RGB in [0, 1], or None: coloured by ``scalars`` through the colour map.
    colour: tuple | None = (1.0, 1.0, 1.0)
    #: What it is, for messages and ``pbvr info`` ("boundary", "isosurface 0.5", a file name).
    name: str = "surface"

    def __post_init__(self):
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.uint32).reshape(-1, 3)
        if self.normals is not None:
            self.normals = np.ascontiguousarray(self.normals, dtype=np.float32).reshape(-1, 3)
        if self.scalars is not None:
            self.scalars = np.ascontiguousarray(self.scalars, dtype=np.float32).reshape(-1)
        if self.colour is not None:
            self.colour = tuple(float(c) for c in self.colour)
            if len(self.colour) != 3:
                raise ValueError(f"{self.name}: a surface colour is three numbers (RGB), got {self.colour}")
        if not 0.0 <= float(self.alpha) <= 1.0:
            raise ValueError(f"{self.name}: a surface opacity must be in [0, 1], got {self.alpha}")
        self.alpha = float(self.alpha)

    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    def with_style(self, alpha: float | None = None, colour=..., name: str | None = None) -> "Surface":
        """The same geometry with another opacity, colour or name."""
        return Surface(self.positions, self.triangles, self.normals, self.scalars,
                       self.alpha if alpha is None else alpha,
                       self.colour if colour is ... else colour,
                       self.name if name is None else name)
