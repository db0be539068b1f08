"""The built-in colour maps read from python/pbvr/data/colormaps.npy are matplotlib's samples
(bit for bit, where matplotlib is installed), so that a one-shot render need not import it."""

import numpy as np
import pytest

from pbvr import transfer


def test_tables_equal_matplotlib_samples():
    matplotlib = pytest.importorskip("matplotlib")
    tables = np.load(transfer._TABLES)
    names = [n for n in transfer.BUILTIN_COLORMAPS if n != "grayscale"]
    assert tables.shape == (len(names), transfer._MATPLOTLIB_SAMPLES, 3)
    t = np.linspace(0.0, 1.0, transfer._MATPLOTLIB_SAMPLES)
    for k, name in enumerate(names):
        expected = np.asarray(matplotlib.colormaps[name](t), dtype=np.float64)[:, :3]
        assert np.array_equal(tables[k], expected), name
        points = transfer._builtin_colormap(name)
        assert np.array_equal(np.asarray(points)[:, 1:], expected), name
