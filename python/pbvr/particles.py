"""The particle set: L_R ensemble members of opaque particles (20 bytes each).

Arrays (numpy, owned by the set, never copied on the way out of the core):
``positions`` (n, 3) float32 world coordinates, ``scalars`` (n,) float32 field values,
``normal_codes`` (n,) uint32 octahedral normals (0 = none), ``member_offsets`` (L_R + 1,) int64:
member ``m`` is ``[member_offsets[m], member_offsets[m+1])``. ``normals`` and ``member_index``
are derived on demand.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _core


@dataclass
class ParticleSet:
    positions: np.ndarray
    scalars: np.ndarray
    normal_codes: np.ndarray
    member_offsets: np.ndarray
    #: Particle size sigma, world units.
    sigma: float
    #: The transfer function's scalar range (colour maps are applied over it).
    scalar_range: tuple
    #: Sampling statistics and the options that made the set.
    stats: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)

    BYTES_PER_PARTICLE = _core.BYTES_PER_PARTICLE

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def repetitions(self) -> int:
        return int(self.member_offsets.shape[0] - 1)

    @property
    def nbytes(self) -> int:
        return len(self) * self.BYTES_PER_PARTICLE

    def member(self, m: int) -> slice:
        return slice(int(self.member_offsets[m]), int(self.member_offsets[m + 1]))

    @property
    def member_index(self) -> np.ndarray:
        """The member of each particle (computed: members are stored as contiguous runs)."""
        return np.repeat(np.arange(self.repetitions, dtype=np.int32), np.diff(self.member_offsets))

    @property
    def normals(self) -> np.ndarray:
        """Unit normals (n, 3) float32 decoded from the codes; zero rows where there is none."""
        c = self.normal_codes
        x = (c & 0xFFFF).astype(np.float32) / 65535.0 * 2.0 - 1.0
        y = (c >> 16).astype(np.float32) / 65535.0 * 2.0 - 1.0
        z = 1.0 - np.abs(x) - np.abs(y)
        fold = z < 0
        xf = np.where(fold, (1.0 - np.abs(y)) * np.sign(x), x)
        yf = np.where(fold, (1.0 - np.abs(x)) * np.sign(y), y)
        n = np.stack([xf, yf, z], axis=1)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        n[c == 0] = 0.0
        return n.astype(np.float32)
