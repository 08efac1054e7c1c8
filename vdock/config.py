"""One config schema: YAML in, typed and validated dataclasses out.

The built-in defaults are the paper's Table 1 and Table 2 (plus the design
choices of ``shared/design``).  A user file overrides any subset; unknown keys,
wrong types and out-of-range values raise :class:`ConfigError` naming the key.

Units are in the key names where they are not SI: ``_px``, ``_deg``, ``_cm``,
``_cm_s`` (cm per second), ``_rad_s``, ``_s``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import yaml

from vdock import yamlfile
from vdock.errors import ConfigError


def _rng(lo: float | None = None, hi: float | None = None, *, gt: float | None = None, length: int | None = None,
         choices: tuple | None = None) -> dict:
    """Metadata for a field: inclusive range, strict lower bound, list length, choices."""
    return {"lo": lo, "hi": hi, "gt": gt, "length": length, "choices": choices}


def _f(default: Any, **meta: Any) -> Any:
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: type(d)(d), metadata=_rng(**meta))
    return field(default=default, metadata=_rng(**meta))


# --------------------------------------------------------------------------- limits
# Upper bounds beyond which a value is surely a mistake (a typo, a unit slip): refused naming
# the key, like a value below its lower bound.  Generous: each is far beyond any robot's need.
MIN_SIZE_PX = (64, 48)  # smaller frames cannot hold the marker's bands
MAX_SIZE_PX = (4096, 4096)  # larger frames exhaust memory in the renderer and detector
MAX_PX = float(max(MAX_SIZE_PX))  # an image distance or threshold beyond the largest frame
COORD_LIMIT_CM = 1000.0  # lengths in the ground frame: 10 m at most
MAX_DURATION_S = 86400.0  # a timeout or duration of more than a day
MAX_CYCLES = 1000  # counts of loop cycles or frames
MAX_RETRIES = 100  # docking attempts (as `vdock eval --retries`)
MAX_GAIN = 1e4  # PID gains and output limits
MAX_SPEED_CM_S = 1000.0  # 10 m/s
MAX_RATE_RAD_S = 20.0  # about 3 turns a second
MAX_RATE_DEG_S = 10000.0
MAX_DISTORTION = 1000.0  # |coefficient| of OpenCV's plumb-bob model
MAX_FOV_DEG = 170.0  # a pinhole camera's field of view across the image: a focal length giving more is a slip
MAX_BACKEND_UNITS = 1e6  # exposure and gain in the capture backend's own units
PIXEL_FORMATS = ("YUYV", "UYVY", "NV12", "YU12", "BGR3", "RGB3", "MJPG")  # colour FOURCCs a capture may ask


# --------------------------------------------------------------------------- camera


@dataclass
class CameraConfig:
    """Table 1 camera: pinhole intrinsics, mounting height, optional distortion."""

    # a size set without its principal point puts u0/v0 at the centre (derive_from)
    width_px: int = _f(640, lo=MIN_SIZE_PX[0], hi=MAX_SIZE_PX[0])
    height_px: int = _f(480, lo=MIN_SIZE_PX[1], hi=MAX_SIZE_PX[1])
    u0_px: float = _f(320.0)
    v0_px: float = _f(240.0)
    kx_px: float = _f(692.8, gt=0, hi=1e5)
    ky_px: float = _f(692.8, gt=0, hi=1e5)
    height_cm: float = _f(8.0, lo=0, hi=COORD_LIMIT_CM)  # h_c: camera above the robot origin
    # OpenCV order k1, k2, p1, p2, k3 (plumb-bob); zeros = pinhole.
    distortion: list = _f([0.0, 0.0, 0.0, 0.0, 0.0], length=5, lo=-MAX_DISTORTION, hi=MAX_DISTORTION)
    # ROS camera_info YAML; when set, it overrides the intrinsics above.
    calibration_file: Optional[str] = _f(None)
    # Hardware capture: device index ("0"), video file, or GStreamer pipeline.
    source: str = _f("0")
    fps: float = _f(30.0, gt=0, hi=1000)
    # Stable colours (drivers/camera): null leaves the camera's automatic control alone.  Values are
    # the capture backend's units (V4L2: exposure_time_absolute in 100 us, gain and white balance
    # temperature in K as the driver gives them); `vdock hw check` says which were accepted.
    # manual exposure (auto exposure off)
    exposure: Optional[float] = _f(None, lo=-MAX_BACKEND_UNITS, hi=MAX_BACKEND_UNITS)
    gain: Optional[float] = _f(None, lo=-MAX_BACKEND_UNITS, hi=MAX_BACKEND_UNITS)
    white_balance_k: Optional[float] = _f(None, gt=0, hi=20000)  # manual white balance (auto white balance off)
    lock_auto: bool = _f(False)  # auto exposure and white balance off, keeping the values they settled on
    # the stream's pixel format (a V4L2 FOURCC), null: the camera's default, often MJPG.  A JPEG's
    # coarse chroma costs the detector accuracy (README, "Light and print"): YUYV where the USB
    # bandwidth allows it (640x480 at 30 fps: 18 MB/s)
    pixel_format: Optional[str] = _f(None, choices=PIXEL_FORMATS)
    # how the camera's levels follow the light: "srgb" (webcams, a tone curve: undone before a
    # border is located, since a motion blur mixes light, not levels) or "linear" (a raw sensor)
    response: str = _f("srgb", choices=("srgb", "linear"))

    def matrix(self):
        import numpy as np
        return np.array([[self.kx_px, 0.0, self.u0_px], [0.0, self.ky_px, self.v0_px], [0.0, 0.0, 1.0]])

    def has_distortion(self) -> bool:
        return any(abs(c) > 0 for c in self.distortion)

    def derive_from(self, given: set) -> None:
        """A resolution given without its principal point: the point is the image centre."""
        if "width_px" in given and "u0_px" not in given:
            self.u0_px = self.width_px / 2.0
        if "height_px" in given and "v0_px" not in given:
            self.v0_px = self.height_px / 2.0

    def validate(self, prefix: str, src) -> None:
        for key, value, size in (("u0_px", self.u0_px, self.width_px), ("v0_px", self.v0_px, self.height_px)):
            if not 0.0 <= value <= size:
                raise ConfigError(f"{prefix}.{key}", f"must lie in the image (0-{size}), got {value:g}", src)
        # the focal length a camera of this size can have: a field of view under MAX_FOV_DEG
        for key, value, size in (("kx_px", self.kx_px, self.width_px), ("ky_px", self.ky_px, self.height_px)):
            least = size / 2.0 / math.tan(math.radians(MAX_FOV_DEG / 2.0))
            if value < least:
                raise ConfigError(f"{prefix}.{key}", f"must be at least {least:.1f} px for an image {size} px "
                                                     f"across (a field of view under {MAX_FOV_DEG:g} deg), "
                                                     f"got {value:g}", src)

    def size_mismatch(self, width: int, height: int) -> str:
        """'' when a frame of ``width`` x ``height`` is the configured size, else why it matters."""
        if (width, height) == (self.width_px, self.height_px):
            return ""
        return (f"frames are {width}x{height} but camera.width_px/height_px are {self.width_px}x{self.height_px}: "
                f"the intrinsics (u0, k_x, l_set) would not fit; set the camera's size or camera.calibration_file")


# --------------------------------------------------------------------------- benchmark
@dataclass
class ColoursConfig:
    """sRGB colours of the printed marker (benchmark.md)."""

    black: list = _f([20, 20, 20], length=3, lo=0, hi=255)
    white: list = _f([240, 240, 240], length=3, lo=0, hi=255)
    red: list = _f([220, 30, 30], length=3, lo=0, hi=255)
    green: list = _f([30, 170, 60], length=3, lo=0, hi=255)
    blue: list = _f([30, 60, 200], length=3, lo=0, hi=255)
    yellow: list = _f([240, 200, 20], length=3, lo=0, hi=255)
    back: list = _f([128, 128, 128], length=3, lo=0, hi=255)


MIN_ARM_CM = 0.5  # L and R this far from B at least: the panels have a direction


@dataclass
class BenchmarkConfig:
    """The V marker: vertices in the ground frame (x_g, y_g), heights, bands."""

    vertex_b_cm: list = _f([0.0, 0.0], length=2, lo=-COORD_LIMIT_CM, hi=COORD_LIMIT_CM)
    vertex_l_cm: list = _f([-5.0, 5.0], length=2, lo=-COORD_LIMIT_CM, hi=COORD_LIMIT_CM)
    vertex_r_cm: list = _f([5.0, 5.0], length=2, lo=-COORD_LIMIT_CM, hi=COORD_LIMIT_CM)
    height_cm: float = _f(15.0, gt=0, hi=COORD_LIMIT_CM)  # h_f (the paper's h_v)
    border_cm: float = _f(5.0, gt=0, hi=COORD_LIMIT_CM)  # l_B: colour band height = border line length
    panel_length_cm: float = _f(12.0, gt=0, hi=COORD_LIMIT_CM)
    top_band_cm: float = _f(4.0, gt=0, hi=COORD_LIMIT_CM)
    bottom_band_cm: float = _f(4.0, gt=0, hi=COORD_LIMIT_CM)
    colours: ColoursConfig = field(default_factory=ColoursConfig)

    def validate(self, prefix: str, src) -> None:
        """L and R each a panel's length from B at most, and not on B; the two panels apart."""
        b = self.vertex_b_cm
        arms = {}
        for key in ("vertex_l_cm", "vertex_r_cm"):
            v = getattr(self, key)
            arms[key] = (v[0] - b[0], v[1] - b[1])
            n = math.hypot(*arms[key])
            if n < MIN_ARM_CM:
                raise ConfigError(f"{prefix}.{key}", f"must be at least {MIN_ARM_CM:g} cm from vertex_b_cm "
                                                     f"{b}, got {v}", src)
            if n > self.panel_length_cm:
                raise ConfigError(f"{prefix}.{key}", f"lies {n:g} cm from vertex_b_cm, beyond panel_length_cm "
                                                     f"({self.panel_length_cm:g})", src)
        (lx, ly), (rx, ry) = arms["vertex_l_cm"], arms["vertex_r_cm"]
        if abs(lx * ry - ly * rx) < 1e-6 * math.hypot(lx, ly) * math.hypot(rx, ry):
            raise ConfigError(f"{prefix}.vertex_r_cm", "the panels B-L and B-R are in one line: not a V", src)


