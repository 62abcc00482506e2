"""What the compiled kernels' modules share (``qp.riccati_kernels``, ``task_kernels``,
``controllers.stage_kernels``; numba, ``cache=True``): compiling them, or loading them from numba's
cache, once per process and one process at a time, before any timed step.

With a cold cache a kernel module takes seconds to compile (riccati's ~40 s on a 2-core machine); a
sweep's or a test run's workers would each compile it at once. A file lock named after the module's
source makes the first one compile and write the cache, and the others wait and load it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Callable
from types import ModuleType

_WARM: set[str] = set()  # the kernel modules this process has compiled (or loaded)


def warm_up(kernels: ModuleType, exercise: Callable[[], None]) -> None:
    """Run ``exercise`` (a call of each of ``kernels``' entry points on a tiny problem) once per process,
    under the module's compile lock."""
    if kernels.__name__ in _WARM:
        return
    with compile_lock(kernels):
        _WARM.add(kernels.__name__)  # before the exercise: one that builds a solver must not come back here
        try:
            exercise()
        except BaseException:
            _WARM.discard(kernels.__name__)
            raise


def compile_lock(kernels: ModuleType):
    """An exclusive lock on a file in the temporary folder, named after a kernels module's source
    (POSIX; elsewhere none: each process then compiles for itself)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        return contextlib.nullcontext()
    tag = hashlib.sha256(os.path.abspath(kernels.__file__).encode()).hexdigest()[:12]
    name = kernels.__name__.rsplit(".", 1)[-1]
    path = os.path.join(tempfile.gettempdir(), f"hmpc-{name}-{tag}.lock")

    @contextlib.contextmanager
    def locked():
        try:
            fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
        except OSError:  # an unwritable temp folder: compile without the lock
            yield
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)

    return locked()
