"""The stable-baselines3 side of pilots: the ``VecEnv`` adapter of the batched env
(``vecenv``), the PPO policies and builder (``ppo``) and SB3 models as pilots (``pilot``).

Everything here imports SB3 and torch; flying a shipped pilot imports none of it
(``policies.pilots``, ``policies.loader``), which tests/test_imports.py checks.
"""