# --------------------------------------------------------------------------- decision
@dataclass
class PidConfig:
    kp: float = _f(0.0, lo=0, hi=MAX_GAIN)
    ki: float = _f(0.0, lo=0, hi=MAX_GAIN)
    kd: float = _f(0.0, lo=0, hi=MAX_GAIN)
    # |output| limit; null = unlimited.  The integrator is clamped (anti-windup).
    limit: Optional[float] = _f(None, gt=0, hi=MAX_GAIN)


@dataclass
class DecisionConfig:
    """Table 2 plus the tolerances of C1-C5 and the servo adjustment S_AJ."""

    w_self_rad_s: float = _f(1.0, lo=-MAX_RATE_RAD_S, hi=MAX_RATE_RAD_S)
    r_g_cm: float = _f(40.0, gt=0, hi=COORD_LIMIT_CM)
    l_set_px: float = _f(86.0, gt=0, hi=MAX_PX)
    v_set_cm_s: float = _f(5.0, gt=0, hi=MAX_SPEED_CM_S)
    pid_w: PidConfig = field(default_factory=lambda: PidConfig(0.005, 0.01, 0.0001, 1.5))
    # The paper gives f_PID^v no limit; its first command would exceed 150 cm/s.
    pid_v: PidConfig = field(default_factory=lambda: PidConfig(2.0, 0.1, 0.05, 30.0))
    c1_px: float = _f(4.0, gt=0, hi=MAX_PX)  # C1: |u0 - u_B| below this
    c2_deg: float = _f(1.0, gt=0, hi=180)  # C2: |eps_s| below this
    c3_px: float = _f(3.0, gt=0, hi=MAX_PX)  # C3: |u_L + u_R - 2 u_B| below this (eq. 1 dead band)
    c4_px: float = _f(1.0, gt=0, hi=MAX_PX)  # C4: |dl - l_set| below this
    c5_deg: float = _f(1.0, gt=0, hi=180)  # C5: |eps_s + 90 V_side| below this
    servo_step_deg: float = _f(3.0, gt=0, hi=180)  # S_AJ: largest servo move per cycle
    servo_hold_px: float = _f(40.0, gt=0, hi=MAX_PX)  # S_AJ: hold the servo while |u_B - u0| exceeds this
    servo_limit_deg: float = _f(95.0, gt=0, hi=180)
    reset_pid_on_state_change: bool = _f(True)
    # Parking drives blind once B is this near the frame's top: about to leave the view, its
    # black band cut by the frame, what is found there can be a segment's end, not B
    parking_blind_v_px: float = _f(20.0, lo=0, hi=MAX_PX)


