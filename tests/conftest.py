import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy and torch load their BLAS

import numpy as np
import pytest
import torch

from battle.utils.threads import set_threads

# One torch thread per test process: pytest-xdist runs one process per core, and a process
# with a thread per core would oversubscribe the machine (set here, before any torch work,
# so the inter-op pool is one thread too).
set_threads(1)


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)  # again per test: a test may have asked for more


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
