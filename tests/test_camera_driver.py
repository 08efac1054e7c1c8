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