@dataclass
class FailureConfig:
    """Failure handling around Algorithm 1 (control/supervisor.py); the paper has none."""

    enabled: bool = _f(True)
    total_timeout_s: float = _f(240.0, gt=0, hi=MAX_DURATION_S)
    blind_timeout_s: float = _f(40.0, gt=0, hi=MAX_DURATION_S)  # searching before B was ever seen: dock not found
    lost_timeout_s: float = _f(40.0, gt=0, hi=MAX_DURATION_S)  # searching after B was seen: lost during approach
    aiming_timeout_s: float = _f(20.0, gt=0, hi=MAX_DURATION_S)
    adistance_timeout_s: float = _f(60.0, gt=0, hi=MAX_DURATION_S)
    atangent_timeout_s: float = _f(20.0, gt=0, hi=MAX_DURATION_S)
    around_timeout_s: float = _f(60.0, gt=0, hi=MAX_DURATION_S)
    parking_timeout_s: float = _f(20.0, gt=0, hi=MAX_DURATION_S)  # no contact within this: no contact
    max_retries: int = _f(2, lo=0, hi=MAX_RETRIES)
    gate_enabled: bool = _f(True)
    gate_lateral_cm: float = _f(2.5, gt=0, hi=COORD_LIMIT_CM)  # near-dock gate (Fetch uses 2.5 cm and 5 deg)
    gate_heading_deg: float = _f(5.0, gt=0, hi=180)
    gate_dwell_cycles: int = _f(5, lo=1, hi=MAX_CYCLES)  # features averaged, standing still, before the gate decides
    backout_speed_cm_s: float = _f(8.0, gt=0, hi=MAX_SPEED_CM_S)
    backout_max_cm: float = _f(80.0, gt=0, hi=COORD_LIMIT_CM)  # give up backing out (blind) after this far
    # after a fruitless search turn, back off this far (0: never)
    reposition_cm: float = _f(40.0, lo=0, hi=COORD_LIMIT_CM)
    search_sweep: bool = _f(False)  # Blind: sweep the pan servo before turning the body
    sweep_rate_deg_s: float = _f(60.0, gt=0, hi=MAX_RATE_DEG_S)
    # a B whose border line does not grow as the robot drives toward it is not the marker
    # (control/approach_check.py): judged after this much driving in Adistance (0: never)...
    approach_check_cm: float = _f(100.0, lo=0, hi=COORD_LIMIT_CM)
    approach_growth_share: float = _f(0.4, gt=0, hi=1)  # ...by this share of the marker's growth
    false_target_hold_s: float = _f(20.0, lo=0, hi=MAX_DURATION_S)  # ...and ignored this long
    false_target_deg: float = _f(8.0, gt=0, hi=180)  # ...within this of its bearing


