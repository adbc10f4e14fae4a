"""Shared test fixtures: the Warp devices to run on, and a quiet Warp."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest
import torch
import warp as wp

wp.config.log_level = wp.LOG_WARNING
torch.set_num_threads(1)

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
"""Every test that takes ``device`` runs on the CPU and, where one is present, on a GPU."""


@pytest.fixture(params=DEVICES)
def device(request) -> str:
    return request.param


@pytest.fixture(scope="session", autouse=True)
def _warp_init():
    wp.init()
