import math
import time

from vdock.drivers.camera.opencv_camera import OpenCVCamera
from vdock.sim.renderer import Renderer
from vdock.sim.rendered_source import VideoOut


def test_video_file_newest_frame_and_end(cfg, tmp_path):
    p = tmp_path / "v.avi"
    out = VideoOut(p, (640, 480), 30)
    r = Renderer(cfg)
    for k in range(20):
        out.write(r.render(0, -100 + 2 * k, math.pi / 2, 0))
    for _ in range(10):
        out.write(r.render(0, -60, math.pi / 2, 0))  # a frozen tail
    out.close()
    cam = OpenCVCamera(cfg.camera, str(p), realtime_file=False)
    first = cam.wait_first()
    assert first.image.shape == (480, 640, 3) and first.seq >= 1
    t_end = time.monotonic() + 5
    while not cam.ended and time.monotonic() < t_end:
        time.sleep(0.01)
    last = cam.latest()
    assert cam.ended and last.seq == 30 and last.stamp_s >= first.stamp_s  # only the newest is kept
    assert cam.frozen_count >= 5  # identical frames are flagged
    cam.close()


def test_missing_camera(cfg):
    import pytest

    from vdock.drivers.interfaces import DeviceError
    with pytest.raises(DeviceError, match="cannot open"):
        OpenCVCamera(cfg.camera, "/nonexistent/video.mp4")


class UvcLike:
    """A capture's property interface as a UVC camera on V4L2 answers it: exposure in 100 us steps
    clamped to 3-2047, auto exposure 1 (manual) or 3, white balance only with auto white balance off,
    no gain control at all."""

    def __init__(self):
        import cv2
        self.cv2 = cv2
        self.props = {cv2.CAP_PROP_AUTO_EXPOSURE: 3.0, cv2.CAP_PROP_EXPOSURE: 156.0, cv2.CAP_PROP_AUTO_WB: 1.0,
                      cv2.CAP_PROP_WB_TEMPERATURE: 4600.0}
        self.calls = []

    def set(self, prop, value):
        self.calls.append(prop)
        cv2 = self.cv2
        if prop not in self.props:
            return False
        if prop == cv2.CAP_PROP_AUTO_EXPOSURE and value not in (1.0, 3.0):
            return False
        if prop == cv2.CAP_PROP_EXPOSURE:
            value = float(min(2047, max(3, round(value))))
        if prop == cv2.CAP_PROP_WB_TEMPERATURE and self.props[cv2.CAP_PROP_AUTO_WB]:
            return True  # said yes, kept its own value
        self.props[prop] = value
        return True

    def get(self, prop):
        return self.props.get(prop, -1.0)


def test_controls_report_accepted_adjusted_and_ignored(cfg):
    import cv2

    from vdock.drivers.camera.controls import apply_controls, report
    cam = UvcLike()
    cfg.camera.exposure, cfg.camera.gain, cfg.camera.white_balance_k = 5000.0, 8.0, 5000.0
    res = apply_controls(cam, cfg.camera, "V4L2")
    assert report(res) == ("auto exposure off accepted, exposure 5000 adjusted to 2047, gain 8 ignored, "
                           "auto white balance off accepted, white balance 5000 K accepted")
    assert cam.calls.index(cv2.CAP_PROP_AUTO_EXPOSURE) < cam.calls.index(cv2.CAP_PROP_EXPOSURE)  # auto off first
    # lock_auto keeps what the camera settled on; a backend other than V4L2 is asked with 0.25 for "manual"
    cam = UvcLike()
    cfg.camera.exposure = cfg.camera.gain = cfg.camera.white_balance_k = None
    cfg.camera.lock_auto = True
    assert report(apply_controls(cam, cfg.camera, "V4L2")) == (
        "auto exposure off accepted, exposure 156 accepted, auto white balance off accepted, "
        "white balance 4600 K accepted")
    assert report(apply_controls(UvcLike(), cfg.camera, "DSHOW")).startswith("auto exposure off ignored")
    cfg.camera.lock_auto = False
    assert apply_controls(UvcLike(), cfg.camera, "V4L2") == []  # nothing asked: the camera is left alone


def test_a_video_file_ignores_every_control(cfg, tmp_path):
    import cv2
    import numpy as np

    p = tmp_path / "w.avi"
    w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for k in range(5):
        w.write(np.full((480, 640, 3), 40 * k, np.uint8))
    w.release()
    cfg.camera.exposure, cfg.camera.gain, cfg.camera.white_balance_k = 100.0, 2.0, 4500.0
    cam = OpenCVCamera(cfg.camera, str(p), realtime_file=False)
    try:
        assert [r.outcome for r in cam.controls] == ["ignored"] * 5
        assert "exposure 100 ignored" in cam.describe()
    finally:
        cam.close()


