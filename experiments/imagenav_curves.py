"""ImageNav imitation curves: held-out label accuracy and held-out SR of ImageNav imitation runs against frames.

Reads each run's ``logs.jsonl`` (and, for SR points evaluated outside the run, ``--point LABEL=FRAMES:SR``) and
draws two panels against the labelled frames the learner has seen (gradient-step samples): ``bc/val_accuracy``
and ``eval/sr/overall``. The table behind the figure, which it prints, also gives the labelled frames stored
(the dataset a BC run reads; the oracle dataset plus DAgger's own episodes for DAgger).

    .venv/bin/python experiments/imagenav_curves.py runs/imagenav_bc_mid runs/imagenav_bc_late \\
        runs/imagenav_bc_gru runs/imagenav_dagger --out docs/img/imagenav_imitation_curves.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib
import yaml

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read_log(run: Path) -> list[dict]:
    """The run's log lines, with ``frames_total`` counted from the start of the chain: a run made with
    ``init_from`` adds the frames its starting checkpoint had seen (meta.json ``frames``)."""
    log = [json.loads(line) for line in (run / "logs.jsonl").read_text().splitlines() if line.strip()]
    start = 0
    config = run / "config.yaml"
    init = yaml.safe_load(config.read_text()).get("init_from") if config.is_file() else None
    if init and (Path(init) / "meta.json").is_file():
        start = int(json.loads((Path(init) / "meta.json").read_text()).get("frames", 0))
    return [{**r, "frames_total": r["frames_total"] + start} for r in log]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    fig, (acc_ax, sr_ax) = plt.subplots(1, 2, figsize=(11, 4))
    print("| run | iteration | samples seen | labelled frames stored | val accuracy | held-out SR |")
    print("|---|---:|---:|---:|---:|---:|")
    for run in args.runs:
        log = [r for r in read_log(run) if "bc/val_accuracy" in r]  # imitation iterations (not PPO's)
        seen = [r["frames_total"] for r in log]
        acc_ax.plot(seen, [r.get("bc/val_accuracy") for r in log], label=run.name)
        evals = [r for r in log if "eval/sr/overall" in r]
        sr_ax.plot([r["frames_total"] for r in evals], [r["eval/sr/overall"] for r in evals], "o-", label=run.name)
        for r in log:
            if "eval/sr/overall" in r or r is log[-1]:
                sr = r.get("eval/sr/overall")
                print(
                    f"| {run.name} | {r['iteration'] + 1} | {r['frames_total']:,} | {r.get('labelled_frames', 0):,} "
                    f"| {r.get('bc/val_accuracy', float('nan')):.3f} | {'' if sr is None else f'{sr:.2f}'} |"
                )
    acc_ax.set(xlabel="labelled frames seen by the learner", ylabel="held-out label accuracy (200 test episodes)")
    sr_ax.set(xlabel="labelled frames seen by the learner", ylabel="held-out SR (100 EASY test episodes)")
    for ax in (acc_ax, sr_ax):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
