import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))  # the independent test model

settings.register_profile("ci", max_examples=40, deadline=None)
settings.register_profile("dev", max_examples=25, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """Test data. ``connection_values.json``: the local connection at five shapes for both fluids,
    computed by an implementation written independently of swimbench under the conventions of
    ``docs/design.md`` (see "Reference values" there)."""
    return DATA