# --------------------------------------------------------------------------- vision
@dataclass
class ColourClassConfig:
    """One colour class in OpenCV HSV (H 0-180; a range with lo > hi wraps through 0)."""

    hue_lo: float = _f(0.0, lo=0, hi=180)
    hue_hi: float = _f(0.0, lo=0, hi=180)


@dataclass
class DetectorConfig:
    """Colour classes and thresholds of the marker detector (vision/detector.py)."""

    downsample: int = _f(2, lo=1, hi=4)  # coarse search runs at 1/downsample resolution
    # hue ranges (OpenCV hue, 0-180) of the colours normalised to their bands: the design hues
    # plus a print's +-10 deg and the normalisation's error
    red: ColourClassConfig = field(default_factory=lambda: ColourClassConfig(160.0, 12.0))
    yellow: ColourClassConfig = field(default_factory=lambda: ColourClassConfig(14.0, 38.0))
    green: ColourClassConfig = field(default_factory=lambda: ColourClassConfig(42.0, 92.0))
    blue: ColourClassConfig = field(default_factory=lambda: ColourClassConfig(96.0, 140.0))
    # The colour model relates each segment to its own black band above and white band below
    # (vision/kernels.py band_class), so no absolute level or saturation floor is needed:
    chroma_min: float = _f(8.0, lo=0, hi=255)  # a pixel with max - min channel below this is grey (noise floor)
    run_jump: float = _f(1.35, gt=1, hi=4)  # a vertical run splits where a channel extreme changes by this factor
    black_ratio: float = _f(0.9, gt=0, hi=1)  # black band: brightest channel below this times the colour's...
    black_white_ratio: float = _f(0.6, gt=0, hi=1)  # ...and its sum below this times the white band's
    white_ratio: float = _f(0.92, gt=0, hi=2)  # white band: every channel at least this times the colour's...
    white_sat_max: float = _f(0.25, lo=0, hi=1)  # ...grey (saturation 0..1 up to this)...
    white_cast_sat_max: float = _f(0.5, lo=0, hi=1)  # ...or up to this when tinted warm like a lamp
    norm_sat_min: float = _f(0.25, gt=0, hi=1)  # saturation of the colour normalised to the black and white bands
    min_area_px: int = _f(5, lo=1, hi=MAX_SIZE_PX[0] * MAX_SIZE_PX[1])  # smallest colour segment, in coarse pixels
    min_dl_px: float = _f(7.0, gt=0, hi=MAX_PX)  # shortest border line accepted (B at 4 m: 8.7 px)
    edge_halfwidth_px: int = _f(5, lo=2, hi=20)  # subpixel edge windows, full-res pixels
    # prior sd of the image slope du/dv of the marker's vertical borders (the camera model's
    # axis is level, so they are vertical; with lens distortion the prior follows the lens):
    # keeps a few noisy rows or a clutter edge touching the border from tilting it; widen it
    # for a camera mounted with roll
    border_slope_sd: float = _f(0.01, gt=0, hi=10)
    track_margin_px: float = _f(40.0, lo=0, hi=MAX_PX)  # search window padding around the last detection
    # frames refined straight from the previous frame's segments (no coarse search) before a
    # search in the window looks again (and finds a vertex that came into view); 0: always search
    track_frames: int = _f(5, lo=0, hi=MAX_CYCLES)
    # online adaptation (vision/colour_adapt.py): confident tracked detections widen each colour
    # class towards the marker's colours under the current light, by at most adapt_max_shift_deg
    # of hue and never into another class; the saturation floor lowers to adapt_sat_floor at
    # the least; back to the configured classes when the marker is lost for adapt_reset_s
    adapt: bool = _f(False)
    adapt_max_shift_deg: float = _f(10.0, lo=0, hi=30)
    adapt_sat_floor: float = _f(0.2, gt=0, hi=1)
    adapt_reset_s: float = _f(2.0, gt=0, hi=MAX_DURATION_S)


