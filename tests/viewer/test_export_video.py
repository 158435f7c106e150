"""`rolldeck export-video`: decoded back with OpenCV, frame for frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from analysis import imaging
from analysis.replay import open_episode
from pipelines.cli import main

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"


def _decode(path: Path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            return frames
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))


@pytest.mark.parametrize("suffix", [".mp4", ".webm"])
def test_every_step_is_a_frame_showing_the_recorded_image(
    suffix: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    episode = RECORDINGS / "pour" / "episode_0000.mcap"
    out = tmp_path / f"top{suffix}"
    assert main(["export-video", str(episode), "-o", str(out), "--camera", "top", "--scale", "4"]) == 0
    assert "101 frames" in capsys.readouterr().out
    frames = _decode(out)
    with open_episode(episode) as ep:
        assert len(frames) == ep.num_steps == 101
        for step in (0, 50, 100):
            want = imaging.upscale(ep.frame("top", step=step).rgb, 4).astype(np.float64)
            assert frames[step].shape == want.shape == (192, 192, 3)
            error = np.abs(frames[step] - want).mean()
            other = np.abs(frames[step] - imaging.upscale(ep.frame("top", step=100 - step if step != 50 else 0).rgb,
                                                            4)).mean()  # fmt: skip
            assert error < 12 and error < other, (step, error, other)  # mp4v/VP8 are lossy; the step's own image


def test_overlays_change_the_frames_and_missing_sources_are_one_line(tmp_path: Path, capsys) -> None:
    perception = RECORDINGS / "pour_perception" / "episode_0000.mcap"
    for overlay in ("none", "slots", "affordances"):
        flags = [] if overlay == "none" else ["--overlay", overlay]
        assert main(["export-video", str(perception), "-o", str(tmp_path / f"{overlay}.avi"), "--camera", "close",
                     *flags]) == 0  # fmt: skip
    plain, slots, labelled = (_decode(tmp_path / f"{o}.avi")[30] for o in ("none", "slots", "affordances"))
    assert plain.shape == slots.shape == labelled.shape and plain.shape[1] >= 256
    assert np.abs(plain.astype(int) - slots).mean() > 5 and np.abs(slots.astype(int) - labelled).mean() > 0.5
    capsys.readouterr()
    plain_run = RECORDINGS / "pour" / "episode_0000.mcap"
    for flags, fragment in ((["--overlay", "slots"], "no slot masks"), (["--camera", "side"], "no camera 'side'")):
        assert main(["export-video", str(plain_run), "-o", str(tmp_path / "x.mp4"), *flags]) == 1
        err = capsys.readouterr().err
        assert fragment in err and len(err.strip().splitlines()) == 1
    assert main(["export-video", str(plain_run), "-o", str(tmp_path / "x.mkv")]) == 2
    assert not list(tmp_path.glob("x*")) and not list(tmp_path.glob(".x*")), "nothing half-written"
