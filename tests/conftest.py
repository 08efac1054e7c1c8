import os
import sys
from pathlib import Path

import pytest

from vdock.config import Config


def _numba_cache_per_worker() -> None:
    """Under pytest-xdist, numba's on-disk cache in a folder of each worker's own (below
    ``.pytest_cache/numba/``, or below NUMBA_CACHE_DIR if that is set), for the worker and the
    vdock processes its tests start (they inherit the environment).  Numba writes an entry as
    two files, the index (signature -> data file) and the data, each replaced atomically but
    not together: two processes saving overloads of one function for different signatures at
    once can leave the index naming a data file that holds the other signature's code, which a
    later load takes without checking (numba 0.68's IndexDataCacheFile.save and load).  One
    worker's tests run one at a time, as a serial run's do.  A cold cache costs no more so
    (the suite on 2 cores: 310 s, 306 s with one shared cache).  Set before any kernel module
    is imported: numba picks the cache's place when a function is decorated."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if not worker:
        return
    base = os.environ.get("NUMBA_CACHE_DIR") or Path(__file__).resolve().parents[1] / ".pytest_cache" / "numba"
    os.environ["NUMBA_CACHE_DIR"] = str(Path(base) / worker)
    if "numba" in sys.modules:  # imported by a plugin already: read the environment again
        from numba.core import config as numba_config
        numba_config.reload_config()


_numba_cache_per_worker()


@pytest.fixture
def cfg() -> Config:
    return Config()


@pytest.fixture(scope="session")
def near_docking(tmp_path_factory) -> dict:
    """One rendered docking from 110 cm (start 10, -110, 95) recorded to MCAP (foxglove schemas), made
    once for the tests that read or replay such a recording (none writes to it): {"mcap", "log"}."""
    from vdock.cli import main
    d = tmp_path_factory.mktemp("near")
    (d / "near.yaml").write_text("start: [10, -110, 95]\n")
    assert main(["sim", "--scenario", str(d / "near.yaml"), "--out", str(d / "o"), "--record", str(d / "rec.mcap"),
                 "--no-plots"]) == 0
    return {"mcap": d / "rec.mcap", "log": d / "o" / "log.csv"}


@pytest.fixture(scope="session")
def near_replay(near_docking):
    """``vdock replay`` of that recording (a real process), run once for the tests that check it."""
    from clitools import cli
    return cli("replay", near_docking["mcap"])


@pytest.fixture(scope="session")
def near_folder(tmp_path_factory, near_docking):
    """That docking as the recording folder of earlier versions (FFV1 frames.mkv, cycles.csv,
    config.yaml: clitools.folder_recording); read, or copied, by the tests that use it."""
    from clitools import folder_recording
    return folder_recording(near_docking["mcap"], tmp_path_factory.mktemp("folder") / "rec")
