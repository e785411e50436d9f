"""Fixtures of the training tests: a small analytic dataset of two-tone spheres."""
from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    # The CI box has 2 shared cores; one thread keeps timings stable and results deterministic.
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def sphere_data(tmp_path_factory):
    """DIR with 4 sphere examples at 64 px (images larger than the tiny model's 32 px input)."""
    from phorhum_cli.train.toy import write_sphere_dataset

    folder = tmp_path_factory.mktemp("spheres")
    write_sphere_dataset(folder, 4, resolution=64, seed=1, n_samples=1024)
    return folder
