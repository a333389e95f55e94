import os
import tempfile

import jax

# The suite keeps its compiled programs in a folder of its own, so that it neither reads
# nor fills the user's cache, and still runs the cached paths the command line takes.
os.environ.setdefault("HARWING_CACHE_DIR", tempfile.mkdtemp(prefix="harwing-test-cache-"))

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
