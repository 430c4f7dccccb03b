"""The learner under torchrun: 2 CPU ranks (gloo, 127.0.0.1) write the checkpoints 1 process writes.

A tiny IceMaze run without images whose episodes end at different steps (starts near the goal), with the LSTM,
observation normalisation and advantage normalisation on, so padding, recurrence and every statistic the ranks
must share are exercised; and a tiny ImageNav run with panoramas, SSL and bf16 encoders, so the packed frames
and the SSL batch drawn across ranks are too (in fp32 and bf16). Each rank uses one thread.
"""

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from pipeline.store import RolloutDataset

TINY = [
    "env=icemaze",
    "reward=progress",
    "episodes_per_iteration=6",
    "actors=1",
    "envs_per_actor=2",
    "eval_episodes=0",
    "env_config.max_steps=10",
    "env_config.render_images=false",
    "env_config.start_from_goal=[0.0,0.1]",
    "model.hidden_size=32",
    "model.use_images=false",
    "model.obs_norm=true",
    "ppo.normalize_advantages=true",
    "threads=1",
    "iterations=2",
]
IMAGENAV_TINY = [
    "env=imagenav",
    "episodes_per_iteration=4",
    "actors=1",
    "envs_per_actor=2",
    "eval_episodes=0",
    "env_config.max_steps=12",
    "env_config.difficulty=easy",
    "env_config.layout={max_rooms: 3}",
    "model.hidden_size=32",
    "ssl.enabled=true",
    "ssl.batch_size=8",
    "threads=1",
    "iterations=1",
]
ENV = {**os.environ, "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
TORCHRUN = [str(Path(sys.executable).with_name("torchrun")), "--standalone", "--nproc-per-node", "2"]


def _train(*args: str, ranks: int, restarts: int = 0, **popen) -> subprocess.Popen:
    launcher = [*TORCHRUN, "--max-restarts", str(restarts), "-m"] if ranks > 1 else [sys.executable, "-m"]
    cmd = [*launcher, "pipeline.cli", "train", "--quiet", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENV, **popen)


def _finish(proc: subprocess.Popen, timeout: float = 120) -> str:
    out, _ = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, out
    return out


def _weights(run: Path, version: int) -> dict[str, torch.Tensor]:
    return load_file(str(run / "checkpoints" / f"ckpt_{version:06d}" / "model.safetensors"))


def _assert_same_checkpoint(a: Path, b: Path, version: int, tolerance: float = 1e-5) -> None:
    wa, wb = _weights(a, version), _weights(b, version)
    assert wa.keys() == wb.keys()
    worst = max((wa[k].double() - wb[k].double()).abs().max().item() for k in wa)
    assert worst < tolerance, f"checkpoint {version} differs by {worst}"


def _played(run: Path) -> tuple[list[int], np.ndarray]:
    """Seed indices, and actions and behaviour log-probs of every stored step, in seed order."""
    episodes = RolloutDataset.open(run / "dataset").episodes(fields=["action", "policy.log_prob"])
    episodes = sorted(episodes, key=lambda ep: int(ep.meta["seed_index"]))
    steps = [np.column_stack([ep.data["action"], ep.data["policy.log_prob"]]) for ep in episodes]
    return [int(ep.meta["seed_index"]) for ep in episodes], np.concatenate(steps)


@pytest.fixture(scope="module")
def one_rank(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("one") / "run"
    _finish(_train("--run", str(root), *TINY, ranks=1))
    return root


def test_two_ranks_write_the_checkpoints_of_one_process(one_rank, tmp_path):
    """Same global minibatches, same steps: every checkpoint within 1e-5, the same dataset, one log line per
    iteration (rank 0 writes), and the same logged losses."""
    root = tmp_path / "run"
    out = _finish(_train("--run-dir", str(root), *TINY, ranks=2))
    assert out.count("latest checkpoint") == 1  # only rank 0 reports
    for version in (1, 2):
        _assert_same_checkpoint(one_rank, root, version)
    (indices, steps), (indices_1, steps_1) = _played(root), _played(one_rank)  # rank 0 played what one process did
    assert indices == indices_1 and np.allclose(steps, steps_1, atol=1e-5)
    logs = [[json.loads(line) for line in (run / "logs.jsonl").read_text().splitlines()] for run in (one_rank, root)]
    assert [r["version"] for r in logs[1]] == [1, 2]
    for single, ranked in zip(*logs, strict=True):
        assert single["frames"] == ranked["frames"] and single["episodes"] == ranked["episodes"]
        for key in ("policy_loss", "value_loss", "entropy", "grad_norm", "explained_variance", "mean_reward"):
            assert ranked[key] == pytest.approx(single[key], rel=1e-4, abs=1e-6), key


def test_resume_under_torchrun_goes_on_like_an_unkilled_run(one_rank, tmp_path):
    """Kill both ranks once checkpoint 1 exists, resume under torchrun: checkpoint 2 is one process's. A second
    start on the same folder fails on rank 0 and stops rank 1 with rank 0's message."""
    root = tmp_path / "run"
    proc = _train("--run-dir", str(root), *TINY, ranks=2, start_new_session=True)
    deadline = time.monotonic() + 120
    while not (root / "checkpoints" / "ckpt_000001").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (root / "checkpoints" / "ckpt_000002").exists()

    again = _train("--run-dir", str(root), *TINY, ranks=2)
    out, _ = again.communicate(timeout=120)
    assert again.returncode != 0 and "already holds a run" in out and "rank 0 failed" in out

    _finish(_train("--resume", str(root), ranks=2))
    _assert_same_checkpoint(one_rank, root, 2)
    assert [json.loads(line)["version"] for line in (root / "logs.jsonl").read_text().splitlines()] == [1, 2]


def _children(pid: int) -> dict[int, dict[str, str]]:
    """The live child processes of ``pid``, each with its environment (Linux /proc)."""
    found = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):
            fields = stat.read_text().rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, ...
            if int(fields[1]) == pid:
                environ = (stat.parent / "environ").read_bytes().split(b"\0")
                found[int(stat.parent.name)] = dict(e.decode().split("=", 1) for e in environ if b"=" in e)
    return found


def _alive(pid: int) -> bool:
    """Whether ``pid`` still runs (a zombie waiting for a reaper does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
        time.sleep(0.05)


def test_a_refused_trainer_names_the_pid_that_holds_the_run(tmp_path):
    from pipeline.checkpoints.run_folder import run_lock
    from pipeline.errors import NavpipeError

    refused = pytest.raises(NavpipeError, match=rf"another navpipe train \(pid {os.getpid()}\) is running")
    with run_lock(tmp_path), refused, run_lock(tmp_path):  # the second start, in this same process
        pass


def test_the_ranks_die_with_a_killed_launcher_and_the_run_resumes(tmp_path):
    """torchrun starts each rank in a session of its own, so SIGKILL reaches the launcher alone: its ranks must
    stop within seconds (an orphaned rank 0 would hold the run lock to the end), and `--resume` then finishes."""
    root = tmp_path / "run"
    proc = _train("--run-dir", str(root), *TINY, "iterations=6", ranks=2)
    _wait_for(root / "checkpoints" / "ckpt_000000", proc)  # rank 0 holds the run: both ranks have joined
    ranks = _children(proc.pid)
    assert sorted(env["RANK"] for env in ranks.values()) == ["0", "1"]
    proc.kill()
    proc.wait()  # not communicate(): the ranks hold its output pipe open for as long as they live
    deadline = time.monotonic() + 3  # the run's 6 iterations take longer than that
    while any(_alive(pid) for pid in ranks) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in ranks), "the ranks outlived their launcher"
    proc.stdout.close()

    _finish(_train("--resume", str(root), ranks=2))
    assert (root / "checkpoints" / "ckpt_000006").exists()


def test_max_restarts_after_a_killed_rank_writes_the_checkpoints_of_one_process(one_rank, tmp_path):
    """torchrun --max-restarts 1 and rank 1 SIGKILLed after checkpoint 1: the restarted ranks join again (under
    keys of their own attempt in torchrun's store) and go on with the run, to one process's checkpoints."""
    root = tmp_path / "run"
    proc = _train("--run-dir", str(root), *TINY, ranks=2, restarts=1)
    _wait_for(root / "checkpoints" / "ckpt_000001", proc)
    rank_1 = next(pid for pid, env in _children(proc.pid).items() if env.get("RANK") == "1")
    os.kill(rank_1, signal.SIGKILL)
    _finish(proc, timeout=180)
    for version in (1, 2):
        _assert_same_checkpoint(one_rank, root, version)
    assert [json.loads(line)["version"] for line in (root / "logs.jsonl").read_text().splitlines()] == [1, 2]


def test_a_torchrun_restart_goes_on_with_the_run_it_created(tmp_path, monkeypatch):
    """torchrun --max-restarts reruns the same `--config ... --run-dir RUN`: on a restart, the run folder holding
    this very config is taken up again; a first start, or another config, is not."""
    from pipeline.config import load_config
    from pipeline.training.distributed_run import _restarted_with
    from pipeline.training.loop import Run, TrainConfig

    cfg = load_config(TrainConfig, overrides=TINY)
    Run.create(tmp_path / "run", cfg)
    assert not _restarted_with(tmp_path / "run", cfg)
    monkeypatch.setenv("TORCHELASTIC_RESTART_COUNT", "1")
    assert _restarted_with(tmp_path / "run", cfg)
    assert not _restarted_with(tmp_path / "run", load_config(TrainConfig, overrides=[*TINY, "iterations=3"]))
    assert not _restarted_with(tmp_path / "other", cfg)


# fp32: IceMaze's tolerance. bf16 rounds each rank's part of a weight gradient to bfloat16 where one process
# rounds the sum (round(a) + round(b) against round(a + b)), and Adam's first steps carry that into the weights:
# measured 5.7e-5 after this run's 8 steps, which moved the weights by up to 9.4e-4.
PRECISION_TOLERANCE = {"fp32": 1e-5, "bf16": 1e-4}


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_two_ranks_train_imagenav_with_ssl_as_one_process(precision, tmp_path):
    """Packed panoramas and SSL under torchrun: checkpoint 1 and the logged SSL loss are one process's. With 4
    episodes in 2 minibatches, some minibatches hold episodes of one rank only, so a rank without frames of its
    own still joins the SSL step."""
    args = [*IMAGENAV_TINY, f"precision={precision}"]
    one, two = tmp_path / "one", tmp_path / "two"
    _finish(_train("--run", str(one), *args, ranks=1), timeout=300)
    _finish(_train("--run-dir", str(two), *args, ranks=2), timeout=300)
    _assert_same_checkpoint(one, two, 1, PRECISION_TOLERANCE[precision])
    single, ranked = (json.loads((run / "logs.jsonl").read_text()) for run in (one, two))
    assert single["frames"] == ranked["frames"]
    rel = 1e-4 if precision == "fp32" else 1e-3
    for key in ("policy_loss", "value_loss", "ssl_loss", "ssl_accuracy", "grad_norm"):
        assert ranked[key] == pytest.approx(single[key], rel=rel, abs=1e-6), key


REFUSED = {
    "algo=bc": "algo=bc trains on one process",
    "algo=dagger": "algo=dagger trains on one process",
    "overlap=true": "overlap=true trains on one process",
    "device=cuda:1": "each rank takes the GPU of its LOCAL_RANK",
    "ppo.num_minibatches=1 episodes_per_iteration=1": "is below the 2 ranks",
}
TRAINS_ON_RANKS = [  # learner options that train under torchrun (the tests above run several of them)
    [],
    [
        "ssl.enabled=true",
        "precision=bf16",
        "env=imagenav",
        "reward=dense",
        "augment.mode=inconsistent",
        "augment.strong_in_rl=true",
    ],
    ["max_policy_lag=1", "value_warmup_iterations=1", "ppo.target_kl=0.05", "model.value_head=hl_gauss"],
    ["model.memory=none", "device=auto", "ray=local", "ppo.normalize_advantages=false"],
]


def _config(*overrides: str):
    from pipeline.config import load_config
    from pipeline.training.loop import TrainConfig

    extra = ["imitation.label=info.oracle_action", "imitation.datasets=[x]"] if "algo=dagger" in overrides else []
    return load_config(TrainConfig, overrides=[*TINY, *extra, *overrides])


@pytest.mark.parametrize("override", sorted(REFUSED))
def test_an_option_that_cannot_train_on_ranks_is_refused_in_one_line(override):
    from pipeline.config import ConfigError
    from pipeline.training.distributed_run import check_ranked

    with pytest.raises(ConfigError, match=re.escape(REFUSED[override])) as refused:
        check_ranked(_config(*override.split()), world=2)
    assert "\n" not in str(refused.value)


@pytest.mark.parametrize("overrides", TRAINS_ON_RANKS, ids=lambda o: " ".join(o) or "defaults")
def test_every_other_learner_option_passes_the_check(overrides):
    from pipeline.training.distributed_run import check_ranked

    check_ranked(_config(*overrides), world=2)


def test_a_refused_option_stops_every_rank_before_rank_0_writes(tmp_path):
    """Each rank refuses in one line and exits; no run folder is created. (A rank slower to print may be ended
    by torchrun first, once the other has exited: on a loaded machine one line is all there is.)"""
    root = tmp_path / "run"
    proc = _train("--run-dir", str(root), *TINY, "overlap=true", ranks=2)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode != 0
    lines = [line for line in out.splitlines() if "navpipe train: error:" in line]
    assert 1 <= len(lines) <= 2 and all("overlap=true trains on one process" in line for line in lines), out
    assert not root.exists()
