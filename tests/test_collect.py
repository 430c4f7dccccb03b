"""``navpipe collect`` as a user runs it: actor processes, appends, refusals, and an actor killed mid-shard.

These run the real CLI in subprocesses on the render-free synthetic ImageNav (same spaces and info as
ImageNav), so what is tested is process start-up, the spawn boundary, the manifest lock and crash safety.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.store import RolloutDataset, validate_dataset

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["resolution=16", "max_steps=30"]


def navpipe(*args: str, wait: bool = True, timeout: float = 240):
    cmd = [sys.executable, "-m", "pipeline.cli", *args]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    if not wait:
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def collect_args(out: Path, *extra: str, episodes: int = 4) -> list[str]:
    return [
        "collect",
        "--env",
        "synthetic",
        "--policy",
        "oracle",
        "--episodes",
        str(episodes),
        "--actors",
        "2",
        "--format",
        "lerobot,mcap",
        "--out",
        str(out),
        "--episodes-per-shard",
        "2",
        *extra,
    ]


def test_collect_validate_append_and_refuse(tmp_path):
    out = tmp_path / "ds"
    first = navpipe(*collect_args(out), *SMALL)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "frames/s" in first.stderr and "collected 4 episodes" in first.stdout
    assert (out / "runs" / "collect-s0-i000000.yaml").is_file()
    ds = RolloutDataset.open(out)
    assert ds.counts()["episodes"] == 4 and {s.actor for s in ds.shards()} == {0, 1}
    assert ds.manifest.env_config["resolution"] == 16

    check = navpipe("validate", str(out))
    assert check.returncode == 0, check.stderr
    assert "4 episodes" in check.stdout and "SR" in check.stdout

    again = navpipe(*collect_args(out, "--no-progress"), *SMALL)
    assert again.returncode == 0, again.stderr[-3000:]
    ds.refresh()
    assert ds.counts()["episodes"] == 8
    seeds = sorted(ep.meta["seed_index"] for ep in ds.episodes(fields=["action"]))
    assert seeds == list(range(8))

    before = (out / "manifest.json").read_bytes()
    refused = navpipe(*collect_args(out, "--no-progress"), "resolution=32", "max_steps=30")
    assert refused.returncode == 2
    assert "another env config" in refused.stderr and "resolution" in refused.stderr
    assert "Traceback" not in refused.stderr
    assert (out / "manifest.json").read_bytes() == before


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--env", "minigrid"], "unknown env 'minigrid'"),
        (["--format", "lerobot,hdf5"], "unknown ['hdf5']"),
        (
            ["--policy", "missing.pt"],
            "neither one of ['random', 'oracle', 'pose-controller'] nor an existing checkpoint",
        ),
        (["--policy", "pyproject.toml"], "not a navpipe checkpoint"),  # exists, but is no checkpoint
        (["--policy", "configs"], "not a navpipe checkpoint"),
        (["--episodes", "0"], "episodes=0 must be >= 1"),
    ],
)
def test_bad_collect_input_touches_nothing(tmp_path, args, message):
    out = tmp_path / "ds"
    result = navpipe("collect", "--env", "synthetic", "--out", str(out), *args, "--no-progress", *SMALL)
    assert result.returncode == 2 and message in result.stderr, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert not out.exists()


def test_validate_and_export_name_missing_paths(tmp_path):
    result = navpipe("validate", str(tmp_path / "nope"))
    assert result.returncode == 1 and "does not exist" in result.stderr
    result = navpipe("export", str(tmp_path / "nope"), "--to", "lerobot", str(tmp_path / "out"))
    assert result.returncode == 2 and "does not exist" in result.stderr
    assert not (tmp_path / "out").exists()


def _tmp_shards(out: Path, shard_suffix: str) -> list[Path]:
    folder = out / "shards"
    return [p for p in folder.glob(f".tmp.*.{shard_suffix}.*")] if folder.is_dir() else []


def test_sigkill_mid_shard_leaves_a_valid_dataset_and_appends_cleanly(tmp_path):
    out = tmp_path / "ds"
    # Each actor plays 6 episodes = 3 shards; step_seconds slows the synthetic env so we can catch actor 0
    # with its second shard (s0-i000000-001) half written.
    slow = ["resolution=16", "max_steps=30", "step_seconds=0.02"]
    proc = navpipe(*collect_args(out, "--no-progress", episodes=12), *slow, wait=False)
    victim = None
    deadline = time.monotonic() + 180
    while victim is None and time.monotonic() < deadline and proc.poll() is None:
        found = _tmp_shards(out, "s0-i000000-001")
        if found:
            victim = int(found[0].name.split(".")[2])
            os.kill(victim, signal.SIGKILL)
        time.sleep(0.02)
    stdout, stderr = proc.communicate(timeout=240)
    assert victim is not None, f"never caught actor 0 mid-shard: {stderr[-2000:]}"
    assert proc.returncode == 2 and "actor 0" in stderr and "died" in stderr, stderr[-2000:]

    report = validate_dataset(out)
    assert report.ok, report.render()
    assert report.warnings, "the half-written shard should be reported as a leftover"
    ds = RolloutDataset.open(out)
    by_actor = {a: [s for s in ds.shards() if s.actor == a] for a in (0, 1)}
    assert len(by_actor[1]) == 3 and sum(s.episodes for s in by_actor[1]) == 6  # the other actor is intact
    assert 1 <= len(by_actor[0]) <= 2
    for fmt in ("lerobot", "mcap"):
        episodes = list(ds.episodes(format=fmt, fields=["action", "next.done"]))
        assert len(episodes) == ds.counts(format=fmt)["episodes"]
        for ep in episodes:
            assert ep.data["next.done"][-1, 0] and not ep.data["next.done"][:-1].any()
            assert len(ep.data["action"]) == ep.meta["steps"]

    # The next collect plays the 2 or 4 seed indices actor 0 left unplayed first, then appends.
    again = navpipe(*collect_args(out, "--no-progress", episodes=4), *slow)
    assert again.returncode == 0, again.stderr[-3000:]
    assert not list((out / "shards").glob(".tmp.*"))
    report = validate_dataset(out)
    assert report.ok and not report.warnings, report.render()
    ds.refresh()
    seeds = [ep.meta["seed_index"] for ep in ds.episodes(fields=["action"])]
    assert len(seeds) == len(set(seeds)) == ds.counts()["episodes"]
    assert sorted(seeds) == list(range(len(seeds)))
    assert json.loads((out / "manifest.json").read_text())["shards"]


def _collect_in_process(root: Path, env: str, policy: str, episodes: int, **env_config) -> RolloutDataset:
    from pipeline.actors.actor import ActorTask, play
    from pipeline.actors.collect import _probe_schema
    from pipeline.actors.envs import env_entry, resolve_env_config
    from pipeline.store.manifest import config_hash

    entry = env_entry(env)
    config = resolve_env_config(entry, env_config, None)
    ds = RolloutDataset.open_for_append(root, entry.gym_id, config, _probe_schema(entry, config))
    task = ActorTask(0, env, config, config_hash(config), policy, str(root), ("lerobot", "mcap"), 0, 0, episodes, 1, 4)
    play(task)
    return ds.refresh()


def _assert_formats_agree(ds: RolloutDataset) -> None:
    import numpy as np

    a, b = list(ds.episodes(format="lerobot")), list(ds.episodes(format="mcap"))
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert x.meta == y.meta
        for name in x.data:
            assert np.array_equal(x.data[name], y.data[name]), name


def test_real_imagenav_oracle_round_trip(tmp_path):
    ds = _collect_in_process(tmp_path / "imagenav", "imagenav", "oracle", 2, resolution=16, max_steps=40)
    _assert_formats_agree(ds)
    ep = next(ds.episodes())
    assert ep.data["observation.images.goal_0"].shape[1:] == (16, 16, 3)
    assert {"scene_id", "difficulty", "geodesic_start_distance", "episode_seed"} <= set(ep.meta)
    assert (ep.data["policy.log_prob"] == 0).all()  # the oracle is deterministic
    report = validate_dataset(ds.root)
    assert report.ok and report.summary["by_difficulty"]["all"]["episodes"] == 2, report.render()


@pytest.mark.slow
def test_real_icemaze_round_trip(tmp_path):
    ds = _collect_in_process(tmp_path / "icemaze", "icemaze", "oracle", 2, max_steps=6)
    _assert_formats_agree(ds)
    ep = next(ds.episodes())
    assert ep.data["observation.occupancy"].shape[1:] == (100, 100)
    assert ep.data["observation.depth"].dtype.name == "float32" and "icy_hallway" in ep.meta
    assert validate_dataset(ds.root).ok


def test_plug_in_hooks_are_functions_that_import_late():
    """Env entries and the checkpoint loader are plain functions that import on call: loading the actors imports
    neither the checkpoint loader nor the learner, every entry resolves, and a broken env module is one clear
    message."""
    code = """
        import dataclasses, sys
        from pipeline.actors import envs, policies
        above = ("pipeline.checkpoints", "pipeline.algos", "pipeline.training")
        assert not any(m.startswith(above) for m in sys.modules), "actors imported the checkpoint loader or learner"
        for entry in envs.ENVS.values():
            assert dataclasses.is_dataclass(envs._load(entry.config_class, "config")), entry.name
            assert callable(envs._load(entry.oracle_class, "oracle")), entry.name
        assert not any(m.startswith(above) for m in sys.modules), "an env entry imported the learner"
        from pipeline.checkpoints.policy import load_policy
        assert policies.default_checkpoint_loader() is load_policy
        print("ok")
    """
    import textwrap

    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0 and result.stdout.split() == ["ok"], result.stderr[-3000:]

    from pipeline.actors.envs import EnvEntry, resolve_env_config
    from pipeline.errors import NavpipeError

    def _missing_env_config() -> type:
        from pipeline.envs.not_written_yet import Config  # noqa: F401

        raise AssertionError("unreachable")

    broken = EnvEntry("broken", "navpipe/Broken-v0", _missing_env_config, _missing_env_config)
    with pytest.raises(NavpipeError, match="the config of env broken .*_missing_env_config.* cannot be imported"):
        resolve_env_config(broken, {}, None)
