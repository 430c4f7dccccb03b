"""One owner per run folder, whatever the stage: two stages started into one new folder at once, one runs and the
other is refused naming it, having written nothing; another stage's start or ``--resume`` into a folder is refused
naming its owner; an older navpipe's folder (only ``<stage>.lock``) resumes under its own stage. A refusal leaves
nothing behind: no run folder holding only its lock, no temporary file of the steps cache."""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path

import pytest
import torch

from pipeline.actors.collect import CollectConfig, collect
from pipeline.actors.envs import env_entry
from pipeline.checkpoints.files import save_checkpoint
from pipeline.checkpoints.run_folder import run_lock
from pipeline.cli import main
from pipeline.config import load_config
from pipeline.errors import NavpipeError
from pipeline.models.relpose import RelPoseNet
from pipeline.training.evaluate import evaluate_policy
from pipeline.training.loop import Run, TrainConfig
from pipeline.training.relpose import RelPoseConfig, train_relpose
from pipeline.training.relpose_agent import AgentConfig, train_agent

TINY = {"resolution": 16, "difficulty": "easy", "max_steps": 12, "layout": {"min_rooms": 1, "max_rooms": 1}}
NET = {"image_size": 16, "dim": 16, "width": 8, "hidden": 8, "distance_bins": 8}
ICE = ["env=icemaze", "reward=progress", "iterations=1", "episodes_per_iteration=1", "ppo.num_minibatches=1",
       "actors=1", "envs_per_actor=1", "model.hidden_size=8", "eval_episodes=0", "env_config.max_steps=4",
       "threads=1"]  # fmt: skip


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict[str, str]:
    """Oracle episodes at 16 px in training and test scenes, and a frozen relative-pose network that reads them."""
    root = tmp_path_factory.mktemp("owner_data")
    for name, split, seed, episodes in [("train", "train", 0, 4), ("test", "test", 1, 4)]:
        cfg = CollectConfig(env="imagenav", policy="oracle", episodes=episodes, actors=1, in_process=True, seed=seed,
                            out=str(root / name), formats=("mcap",), env_config=TINY, split=split)  # fmt: skip
        collect(cfg, show_progress=False)
    torch.manual_seed(0)
    estimator = save_checkpoint(root / "estimator", 0, RelPoseNet(**NET), config={})
    return {"train": str(root / "train"), "test": str(root / "test"), "estimator": str(estimator)}


def _relpose_cfg(data: dict[str, str]) -> RelPoseConfig:
    return RelPoseConfig(datasets=(data["train"],), eval_dataset=data["test"], resolution=16, dim=8, width=8,
                         hidden=8, distance_bins=8, scenes_per_batch=2, frames_per_scene=4, eval_pairs=30,
                         eval_band=(0.0, 4.0), minutes=0, max_steps=2, eval_every=2, threads=1,
                         env_config=TINY)  # fmt: skip


def _agent_cfg(data: dict[str, str], **fields) -> AgentConfig:
    base = dict(estimator=data["estimator"], datasets=(data["train"],), validation_dataset=data["test"], epochs=1,
                batch_size=16, hidden=16, dagger_iterations=0, actors=1, threads=1, env_config=TINY,
                steps_cache=None)  # fmt: skip
    return AgentConfig(**{**base, **fields})


def _stages(data: dict[str, str]) -> dict:
    """Each stage's tiny run into a folder, as its command starts it."""
    return {
        "relpose": lambda run: train_relpose(_relpose_cfg(data), run, show_progress=False),
        "relpose-agent": lambda run: train_agent(_agent_cfg(data), run, show_progress=False),
        "train": lambda run: Run.create(run, load_config(TrainConfig, overrides=ICE)).train(show_progress=False),
        "eval": lambda run: evaluate_policy(
            "random", run, entry=env_entry("imagenav"), env_config=TINY, episodes=2, protocol="training", actors=1
        ),  # fmt: skip
    }


def _tree(root: Path) -> list[str]:
    """Every path under ``root``, TensorBoard event files by their folder (their names hold a time and a host)."""
    names = {p.relative_to(root).as_posix() for p in root.rglob("*")}
    return sorted({n.split("/events.out.tfevents.")[0] + "/events" if "events.out.tfevents" in n else n
                   for n in names})  # fmt: skip


