"""What the far end sees: the wearer's whole frame, played out without concealment.

The receive pipeline runs in-process on real UDP sockets (loopback), fed by a cheap
trajectory sender or by the real capture pipeline on the mock camera.
"""

from __future__ import annotations

import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from firmware_host.receive.sink import FrameSink
from vsynth.errors import ModelError
from vsynth.model import load_model
from vsynth.model.still import still_of

from ..harness import (
    KEY_FILE,
    TEST_KEY,
    Run,
    TrajectorySender,
    capture_config,
    free_udp_port,
    receive_config,
    wait_until,
)

REPO = __import__("pathlib").Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def still_model(box_model, grid_dir, tmp_path_factory):
    """The box model with a still of the speaker (a GRID frame and its tracked params)."""
    from vsynth.pipelines.model import still_file

    out = tmp_path_factory.mktemp("still") / "model.npz"
    clips = sorted((grid_dir / "video").glob("*.mpg"))
    still_file(box_model, out, videos=[clips[0]], float16=True)
    return out


class Frames(FrameSink):
    """Keeps every frame written."""

    def __init__(self):
        super().__init__()
        self.frames = []

    def write(self, frame):
        super().write(frame)
        self.frames.append(frame.copy())


def test_a_model_file_carries_its_still(still_model, box_model, tmp_path):
    m = load_model(still_model)
    s = still_of(m)
    assert s.image.shape == (288, 360, 3) and s.params.shape == (m.n_params,)
    assert m.model_id == load_model(box_model).model_id       # an extra: same model id
    m.extras["still_params"] = np.full(m.n_params, np.nan, np.float32)
    with pytest.raises(ModelError, match="finite"):
        still_of(m)
    m.extras["still_image"] = np.frombuffer(b"not an image", np.uint8)
    with pytest.raises(ModelError, match="not an image"):
        still_of(m)


def test_the_receiver_shows_the_models_still_with_no_configuration(still_model):
    """Before any sender, the output is the wearer's still at the output size -- not the
    mean face, not black."""
    out = Frames()
    run = Run("receive", receive_config(still_model, f"udp://@:{free_udp_port()}"),
              output=out)
    assert wait_until(lambda: out.n_frames >= 3, 10)
    run.finish()
    still = cv2.resize(still_of(load_model(still_model)).image, (180, 144),
                       interpolation=cv2.INTER_LINEAR)
    assert np.array_equal(out.frames[-1], still)


@pytest.mark.parametrize("bundle", [6, 1])
def test_a_perfect_link_conceals_nothing_after_the_first_frame(still_model, bundle):
    """HELLO's bundle sizes the jitter buffer: at the shipped bundle and at one frame a
    packet no tick after the first good one is held, interpolated, decaying or late."""
    port = free_udp_port()
    out = Frames()
    run = Run("receive", receive_config(still_model, f"udp://@:{port}"), output=out)
    tx = TrajectorySender(still_model, port, key=TEST_KEY, bundle=bundle)
    try:
        assert wait_until(lambda: run.pipe.stats["first_good_tick"] is not None, 10)
        time.sleep(3.0)
        s = run.finish()                      # the receiver stops while frames still flow
    finally:
        tx.close()
    assert s["bundle"] == bundle and run.pipe.playout.bundle == bundle
    assert run.pipe.playout.depth >= bundle + 1
    pb = s["playout"]
    assert pb["good"] >= 60
    assert pb["held"] == pb["interpolated"] == pb["decaying"] == pb["late"] == 0, pb
    # Whether this machine renders every tick in time (``render_skipped``) is CPU, not the
    # link: the far-end bench measures it (repeat_frac), a test cannot promise it.


