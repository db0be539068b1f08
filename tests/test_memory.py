"""pbvr.memory: the command line keeps freed memory for reuse (glibc's mallopt), and the
environment can turn it off."""

import os
import subprocess
import sys

import pytest

CODE = "from pbvr.memory import keep_freed_memory; print(keep_freed_memory())"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_keep_freed_memory_is_on_and_can_be_turned_off():
    run = lambda env: subprocess.run([sys.executable, "-c", CODE], capture_output=True,  # noqa: E731
                                     text=True, env={**os.environ, **env}, timeout=60)
    assert run({}).stdout.strip() == "True"
    assert run({"PBVR_KEEP_FREED_MEMORY": "0"}).stdout.strip() == "False"
