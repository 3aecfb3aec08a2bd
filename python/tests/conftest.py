"""Shared fixtures of the grove package tests.

The tests import grove from PYTHONPATH (the ctest entry sets it to the CMake build tree's
python/ folder and the source python/ folder) or from an installed package. GROVE_CLI names the
grove binary for the tests that compare with the CLI; they skip without it.
"""
import os
import shutil
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

sys.path.insert(0, os.path.dirname(__file__))  # reference.py, pngread.py

settings.register_profile(
    "grove", deadline=None, database=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
# CI and make test: fixed examples, so a run is repeatable.
settings.register_profile("grove-ci", parent=settings.get_profile("grove"), derandomize=True)
# A long search: pytest --hypothesis-profile=grove-stress
settings.register_profile("grove-stress", parent=settings.get_profile("grove"), max_examples=3000)
settings.load_profile("grove-ci" if os.environ.get("GROVE_CI_PROFILE") or os.environ.get("CI") else "grove")

import grove  # noqa: E402


@pytest.fixture(scope="session")
def cli():
    path = os.environ.get("GROVE_CLI") or shutil.which("grove")
    if not path or not os.path.exists(path):
        pytest.skip("set GROVE_CLI to the grove binary to compare with the CLI")
    return os.path.abspath(path)


@pytest.fixture(scope="session")
def standard_scenes():
    names = grove.standard_scene_names()
    if not names:
        pytest.skip("no standard scene folder (../shared/scenes or $GROVE_SCENES)")
    return names


def pytest_report_header(config):
    return (f"grove {grove.__version__} from {os.path.dirname(grove.__file__)}, "
            f"native {grove._grove.__file__}, CUDA built {grove.built_with_cuda()}, "
            f"available {grove.cuda_available()}")


def random_rays(rng, n, lo=-2.0, hi=2.0):
    org = rng.uniform(lo, hi, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3)).astype(np.float32)
    d[np.all(d == 0, axis=1)] = 1
    return org, d


def aimed_rays(rng, vertices, indices, n, spread=3.0):
    """Rays from random points towards random points of random triangles: many hits."""
    tri = vertices[indices[rng.integers(0, len(indices), n)]].astype(np.float64)
    w = rng.dirichlet([1, 1, 1], n)
    target = np.einsum("nk,nkc->nc", w, tri)
    org = target + rng.normal(size=(n, 3)) * spread
    d = target - org
    d[np.linalg.norm(d, axis=1) < 1e-6] = [0, 0, 1]
    return org.astype(np.float32), d.astype(np.float32)
