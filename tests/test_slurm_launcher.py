"""The SLURM launcher asks for a GPU exactly when the runs are to use one (``device=cuda``): the README's cluster
line must not request 0 GPUs and then train on ``cuda``."""
from __future__ import annotations

import pathlib

import pytest
from hydra import compose, initialize_config_dir

import training.train  # noqa: F401  (the gpus_for and run_id resolvers)

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytest.importorskip("hydra_plugins.hydra_submitit_launcher")


def _launcher(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["hydra/launcher=slurm", *overrides], return_hydra_config=True)
    return cfg.hydra.launcher


@pytest.mark.parametrize("overrides, gpus", [
    (["device=cuda", "experiment=vp_release"], 1),     # the README's SLURM line
    (["device=cuda:0"], 1),
    ([], 0),                                           # device=cpu, the default
    (["device=auto"], 0),
    (["device=cuda", "hydra.launcher.gpus_per_node=2"], 2),
])
def test_slurm_asks_for_a_gpu_when_the_runs_use_cuda(overrides, gpus):
    launcher = _launcher(*overrides)
    assert launcher.gpus_per_node == gpus
    assert launcher._target_.endswith("SlurmLauncher") and launcher.signal_delay_s == 120