class FormatLike:
    """A capture's pixel-format property as a UVC webcam on V4L2 answers it: MJPG by default,
    YUYV taken, any other format said yes to and not taken."""

    def __init__(self, takes=("MJPG", "YUYV"), refuses=False):
        import cv2
        self.cv2, self.takes, self.refuses = cv2, takes, refuses
        self.fourcc = float(cv2.VideoWriter_fourcc(*"MJPG"))

    def set(self, prop, value):
        if prop != self.cv2.CAP_PROP_FOURCC or self.refuses:
            return False
        n = int(value)
        if "".join(chr((n >> (8 * k)) & 0xFF) for k in range(4)) in self.takes:
            self.fourcc = value
        return True

    def get(self, prop):
        return self.fourcc if prop == self.cv2.CAP_PROP_FOURCC else -1.0


def test_the_pixel_format_is_asked_for_and_reported(cfg):
    """``camera.pixel_format``: YUYV taken is accepted, a format the camera keeps its MJPG for is
    reported adjusted, one a backend refuses ignored; unset, the camera is not asked."""
    from vdock.drivers.camera.controls import apply_format, fourcc_text, report

    cfg.camera.pixel_format = "YUYV"
    cam = FormatLike()
    assert report(apply_format(cam, cfg.camera)) == "pixel format YUYV accepted"
    assert fourcc_text(cam.fourcc) == "YUYV"
    cfg.camera.pixel_format = "NV12"
    assert report(apply_format(FormatLike(), cfg.camera)) == "pixel format NV12 adjusted to MJPG"
    assert report(apply_format(FormatLike(refuses=True), cfg.camera)) == "pixel format NV12 ignored"
    cfg.camera.pixel_format = None
    assert apply_format(FormatLike(), cfg.camera) == []
    assert fourcc_text(0.0) == "" and fourcc_text(-1.0) == "" and fourcc_text(float("nan")) == ""


def test_a_video_file_ignores_the_pixel_format(cfg, tmp_path):
    """A recorded video's format is its own: asking for YUYV is reported ignored (or adjusted to
    the file's codec), and the frames still come."""
    import cv2
    import numpy as np

    p = tmp_path / "w.avi"
    w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for k in range(3):
        w.write(np.full((480, 640, 3), 60 * k, np.uint8))
    w.release()
    cfg.camera.pixel_format = "YUYV"
    cam = OpenCVCamera(cfg.camera, str(p), realtime_file=False)
    try:
        assert cam.controls[0].name == "pixel format YUYV" and cam.controls[0].outcome != "accepted"
        assert "pixel format YUYV" in cam.describe() and cam.wait_first().image.shape == (480, 640, 3)
    finally:
        cam.close()


def _grey_sequence(tmp_path, n=5):
    """A real capture of grey frames: a PNG sequence read with OpenCV's RGB conversion off, as a
    monochrome camera or a GREY / Y16 pixel format delivers them."""
    import cv2
    import numpy as np
    for k in range(n):
        cv2.imwrite(str(tmp_path / f"g_{k:03d}.png"), np.full((48, 64), 100 + k, np.uint8))
    cap = cv2.VideoCapture(str(tmp_path / "g_%03d.png"))
    cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
    return cap


def test_frames_that_cannot_show_colour_are_refused_by_name(tmp_path):
    import numpy as np

    from vdock.drivers.camera.opencv_camera import as_bgr
    ok, grey = _grey_sequence(tmp_path).read()
    assert ok and grey.shape == (48, 64)
    img, why = as_bgr(grey)
    assert img is None and "frames are 48x64, not colour" in why
    img, why = as_bgr(np.zeros((48, 64, 3), np.uint16))
    assert img is None and "uint16" in why
    bgra = np.dstack([np.full((48, 64), c, np.uint8) for c in (10, 20, 30, 255)])
    img, why = as_bgr(bgra)
    assert why == "" and img.shape == (48, 64, 3) and img[0, 0].tolist() == [10, 20, 30]
    bgr = np.zeros((48, 64, 3), np.uint8)
    assert as_bgr(bgr)[0] is bgr


def test_a_grey_camera_ends_its_stream_with_the_reason(cfg, tmp_path, monkeypatch):
    """The capture thread stops at the first grey frame; wait_first and the runtime's health say why
    (the detector would otherwise fail on the frame inside the loop)."""
    import pytest

    import vdock.drivers.camera.opencv_camera as oc
    from vdock.drivers.interfaces import DeviceError
    monkeypatch.setattr(oc, "_open", lambda source, c: (_grey_sequence(tmp_path), []))
    cam = oc.OpenCVCamera(cfg.camera, str(tmp_path / "g_%03d.png"), realtime_file=False)
    with pytest.raises(DeviceError, match="frames are 48x64, not colour"):
        cam.wait_first(2.0)
    assert cam.ended and cam.latest() is None
    cam.close()
