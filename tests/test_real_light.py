"""The real-light camera model: seeded, the compiled pass equal to the numpy formulas it replaced,
the noise of the stated size, JPEG where it is kept identical to a whole-frame JPEG."""

import math

import cv2
import numpy as np
import pytest

from vdock.sim.light_kernels import ENCODE_MAX, add_noise, curves, decode, encode, expose, noise_bank
from vdock.sim.nuisance import Nuisance, box_kernel
from vdock.sim.real_light import DEFOCUS_CUT, SiteCamera, defocus_taps, jpeg_box
from vdock.sim.renderer import Renderer

_ONE = np.ones(1, np.float32)


def _srgb_decode(img):
    u = img.astype(np.float64) / 255.0
    return np.where(u <= 0.04045, u / 12.92, ((u + 0.055) / 1.055) ** 2.4)


def _srgb_encode(lin):
    x = np.clip(lin, 0.0, 1.0)
    return 255.0 * np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _scene(cfg, seed=3):
    r = Renderer(cfg, seed=seed, clutter=120)
    return r.render_layers(40.0, -160.0, math.atan2(160, -40) + 0.1, 0.0)


def test_a_seed_gives_the_same_frames(cfg):
    cfg.sim.real_light = 1.0

    def frames(seed):
        site = SiteCamera.of(cfg, seed)
        r = Renderer(site.cfg, seed=seed, clutter=120)
        return [r.render(30.0 + 10 * k, -150.0, math.atan2(150, -30), 0.0, light=site.light) for k in range(4)]

    a, b, c = frames(7), frames(7), frames(8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not any(np.array_equal(x, y) for x, y in zip(a, c))
    assert not np.array_equal(a[0], a[1])


def test_curves_follow_srgb():
    zb, za, dc, ec = curves()
    levels = np.arange(256)
    got = np.array([decode(np.uint8(v), zb, za, dc) for v in levels])
    assert np.abs(got - _srgb_decode(levels)).max() < 1e-5
    x = np.linspace(0.0, 1.0, 20001, dtype=np.float32)
    enc = np.array([encode(v, ec) for v in x])
    assert np.abs(enc - np.minimum(_srgb_encode(x.astype(np.float64)) + 0.5, 255)).max() < 0.022
    exact = np.floor(_srgb_encode(x.astype(np.float64)) + 0.5)
    assert np.abs(np.floor(enc) - exact).max() <= 1
    assert np.mean(np.floor(enc) != exact) < 6e-3  # only where the curve is within 0.021 of a half level


def test_the_encode_stays_below_256_so_truncation_is_its_clip():
    """The sensor pass stores int(curve + 0.5) unclipped: the polynomial must stay below 256."""
    ec = curves()[3]
    t = np.linspace(0.0031308 ** 0.5, 1.0, 100001)
    top = np.polyval(ec.astype(np.float64), t).max()
    assert math.floor(top) == 255 and abs(top - ENCODE_MAX) < 1e-4  # full scale is level 255, no more


@pytest.mark.parametrize("sigma", [0.2, 0.25, 0.3, 0.45, 0.52, 0.6, 0.8, 0.81, 0.9])
def test_defocus_taps_leave_out_less_than_their_cut(sigma):
    """The short kernel blurs a black-to-white edge (255 levels) as OpenCV's full 4-sigma one does,
    to within DEFOCUS_CUT x 255 (0.26) of a level, and no tap more is kept than that needs."""
    full = cv2.getGaussianKernel(2 * math.ceil(4 * sigma) + 1, sigma, cv2.CV_64F)[:, 0]
    short = defocus_taps(sigma)
    assert short.dtype == np.float32 and abs(short.sum() - 1) < 1e-6 and len(short) % 2 == 1
    edge = np.r_[np.zeros(20), np.full(20, 255.0)]
    a = np.convolve(edge, full, "same")[8:32]
    b = np.convolve(edge, short.astype(np.float64), "same")[8:32]
    assert np.abs(a - b).max() <= DEFOCUS_CUT * 255
    r, R = len(short) // 2, len(full) // 2
    if r < R:  # one tap fewer on each side would leave out the cut or more
        assert 1 - full[R - r + 1:R + r].sum() >= DEFOCUS_CUT if r > 0 else True
    assert 1 - full[R - r:R + r + 1].sum() < DEFOCUS_CUT


@pytest.mark.parametrize("case", ["plain", "shadow", "shadow-rows", "shadow-left", "shadow-right", "highlight",
                                  "blur", "blur3", "blur5", "blur15", "defocus", "defocus3", "defocus5", "defocus9",
                                  "blur3+defocus3", "blur3+defocus5", "all"])
def test_one_pass_matches_the_numpy_formulas(cfg, case):
    """Noise off: the compiled pass gives, to one level, what decode, vignette x shadow gain,
    channel gains, the highlight, cv2.filter2D's box, cv2.GaussianBlur and encode give; with
    hard stripes at the frame's left and right edges, where the border rules act."""
    img, alpha = _scene(cfg)
    img[:, [0, 3, 637]] = 255
    img[:, [1, 2, 638, 639]] = 0
    h, w = img.shape[:2]
    cg = np.array([0.9, 1.0, 1.15], np.float32)
    vig = 0.3
    shadow = np.array([1.0, 1.0, 0.0, 1.0, 0.0, 0.0])
    blob = np.zeros(4)
    box, taps = _ONE, _ONE
    if case in ("shadow", "all"):
        shadow = np.array([0.45, math.cos(2.0), math.sin(2.0), 17.0, 300.0, 210.0])
    # the smoothstep is worked out only near the shadow's edge: an edge along the rows (no x
    # term), a sharp one near the left side, and one that reaches past the right side
    if case == "shadow-rows":
        shadow = np.array([0.45, math.cos(math.pi / 2), 1.0, 40.0, 300.0, 210.0])
    if case == "shadow-left":
        shadow = np.array([0.45, -1.0, 0.0, 4.0, 20.0, 210.0])
    if case == "shadow-right":
        shadow = np.array([0.45, math.cos(0.3), math.sin(0.3), 60.0, 630.0, 210.0])
    if case in ("highlight", "all"):
        ys, xs = np.nonzero(alpha > 0.5)
        blob = np.array([0.4, float(xs[len(xs) // 2]), float(ys[len(xs) // 2]), 9.0])
    # 7 taps or fewer are summed in registers, longer filters tap by tap: both are checked
    if case in ("blur", "all"):
        box = box_kernel(6.3)[0]
    # a short blur and the defocus are one kernel of up to 7 taps, two passes at the frame's edges
    if "+" in case:
        box = box_kernel(2.6)[0]
        case = case.split("+")[1]
    if case in ("blur3", "blur5", "blur15"):
        box = box_kernel({"blur3": 2.6, "blur5": 4.2, "blur15": 15.0}[case])[0]
        assert len(box) == int(case[4:])
    if case in ("defocus", "all"):
        taps = cv2.getGaussianKernel(7, 0.8, cv2.CV_32F)[:, 0]
    if case in ("defocus3", "defocus5", "defocus9"):
        n = int(case[-1])
        taps = cv2.getGaussianKernel(n, {3: 0.3, 5: 0.6, 9: 1.1}[n], cv2.CV_32F)[:, 0]
    got = expose(img.reshape(h, -1), curves(), cg, vig, shadow, blob, alpha, 0, 0, box, taps, noise_bank(), 1,
                 1e-12, 0.0).reshape(h, w, 3)

    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    gain = 1.0 - vig * r2
    if shadow[0] < 1:
        t = np.clip(0.5 + ((xx - shadow[4]) * shadow[1] + (yy - shadow[5]) * shadow[2]) / shadow[3], 0, 1)
        gain *= 1.0 - (1.0 - shadow[0]) * t * t * (3 - 2 * t)
    lin = _srgb_decode(img) * gain[:, :, None] * cg[None, None, :]
    if blob[0] > 0:
        lin += (blob[0] * np.exp(-((xx - blob[1]) ** 2 + (yy - blob[2]) ** 2) / (2 * blob[3] ** 2))
                * (np.abs(xx - blob[1]) <= 3 * blob[3] + 1) * (np.abs(yy - blob[2]) <= 3 * blob[3] + 1) * alpha)[:, :, None]
    lin = lin.astype(np.float32)
    if len(box) > 1:
        lin = cv2.filter2D(lin, -1, box[None, :], borderType=cv2.BORDER_REPLICATE)
    if len(taps) > 1:
        lin = cv2.sepFilter2D(lin, -1, taps, taps, borderType=cv2.BORDER_REFLECT_101)
    want = np.floor(_srgb_encode(lin.astype(np.float64)) + 0.5)
    assert np.abs(got.astype(float) - want).max() <= 1


def test_noise_has_the_stated_size(cfg):
    """A flat grey scene: the frame's spread is the shot + read noise of the light's sensor."""
    level = 150
    img = np.full((480, 640, 3), level, np.uint8)
    full_well, read = 900.0, 2.0
    got = expose(img.reshape(480, -1), curves(), np.ones(3, np.float32), 0.0, np.array([1.0, 1, 0, 1, 0, 0]),
                 np.zeros(4), np.zeros((1, 1), np.float32), 0, 0, _ONE, _ONE, noise_bank(), 5,
                 1.0 / full_well, (read / 255.0) ** 2).astype(np.float64)
    x = float(_srgb_decode(np.array([level]))[0])
    sd_lin = math.sqrt(x / full_well + (read / 255.0) ** 2)
    ref = np.floor(_srgb_encode(x + sd_lin * np.random.default_rng(0).standard_normal(1_000_000)) + 0.5)
    assert got.mean() == pytest.approx(ref.mean(), abs=0.02)
    assert got.std() == pytest.approx(ref.std(), rel=0.02)
    rows = got.reshape(480, 640, 3)[:, :, 1]
    assert abs(np.corrcoef(rows[:-1].ravel(), rows[1:].ravel())[0, 1]) < 0.02  # rows read apart


def test_simple_nuisance_noise_is_seeded_and_of_its_sigma():
    img = np.full((480, 640, 3), 120, np.uint8)
    a, b, c = (Nuisance(noise_sigma=3.0, seed=s).apply(img) for s in (4, 4, 5))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    d = a.astype(np.float64) - 120
    assert abs(d.mean()) < 0.02 and d.std() == pytest.approx(math.sqrt(9.0 + 1 / 12), rel=0.03)
    flat = img.reshape(480, -1).copy()
    add_noise(flat, noise_bank(), 4, 0.0)
    assert np.array_equal(flat, img.reshape(480, -1))


@pytest.mark.parametrize("quality", [60, 90])
def test_jpeg_box_is_the_whole_frame_jpeg_there(cfg, quality):
    img, _ = _scene(cfg)
    img = np.clip(img + np.random.default_rng(0).normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    whole = cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])[1], cv2.IMREAD_COLOR)
    for box in ((101, 50, 290, 203), (0, 0, 40, 30), (610, 455, 640, 480)):
        part = img.copy()
        jpeg_box(part, quality, box)
        x0, y0, x1, y1 = box[0] // 16 * 16, box[1] // 16 * 16, -(-box[2] // 16) * 16, -(-box[3] // 16) * 16
        assert np.array_equal(part[y0:y1, x0:x1], whole[y0:y1, x0:x1])
        outside = np.ones(img.shape[:2], bool)
        outside[y0:y1, x0:x1] = False
        assert np.array_equal(part[outside], img[outside])
        assert not np.array_equal(part[y0:y1, x0:x1], img[y0:y1, x0:x1])


def test_jpeg_is_kept_to_the_print_blocks_or_the_whole_empty_frame(cfg):
    """Same draws with and without JPEG: with the print in view the frames differ only in the
    16 px blocks around it; without it, all over."""
    cfg.sim.real_light = 1.0
    site = SiteCamera.of(cfg, 4)
    r = Renderer(site.cfg, seed=4, clutter=120)
    pose = (25.0, -170.0, math.atan2(170, -25) + 0.05, 0.0)
    img, alpha = r.render_layers(*pose)
    ys, xs = np.nonzero(alpha > 0)
    seen = {"print": 0, "empty": 0}
    for k in range(12):
        for kind, a in (("print", alpha), ("empty", None)):
            la, lb = (SiteCamera.of(cfg, 4).light for _ in range(2))
            la.rng, lb.rng = np.random.default_rng(k), np.random.default_rng(k)
            with_jpeg, without = la.apply(img, a, 2.0), lb.apply(img, a, 2.0, jpeg=False)
            diff = np.any(with_jpeg != without, axis=2)
            if not diff.any():
                continue  # no JPEG drawn this frame
            seen[kind] += 1
            dy, dx = np.nonzero(diff)
            if kind == "print":
                reach = 16 + 2 + 5 + 1  # a block, the blur, the defocus
                assert dx.min() >= xs.min() - reach and dx.max() <= xs.max() + reach
                assert dy.min() >= ys.min() - reach and dy.max() <= ys.max() + reach
            else:
                assert dx.min() < 16 and dx.max() >= 624 and dy.min() < 16 and dy.max() >= 464
    assert seen["print"] >= 3 and seen["empty"] >= 3
