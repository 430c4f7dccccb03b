"""One override rule for every command, the reward checked when a train config loads, env differences asked of
the env registry, and ``--help`` listing every config field.

Nothing here plays an episode: the stage each command would call is replaced by one that records its input.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_config
from pipeline.training.loop import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
ICEMAZE_MODEL = ROOT / "models" / "icemaze"


class Stop(Exception):
    """Raised by a stand-in stage with what the command handed it."""


def _record(*args, **kwargs):
    raise Stop(args, kwargs)


def _handed(argv: list[str]) -> tuple[tuple, dict]:
    with pytest.raises(Stop) as stop:
        main(argv)
    return stop.value.args


def _one_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"navpipe {argv[0]}: error: "), lines
    return lines[0]


# ------------------------------------------------------------------------------------------- one override rule
def test_train_takes_env_fields_bare_or_under_env_config(monkeypatch, tmp_path):
    from pipeline.training.loop import Run

    monkeypatch.setattr(Run, "create", _record)
    for item in ("resolution=32", "env_config.resolution=32"):
        (_, cfg), _ = _handed(["train", "--run", str(tmp_path / "r"), item, "iterations=3"])
        assert cfg.env_config == {"resolution": 32} and cfg.iterations == 3


def test_collect_takes_env_fields_bare_or_under_env_config(monkeypatch):
    import pipeline.actors as actors

    monkeypatch.setattr(actors, "collect", _record)
    got = [
        _handed(["collect", "--env", "synthetic", item, "seed=4"])[0][0]
        for item in ("resolution=8", "env_config.resolution=8")
    ]
    assert got[0] == got[1] and got[0].env_config == {"resolution": 8} and got[0].seed == 4


def test_eval_takes_its_own_fields_and_env_fields_either_way(monkeypatch, tmp_path):
    import pipeline.training.evaluate as evaluate

    monkeypatch.setattr(evaluate, "evaluate_policy", _record)
    base = ["eval", "--checkpoint", str(ICEMAZE_MODEL), "--out", str(tmp_path / "e")]
    for item in ("max_steps=5", "env_config.max_steps=5"):
        _, kwargs = _handed([*base, item, "episodes=3"])
        assert kwargs["env_config"]["max_steps"] == 5 and kwargs["episodes"] == 3
        assert "episodes" not in kwargs["env_config"] and "env_config" not in kwargs["env_config"]


def test_an_unknown_key_names_the_command_and_the_env_config(capsys, tmp_path):
    err = _one_error(capsys, ["collect", "--env", "synthetic", "--out", str(tmp_path / "d"), "bogus=1"])
    assert "bogus" in err and "CollectConfig" in err and "SyntheticConfig" in err
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(
    "argv",
    [["validate", "somewhere"], ["export", "somewhere", "--to", "lerobot", "out"], ["report", "runs/x"], ["demo"]],
)
def test_commands_without_a_config_refuse_overrides_in_one_line(capsys, argv):
    err = _one_error(capsys, [*argv, "seed=1"])
    assert "takes no key=value overrides" in err and "seed=1" in err


# ----------------------------------------------------------------------------------- reward checked at load
@pytest.mark.parametrize("env,reward", [("imagenav", "progress"), ("icemaze", "dense"), ("imagenav", "bogus")])
def test_an_unknown_reward_for_the_env_fails_when_the_config_loads(env, reward):
    with pytest.raises(ConfigError, match=f"reward='{reward}' is not a reward of env {env}"):
        load_config(TrainConfig, overrides=[f"env={env}", f"reward={reward}"])


def test_a_bad_reward_writes_no_run(capsys, tmp_path):
    err = _one_error(capsys, ["train", "--run", str(tmp_path / "r"), "env=icemaze", "reward=dense"])
    assert "reward" in err and "progress" in err
    assert not (tmp_path / "r").exists()


def test_the_default_reward_is_the_one_the_env_plays():
    assert load_config(TrainConfig).reward == "dense"
    assert load_config(TrainConfig, overrides=["env=icemaze", "env_config.reward=progress"]).reward == "progress"
    assert load_config(TrainConfig, overrides=["env=icemaze"]).reward == "min_distance"  # IceMazeConfig's default


# ------------------------------------------------------------------------------------------ the env registry
def test_env_differences_are_fields_of_the_registry_entry():
    from pipeline.actors.envs import env_entry

    imagenav, icemaze = env_entry("imagenav"), env_entry("icemaze")
    assert (imagenav.train_split, imagenav.eval_split) == ("train", "test")
    assert (icemaze.train_split, icemaze.eval_split) == (None, None)
    assert imagenav.rewards() == ("dense", "sparse")
    assert icemaze.rewards() == ("min_distance", "progress", "sparse")
    assert (imagenav.agent, icemaze.agent) == ("ImageNavAgent", "IceMazeAgent")


def test_no_module_of_ours_picks_an_env_by_comparing_its_name():
    files = [
        *sorted((ROOT / "pipeline" / "cli").glob("*.py")),
        ROOT / "pipeline" / "actors" / "envs.py",
        *(ROOT / "pipeline" / "training" / name for name in ("loop.py", "evaluate.py")),
        *(ROOT / "pipeline" / "algos" / name for name in ("trainer.py", "rewards.py")),
    ]
    pattern = re.compile(r"""[!=]=\s*["'](imagenav|icemaze|synthetic)["']""")
    found = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in files for m in pattern.finditer(p.read_text())]
    assert not found, found


