"""HIL suite: needs a SocketCAN channel (vcan0); run by ``make hil``, never by ``make test``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.hil.harness import CHANNEL, have_channel


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.hil)
            if not have_channel():
                item.add_marker(pytest.mark.skip(reason=f"no SocketCAN channel {CHANNEL}"))


@pytest.fixture
def hil_dir(request, tmp_path) -> Path:
    """Where a run keeps its logs: $HIL_OUT/<test> (shared folder of the VM) or tmp."""
    base = os.environ.get("HIL_OUT")
    d = Path(base) / request.node.name if base else tmp_path
    d.mkdir(parents=True, exist_ok=True)
    return d
