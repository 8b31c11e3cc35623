"""Studies (``conf/study/<name>.yaml``): the sweep a study runs, its committed run store, compact in-flight states
of runs in progress, pilots and the status table. It orchestrates :mod:`training` runs and :mod:`analysis` reports
(the layer above both): ``python -m study.reproduce <study>``."""
