"""The MCAP recorder: every cycle's messages into one ``.mcap`` file (zstd chunks), with the
effective config attached, written under a temporary name and moved into place on close."""

from __future__ import annotations

import os
import time
from pathlib import Path

from mcap.writer import CompressionType, Writer

from vdock import __version__
from vdock import config as config_mod
from vdock.config import Config
from vdock.errors import InputError
from vdock.telemetry.cycle import Cycle
from vdock.telemetry.messages import ChannelSpec, Encoder

CONFIG_ATTACHMENT = "config.yaml"
METADATA = "vdock"


def recording_path(path: str | Path, force: bool = False, inputs=()) -> Path:
    """Where ``--record PATH`` may write: an ``.mcap`` name, checked as every output is
    (:func:`vdock.fileio.check_output`: not an input, not a folder, not an existing file unless
    ``force``, a writable place); a symlink is followed (the link is kept, its target rewritten).
    The one place that judges a recording's output path."""
    from vdock.fileio import check_output, real

    p = Path(path)
    if p.suffix.lower() != ".mcap":
        raise InputError(f"--record {p}: a recording is an MCAP file; name it {p.name}.mcap")
    check_output(p, "--record", force, inputs)
    target = real(p)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--record {p}: {exc.strerror}") from None
    return target


class McapRecorder:
    """A sink writing an MCAP file; ``ros2`` writes the camera and body command with ROS 2 schemas."""

    def __init__(self, path: str | Path, cfg: Config, encoder: Encoder, ros2: bool = False, force: bool = False,
                 source: str = "", control: str = "supervisor"):
        self.path = recording_path(path, force)
        self.encoder, self.ros2 = encoder, ros2
        self._tmp = self.path.with_name(f".{self.path.name}.partial")
        try:
            self._fh = open(self._tmp, "wb")
        except OSError as exc:
            raise InputError(f"--record {path}: {exc.strerror}") from None
        self.writer = Writer(self._fh, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2" if ros2 else "", library=f"vdock {__version__}")
        now = time.time_ns()
        self.writer.add_metadata(METADATA, {"version": __version__, "source": source, "ros2": str(ros2).lower(),
                                           "control": control})
        self.writer.add_attachment(now, now, CONFIG_ATTACHMENT, "application/yaml",
                                   config_mod.dump_yaml(cfg).encode())
        self._schemas: dict[tuple, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.cycles = 0

    def _channel(self, spec: ChannelSpec) -> int:
        cid = self._channels.get(spec.topic)
        if cid is None:
            key = (spec.schema_name, spec.schema_encoding, spec.schema_data)
            if key not in self._schemas:
                self._schemas[key] = self.writer.register_schema(spec.schema_name, spec.schema_encoding,
                                                                 spec.schema_data)
            cid = self.writer.register_channel(spec.topic, spec.message_encoding, self._schemas[key])
            self._channels[spec.topic] = cid
        return cid

    def cycle(self, c: Cycle) -> None:
        t = self.encoder.log_time_ns(c)
        for spec, data in self.encoder.messages(c, self.ros2):
            cid = self._channel(spec)
            seq = self._seq.get(cid, 0)
            self._seq[cid] = seq + 1
            self.writer.add_message(cid, log_time=t, data=data, publish_time=t, sequence=seq)
        self.cycles += 1

    def close(self) -> None:
        if self._fh.closed:
            return
        self.writer.finish()
        self._fh.close()
        if self.cycles == 0:  # the run never started: leave no empty recording (nor replace one)
            os.remove(self._tmp)
            return
        if self.path.exists():  # --force: keep the replaced file's mode
            os.chmod(self._tmp, self.path.stat().st_mode & 0o7777)
        os.replace(self._tmp, self.path)
