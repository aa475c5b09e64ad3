"""Argument types for the command-line tools (``argparse`` ``type=`` callables).

Each one turns a command-line string into a value or raises
:class:`argparse.ArgumentTypeError`, which ``argparse`` prints as a one-line
``error:`` with the usage and exit status 2: nothing runs, no traceback. Used by
``aiauv-train``, ``aiauv-evaluate``, ``aiauv-scenario`` and the ``benchmarks/`` scripts.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any


def positive_int(text: str) -> int:
    """An integer >= 1 (a count: steps, episodes, envs, seeds, threads)."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (a seed, an offset)."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite float >= 0 (a weight, a bound, a speed)."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite float > 0 (a duration, a scale)."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def env_id(text: str) -> str:
    """A registered AIAUV env id (``aiauv_gym/AIAUVReach-v1``, ...)."""
    from aiauv_gym.registration import ENV_IDS, register_envs

    register_envs()
    if text not in ENV_IDS:
        raise argparse.ArgumentTypeError(f"unknown env id {text!r}; known: {sorted(ENV_IDS)}")
    return text


def finite_float(text: str) -> float:
    """A finite float (no NaN, no infinity)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def existing_file(text: str) -> Path:
    """The path of an existing file."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no such file: {text!r}")
    return path


def existing_dir(text: str) -> Path:
    """The path of an existing folder."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"no such folder: {text!r}")
    return path


def json_object(text: str) -> dict[str, Any]:
    """A JSON object (``'{"action_mode": "inputs"}'``) as a dict."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object {{...}}, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """``--help`` with each option's default, unless the help already says it.

    Like :class:`argparse.ArgumentDefaultsHelpFormatter`, but silent on ``None``
    defaults (options whose default comes from elsewhere say so in their help), on
    flags and on help texts that mention their default themselves.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (
            "default" in text
            or action.default is None
            or action.default is argparse.SUPPRESS
            or isinstance(action.default, bool)
            or not action.option_strings
        ):
            return text
        return text + " (default: %(default)s)"
