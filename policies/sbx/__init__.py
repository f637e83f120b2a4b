"""The sbx learner: SBX's JAX PPO with ICARUS's rollout loop and update (docs/training.md).

SBX imports TensorFlow Probability's JAX substrate, which imports scipy; crazyflow (a
backend plugin) needs scipy's array API switched on before scipy's first import, so it is
switched on here, before SBX, as crazyflow itself does.
"""

import os

os.environ.setdefault("SCIPY_ARRAY_API", "1")
