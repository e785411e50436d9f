"""numpy's OpenBLAS runs on one thread under phorhum (phorhum_cli/__init__.py): its idle workers
busy-wait in sched_yield after every call, which cost system time and a core on 2-core machines."""
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="counts /proc/self/task")

COUNT = "import os, numpy; numpy.ones((64, 64)) @ numpy.ones((64, 64)); print(len(os.listdir('/proc/self/task')))"


def _threads(code: str, **env: str) -> int:
    base = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env={**base, **env}, capture_output=True,
                         text=True, check=True)
    return int(out.stdout.strip())


def test_phorhum_import_keeps_openblas_on_one_thread():
    assert _threads("import phorhum_cli; " + COUNT) == 1


def test_numpy_alone_would_start_blas_workers():
    # What the line in phorhum_cli/__init__.py prevents: OpenBLAS starts one worker per core.
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: OpenBLAS starts no workers anyway")
    assert _threads(COUNT) >= 2


def test_the_callers_choice_is_kept():
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core")
    assert _threads("import phorhum_cli; " + COUNT, OPENBLAS_NUM_THREADS="2") == 2
