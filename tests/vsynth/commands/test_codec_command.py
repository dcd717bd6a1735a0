from __future__ import annotations

import numpy as np

from tools.harness.synthetic import smooth_trajectory
from vsynth.cli import main


def test_codec_rate_on_a_track(tmp_path, capsys):
    x = smooth_trajectory(3 * 0.85 ** np.arange(20), 300, rho=0.95, seed=2)
    np.savez(tmp_path / "t.npz", params=x, other=np.zeros(3))
    assert main(["codec", "rate", str(tmp_path / "t.npz"), "--bitrate", "1000"]) == 0
    out = capsys.readouterr().out
    assert "payload" in out and "bits/frame" in out
    assert main(["codec", "rate", str(tmp_path / "missing.npz")]) == 66
    np.save(tmp_path / "bad.npy", np.zeros(5))
    assert main(["codec", "rate", str(tmp_path / "bad.npy")]) == 65