@dataclass
class TrackerConfig:
    """Kalman filter over the features (vision/tracker.py)."""

    enabled: bool = _f(True)
    max_missed: int = _f(3, lo=0, hi=MAX_CYCLES)  # frames predicted through before B is declared lost
    # the same while B is far (dl below far_dl_px): detections flicker there
    max_missed_far: int = _f(10, lo=0, hi=MAX_CYCLES)
    far_dl_px: float = _f(12.0, gt=0, hi=MAX_PX)
    gate_sigma: float = _f(4.0, gt=0, hi=100)  # Mahalanobis gate, in standard deviations
    meas_sigma_px: float = _f(0.4, gt=0, hi=MAX_PX)  # measurement noise of u and dl
    accel_sigma_px_s2: float = _f(150.0, gt=0, hi=1e7)  # process noise: image acceleration
    use_commanded_rate: bool = _f(True)  # predict the image shift of a body/servo turn


# --------------------------------------------------------------------------- hardware
@dataclass
class ServoConfig:
    """The pan servo (drivers/servo): protocol by name, serial port, mapping to eps_s."""

    protocol: str = _f("sim", choices=("sim", "dynamixel2", "maestro"))
    port: str = _f("/dev/ttyUSB0")
    baudrate: int = _f(57600, gt=0, hi=100_000_000)
    id: int = _f(1, lo=0, hi=252)  # Dynamixel ID, or Maestro channel
    zero_offset_deg: float = _f(180.0, lo=-360, hi=360)  # device angle at eps_s = 0 (Dynamixel 2048 = 180)
    direction: int = _f(1, choices=None)  # +1: the device's positive turn is eps_s > 0 (left)
    min_deg: float = _f(-95.0, lo=-180, hi=180)  # limits in eps_s
    max_deg: float = _f(95.0, lo=-180, hi=180)
    speed_deg_s: float = _f(180.0, gt=0, hi=MAX_RATE_DEG_S)
    # per attempt; a dead servo is known after (retries + 1) x this (a write may take 0.5 s)
    timeout_s: float = _f(0.03, gt=0, hi=60)
    retries: int = _f(2, lo=0, hi=10)
    # Dynamixel: a servo in alarm (hardware error, torque cleared) is rebooted (0x08) at start and in
    # `vdock hw check`; false: it is reported and must be power-cycled
    reboot_on_error: bool = _f(False)
    maestro_center_us: float = _f(1500.0, gt=0, hi=10000)  # pulse at eps_s = 0
    maestro_us_per_deg: float = _f(10.0, gt=0, hi=1000)

    def validate(self, prefix: str, src) -> None:
        if self.direction not in (-1, 1):
            raise ConfigError(f"{prefix}.direction", f"must be 1 or -1, got {self.direction}", src)
        if self.min_deg >= self.max_deg:
            raise ConfigError(f"{prefix}.min_deg", f"must be below max_deg ({self.max_deg})", src)