def _at_once(stages: dict, names: tuple[str, str], run: Path) -> dict[str, BaseException | None]:
    """Start both stages into ``run`` in threads released together; what each raised (None: it ran)."""
    start, outcome = threading.Barrier(2), {}

    def go(name: str) -> None:
        start.wait()
        try:
            stages[name](run)
            outcome[name] = None
        except BaseException as exc:  # noqa: BLE001 (reported to the test, which asserts on it)
            outcome[name] = exc

    threads = [threading.Thread(target=go, args=(name,)) for name in names]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return outcome


@pytest.mark.parametrize(
    "names",
    [("relpose", "relpose-agent"), ("train", "relpose"), ("train", "relpose-agent"), ("eval", "relpose"),
     ("eval", "relpose-agent"), ("eval", "train")],
)  # fmt: skip
def test_two_stages_started_into_one_new_folder_at_once_one_runs_and_the_other_writes_nothing(data, tmp_path, names):
    stages = _stages(data)
    outcome = _at_once(stages, names, tmp_path / "run")
    ran = [name for name in names if outcome[name] is None]
    assert len(ran) == 1, outcome
    (winner,) = ran
    (loser,) = [name for name in names if name != winner]
    refusal = outcome[loser]
    assert isinstance(refusal, NavpipeError), repr(refusal)
    assert f"navpipe {winner}" in str(refusal) and "\n" not in str(refusal), str(refusal)
    if "running" in str(refusal):
        assert f"pid {os.getpid()}" in str(refusal), str(refusal)
    assert json.loads((tmp_path / "run" / "owner.json").read_text()) == {"stage": winner}
    stages[winner](tmp_path / "alone")  # the folder holds what the winner writes alone, nothing of the loser
    assert _tree(tmp_path / "run") == _tree(tmp_path / "alone")
    if (tmp_path / "alone" / "config.yaml").exists():  # a training stage's (an evaluation writes none)
        assert (tmp_path / "run" / "config.yaml").read_text() == (tmp_path / "alone" / "config.yaml").read_text()


