"""Suite-wide fixtures."""
import os
import tempfile

import pytest


@pytest.fixture(scope="session", autouse=True)
def _temporary_folders_below_pytest(tmp_path_factory):
    """Every temporary folder the tests make, theirs and their subprocesses' (FMU hosts,
    fresh interpreters, a stock-binary host that leaves by os._exit), goes below pytest's
    base folder, which pytest rotates: nothing piles up in /tmp."""
    folder = str(tmp_path_factory.mktemp("tmp"))
    old_env, old_dir = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"], tempfile.tempdir = folder, folder
    yield
    tempfile.tempdir = old_dir
    if old_env is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = old_env
