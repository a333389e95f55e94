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
# The cache folder is set up as the command line sets it up (the commands the tests start as
# processes write and read it, and the exported programs of services/aot.py, StableHLO
# rather than executables, are shared through it), but the workers themselves keep JAX's
# executable cache off. Three times in six runs of the suite a worker aborted natively
# inside JAX's executable.serialize() while writing an entry (tests/test_regression_pins.py
# twice, tests/test_design_search.py once; the last with only programs of 1 s or more
# written). The fault is the cache writer's (XLA's CPU executables do not serialise
# reliably, services/aot.py); it is not found or fixed here.
enable_compilation_cache()
jax.config.update("jax_enable_compilation_cache", False)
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
