"""The paper's experiments: protocols, resumable sweeps and reports.

* :mod:`~spikemap.experiments.protocol`: a TOML protocol expanded into runs;
* :mod:`~spikemap.experiments.store`: the sweep folder, written run by run;
* :mod:`~spikemap.experiments.runner`: one run (train, then evaluate);
* :mod:`~spikemap.experiments.executors`: a local process pool or Ray;
* :mod:`~spikemap.experiments.sweep`: ``spikemap sweep``;
* :mod:`~spikemap.experiments.stats`, :mod:`~spikemap.experiments.figures`,
  :mod:`~spikemap.experiments.report`: ``spikemap report``.

Nothing heavy (torch, ray, pandas) is imported until a run or report needs it.
"""