@dataclass
class BaseConfig:
    """The mobile base over CAN (drivers/base): protocol by name, python-can bus."""

    protocol: str = _f("sim", choices=("sim", "agilex", "dbc"))
    interface: str = _f("socketcan")  # python-can interface name ("virtual" in tests)
    channel: str = _f("can0")
    bitrate: int = _f(500000, gt=0, hi=20_000_000)
    command_period_s: float = _f(0.02, gt=0, hi=1)  # AgileX expects 0x111 at 50 Hz
    # the periodic command goes to zero when send() has been quiet this long (a stalled loop), and
    # stops after zero_hold_s of zeros; well under the AgileX base's own 500 ms timeout
    send_deadline_s: float = _f(0.2, gt=0, hi=0.45)
    zero_hold_s: float = _f(0.5, lo=0, hi=3600)
    # AgileX: which fault/warning map reads 0x211's error bytes (agilex_errors.py)
    model: str = _f("scout", choices=("scout", "tracer", "bunker", "hunter"))
    # AgileX: clear latched faults with 0x441 (the model's "clear all" code) when the base reports one
    clear_errors: bool = _f(False)
    dbc_file: Optional[str] = _f(None)  # protocol dbc: the user's DBC file
    # protocol dbc: which message/signal carries what ("Message.Signal"), and scales to cm/s, rad/s
    cmd_v_signal: str = _f("")
    cmd_w_signal: str = _f("")
    fb_v_signal: str = _f("")
    fb_w_signal: str = _f("")
    estop_signal: str = _f("")
    contact_signal: str = _f("")  # docking contact / charging ("none": the base has none)
    v_scale_cm_s: float = _f(100.0, gt=0, hi=1e6)  # signal value (physical, after the DBC's scaling) -> cm/s
    w_scale_rad_s: float = _f(1.0, gt=0, hi=1e6)


@dataclass
class RuntimeConfig:
    """The real-time loop (vdock run) and its watchdogs."""

    rate_hz: float = _f(10.0, gt=0, hi=200)  # the paper's dT = 0.1 s
    frame_timeout_s: float = _f(0.12, gt=0, hi=3600)  # no fresh frame for this long: stop
    feedback_timeout_s: float = _f(0.12, gt=0, hi=3600)  # base feedback silent this long: stop
    on_fault: str = _f("wait", choices=("wait", "exit"))  # resume when healthy, or exit
    resume_after_s: float = _f(0.5, gt=0, hi=MAX_DURATION_S)  # healthy this long before resuming
    fault_exit_s: float = _f(10.0, gt=0, hi=MAX_DURATION_S)  # with on_fault wait: give up after this long unhealthy


@dataclass
class ServeConfig:
    """``vdock serve``: the control API and the browser console."""

    bind: str = _f("127.0.0.1:8080")  # HOST:PORT; a non-loopback HOST needs a token
    token: Optional[str] = _f(None)  # or the environment's VDOCK_SERVE_TOKEN; at least 16 characters
    # a docking stops when no client has polled for this long
    deadman_s: Optional[float] = _f(None, gt=0, hi=MAX_DURATION_S)
    motion_rate_per_s: float = _f(2.0, gt=0, hi=1000)  # dock, undock and cancel requests (stop is never limited)
    motion_burst: int = _f(5, lo=1, hi=1000)
    max_stream_clients: int = _f(32, lo=1, hi=1000)  # status and camera streams at once


# --------------------------------------------------------------------------- sim
MAX_SIM_CYCLES = 200_000  # a run longer than this would hold its whole log in memory for nothing
MAX_SIM_SUBSTEPS = 20_000_000  # quadrature points of a whole run: beyond, a run takes minutes


@dataclass
class SimConfig:
    """Pose refresher (eq. 8-10) and the simulated world."""

    dt_s: float = _f(0.1, lo=0.005, hi=1.0)  # the paper's Delta T
    t_v_s: float = _f(0.1, gt=0, hi=100)  # T_v
    t_w_s: float = _f(0.1, gt=0, hi=100)  # T_w
    substeps: int = _f(20, lo=1, hi=10000)  # quadrature points per cycle for eq. (9)
    t_max_s: float = _f(300.0, gt=0, hi=MAX_DURATION_S)
    # the rendered camera's real light (sim/real_light.py): a printed marker under room light seen
    # by a real camera, 0 (ideal colours, the simple nuisances) to 1 (at least as harsh as a
    # faded print, a 2700 K lamp balanced only partly, half exposure, shade, glare, blur, noise, JPEG)
    real_light: float = _f(0.0, lo=0, hi=1)
    # contact (docked) when the robot origin reaches this y_g
    park_line_y_cm: float = _f(0.0, lo=-COORD_LIMIT_CM, hi=COORD_LIMIT_CM)
    # outside it, y_g = park line is the mother's hull
    entrance_half_width_cm: float = _f(15.0, gt=0, hi=COORD_LIMIT_CM)
    contact_lateral_cm: float = _f(3.0, gt=0, hi=COORD_LIMIT_CM)  # the charging contact closes only this well aligned
    contact_heading_deg: float = _f(10.0, gt=0, hi=180)
    # past the park line, deeper than this: inside the mother robot
    dock_depth_cm: float = _f(5.0, gt=0, hi=COORD_LIMIT_CM)

    def validate(self, prefix: str, src) -> None:
        if self.t_max_s / self.dt_s > MAX_SIM_CYCLES:
            raise ConfigError(f"{prefix}.t_max_s", f"t_max_s / dt_s is {self.t_max_s / self.dt_s:.0f} cycles, "
                                                   f"more than {MAX_SIM_CYCLES}", src)
        if self.t_max_s / self.dt_s * self.substeps > MAX_SIM_SUBSTEPS:
            raise ConfigError(f"{prefix}.substeps", f"{self.substeps} per cycle over {self.t_max_s / self.dt_s:.0f} "
                                                    f"cycles is more than {MAX_SIM_SUBSTEPS:.0e} steps", src)