# ------------------------------------------------------------------------------------------------------ --help
def _dotted_fields(cls: type, prefix: str = "") -> list[str]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out += _dotted_fields(hints[f.name], f"{prefix}{f.name}.")
        else:
            out.append(prefix + f.name)
    return out


def _help(capsys, command: str) -> str:
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


def test_train_help_lists_every_field_with_default_and_meaning(capsys):
    from pipeline.envs.icemaze.env import IceMazeConfig
    from pipeline.envs.imagenav.config import ImageNavConfig

    text = _help(capsys, "train")
    for name in _dotted_fields(TrainConfig):
        assert re.search(rf"^  {re.escape(name)}: ", text, re.M), name
    for name in _dotted_fields(ImageNavConfig) + _dotted_fields(IceMazeConfig):
        assert re.search(rf"^  env_config\.{re.escape(name)}: ", text, re.M), name
    assert re.search(r"^  ppo\.gae_lambda: float = 0\.95\n +Table 3's tau", text, re.M)
    assert re.search(r"^  iterations: int = 10$", text, re.M)
    assert re.search(r"^  actors: int = 2\n +actor processes", text, re.M)
    assert "Overrides: trailing key=value arguments" in text


def test_collect_and_relpose_help_list_their_fields(capsys):
    from pipeline.actors import CollectConfig
    from pipeline.training.relpose import RelPoseConfig

    for command, cls in (("collect", CollectConfig), ("relpose", RelPoseConfig)):
        text = _help(capsys, command)
        for name in _dotted_fields(cls):
            assert re.search(rf"^  {re.escape(name)}: ", text, re.M), (command, name)
    assert "env_config.resolution: int = 64" in _help(capsys, "collect")


def test_commands_without_a_config_say_so_in_their_help(capsys):
    for command in ("validate", "export", "report", "demo"):
        assert "Overrides: none" in _help(capsys, command)


# ----------------------------------------------------------------------------- unknown flags and keys
@pytest.mark.parametrize(
    "argv,says",
    [
        (["eval", "--checkpoint", "models/icemaze", "--epsiodes", "3"], "navpipe eval: error: unknown argument "
         "'--epsiodes' (did you mean --episodes?)"),
        (["collect", "--env", "synthetic", "--polcy", "random"], "navpipe collect: error: unknown argument '--polcy' "
         "(did you mean --policy?)"),
        (["relpose", "--reusme", "x"], "navpipe relpose: error: unknown argument '--reusme' (did you mean --resume?)"),
    ],
)  # fmt: skip
def test_an_unknown_flag_is_named_with_its_subcommand_and_nearest_flag(capsys, argv, says):
    err = _one_error(capsys, argv)
    assert err.startswith(says), err


def test_a_misspelled_key_gets_the_nearest_field(capsys, tmp_path):
    err = _one_error(capsys, ["collect", "--env", "synthetic", "--out", str(tmp_path / "d"), "episodse=3"])
    assert "(did you mean episodes?)" in err
    err = _one_error(capsys, ["eval", "--checkpoint", str(ICEMAZE_MODEL), "max_step=3"])
    assert "(did you mean max_steps?)" in err


