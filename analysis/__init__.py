"""analysis: behaviour analysis of agents and real mice in the cellworld arena — the paper's metrics with
metric functions (:mod:`analysis.metrics`) and their one table of labels, units and paper values
(:mod:`analysis.metric_table`), figures (:mod:`analysis.figures`), the comparison report
(:mod:`analysis.report`), seed-level study statistics (:mod:`analysis.study`), the policy KL
(:mod:`analysis.policy_kl`) and the ``python -m analysis.analyze`` entry point. Real mouse episodes are read by
:mod:`cellworld.mouse`. Trajectories use the shared format of :mod:`cellworld.trajectory`; see docs/ANALYSIS.md."""
