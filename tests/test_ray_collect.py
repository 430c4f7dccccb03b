"""Ray actors writing one store: exact counts, valid datasets, a killed actor replaced.

Every Ray process these tests start listens on 127.0.0.1 only (Ray's single-node switch) and is ended by the
test that started it: ``--ray local`` clusters by the collect that started them, the head node by its fixture.
"""

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.actors import CollectConfig, collect
from pipeline.actors.actor import ActorTask, play
from pipeline.actors.ray_actors import actor_gpus
from pipeline.actors.staging import adopt, discard, open_staging
from pipeline.store import RolloutDataset
from pipeline.store.manifest import config_hash
from pipeline.store.shards import untrusted_entries
from pipeline.store.validate import validate_dataset

# Loopback only, and token authentication with a token of this test session (no ~/.ray/auth_token needed).
RAY_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
RAY_BIN = Path(sys.executable).with_name("ray")
SYNTHETIC = {"env": "synthetic", "policy": "oracle", "formats": ("mcap",), "episodes_per_shard": 2}


@pytest.fixture(scope="module", autouse=True)
def loopback_ray():
    """This process's Ray (imported by the tests below) binds to 127.0.0.1 and authenticates with the token."""
    with pytest.MonkeyPatch.context() as patch:
        for key, value in RAY_ENV.items():
            patch.setenv(key, value)
        yield


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory, loopback_ray):
    """A 2-CPU Ray head node on 127.0.0.1 (``ray start --block``: terminating it ends its processes)."""
    port = _free_port()
    log = tmp_path_factory.mktemp("ray") / "head.log"
    cmd = [str(RAY_BIN), "start", "--head", "--block", f"--port={port}", "--num-cpus=2"]
    cmd += ["--node-ip-address=127.0.0.1", f"--ray-client-server-port={_free_port()}"]
    cmd += ["--include-dashboard=false", "--disable-usage-stats"]
    with open(log, "w") as out:
        head = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env={**os.environ, **RAY_ENV})
    try:
        deadline = time.monotonic() + 90
        while "Ray runtime started" not in log.read_text():
            assert head.poll() is None and time.monotonic() < deadline, f"ray head did not start:\n{log.read_text()}"
            time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:
        head.terminate()
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            head.kill()
            head.wait()


def _seed_indices(root: Path) -> list[int]:
    return sorted(int(ep.meta["seed_index"]) for ep in RolloutDataset.open(root).episodes(fields=["action"]))


def _assert_exact_and_valid(root: Path, n: int) -> None:
    report = validate_dataset(root)
    assert report.ok, report.problems
    assert not report.warnings and not untrusted_entries(root)  # no staging folder or partial shard is left
    assert _seed_indices(root) == list(range(n))


def test_staging_adopts_each_committed_shard_once_and_never_a_partial_one(tmp_path):
    """The driver's side without Ray: an attempt plays into its staging dataset, the driver adopts its committed
    shards (once, however often it polls), and the partial shard of a killed writer goes with the folder."""
    root = tmp_path / "ds"
    collect(CollectConfig(**SYNTHETIC, episodes=2, actors=1, in_process=True, out=str(root)), show_progress=False)
    ds = RolloutDataset.open(root)
    config = ds.manifest.env_config
    task = ActorTask(0, "synthetic", config, config_hash(config), "oracle", str(root), ("mcap",), 0, 2, 4, 1, 2)
    staging = open_staging(ds, task, attempt=0)
    play(staging.task)
    (staging.folder / "shards" / ".tmp.999999.s0-i000006-000.mcap").write_bytes(b"half a shard")
    assert adopt(staging) == 4 and adopt(staging) == 0 and staging.missing() == []
    discard(staging)
    _assert_exact_and_valid(root, 6)


def test_actors_reserve_a_cpu_or_for_the_warp_renderer_a_gpu():
    assert actor_gpus(0.0, {}, {"CPU": 8.0, "GPU": 2.0}) == 0.0
    assert actor_gpus(0.0, {"renderer": "warp"}, {"CPU": 8.0, "GPU": 2.0}) == 1.0
    assert actor_gpus(0.0, {"renderer": "warp"}, {"CPU": 8.0}) == 0.0  # Warp's CPU backend then
    assert actor_gpus(0.5, {}, {"CPU": 8.0, "GPU": 1.0}) == 0.5


def test_local_ray_cluster_collects_the_same_dataset_as_local_processes(tmp_path):
    """``ray=local`` with 2 actors: N episodes, valid, and the very manifest (checksums included) that 2 local
    actor processes write; the cluster is gone afterwards."""
    import ray

    settings = {**SYNTHETIC, "episodes": 10, "actors": 2, "env_config": {"max_steps": 20}}
    result = collect(CollectConfig(**settings, out=str(tmp_path / "ray"), ray="local"), show_progress=False)
    assert not ray.is_initialized()
    assert result.episodes == 10
    _assert_exact_and_valid(tmp_path / "ray", 10)
    assert {s.actor for s in RolloutDataset.open(tmp_path / "ray").manifest.shards} == {0, 1}
    collect(CollectConfig(**settings, out=str(tmp_path / "procs")), show_progress=False)
    assert (tmp_path / "ray" / "manifest.json").read_bytes() == (tmp_path / "procs" / "manifest.json").read_bytes()