@pytest.mark.parametrize("command", ["collect", "probe"])
def test_quiet_is_the_one_quiet_flag(command):
    from pipeline.cli import build_parser

    parser = build_parser()
    base = ["--env", "synthetic"] if command == "collect" else []
    assert parser.parse_args([command, *base, "--quiet"]).quiet
    assert parser.parse_args([command, *base, "--no-progress"]).quiet  # the older spelling, the same flag


# ------------------------------------------------------------------- misleading messages, one line each
@pytest.mark.parametrize(
    "tail",
    [
        ["--episodes", "3", "max_steps=5", "seed=4"],
        ["max_steps=5", "seed=4", "--episodes", "3"],
        ["max_steps=5", "--episodes", "3", "seed=4"],  # overrides on both sides of a flag
        ["max_steps=5", "--episodes", "3", "--actors", "1", "seed=4"],
    ],
)
def test_overrides_are_taken_before_between_and_after_flags(monkeypatch, tmp_path, tail):
    import pipeline.training.evaluate as evaluate

    monkeypatch.setattr(evaluate, "evaluate_policy", _record)
    _, kwargs = _handed(["eval", "--checkpoint", str(ICEMAZE_MODEL), "--out", str(tmp_path / "e"), *tail])
    assert kwargs["env_config"]["max_steps"] == 5 and kwargs["episodes"] == 3 and kwargs["seed"] == 4


def test_a_stage_into_an_older_folder_of_another_stage_names_that_stage(capsys, tmp_path):
    run = tmp_path / "run"  # an older navpipe's relpose run: its lock, config and logs
    run.mkdir()
    (run / "relpose.lock").write_text("")
    (run / "config.yaml").write_text("fusion: correlation\n")
    (run / "logs.jsonl").write_text('{"step": 0}\n')
    for argv in (["relpose-agent", "--run", str(run)], ["relpose-agent", "--resume", str(run)]):
        err = _one_error(capsys, argv)
        assert "holds a navpipe relpose run" in err and f"navpipe relpose --resume {run}" in err, err
        assert "relpose-agent run" not in err and "unknown config key" not in err, err
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml", "logs.jsonl", "relpose.lock"]


def test_a_missing_checkpoint_is_said_not_to_exist_with_the_nearest_path(capsys):
    err = _one_error(capsys, ["eval", "--checkpoint", str(ROOT / "models" / "imagenv")])
    assert f"{ROOT / 'models' / 'imagenv'} does not exist (did you mean {ROOT / 'models' / 'imagenav'}?)" in err
    assert "not a navpipe checkpoint" not in err


def test_a_misspelled_command_gets_the_nearest_one_in_one_line(capsys):
    assert main(["trian", "--run", "x"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "navpipe: error: unknown command 'trian' (did you mean train?); navpipe --help lists the commands"
    ]


@pytest.mark.parametrize(
    "argv,says",
    [
        (["train", "ppo.learnig_rate=3e-4"], "(did you mean ppo.learning_rate?)"),
        (["train", "env_config.layout.max_roms=3"], "(did you mean env_config.layout.max_rooms?)"),
        (["probe", "epochz=2"], "(did you mean probe.epochs?)"),
        (["probe", "probe.epochz=2"], "(did you mean probe.epochs?)"),
    ],
)
def test_a_misspelled_nested_key_gets_the_nearest_field(capsys, tmp_path, argv, says):
    err = _one_error(capsys, [*argv, "--run" if argv[0] == "train" else "--out", str(tmp_path / "r")])
    assert says in err and argv[1].split("=")[0] in err, err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    "argv,says",
    [
        (["eval", "--checkpoint", str(ICEMAZE_MODEL), "--e", "3"], "'--e' is the start of several flags (--env or "
         "--episodes)"),
        (["relpose", "--r=runs/x"], "'--r' is the start of several flags (--run or --resume)"),
    ],
)  # fmt: skip
def test_a_prefix_of_two_flags_is_one_line_naming_both(capsys, argv, says):
    assert says in _one_error(capsys, argv)
