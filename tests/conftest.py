"""Settings of the whole test session, made before any test imports JAX.

The sbx learner compiles its acting network and its update with XLA once per process and
shape (seconds each); the tests' tiny trainings all have the tiny recipe's shapes, so they
share the compiled programs through JAX's persistent compilation cache, one folder per
test session (sweeps' worker processes inherit it).
"""

import os
import tempfile

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="icarus-xla-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
