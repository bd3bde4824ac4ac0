"""Worker processes set torch's intra-op threads from the settings when they start."""

from __future__ import annotations

import pytest
import torch
from celery.signals import worker_init, worker_process_init

from server.config import Settings
from worker import celery_app


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("threads", [1, 3])
def test_the_worker_start_signals_set_torch_threads_from_the_settings(monkeypatch, restore_threads, threads):
    monkeypatch.setattr(celery_app, "get_settings", lambda: Settings(torch_threads=threads))
    for signal in (worker_init, worker_process_init):
        torch.set_num_threads(2)  # a value the settings do not ask for, so the signal must change it
        signal.send(sender=None)
        assert torch.get_num_threads() == threads


def test_the_setting_is_bounded():
    with pytest.raises(ValueError, match="torch_threads"):
        Settings(torch_threads=0)
