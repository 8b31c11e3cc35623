"""analysis: behaviour analysis of agents and real mice in the cellworld arena — the mouse-data loader
(:mod:`analysis.mouse`), the paper's metrics with bootstrap CIs (:mod:`analysis.metrics`), figures
(:mod:`analysis.figures`), the comparison report (:mod:`analysis.report`) and the ``python -m analysis.analyze``
entry point. Trajectories use the shared format of :mod:`cellworld.trajectory`; see docs/ANALYSIS.md."""
