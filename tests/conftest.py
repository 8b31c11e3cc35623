"""Test-wide settings: one torch thread (tests may run beside other processes), wandb offline, quiet torchrl."""
import os

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("RL_WARNINGS", "0")

import torch  # noqa: E402
from hypothesis import settings  # noqa: E402

torch.set_num_threads(1)
# fuzz tests: no example database in the working tree, no per-example deadline (CPUs may be shared)
settings.register_profile("micebench", database=None, deadline=None)
settings.load_profile("micebench")
