"""Read a vdock MCAP recording back for ``vdock replay``: the recorded config and, per cycle in
which vision and control ran, the frame and the inputs and decisions as the folder format's row."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Iterator, Optional

import numpy as np
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

from vdock import config as config_mod
from vdock import yamlfile
from vdock.config import Config
from vdock.errors import InputError
from vdock.telemetry import messages as m
from vdock.telemetry.mcap_file import CONFIG_ATTACHMENT, METADATA

MAGIC = b"\x89MCAP0\r\n"
NEEDED = (m.IMAGE.topic, m.LOOP.topic, m.FEATURES.topic, m.STATE.topic, m.COMMANDS.topic, m.SERVO.topic,
          m.BASE.topic)


class _JsonDecoders(DecoderFactory):
    def decoder_for(self, message_encoding: str, schema) -> Optional[object]:
        return json.loads if message_encoding == "json" else None


def _image(msg, where: str) -> np.ndarray:
    if msg.encoding != "bgr8":
        raise InputError(f"{where}: frames are {msg.encoding!r}, replay reads bgr8")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    return np.frombuffer(msg.data, np.uint8).reshape(h, step)[:, : w * 3].reshape(h, w, 3)


def _row(parts: dict) -> dict:
    """The cycle's messages as the row ``vdock.recording.replay`` compares."""
    loop, feats, cmd = parts[m.LOOP.topic], parts[m.FEATURES.topic]["tracked"], parts[m.COMMANDS.topic]
    return {"cycle": loop["cycle"], "t_s": loop["t_s"], "dt_s": loop["dt_s"], "cam_rate_rad_s": loop["cam_rate_rad_s"],
            "reset": int(loop["reset"]), "servo_deg": parts[m.SERVO.topic]["angle_deg"],
            "contact": int(parts[m.BASE.topic]["contact"]), "state": parts[m.STATE.topic]["state"],
            "B_f": int(feats["B_f"]), "u_L": feats["u_L"], "u_B": feats["u_B"], "u_R": feats["u_R"], "dl": feats["dl"],
            "v_cmd_cm_s": cmd["v_cm_s"], "w_cmd_rad_s": cmd["w_rad_s"], "servo_cmd_deg": cmd["servo_deg"]}


class McapRecording:
    """An opened recording: ``config`` (as recorded), ``control`` (what decided), ``cycles`` (all,
    fault cycles too) and ``frames()``."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        p = self.path
        if not p.is_file():
            raise InputError(f"{p}: no such file")
        with open(p, "rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                raise InputError(f"{p}: not an MCAP file")
        self._fh = open(p, "rb")
        self.reader = make_reader(self._fh, decoder_factories=[_JsonDecoders(), ProtobufDecoders(), Ros2Decoders()])
        try:
            summary = self.reader.get_summary()
        except (McapError, struct.error, ValueError, EOFError) as exc:
            summary = None
            why = exc.__class__.__name__
        else:
            why = "no summary"
        if summary is None:
            self._fh.close()
            raise InputError(f"{p}: truncated or damaged MCAP ({why}: the recording did not finish)")
        topics = {ch.topic for ch in summary.channels.values()}
        missing = [t for t in NEEDED if t not in topics]
        if missing:
            self._fh.close()
            raise InputError(f"{p}: no {missing[0]} channel (not a vdock recording)")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        loop_id = next(i for i, ch in summary.channels.items() if ch.topic == m.LOOP.topic)
        self.cycles = int(counts.get(loop_id, 0))
        self.config = self._config()
        meta = {}
        for rec in self.reader.iter_metadata():
            if rec.name == METADATA:
                meta = rec.metadata
        self.control = meta.get("control", "supervisor")

    def _config(self) -> Config:
        for att in self.reader.iter_attachments():
            if att.name == CONFIG_ATTACHMENT:
                where = f"{self.path}:{CONFIG_ATTACHMENT}"
                try:
                    return config_mod.from_dict(yamlfile.parse(att.data.decode()), source=where)
                except (yamlfile.YamlProblem, UnicodeDecodeError):
                    raise InputError(f"{where}: not valid YAML") from None
        return Config()

    def frames(self) -> Iterator[tuple[np.ndarray, dict]]:
        """(frame, row) for each cycle in which vision and control ran, in time order."""
        t, parts = None, {}
        try:
            for _, channel, msg, decoded in self.reader.iter_decoded_messages(topics=list(NEEDED)):
                if msg.log_time != t:
                    if parts:
                        yield from self._cycle(parts)
                    t, parts = msg.log_time, {}
                parts[channel.topic] = decoded
            if parts:
                yield from self._cycle(parts)
        except (McapError, struct.error, ValueError, EOFError, KeyError) as exc:
            raise InputError(f"{self.path}: damaged MCAP ({exc.__class__.__name__}: {exc})") from None

    def _cycle(self, parts: dict) -> Iterator[tuple[np.ndarray, dict]]:
        loop = parts.get(m.LOOP.topic)
        if loop is None or not loop["processed"]:
            return
        missing = [t for t in NEEDED if t not in parts]
        if missing:
            raise InputError(f"{self.path}: cycle {loop['cycle']} has no {missing[0]} message")
        yield _image(parts[m.IMAGE.topic], str(self.path)), _row(parts)

    def close(self) -> None:
        self._fh.close()
