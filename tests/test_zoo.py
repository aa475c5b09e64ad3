"""RL Zoo reads the shipped hyperparameter files as they are, and trains under the filter."""

import importlib
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

from aiauv_gym.registration import ENV_IDS
from aiauv_gym.wrappers import SafetyFilter
from baselines.hyperparams import FOLDER, load

ROOT = Path(__file__).resolve().parents[1]
# the keys whose string values rl_zoo3 2.x evaluates (exp_manager._preprocess_hyperparams,
# _preprocess_normalization, _preprocess_schedules); any other string goes to SB3 verbatim
ZOO_EVALUATED = {"policy_kwargs", "normalize", "monitor_kwargs", "replay_buffer_kwargs"}
SCHEDULES = {"learning_rate", "clip_range"}
ZOO_ALGOS = ("ppo", "sac")  # rl_zoo3 has no PPO-Lagrangian
ENV_IDS_0 = "aiauv_gym/AIAUVReach-v1"


@pytest.mark.parametrize("algo", ZOO_ALGOS)
def test_zoo_entries_have_no_string_that_rl_zoo_would_pass_on_unevaluated(algo):
    table = load(algo)
    assert set(ENV_IDS) <= set(table)
    for env_id in ENV_IDS:
        entry = table[env_id]
        assert isinstance(entry["env_kwargs"], dict)  # rl_zoo3 does not eval env_kwargs
        for key, value in entry.items():
            if isinstance(value, str) and key not in ZOO_EVALUATED | {"policy"}:
                assert key in SCHEDULES and value.startswith("lin_"), (key, value)
        # env_wrapper in rl_zoo3's format: a list of {"module.Class": kwargs}
        (wrapper,) = entry["env_wrapper"]
        ((name, kwargs),) = wrapper.items()
        module, cls = name.rsplit(".", 1)
        assert getattr(importlib.import_module(module), cls) is SafetyFilter
        env = SafetyFilter(gym.make(env_id, **entry["env_kwargs"]), **kwargs)
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env.close()


@pytest.mark.parametrize("algo", ZOO_ALGOS)
def test_module_form_of_the_conf_file_is_the_yml(algo):
    module = importlib.import_module(f"baselines.hyperparams.{algo}")
    assert module.hyperparams == yaml.safe_load((FOLDER / f"{algo}.yml").read_text())
    assert (ROOT / "hyperparams" / f"{algo}.yml").resolve() == (FOLDER / f"{algo}.yml")


ZOO_RUNS = {
    # a few hundred steps: one env, tiny batches (the yml's other keys as shipped)
    "ppo": ["n_envs:1", "n_steps:128", "batch_size:64", "n_epochs:1"],
    "sac": ["n_envs:1", "learning_starts:64", "buffer_size:1000", "batch_size:32"],
}


@pytest.mark.parametrize(
    "algo, conf",
    [("ppo", "hyperparams/ppo.yml"), ("sac", "baselines.hyperparams.sac")],
)
def test_rl_zoo_trains_from_the_shipped_file_under_the_filter(tmp_path, algo, conf):
    pytest.importorskip("rl_zoo3")
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", ENV_IDS_0]
    cmd += ["--gym-packages", "aiauv_gym", "--conf-file", conf, "-n", "256"]
    cmd += ["--eval-freq", "-1", "--seed", "0", "--log-folder", str(tmp_path)]
    cmd += ["--hyperparams", *ZOO_RUNS[algo]]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    (run,) = (tmp_path / algo).iterdir()
    assert (run / f"{ENV_IDS_0.replace('/', '-')}.zip").is_file()
    config = (run / ENV_IDS_0.replace("/", "-") / "config.yml").read_text()
    assert "aiauv_gym.wrappers.SafetyFilter" in config and "task_rates" in config
    monitor = (run / "0.monitor.csv").read_text().splitlines()
    assert monitor[0].startswith("#")  # the Monitor of rl_zoo3 ran
