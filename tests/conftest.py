import os
import signal
import tempfile

import jax
import pytest

from harwing_jax.services.resources import enable_compilation_cache

# The suite keeps its compiled programs in a folder of its own, so that it neither reads
# nor fills the user's cache, and still runs the cached paths the command line takes.
os.environ.setdefault("HARWING_CACHE_DIR", tempfile.mkdtemp(prefix="harwing-test-cache-"))

jax.config.update("jax_enable_x64", True)
# On from the start, as the command line turns it on: the two workers of `-n auto` and the
# commands the tests start as processes then compile a program that another has compiled
# once, not again.
enable_compilation_cache()
# Only programs that take a second or more to compile are written (126 of the 1533 a whole
# run wrote with no floor, and nearly all of the compile time it saves): twice in five
# runs of the suite a worker aborted natively inside JAX's executable.serialize() while
# writing an entry, a fault of the cache writer not found or fixed here; fewer writes,
# fewer chances of it. The command line and the Python API still write every program.
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture(scope="module")
def one_blas_thread():
    """One OpenBLAS thread while a module runs (``pytestmark = pytest.mark.usefixtures(...)``
    there). JAX's CPU LAPACK kernels and SciPy share OpenBLAS, whose worker threads
    spin-wait: on two cores shared with other processes an 88-state solve took 2.8 s instead
    of 30 ms with its default two threads, and small solves ran up to 100x slower."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: only the speed depends on it
        yield
        return
    with threadpool_limits(1, user_api="blas"):
        yield


@pytest.fixture
def sigint_raises():
    """SIGINT raising KeyboardInterrupt while the test runs, whatever pytest inherited: a
    background job of a non-interactive shell (`cmd &` in a script) starts it with
    SIGINT ignored, and Python then installs no KeyboardInterrupt handler of its own."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:  # None: a handler not set from Python, which cannot be put back; the default
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
