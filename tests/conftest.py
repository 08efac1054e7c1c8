import pytest

from vdock.config import Config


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
