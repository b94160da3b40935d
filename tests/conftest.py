import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(autouse=True, scope="session")
def _private_user_data_dir(tmp_path_factory):
    """The tests never read or write the real user's data folder (coupler.data.user_dir):
    an RVE installed there would otherwise become the tests' "default"."""
    old = os.environ.get("XDG_DATA_HOME")
    os.environ["XDG_DATA_HOME"] = str(tmp_path_factory.mktemp("xdg_data"))
    yield
    if old is None:
        os.environ.pop("XDG_DATA_HOME", None)
    else:
        os.environ["XDG_DATA_HOME"] = old


@pytest.fixture(scope="module")
def rve():
    """The 70-disc example RVE, once per module (modules that change it define their own)."""
    from coupler.rve import example_rve_path, load_rve

    return load_rve(example_rve_path())
