"""The viewer's opacity editor: picking, dragging, adding, removing points, and its spec."""

import numpy as np
import pytest

from pbvr.transfer import TransferFunction, parse_opacity
from pbvr.viewer.opacity_editor import OpacityEditor, alpha_of, histogram_path, spec, y_of


def test_scale_round_trips():
    for a in (0.0, 0.01, 0.1, 0.5, 0.9):
        assert alpha_of(y_of(a)) == pytest.approx(a)
    assert y_of(0.01) == pytest.approx(0.9)   # a small opacity is a tenth up the box


def test_drag_moves_a_point_between_its_neighbours_and_keeps_the_ends():
    ed = OpacityEditor([(0, 0), (0.5, 0.04), (1, 0.3)])
    x, y = ed.screen()[1]
    ed.press(x + 0.01, y)
    assert ed.move(0.95, y_of(0.2))          # past the last point: held before it
    assert ed.release()
    t, a = ed.points[1]
    assert 0.9 < t < 1.0 and a == pytest.approx(0.2)
    ed.press(0.0, y_of(0.0))                  # the first point keeps t = 0
    ed.move(0.3, y_of(0.05))
    ed.release()
    assert ed.points[0] == [0.0, pytest.approx(0.05)]
    # The spec parses back to the points, and makes a transfer function.
    np.testing.assert_allclose(parse_opacity(spec(ed.points)), ed.points, atol=1e-3)
    TransferFunction("viridis", spec(ed.points))


def test_press_away_from_points_adds_one_and_double_click_removes_it():
    ed = OpacityEditor([(0, 0), (1, 0.3)])
    ed.press(0.25, y_of(0.1))
    assert len(ed.points) == 3 and ed.points[1] == [0.25, pytest.approx(0.1)]
    assert ed.release()
    assert not ed.remove(0.0, y_of(0.0))      # the ends stay
    assert ed.remove(0.25, y_of(0.1)) and len(ed.points) == 2
    assert not ed.move(0.5, 0.5)              # nothing picked


def test_histogram_path_is_a_closed_outline_of_log_counts():
    values = np.concatenate([np.zeros(1000), np.ones(10)])
    path = histogram_path(values, 0.0, 1.0)
    assert path.startswith("M0,1") and path.endswith("Z")
    ys = [float(p.split(",")[1]) for p in path.replace("M", "").replace("L", "").split()[1:-2]]
    assert min(ys) == pytest.approx(0.05)     # the fullest bin reaches the top (95%)
    assert max(ys) == 1.0                     # empty bins are at the bottom