def _kill_mid_shard(root: Path, driver: subprocess.Popen, timeout: float = 120) -> int:
    """SIGKILL actor 0's first Ray actor once it has committed a shard and is writing the next; its pid."""
    staging = root / "shards" / f".tmp.{driver.pid}.ray-a0-r0"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert driver.poll() is None, driver.communicate()
        manifest = staging / "manifest.json"
        partial = list((staging / "shards").glob(".tmp.*")) if (staging / "shards").is_dir() else []
        if partial and manifest.is_file() and RolloutDataset.open(staging).manifest.shards:
            pid = int(partial[0].name.split(".")[2])
            os.kill(pid, signal.SIGKILL)
            return pid
        time.sleep(0.05)
    raise AssertionError("actor 0 never had a committed and an open shard at once")


def test_a_killed_ray_actor_is_replaced_and_the_dataset_holds_exactly_n_episodes(ray_head, tmp_path):
    """Kill one Ray actor mid-shard: its partial shard is dropped, a new actor plays exactly the indices it did not
    commit, and ``navpipe collect`` ends with N valid episodes, each seed index once."""
    root, n = tmp_path / "ds", 12
    cmd = [sys.executable, "-m", "pipeline.cli", "collect", "--env", "synthetic", "--policy", "oracle"]
    cmd += ["--episodes", str(n), "--actors", "2", "--format", "mcap", "--episodes-per-shard", "2"]
    cmd += ["--ray", ray_head, "--out", str(root), "--no-progress", "step_seconds=0.02", "max_steps=30"]
    driver = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        killed = _kill_mid_shard(root, driver)
        out, err = driver.communicate(timeout=180)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 0, err
    assert "actor 0's Ray actor died" in err and f"collected {n} episodes" in out
    with pytest.raises(ProcessLookupError):
        os.kill(killed, 0)
    _assert_exact_and_valid(root, n)
    ids = {s.shard_id for s in RolloutDataset.open(root).manifest.shards if s.actor == 0}
    assert "s0-i000000-000" in ids and any(not i.startswith("s0-i000000-") for i in ids)  # kept, then replaced


ICE_TRAIN = [
    "env=icemaze",
    "reward=progress",
    "episodes_per_iteration=4",
    "actors=2",
    "envs_per_actor=1",
    "eval_episodes=0",
    "env_config.max_steps=6",
    "env_config.render_images=false",
    "model.hidden_size=32",
    "model.use_images=false",
    "threads=1",
]


def _train(run: Path, *extra: str) -> None:
    cmd = [sys.executable, "-m", "pipeline.cli", "train", "--quiet", "--run", str(run), *extra, *ICE_TRAIN]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr


def test_train_with_ray_actors_learns_what_local_actors_learn(ray_head, tmp_path):
    """``navpipe train --ray ADDRESS``: Ray actors (kept between the iterations) play each iteration into the run's
    dataset, which validates; checkpoint 1 equals that of a run on local actor processes."""
    from safetensors.torch import load_file

    _train(tmp_path / "ray", "--ray", ray_head, "iterations=2")
    _train(tmp_path / "local", "iterations=1")
    _assert_exact_and_valid(tmp_path / "ray" / "dataset", 8)
    name = "checkpoints/ckpt_000001/model.safetensors"
    a, b = (load_file(str(tmp_path / run / name)) for run in ("ray", "local"))
    assert max((a[k] - b[k]).abs().max().item() for k in a) < 1e-5


def test_ray_collect_fills_holes_and_leaves_no_ray_process(tmp_path):
    """``ray=local`` plays the seed's missing indices, then appends; after it, no process of its cluster is left."""
    import psutil
    import ray

    root = tmp_path / "ds"
    local = {**SYNTHETIC, "actors": 1, "in_process": True, "env_config": {"max_steps": 12}, "out": str(root)}
    collect(CollectConfig(**local, episodes=4), show_progress=False)
    collect(CollectConfig(**local, episodes=2, first_index=8), show_progress=False)  # a hole at 4..7
    ray_settings = {k: v for k, v in local.items() if k != "in_process"}
    before = {p.pid for p in psutil.Process(os.getpid()).children(recursive=True)}  # e.g. the module's ray head
    collect(CollectConfig(**{**ray_settings, "actors": 2}, episodes=6, ray="local"), show_progress=False)
    assert not ray.is_initialized()
    played = RolloutDataset.open(root).episodes(fields=["action"])
    assert sorted(int(ep.meta["seed_index"]) for ep in played) == list(range(12))
    report = validate_dataset(root)
    assert report.ok and not report.warnings, report.render()
    mine = [p for p in psutil.Process(os.getpid()).children(recursive=True) if p.pid not in before]
    assert not [p for p in mine if p.is_running() and p.status() != psutil.STATUS_ZOMBIE], mine
