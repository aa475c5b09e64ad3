"""Scenario configuration: every bad input is refused before the run, naming the key (issue 9).

Also the packaged configs (``thesis``, ``thesis-literal``), ``extends``, the CLI's
argument checks and the ensemble's perturbations.
"""

from __future__ import annotations

import copy
import json
from importlib import resources

import numpy as np
import pytest

from aiauv_gym.errors import ConfigurationError
from aiauv_gym.scenario import ScenarioConfig
from aiauv_gym.scenario.cli import main as scenario_main
from aiauv_gym.scenario.config import MAX_STEPS, PACKAGED
from aiauv_gym.scenario.ensemble import perturbed_configs


@pytest.fixture(scope="module")
def packaged() -> dict:
    text = resources.files("aiauv_gym.configs").joinpath(PACKAGED["thesis"]).read_text()
    return json.loads(text)


def write(tmp_path, data, name="cfg.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def edited(packaged: dict, **changes) -> dict:
    data = copy.deepcopy(packaged)
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("changes", "key", "fragment"),
    [
        ({"duration": 0.01}, "duration", "shorter than one control period"),
        ({"duration": float("inf")}, "duration", "finite"),
        ({"duration": True}, "duration", "must be a number"),
        ({"duration": "400"}, "duration", "must be a number"),
        ({"duration": -1.0}, "duration", "> 0"),
        ({"control_period": 1e-9}, "control_period", "more than"),
        ({"control_period": 0.0}, "control_period", "> 0"),
        ({"preserv": "clf"}, "preserv", "did you mean 'preserve'"),
        ({"base_setpoint": "final"}, "base_setpoint", "initial"),
        ({"base_setpoint": [1.0, 2.0]}, "base_setpoint", "3 entries"),
        ({"preserve": "everything"}, "preserve", "must be one of"),
        ({"conditioning": "magic"}, "conditioning", "must be one of"),
        ({"conditioning_kappa": 2.0}, "conditioning_kappa", "(0, 1)"),
        ({"clf_normalization": "cube"}, "clf_normalization", "must be one of"),
        ({"integrator": "euler"}, "integrator", "must be one of"),
        ({"epsilon": [1.2, 0.2, 1.2]}, "epsilon", "4 entries"),
        ({"weights": [60, 60, 10, -1]}, "weights[3]", "> 0"),
        ({"ecbf_gains": [3.0, "4"]}, "ecbf_gains[1]", "must be a number"),
        ({"max_substep": 0.1}, "max_substep", "must not exceed"),
        ({"rate_penalty": -0.1}, "rate_penalty", ">= 0"),
        ({"reference": {"damping": 1.0}}, "reference.natural_frequency", "misses"),
        ({"reference": {"damping": 1.0, "natural_frequency": 0.1, "gain": 2}}, "gain", "unknown"),
        ({"obstacles": [{"radius": 0.3}]}, "obstacles[0].center", "misses"),
        ({"obstacles": [{"center": [0, 0], "radius": 0.3}]}, "obstacles[0].center", "3 entries"),
        ({"obstacles": [{"center": [0, 0, 0], "radius": 0}]}, "obstacles[0].radius", "> 0"),
        ({"initial_state": {"p": [0, 0, 0], "q": [0, 0, 0, 0], "theta": [0] * 8}}, "q", "nonzero"),
        ({"initial_state": {"p": [0, 0, 0], "theta": [0] * 8}}, "initial_state.q", "misses"),
    ],
)
def test_bad_keys_name_the_key(tmp_path, packaged, changes, key, fragment):
    path = write(tmp_path, edited(packaged, **changes))
    with pytest.raises(ConfigurationError) as info:
        ScenarioConfig.load(path)
    msg = str(info.value)
    assert key in msg and fragment in msg, msg
    assert str(path) in msg  # the message names the file too


def test_segment_errors_name_the_segment(tmp_path, packaged):
    data = copy.deepcopy(packaged)
    del data["segments"][2]["reachable"]
    with pytest.raises(ConfigurationError, match=r"segments\[2\]\.reachable"):
        ScenarioConfig.load(write(tmp_path, data))
    data = copy.deepcopy(packaged)
    data["segments"][3]["start"] = 10.0
    with pytest.raises(ConfigurationError, match="begin at 0 and increase"):
        ScenarioConfig.load(write(tmp_path, data))
    data = copy.deepcopy(packaged)
    data["segments"][5]["attitude_from_segment"] = 7
    with pytest.raises(ConfigurationError, match=r"segments\[5\]\.attitude_from_segment"):
        ScenarioConfig.load(write(tmp_path, data))
    data = copy.deepcopy(packaged)
    data["segments"][0]["witness_theta"] = [0.0] * 7
    with pytest.raises(ConfigurationError, match=r"segments\[0\]\.witness_theta"):
        ScenarioConfig.load(write(tmp_path, data))


def test_missing_and_malformed_files(tmp_path, packaged):
    data = copy.deepcopy(packaged)
    del data["duration"]
    with pytest.raises(ConfigurationError, match="missing keys.*duration"):
        ScenarioConfig.load(write(tmp_path, data))
    with pytest.raises(ConfigurationError, match="top level must be a JSON object"):
        ScenarioConfig.load(write(tmp_path, [1, 2, 3]))
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(ConfigurationError, match="not valid JSON"):
        ScenarioConfig.load(bad)
    with pytest.raises(ConfigurationError, match="no such file"):
        ScenarioConfig.load(tmp_path / "absent.json")


