from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest
import torch

HERE = Path(__file__).parent


def load_toy_env() -> ModuleType:
    spec = importlib.util.spec_from_file_location("ppo_toy_env", HERE / "toy_env.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


@pytest.fixture
def toy_factory():  # type: ignore[no-untyped-def]
    return load_toy_env().make_toy
