"""Probe jobs: does a navigation encoder know which room it looks at? (paper section 5.5, Table 2, appendix D).

- :mod:`probes.dataset` renders and stores the labelled room-type set (train views from ImageNav's training
  scenes, validation views from its held-out test scenes) and loads it back.
- :mod:`probes.linear` freezes an encoder and trains a linear layer on its average-pooled features.
- :mod:`probes.supervised` trains the same architecture end to end: the upper reference row.
- :mod:`probes.report` writes the Table 2 layout (markdown), JSON and confusion-matrix plots.

:mod:`probes.job`'s :func:`run_probes` does a whole ``navpipe probe`` job, configured by :mod:`probes.config`
(no torch there). This package imports :mod:`pipeline`, never the reverse. The names below load their module on
first use, so importing the configs to check one loads no network.
"""

from __future__ import annotations

from pipeline.lazy import lazy_exports

_LAZY = {
    "ProbeConfig": "probes.config",
    "ProbeDataConfig": "probes.config",
    "ProbeJobConfig": "probes.config",
    "ProbeDataset": "probes.dataset",
    "build_probe_dataset": "probes.dataset",
    "class_balance": "probes.dataset",
    "ensure_probe_dataset": "probes.dataset",
    "load_probe_dataset": "probes.dataset",
    "view_label": "probes.dataset",
    "ProbeResult": "probes.linear",
    "linear_probe": "probes.linear",
    "ProbeRow": "probes.report",
    "table_markdown": "probes.report",
    "supervised_reference": "probes.supervised",
    "RowRequest": "probes.job",
    "checkpoint_request": "probes.job",
    "run_probes": "probes.job",
}
__all__, __getattr__ = lazy_exports(__name__, _LAZY)
