"""``sac.yml`` as a module for ``rl_zoo3.train --conf-file baselines.hyperparams.sac``."""

from baselines.hyperparams import load

hyperparams = load("sac")
