"""``ppo.yml`` as a module for ``rl_zoo3.train --conf-file baselines.hyperparams.ppo``."""

from baselines.hyperparams import load

hyperparams = load("ppo")
