"""The particle set: L_R ensemble members of opaque particles (20 bytes each).

Arrays (numpy, owned by the set, never copied on the way out of the core):
``positions`` (n, 3) float32 world coordinates, ``scalars`` (n,) float32 field values,
``normal_codes`` (n,) uint32 octahedral normals (0 = none), ``member_offsets`` (L_R + 1,) int64:
member ``m`` is ``[member_offsets[m], member_offsets[m+1])``, member ``first_member + m`` of
its ensemble. ``normals`` and ``member_index`` are derived on demand.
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
    #: Sampling statistics and the options that made the set (with the opacity table, the
    #: digest of its edits and the cell count that an edit of its opacity checks:
    #: :mod:`pbvr.reuse`).
    stats: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    #: The ensemble index of member 0 here: a set may hold members ``a..b-1`` of a larger
    #: ensemble (``pbvr.sample(..., members=range(a, b))``).
    first_member: int = 0

    BYTES_PER_PARTICLE = _core.BYTES_PER_PARTICLE

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    @property
    def repetitions(self) -> int:
        """The number of members held."""
        return int(self.member_offsets.shape[0] - 1)

    @property
    def members(self) -> range:
        """The ensemble indices of the members held."""
        return range(self.first_member, self.first_member + self.repetitions)

    @property
    def nbytes(self) -> int:
        return len(self) * self.BYTES_PER_PARTICLE

    def member(self, m: int) -> slice:
        return slice(int(self.member_offsets[m]), int(self.member_offsets[m + 1]))

    @property
    def member_index(self) -> np.ndarray:
        """The ensemble member of each particle (computed: members are stored as contiguous
        runs)."""
        return np.repeat(np.arange(self.first_member, self.first_member + self.repetitions,
                                   dtype=np.int32), np.diff(self.member_offsets))

    @property
    def normals(self) -> np.ndarray:
        """Unit normals (n, 3) float32 decoded from the codes (the core's decoder); zero rows
        where there is none."""
        return _core.decode_normals(self.normal_codes)
