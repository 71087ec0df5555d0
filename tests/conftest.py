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


@pytest.fixture(scope="session")
def agora_sample(tmp_path_factory):
    """Shard folder of the converted built-in AGORA sample (``pmmd-prepare agora --sample``), made once per session.

    The AGORA-format source data it was converted from is in ``<folder>/agora_sample_data``.
    """
    from pmmd.cli.prepare import main

    out = tmp_path_factory.mktemp("agora_sample")
    assert main(["agora", "--sample", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="session")
def pw3d_sample(tmp_path_factory):
    """Shard folder of the converted built-in 3DPW sample (``pmmd-prepare 3dpw --sample``), made once per session."""
    from pmmd.cli.prepare import main

    out = tmp_path_factory.mktemp("pw3d_sample")
    assert main(["3dpw", "--sample", "--out", str(out), "--no-progress"]) == 0
    return out