@dataclass
class Config:
    camera: CameraConfig = field(default_factory=CameraConfig)
    benchmark: BenchmarkConfig = field(default_factory=BenchmarkConfig)
    decision: DecisionConfig = field(default_factory=DecisionConfig)
    failure: FailureConfig = field(default_factory=FailureConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    base: BaseConfig = field(default_factory=BaseConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    serve: ServeConfig = field(default_factory=ServeConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    def validate(self, prefix: str, src) -> None:
        if self.base.protocol != "sim" and self.base.send_deadline_s < 1.5 / self.runtime.rate_hz:
            raise ConfigError("base.send_deadline_s", f"must be at least 1.5 loop periods "
                              f"({1.5 / self.runtime.rate_hz:.3f} s at runtime.rate_hz {self.runtime.rate_hz:g})", src)


# --------------------------------------------------------------------------- loading
def _is_optional(tp: Any) -> tuple[bool, Any]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return True, args[0]
    return False, tp


def _check_range(key: str, value: float, meta: dict, src: str | None) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(key, f"must be finite, got {value}", src)
    lo, hi, gt = meta.get("lo"), meta.get("hi"), meta.get("gt")
    if lo is not None and value < lo:
        raise ConfigError(key, f"must be >= {lo}, got {value}", src)
    if gt is not None and value <= gt:
        raise ConfigError(key, f"must be > {gt}, got {value}", src)
    if hi is not None and value > hi:
        raise ConfigError(key, f"must be <= {hi}, got {value}", src)


def _coerce(key: str, tp: Any, value: Any, meta: dict, src: str | None) -> Any:
    optional, tp = _is_optional(tp)
    if value is None:
        if optional:
            return None
        raise ConfigError(key, "must not be null", src)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(key, f"expected a mapping, got {type(value).__name__}", src)
        return _build(tp, value, key, src, None)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, f"expected true or false, got {yamlfile.brief(value)}", src)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"expected an integer, got {yamlfile.brief(value)}", src)
        _check_range(key, value, meta, src)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(key, f"expected a number, got {yamlfile.brief(value)}", src)
        value = float(value)
        _check_range(key, value, meta, src)
        return value
    if tp is str:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = str(value)
        if not isinstance(value, str):
            raise ConfigError(key, f"expected a string, got {yamlfile.brief(value)}", src)
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(key, f"must be one of {', '.join(choices)}, got {yamlfile.brief(value)}", src)
        return value
    if tp is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"expected a list, got {yamlfile.brief(value)}", src)
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise ConfigError(key, f"expected {n} numbers, got {len(value)}", src)
        out = []
        for i, item in enumerate(value):
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise ConfigError(f"{key}[{i}]", f"expected a number, got {yamlfile.brief(item)}", src)
            _check_range(f"{key}[{i}]", float(item), meta, src)
            out.append(float(item))
        return out
    if tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(key, f"expected a mapping, got {yamlfile.brief(value)}", src)
        return dict(value)
    raise ConfigError(key, f"unsupported type {tp}", src)  # pragma: no cover - schema bug


def _build(cls: type, data: dict, prefix: str, src: str | None, base: Any) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            key = f"{prefix}.{k}" if prefix else str(k)
            raise ConfigError(key, f"unknown key (known: {', '.join(names)})", src)
    obj = base if base is not None else cls()
    for name, f in names.items():
        if name not in data:
            continue
        key = f"{prefix}.{name}" if prefix else name
        tp = hints[name]
        current = getattr(obj, name)
        if dataclasses.is_dataclass(current) and isinstance(data[name], dict):
            _build(type(current), data[name], key, src, current)
        else:
            setattr(obj, name, _coerce(key, tp, data[name], dict(f.metadata), src))
    derive = getattr(obj, "derive_from", None)
    if callable(derive):
        derive(set(data))
    check = getattr(obj, "validate", None)
    if callable(check):
        check(prefix, src)
    return obj


