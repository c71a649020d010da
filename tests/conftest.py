import os
import shutil
from pathlib import Path

import pytest

os.environ.setdefault("DEPTHAI_TELEMETRY", "0")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is absent")
    return SHARED_DATA


@pytest.fixture
def run_dir():
    """A short directory for ipc sockets, removed afterwards (pytest's tmp_path can be too long)."""
    from runtime_helpers import short_run_dir
    d = short_run_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    """A test that takes the ``shared_data`` fixture carries the ``shared_data`` marker, so
    ``-m "not shared_data"`` / ``-m shared_data`` select by it."""
    for item in items:
        if "shared_data" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.shared_data)
