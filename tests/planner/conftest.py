import pytest
import torch

from s3d_shared.capability import PROVISIONAL
from s3d_shared.costs.analytical import AnalyticalCostModel, provisional_spec
from s3d_shared.costs.predicted import random_provisional

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def cap():
    return PROVISIONAL


@pytest.fixture(scope="session")
def analytical(cap):
    return AnalyticalCostModel(provisional_spec(cap))


@pytest.fixture(scope="session")
def predicted():
    return random_provisional(0)


@pytest.fixture(scope="module")
def min_energy(cap):
    """The built-in min_energy map (test_chance*.py plan min_success queries on it)."""
    from s3d_shared.maps import builtin_maps

    return builtin_maps(cap)["min_energy"]
