"""``python -m aiauv_gym.scenario``."""

from aiauv_gym.scenario.cli import main

raise SystemExit(main())
