"""The command-line tools refuse bad input before anything runs: exit 2, one line, no traceback."""

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from baselines import evaluate, train

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "aiauv_gym/AIAUVReach-v1"


def _refused(main, argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err
    return err


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--timesteps", "-5"], "--timesteps"),
        (["--timesteps", "0"], "--timesteps"),
        (["--n-envs", "0"], "--n-envs"),
        (["--episode-steps", "0"], "--episode-steps"),
        (["--eval-episodes", "0"], "--eval-episodes"),
        (["--seed", "-1"], "--seed"),
        (["--torch-threads", "0"], "--torch-threads"),
        (["--correction-penalty", "nan"], "--correction-penalty"),
        (["--correction-penalty", "-1"], "--correction-penalty"),
        (["--hyperparams", "MISSING.yml"], "MISSING.yml"),
        (["--env-id", "Nope-v0"], "--env-id"),
        (["--algo", "dqn"], "--algo"),
        (["--env-kwargs", '{"bogus": 1}'], "bogus"),
        (["--env-kwargs", '{"action_mode": "bogus"}'], "action_mode"),
        (["--env-kwargs", "[1, 2]"], "--env-kwargs"),
        (["--env-kwargs", "{not json"], "--env-kwargs"),
    ],
)
def test_train_refuses_bad_options_before_it_runs(tmp_path, capsys, argv, names):
    out = tmp_path / "run"
    err = _refused(train.main, [*argv, "--out", str(out)], capsys)
    assert names in err
    assert not out.exists()  # nothing ran


def test_train_refuses_a_hyperparameter_file_without_the_env(tmp_path, capsys):
    bad = tmp_path / "other.yml"
    bad.write_text("SomeOtherEnv-v0:\n  n_envs: 1\n")
    err = _refused(train.main, ["--hyperparams", str(bad), "--out", str(tmp_path / "r")], capsys)
    assert ENV_ID in err and "SomeOtherEnv-v0" in err
    bad.write_text("- just a list\n")
    assert "RL Zoo" in _refused(train.main, ["--hyperparams", str(bad)], capsys)


@pytest.mark.parametrize(
    "argv, names",
    [
        (["--episodes", "-1"], "--episodes"),
        (["--episodes", "0"], "--episodes"),
        (["--steps", "0"], "--steps"),
        (["--seed", "-3"], "--seed"),
        (["--run", "MISSING"], "MISSING"),
        (["--action-mode", "bogus"], "--action-mode"),
        (["--env-id", "Nope-v0"], "--env-id"),
        (["--skip", "nobody"], "--skip"),
    ],
)
def test_evaluate_refuses_bad_options_before_it_runs(tmp_path, capsys, argv, names):
    out = tmp_path / "eval"
    assert names in _refused(evaluate.main, [*argv, "--out", str(out)], capsys)
    assert not out.exists()


def test_evaluate_run_must_be_a_training_output_folder(tmp_path, capsys):
    (tmp_path / "summary.json").write_text("{}")
    assert "model.zip" in _refused(evaluate.main, ["--run", str(tmp_path)], capsys)


@pytest.mark.parametrize("parser", [train.build_parser(), evaluate.build_parser()])
def test_every_option_has_help_and_help_shows_the_defaults(parser):
    for action in parser._actions:
        assert action.help, action.option_strings
    text = parser.format_help()
    for action in parser._actions:
        shown = action.default not in (None, argparse.SUPPRESS) and not isinstance(
            action.default, bool
        )
        if shown and action.option_strings:
            assert f"default: {action.default}" in " ".join(text.split()), action.dest


BENCHMARK_BAD_ARGS = {
    "bench_controller.py": ["--steps", "0"],
    "bench_env.py": ["--blocks", "0"],
    "bench_env_ab.py": ["--current", "-1"],
    "bench_qp.py": ["--n", "-5"],
    "falsify_filter.py": ["--modes", "bogus"],
    "filter_permissiveness.py": ["--mode", "bogus"],
    "filter_robustness.py": ["--seeds", "0"],
    "kick_margins.py": ["--horizon", "0"],
    "profile_filter.py": ["--steps", "-1"],
    "bench_render.py": ["--frames", "0"],
    "bench_certificate_ab.py": ["--rounds", "0"],
    "bench_vector.py": ["--sizes", "0"],
    "bench_vector_filter.py": ["--ppo-envs", "0"],
    "cold_start.py": ["--env-id", "bogus"],
    "ocean_reference.py": ["--workers", "0"],
    "bench_robust.py": ["--steps", "0"],
    "bench_qp_compiled.py": ["--steps", "0"],
    "robust_noise_margins.py": ["--starts", "0"],
    "robust_ab.py": ["--seeds", "0"],
    "bench_detour_shaping.py": ["--steps", "0"],
}


def test_every_benchmark_cli_with_options_is_checked():
    with_options = {
        p.name for p in (ROOT / "benchmarks").glob("*.py") if "add_argument" in p.read_text()
    }
    assert with_options == set(BENCHMARK_BAD_ARGS)


@pytest.mark.parametrize("script, argv", sorted(BENCHMARK_BAD_ARGS.items()))
def test_benchmark_clis_refuse_bad_options(script, argv):
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *argv],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "error:" in proc.stderr and "Traceback" not in proc.stderr
    assert argv[0] in proc.stderr


def test_aiauv_train_without_the_train_extra_names_it(monkeypatch, capsys):
    from baselines import _entry

    monkeypatch.setitem(sys.modules, "baselines.train", None)  # import fails as if missing
    monkeypatch.setattr(_entry, "TRAIN_DEPENDENCIES", ("baselines.train",))
    with pytest.raises(SystemExit) as exc:
        _entry.train()
    assert "aiauv_gym[train]" in str(exc.value.code)
