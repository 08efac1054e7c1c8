"""The MCAP recorder: every cycle's messages into one ``.mcap`` file (zstd chunks), with the
effective config attached, written as ``PATH.partial`` and moved into place when the run is done
(an interrupted run keeps it there, finished, and the earlier recording whole)."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Optional

from mcap.writer import CompressionType, Writer

from vdock import __version__
from vdock import config as config_mod
from vdock.config import Config
from vdock.errors import InputError, keep_note
from vdock.fileio import partial_name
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
    partial = target.with_name(partial_name(target.name))
    if (partial.exists() or partial.is_symlink()) and not force:  # an interrupted recording: the user's too
        raise InputError(f"--record {p}: {partial} exists (an interrupted recording); add --force to replace it")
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
        self.shown = f"--record {path}"
        self.encoder, self.ros2 = encoder, ros2
        self._tmp = self.path.with_name(partial_name(self.path.name))  # until the recording is done
        self._failed = False
        self._schemas: dict[tuple, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.cycles = 0
        try:
            if self._tmp.is_symlink():  # (never written through)
                self._tmp.unlink()
            self._fh = open(self._tmp, "wb")
        except OSError as exc:
            raise InputError(f"{self.shown}: {exc.strerror}") from None
        try:
            self.writer = Writer(self._fh, compression=CompressionType.ZSTD)
            self.writer.start(profile="ros2" if ros2 else "", library=f"vdock {__version__}")
            now = time.time_ns()
            self.writer.add_metadata(METADATA, {"version": __version__, "source": source,
                                               "ros2": str(ros2).lower(), "control": control})
            self.writer.add_attachment(now, now, CONFIG_ATTACHMENT, "application/yaml",
                                       config_mod.dump_yaml(cfg).encode())
            self._fh.flush()
        except OSError as exc:
            self._drop()
            raise self._cannot_write(exc) from None

    def _cannot_write(self, exc: OSError) -> InputError:
        self._failed = True
        return InputError(f"{self.shown}: cannot write ({exc.strerror or exc})")

    def _drop(self) -> None:
        """Close quietly and remove the unfinished file."""
        try:
            self._fh.close()
        except OSError:
            pass
        self._tmp.unlink(missing_ok=True)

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
        if self._failed:
            return
        t = self.encoder.log_time_ns(c)
        try:
            for spec, data in self.encoder.messages(c, self.ros2):
                cid = self._channel(spec)
                seq = self._seq.get(cid, 0)
                self._seq[cid] = seq + 1
                self.writer.add_message(cid, log_time=t, data=data, publish_time=t, sequence=seq)
        except OSError as exc:  # a full disk: said naming the recording
            raise self._cannot_write(exc) from None
        self.cycles += 1

    def close(self, complete: Optional[bool] = None) -> None:
        """Finish the recording.  ``complete`` (by default: no exception is on its way, the run
        ended) replaces ``path`` (an earlier recording, with ``--force``, keeping its mode); a run
        that failed or was interrupted keeps the earlier recording, and what it recorded is kept,
        finished (a readable MCAP), in ``PATH.partial``, said in the line that ends the command.
        Nothing recorded: no file is left."""
        if self._fh.closed:
            return
        if complete is None:
            complete = sys.exc_info()[0] is None
        if self._failed:  # (a write failed: the file cannot be finished)
            if self.cycles == 0:
                self._drop()
                return
            try:
                self._fh.close()
            except OSError:
                pass
            keep_note(self._tmp, f"the recording up to the failure is in {self._tmp} (cut short)")
            return
        try:
            self.writer.finish()
            self._fh.close()
        except OSError as exc:
            exc = self._cannot_write(exc)
            self.close()  # (kept, cut short, or removed)
            raise exc from None
        if self.cycles == 0:  # the run never started: leave no empty recording (nor replace one)
            os.remove(self._tmp)
            return
        if not complete:
            keep_note(self._tmp, f"the recording so far is in {self._tmp}")
            return
        if self.path.exists():  # --force: keep the replaced file's mode
            os.chmod(self._tmp, self.path.stat().st_mode & 0o7777)
        os.replace(self._tmp, self.path)
