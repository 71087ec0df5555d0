import os
import tempfile

import pytest

# Every test session generates the stand-in body model afresh in its own cache folder.
os.environ.setdefault("PMMD_CACHE", tempfile.mkdtemp(prefix="pmmd-cache-"))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@pytest.fixture(scope="session")
def standin_model():
    from pmmd.body import standin_body_model

    return standin_body_model("neutral", kid=True)
