"""Every picture voxbench draws (matplotlib, Agg), one module a kind; each function writes or returns its figure:

- :mod:`voxbench.plots.leaderboard`: ROC curves, the monitor statistic against the true D2D error (the paper's
  Fig. 5), error histograms, a scan pair with its flagged voxels (Fig. 7);
- :mod:`voxbench.plots.tables`: Table II's RMS forward error per method (:func:`~voxbench.plots.tables.plot_summary`)
  and along a sweep (:func:`~voxbench.plots.tables.plot_sweep`);
- :mod:`voxbench.plots.scenes`: scans and scenes (top-down, elevation, range images, a ray-cast camera);
- :mod:`voxbench.plots.envs`: the environments' ``rgb_array`` frames.

Nothing is imported here, so a caller pays only for the module it uses.
"""
