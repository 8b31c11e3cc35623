"""Test-wide settings: one torch thread (tests may run beside other processes), wandb offline, quiet torchrl, and
a private temporary cache directory (compiled kernel, world tables), so tests never read or write the user's cache."""
import atexit
import os
import shutil
import tempfile

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
os.environ.setdefault("RL_WARNINGS", "0")
os.environ["MICEBENCH_CACHE_DIR"] = tempfile.mkdtemp(prefix="micebench-test-cache-")
atexit.register(shutil.rmtree, os.environ["MICEBENCH_CACHE_DIR"], ignore_errors=True)

import torch  # noqa: E402
from hypothesis import settings  # noqa: E402

torch.set_num_threads(1)
# fuzz tests: no example database in the working tree, no per-example deadline (CPUs may be shared)
settings.register_profile("micebench", database=None, deadline=None)
settings.load_profile("micebench")