def test_the_far_end_is_a_whole_frame_like_the_camera(still_model, grid_dir):
    """The real sender on a GRID clip at 720x576: the fresh still of the session arrives,
    coarse then sharp, and is drawn into; the received frames have no black where the
    camera has none and look like the camera's frames (PSNR-Y of the last one against the
    nearest camera frame)."""
    from vsynth.video import read_frames

    port = free_udp_port()
    out = Frames()
    run = Run("receive", receive_config(still_model, f"udp://@:{port}",
                                        output__width=360, output__height=288), output=out)
    clip = sorted((grid_dir / "video").glob("*.mpg"))[5]
    cam = f"file://{clip}?loop=1&fps=25&scale=2"
    tx = Run("capture", capture_config(still_model, cam, f"udp://127.0.0.1:{port}",
                                       link__still_rate=200000.0))
    try:
        assert wait_until(lambda: run.pipe.stats["fresh_stills"] == 2, 40)
        time.sleep(1.0)
    finally:
        tx.finish()
        s = run.finish()
    shown = out.frames[s["first_good_tick"]:]
    grey = np.stack([cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in shown])
    assert (grey < 16).mean() < 0.01                    # GRID's frames have no black
    camera = read_frames(clip)                          # 360x288: the output's size

    def psnr_y(a, b):
        ya, yb = (cv2.cvtColor(x, cv2.COLOR_BGR2YUV)[..., 0].astype(float) for x in (a, b))
        return 10 * np.log10(255 ** 2 / np.mean((ya - yb) ** 2))

    assert max(psnr_y(out.frames[-2], c) for c in camera) > 28.0


def test_the_head_region_moves_with_the_pose(still_model):
    """Moving the face's pose moves the still's head (hair, ears) with it."""
    from vsynth.render import Renderer
    from vsynth.render.head import MovingHead

    model = load_model(still_model)
    still = still_of(model)
    head = MovingHead(Renderer(model, (288, 360), still.image), still.params)
    moved = still.params.copy()
    moved[2] += 12.0                                     # 12 px to the right
    a = cv2.cvtColor(head.frame(still.params), cv2.COLOR_BGR2GRAY).astype(np.float32)
    b = cv2.cvtColor(head.frame(moved), cv2.COLOR_BGR2GRAY).astype(np.float32)
    pts = model.landmarks(still.params)
    y0 = int(pts[17:27, 1].min())                        # the hair, above the brows
    top = slice(max(0, y0 - 60), y0)
    x = slice(int(pts[0, 0]) - 20, int(pts[16, 0]) + 20)
    (dx, dy), _ = cv2.phaseCorrelate(a[top, x], b[top, x])
    assert abs(dx - 12.0) < 2.0 and abs(dy) < 2.0
    bottom = slice(280, 288)                             # the shoulders stay
    assert np.abs(a[bottom] - b[bottom]).mean() < 1.0


def test_an_impossible_playout_depth_is_exit_78(still_model, tmp_path):
    """A fixed depth that cannot hold the sender's bundle ends the service as a
    configuration error, naming the key."""
    port = free_udp_port()
    cfg = tmp_path / "r.toml"
    cfg.write_text(f'[link]\nurl = "udp://@:{port}"\nkey_file = "{KEY_FILE}"\n'
                   f'[model]\npath = "{still_model}"\n[playout]\ndepth = 4\n')
    p = subprocess.Popen([sys.executable, "-m", "firmware_host.receive", "-c", str(cfg)],
                         cwd=REPO, stderr=subprocess.PIPE, text=True)
    time.sleep(2.0)
    tx = TrajectorySender(still_model, port, key=TEST_KEY, bundle=6)
    try:
        err = p.communicate(timeout=30)[1]
    finally:
        tx.close()
    assert p.returncode == 78, err
    assert "playout.depth = 4 cannot play packets of 6 frames" in err
    cfg.write_text(f'[link]\nurl = "udp://@:{port}"\nkey_file = "{KEY_FILE}"\n'
                   '[playout]\ndepth = 1000\n')
    r = subprocess.run([sys.executable, "-m", "firmware_host.receive", "-c", str(cfg),
                        "--check-config"], cwd=REPO, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 78 and "playout.depth" in r.stderr