def test_step_limit_needs_allow_long(tmp_path, packaged):
    period = 400.0 / (MAX_STEPS + 10)
    data = edited(packaged, control_period=period, max_substep=period)
    with pytest.raises(ConfigurationError, match="allow_long"):
        ScenarioConfig.load(write(tmp_path, data))
    cfg = ScenarioConfig.load(write(tmp_path, data), allow_long=True)
    assert cfg.n_steps > MAX_STEPS


def test_overrides_are_checked_like_the_file():
    with pytest.raises(ConfigurationError, match="'du_max'"):
        ScenarioConfig.load(du_max="0.1")
    with pytest.raises(ConfigurationError, match="'duration'"):
        ScenarioConfig.load(duration=float("nan"))


def test_packaged_configs_and_extends(tmp_path):
    thesis = ScenarioConfig.load("thesis")
    default = ScenarioConfig.load()
    assert thesis.du_max == default.du_max and thesis.segments == default.segments
    literal = ScenarioConfig.load("thesis-literal")
    # The literal config differs from the packaged one in the documented switches only.
    assert literal.segments == thesis.segments and literal.initial_state == thesis.initial_state
    assert (literal.clf_normalization, literal.preserve, literal.conditioning) == (
        "none",
        "clf",
        "none",
    )
    assert literal.rate_penalty == 0.0 and literal.barrier_tightening == 0.0
    assert literal.du_max == 0.1 and literal.reference["natural_frequency"] == 0.12
    child = write(tmp_path, {"extends": "thesis", "du_max": 0.2, "_note": "a comment"})
    cfg = ScenarioConfig.load(child)
    assert cfg.du_max == 0.2 and cfg.segments == thesis.segments
    with pytest.raises(ConfigurationError, match="unknown key 'dumax'"):
        ScenarioConfig.load(write(tmp_path, {"extends": "thesis", "dumax": 0.2}))


@pytest.mark.parametrize(
    "argv",
    [
        ["--duration", "0.01"],
        ["--duration", "inf"],
        ["--duration", "nan"],
        ["--ensemble", "-1"],
    ],
)
def test_cli_rejects_bad_arguments_before_running(tmp_path, argv, capsys):
    out = tmp_path / "run"
    code = None
    try:
        code = scenario_main([*argv, "--out", str(out), "--no-progress"])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert "error" in err and ("duration" in err or "ensemble" in err), err
    assert not (out / "metrics.json").exists()


def test_cli_out_naming_a_file(tmp_path, capsys):
    target = tmp_path / "a_file"
    target.write_text("x")
    with pytest.raises(SystemExit) as info:
        scenario_main(["--duration", "1", "--out", str(target), "--no-progress"])
    assert info.value.code == 2
    assert "existing file" in capsys.readouterr().err


def test_cli_bad_config_file(tmp_path, capsys, packaged):
    path = write(tmp_path, edited(packaged, preserv="clf"))
    code = scenario_main(["--config", str(path), "--out", str(tmp_path / "r"), "--no-progress"])
    assert code == 2
    assert "preserv" in capsys.readouterr().err


def test_perturbed_starts_stay_within_their_box():
    cfg = ScenarioConfig.load()
    cfgs = perturbed_configs(cfg, 8, seed=3)
    assert len(cfgs) == 9 and cfgs[0] is cfg
    p0, th0 = np.asarray(cfg.initial_state["p"]), np.asarray(cfg.initial_state["theta"])
    starts = set()
    for c in cfgs[1:]:
        dp = np.asarray(c.initial_state["p"]) - p0
        dth = np.asarray(c.initial_state["theta"]) - th0
        assert np.all(np.abs(dp) <= 1e-3) and np.all(np.abs(dth) <= 1e-3)
        assert np.abs(dp).max() > 0 and np.abs(dth).max() > 0
        starts.add(tuple(dp))
    assert len(starts) == 8  # all different
    assert cfg.initial_state["p"] == list(p0)  # the original is untouched
    again = perturbed_configs(cfg, 8, seed=3)
    assert all(a.initial_state == b.initial_state for a, b in zip(cfgs, again, strict=True))
    with pytest.raises(ConfigurationError):
        perturbed_configs(cfg, -1)


def test_readme_tables_are_written_from_the_run(tmp_path):
    """scripts/readme_tables.py fills the marked README blocks from metrics.json."""
    from helpers import load_script

    mod = load_script("readme_tables")
    run = tmp_path / "run"
    assert scenario_main(["--duration", "2", "--out", str(run), "--no-progress"]) == 0
    readme = tmp_path / "README.md"
    readme.write_text(
        "intro\n<!-- scenario-table:start -->\nold\n<!-- scenario-table:end -->\n"
        "<!-- scenario-ensemble:start -->\n<!-- scenario-ensemble:end -->\nrest\n"
    )
    figures = tmp_path / "figures"
    args = ["--readme", str(readme), "--figures", str(figures)]
    assert mod.main([str(run), *args]) == 0
    text = readme.read_text()
    metrics = json.loads((run / "metrics.json").read_text())
    assert "old" not in text and text.startswith("intro\n") and text.endswith("rest\n")
    median = metrics["hierarchical"]["solve_time_ms"]["median"]
    assert f"{median:.2f} /" in text  # the number comes from the run
    assert (figures / "overview_n_task.png").exists()
    assert (figures / "metrics_scenario.json").read_text() == (run / "metrics.json").read_text()
    assert mod.main([str(run), *args, "--check"]) == 0
    readme.write_text(text.replace(f"{median:.2f} /", "9.99 /"))
    assert mod.main([str(run), *args, "--check"]) == 1
