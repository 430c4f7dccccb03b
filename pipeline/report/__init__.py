"""``navpipe report``: one markdown report with PNG figures for one or more training runs.

What it holds, in the paper's layouts (seeds/ssl-sparse-rewards-imagenav.txt):

- learning curves of SR and SPL by difficulty against frames (Figure 4), one line per run, from ``logs.jsonl``:
  the evaluation points where a run has them, else the SR/SPL of each iteration's own training episodes;
- Table 1 (SR and SPL per difficulty) from each run's latest evaluation (``eval/v<version>/results.json``);
- Table 2 (linear-probe top-5 / top-1) from probe result files (``navpipe probe``'s ``results.json``) found in a
  run folder or passed with ``--probes``; the probe job's confusion-matrix PNGs are copied alongside;
- top-down maps of sample episodes from a run's evaluation dataset (Figure 6): the path with start, goal and a few
  observation panoramas along it, one success and one failure when both exist;
- for IceMaze runs, SR by icy layout against frames and a table; for them or with ``--icemaze``, the paths on both
  hallway layouts (a trained run's stored episodes, else the scripted reference policies').

Everything is read from files the other stages write (never through the learner or the ``probes`` package), so a
report can be made of runs copied from anywhere. One module per job, each importing only those above it:

- :mod:`~pipeline.report.backend`: the matplotlib backend (matplotlib is imported when the first figure is drawn);
- :mod:`~pipeline.report.runs`: run folders (config, logs, evaluations, where their stored episodes are);
- :mod:`~pipeline.report.probe_results`: ``navpipe probe`` results files;
- :mod:`~pipeline.report.curves`: learning curves (Figure 4);
- :mod:`~pipeline.report.tables`: the markdown tables (Table 1 rows, runs compared, IceMaze, Table 2);
- :mod:`~pipeline.report.episodes`: stored episodes picked, loaded and drawn (Figure 6);
- :mod:`~pipeline.report.icemaze_paths`: IceMaze paths, scripted or stored, on both layouts;
- :mod:`~pipeline.report.assemble`: ``report.md`` and its figures (:func:`write_report`).

Notebooks call the same functions (``report.load_run``, ``report.plot_learning_curves``, ``report.table1_rows``
...), re-exported here.
"""

from pipeline.report.assemble import write_report
from pipeline.report.curves import Curve, curve_label, curve_source, frames_tick, learning_curves, plot_learning_curves
from pipeline.report.episodes import (
    GOAL_FIELDS,
    PANORAMA_FIELDS,
    episode_path,
    load_episodes,
    panorama_steps,
    pick_sample_episodes,
    plot_episode_figure6,
)
from pipeline.report.icemaze_paths import IceMazePath, plot_icemaze_paths, scripted_icemaze_paths, stored_icemaze_paths
from pipeline.report.probe_results import ProbeResults, find_probe_results
from pipeline.report.runs import (
    ICEMAZE_GROUPS,
    METRICS,
    EvalResult,
    RunData,
    find_evals,
    load_run,
    load_runs,
    read_logs,
    sample_episode_source,
)
from pipeline.report.tables import icemaze_markdown, runs_markdown, table1_rows, table2_markdown

__all__ = [
    "GOAL_FIELDS",
    "ICEMAZE_GROUPS",
    "METRICS",
    "PANORAMA_FIELDS",
    "Curve",
    "EvalResult",
    "IceMazePath",
    "ProbeResults",
    "RunData",
    "curve_label",
    "curve_source",
    "episode_path",
    "find_evals",
    "find_probe_results",
    "frames_tick",
    "icemaze_markdown",
    "learning_curves",
    "load_episodes",
    "load_run",
    "load_runs",
    "panorama_steps",
    "pick_sample_episodes",
    "plot_episode_figure6",
    "plot_icemaze_paths",
    "plot_learning_curves",
    "read_logs",
    "runs_markdown",
    "sample_episode_source",
    "scripted_icemaze_paths",
    "stored_icemaze_paths",
    "table1_rows",
    "table2_markdown",
    "write_report",
]
