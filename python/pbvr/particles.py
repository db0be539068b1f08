"""The particle set: L_R ensemble members of opaque particles (20 bytes each).

Arrays (numpy, owned by the set, never copied on the way out of the core):
``positions`` (n, 3) float32 world coordinates, ``scalars`` (n,) float32 field values,
``normal_codes`` (n,) uint32 octahedral normals (0 = none), ``member_offsets`` (L_R + 1,) int64:
member ``m`` is ``[member_offsets[m], member_offsets[m+1])``, member ``first_member + m`` of
its ensemble. ``normals`` and ``member_index`` are derived on demand.

A set sampled with a colour field (``pbvr.sample(..., colour_field=NAME)``) also holds
``colour_scalars`` (n,) float32, that field at each particle (24 bytes a particle then), and
``colour_range``, the range its colour map spans: the particles are coloured by them while
their density (and normals) follow the sampled field (docs/CONVENTIONS.md item 23).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import _core, display


def _row_major(arr, dtype) -> np.ndarray:
    """``arr`` as an array of ``dtype`` in row-major order: converted where its type differs or
    it lies in column order; otherwise itself (a strided or broadcast view too: the core
    refuses those in one line rather than a copy being made here)."""
    a = np.asanyarray(arr)  # (a memory-mapped array stays one)
    if a.dtype != dtype or (a.flags.f_contiguous and not a.flags.c_contiguous):
        return np.ascontiguousarray(a, dtype=dtype)
    return a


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
    #: The colour field's value at each particle, or None (the scalars colour them).
    colour_scalars: np.ndarray | None = None
    #: The range the colour map spans over ``colour_scalars`` (None without them).
    colour_range: tuple | None = None

    BYTES_PER_PARTICLE = _core.BYTES_PER_PARTICLE
    #: Bytes a particle's colour value adds.
    BYTES_PER_COLOUR = 4

    def __post_init__(self):
        # The core reads the arrays' memory as it lies: row-major (n, 3) positions, float32
        # scalars, uint32 normal codes, int64 offsets. Arrays already so (the sampler's, a
        # memory-mapped file's) are kept as they are; those of another type or in column order
        # (a transposed array) are converted once here instead of being refused or misread.
        self.positions = _row_major(self.positions, np.float32)
        self.scalars = _row_major(self.scalars, np.float32)
        self.normal_codes = _row_major(self.normal_codes, np.uint32)
        self.member_offsets = _row_major(self.member_offsets, np.int64)
        if self.colour_scalars is not None:
            self.colour_scalars = _row_major(self.colour_scalars, np.float32)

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
        colours = 0 if self.colour_scalars is None else self.BYTES_PER_COLOUR
        return len(self) * (self.BYTES_PER_PARTICLE + colours)

    @property
    def display_scalars(self) -> np.ndarray:
        """What colours the particles: ``colour_scalars`` if the set has them, else
        ``scalars``."""
        return self.scalars if self.colour_scalars is None else self.colour_scalars

    @property
    def display_range(self) -> tuple:
        """The range the colour map spans over :attr:`display_scalars`."""
        if self.colour_scalars is None:
            return self.scalar_range
        return self.colour_range if self.colour_range is not None else self.scalar_range

    def summary(self) -> list:
        """``(name, value)`` rows that describe the set: particles, members, bytes, field and
        range, particle size, the sampler (and the colour field)."""
        o = self.options
        rows = [("particles", f"{len(self):,} ({self.nbytes / 1e6:,.1f} MB)"),
                ("members", f"{self.repetitions}" + (f" (from {self.first_member})"
                                                     if self.first_member else "")),
                ("field", f"{o.get('field', '?')} in [{display.number(self.scalar_range[0])}, "
                          f"{display.number(self.scalar_range[1])}]")]
        if self.colour_scalars is not None:
            lo, hi = self.display_range
            rows.append(("colour field", f"{o.get('colour_field', '?')} in "
                                         f"[{display.number(lo)}, {display.number(hi)}]"))
        rows.append(("particle size", display.number(self.sigma)))
        if "sampler" in o:
            rows.append(("sampler", f"{o['sampler']} (seed {o.get('seed', '?')})"))
        return rows

    def __repr__(self) -> str:
        return display.text_table("pbvr.ParticleSet", self.summary())

    def _repr_html_(self) -> str:
        return display.html_table("pbvr.ParticleSet", self.summary())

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