def test_another_stage_into_an_owned_folder_is_refused_naming_the_owner_and_its_live_pid(data, tmp_path, capsys):
    run = tmp_path / "run"
    train_relpose(_relpose_cfg(data), run, show_progress=False)
    before = _tree(run)
    for argv in (["relpose-agent", "--run", str(run)], ["relpose-agent", "--resume", str(run)],
                 ["train", "--run", str(run)], ["train", "--resume", str(run)]):  # fmt: skip
        assert main([*argv, "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "holds a navpipe relpose run" in err, err
        assert f"navpipe relpose --resume {run}" in err, err
    live = pytest.raises(NavpipeError, match=f"holds a navpipe relpose run \\(pid {os.getpid()} is running it\\)")
    with run_lock(run, "relpose"), live:  # a live relpose: its pid is named
        train_agent(_agent_cfg(data), run, show_progress=False)
    assert _tree(run) == before
    assert main(["relpose", "--resume", str(run), "--quiet"]) == 0  # its own stage goes on
    assert "is complete" in capsys.readouterr().out


def test_a_train_folder_belongs_to_train_from_the_moment_its_config_is_written(data, tmp_path):
    cfg = load_config(TrainConfig, overrides=ICE)
    run = Run.create(tmp_path / "run", cfg)  # its config written, no checkpoint yet
    with pytest.raises(NavpipeError, match="holds a navpipe train run; pass navpipe relpose another --run"):
        train_relpose(_relpose_cfg(data), run.root, show_progress=False)
    with pytest.raises(NavpipeError, match="already holds a run"):  # a second start would rewrite its record
        Run.create(tmp_path / "run", cfg)
    run.train(show_progress=False)
    assert (run.root / "checkpoints" / "ckpt_000001").is_dir()
    assert json.loads((run.root / "owner.json").read_text()) == {"stage": "train"}


def test_a_folder_an_older_navpipe_wrote_resumes_under_its_own_stage_only(data, tmp_path, capsys):
    run = tmp_path / "run"
    train_relpose(_relpose_cfg(data), run, show_progress=False)
    (run / "owner.json").unlink()  # as an older navpipe left it: only its stage's lock file
    (run / "run.lock").rename(run / "relpose.lock")
    before = _tree(run)
    assert main(["relpose-agent", "--resume", str(run), "--quiet"]) == 2
    assert "holds a navpipe relpose run" in capsys.readouterr().err
    assert main(["relpose-agent", "--run", str(run), "--quiet"]) == 2
    assert "holds a navpipe relpose run" in capsys.readouterr().err
    assert _tree(run) == before, "a refused start wrote into the folder"
    assert main(["relpose", "--resume", str(run), "--quiet"]) == 0
    assert "is complete" in capsys.readouterr().out
    assert json.loads((run / "owner.json").read_text()) == {"stage": "relpose"}


def test_eval_and_probe_own_their_out_folder(data, tmp_path, capsys):
    run = tmp_path / "run"
    train_relpose(_relpose_cfg(data), run, show_progress=False)
    before = _tree(run)
    assert main(["probe", "--random-init", "--out", str(run), "--quiet"]) == 2  # refused before the set is built
    assert "holds a navpipe relpose run; pass navpipe probe another --out" in capsys.readouterr().err
    assert _tree(run) == before
    evaluation = tmp_path / "evaluation"
    evaluation.mkdir()
    (evaluation / "owner.json").write_text('{"stage": "eval"}\n')
    assert main(["relpose", "--run", str(evaluation), "--quiet"]) == 2
    assert "holds an evaluation (navpipe eval); pass navpipe relpose another --run" in capsys.readouterr().err
    assert sorted(p.name for p in evaluation.iterdir()) == ["owner.json"]


# ------------------------------------------------------------------------------- a refusal leaves nothing
def _empty_dataset(data: dict[str, str], root: Path) -> str:
    manifest = json.loads((Path(data["train"]) / "manifest.json").read_text())
    root.mkdir()
    (root / "manifest.json").write_text(json.dumps({**manifest, "shards": []}))
    return str(root)


@pytest.mark.parametrize("bad", ["steps_cache_is_a_file", "empty_dataset", "empty_validation_dataset"])
def test_a_refused_agent_run_leaves_no_run_folder(data, tmp_path, bad):
    if bad == "steps_cache_is_a_file":
        (tmp_path / "cache").write_text("not a folder")
        cfg = _agent_cfg(data, steps_cache=str(tmp_path / "cache" / "steps"))
    elif bad == "empty_dataset":
        cfg = _agent_cfg(data, datasets=(_empty_dataset(data, tmp_path / "empty"),))
    else:
        cfg = _agent_cfg(data, validation_dataset=_empty_dataset(data, tmp_path / "empty"))
    with pytest.raises(NavpipeError) as refused:
        train_agent(cfg, tmp_path / "runs" / "agent", show_progress=False)
    assert "\n" not in str(refused.value)
    assert not (tmp_path / "runs").exists()


def test_a_folder_where_the_steps_cache_file_belongs_is_refused_and_leaves_no_temporary(data, tmp_path):
    import pipeline.training.relpose_agent as stage

    cache = tmp_path / "cache"
    cfg = _agent_cfg(data, steps_cache=str(cache))
    train_agent(cfg, tmp_path / "first", show_progress=False)
    (path,) = cache.glob("train-*.safetensors")
    path.unlink()
    path.mkdir()  # a folder under the cache file's name
    with pytest.raises(NavpipeError, match="is a folder"):
        train_agent(cfg, tmp_path / "second", show_progress=False)
    assert not (tmp_path / "second").exists()
    steps = stage.dataset_steps(stage.load_estimator(data["estimator"])[0], data["test"], 0.9)
    with pytest.raises(NavpipeError, match="cannot write the steps cache"):
        stage._save_steps(steps, path, {"format": "x"})  # the write itself fails: its temporary goes too
    assert not [p.name for p in cache.iterdir() if p.name.endswith(".tmp")], "a temporary was left"
