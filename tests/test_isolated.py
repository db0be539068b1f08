"""pbvr.io.isolated: a reader run in a child process (VTK's readers crash and loop on some
damaged files): its result (arrays through a memory file, or the pipe), warnings and errors
come back; a crash, a child without a result and one past its time are one line each."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pbvr


def test_a_reader_run_apart_gives_its_result_warnings_errors_and_crashes():
    """pbvr.io.isolated: the child's result, warnings and errors come back; a child killed by
    a signal (as VTK's EnSight reader dies on some damaged files) is one line."""
    import os
    import signal

    from pbvr.errors import FormatError
    from pbvr.io.isolated import isolated

    def work():
        warnings.warn("a note", pbvr.PbvrWarning)
        return {"pid": os.getpid(), "values": np.arange(5.0)}

    with pytest.warns(pbvr.PbvrWarning, match="a note"):
        got = isolated(work, "f.case", "the reader")
    np.testing.assert_array_equal(got["values"], np.arange(5.0))
    assert got["pid"] != os.getpid()

    def fails():
        raise FormatError("f.case: bad")

    with pytest.raises(FormatError, match=r"^f\.case: bad$"):
        isolated(fails, "f.case", "the reader")
    with pytest.raises(FormatError, match=r"^f\.case: the reader crashed on this file "
                                          r"\(SIGSEGV\): it is damaged"):
        isolated(lambda: os.kill(os.getpid(), signal.SIGSEGV), "f.case", "the reader")
    with pytest.raises(FormatError, match=r"f\.case: the reader failed \(ZeroDivisionError"):
        isolated(lambda: 1 / 0, "f.case", "the reader")


def test_a_reader_that_does_not_return_is_stopped(monkeypatch):
    """A child past its time is killed and named in one line (VTK's EnSight reader loops
    for ever on some damaged files); PBVR_READ_TIMEOUT sets the time."""
    import time

    from pbvr.errors import FormatError
    from pbvr.io.isolated import isolated

    start = time.monotonic()
    with pytest.raises(FormatError, match=r"^f\.case: the reader did not finish in 0\.5 s: it "
                                          r"loops on a damaged file"):
        isolated(lambda: time.sleep(30), "f.case", "the reader", timeout=0.5)
    assert time.monotonic() - start < 10
    monkeypatch.setenv("PBVR_READ_TIMEOUT", "0.3")
    with pytest.raises(FormatError, match=r"did not finish in 0\.3 s"):
        isolated(lambda: time.sleep(30), "f.case", "the reader", timeout=100)
    monkeypatch.setenv("PBVR_READ_TIMEOUT", "5")
    assert isolated(lambda: 7, "f.case", "the reader") == 7


@pytest.mark.parametrize("through", ["memory file", "pipe"])
def test_arrays_come_back_whole(monkeypatch, through):
    """Arrays of several types and sizes (none a multiple of the alignment, one empty, one not
    contiguous, one of 3 MB), in a mesh-like object: equal values, writable, through the
    memory file and through the pipe alone."""
    from pbvr.io import isolated as I

    if through == "pipe":
        monkeypatch.setattr(I, "_memory_file", lambda: None)
    rng = np.random.default_rng(4)
    arrays = {"f64": rng.random((1001, 3)), "u8": rng.integers(0, 255, 77).astype(np.uint8),
              "i64": rng.integers(-5, 5, 400_003), "empty": np.zeros(0, np.float32),
              "strided": rng.random((50, 8))[:, ::3], "f32": rng.random(13).astype(np.float32)}
    got = I.isolated(lambda: {"arrays": arrays, "text": "x" * 5000}, "f.case", "the reader")
    assert got["text"] == "x" * 5000 and set(got["arrays"]) == set(arrays)
    for name, a in arrays.items():
        b = got["arrays"][name]
        assert b.dtype == a.dtype and b.shape == a.shape, name
        np.testing.assert_array_equal(b, a, err_msg=name)
    got["arrays"]["f64"][0, 0] = -1.0  # writable, and its own
    assert arrays["f64"][0, 0] != -1.0