def from_dict(data: dict | None, base: Config | None = None, source: str | None = None) -> Config:
    """Overlay ``data`` on ``base`` (default: the built-in config) and validate."""
    cfg = base if base is not None else Config()
    if data is None:
        return cfg
    if not isinstance(data, dict):
        raise ConfigError("(top level)", f"expected a mapping, got {type(data).__name__}", source)
    return _build(Config, data, "", source, cfg)


def load(path: str | Path | None = None) -> Config:
    """Load the built-in defaults, overlaid by the YAML file ``path`` if given."""
    cfg = Config()
    if path is None:
        return cfg
    if not str(path).strip():  # Path("") is the current folder
        raise ConfigError("(file)", "empty path")
    p = Path(path)
    try:
        text = yamlfile.read_text(p)
    except FileNotFoundError:
        raise ConfigError("(file)", "no such file", str(p)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("(file)", f"cannot read: {exc.__class__.__name__}", str(p)) from None
    except yamlfile.YamlProblem as exc:
        raise ConfigError("(file)", str(exc), str(p)) from None
    try:
        data = yamlfile.parse(text)
    except yamlfile.YamlProblem as exc:
        raise ConfigError("(yaml)", str(exc), str(p)) from None
    return overlay(data, cfg, str(p), p.parent)


def overlay(data: dict | None, base: Config, source: str, base_dir: Path) -> Config:
    """:func:`from_dict`, and the files ``data`` names read as a config file's are: a
    ``camera.calibration_file`` it sets is checked and applied, a ``base.dbc_file`` it sets is
    taken relative to ``base_dir`` (a config file's folder; the current one for ``--set``)."""
    cfg = from_dict(data, base, source)
    if not isinstance(data, dict):
        return cfg
    for section, key in (("camera", "calibration_file"), ("base", "dbc_file")):
        given = data.get(section)
        if isinstance(given, dict) and given.get(key) is not None and not str(given[key]).strip():
            raise ConfigError(f"{section}.{key}", "empty path (null for none)", source)
    if isinstance(data.get("camera"), dict) and "calibration_file" in data["camera"]:
        _apply_calibration_file(cfg, base_dir, source)
    if isinstance(data.get("base"), dict) and data["base"].get("dbc_file"):  # like camera.calibration_file
        cfg.base.dbc_file = str(_beside(base_dir, cfg.base.dbc_file))
    return cfg


def _beside(base_dir: Path, name: str) -> Path:
    path = Path(name).expanduser()
    return path if path.is_absolute() else base_dir / path


# camera_info field -> the camera key it sets
_CAMERA_INFO_KEYS = {"width_px": "image_width", "height_px": "image_height", "kx_px": "camera_matrix fx",
                     "ky_px": "camera_matrix fy", "u0_px": "camera_matrix cx", "v0_px": "camera_matrix cy",
                     "distortion": "distortion_coefficients"}


def _apply_calibration_file(cfg: Config, base_dir: Path, src: str | None = None) -> None:
    """Read the ROS camera_info file and check its values with the camera schema."""
    if not cfg.camera.calibration_file:
        return
    from vdock.calibration.camera_info import read_camera_info

    path = _beside(base_dir, cfg.camera.calibration_file)
    try:
        info = read_camera_info(path)
    except ConfigError as exc:  # said with the config (or --set) that named the file
        raise ConfigError(exc.key, exc.reason, src) from None
    K = info.K
    values = {"width_px": info.width, "height_px": info.height, "kx_px": float(K[0, 0]), "ky_px": float(K[1, 1]),
              "u0_px": float(K[0, 2]), "v0_px": float(K[1, 2]),
              "distortion": [float(x) for x in (list(info.dist.ravel()) + [0.0] * 5)[:5]]}
    try:
        _build(CameraConfig, values, "camera", src, cfg.camera)
    except ConfigError as exc:
        name = _CAMERA_INFO_KEYS.get(exc.key.split(".", 1)[1].split("[")[0], exc.key)
        raise ConfigError("camera.calibration_file", f"{path}: {name}: {exc.reason}", src) from None


def to_dict(cfg: Any) -> Any:
    return dataclasses.asdict(cfg)


def dump_yaml(cfg: Config) -> str:
    """The config as YAML, with ``serve.token`` masked: it goes to screens and recordings."""
    d = to_dict(cfg)
    if d["serve"]["token"] is not None:
        d["serve"]["token"] = "(set, not shown)"
    return yaml.safe_dump(d, sort_keys=False, default_flow_style=None)
