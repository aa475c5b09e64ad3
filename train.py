"""Train PPO, PPO-Lagrangian or SAC on an AIAUV env: a thin entry to ``aiauv-train``.

The code lives in :mod:`baselines.train` (installed with the package, console script
``aiauv-train``); ``python train.py ...`` in a clone is the same command.
"""

from baselines.train import cli

if __name__ == "__main__":
    cli()
