"""The report's clips of its worst episodes: real WebM, decoded back with OpenCV."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import cv2
import numpy as np

from analysis import imaging
from analysis.replay import open_episode
from analysis.report import BatchOptions, compute
from analysis.report_clips import clip_steps, clips_html, worst_episodes

FIXTURE = Path(__file__).resolve().parents[2] / "recordings" / "push_policy"


def test_clips_of_the_worst_episodes_decode_to_their_frames(tmp_path: Path) -> None:
    _, doc = compute(BatchOptions(segmentation="off"), [FIXTURE])
    worst = worst_episodes(doc)
    assert len(worst) == 3 and not worst[0]["episode"]["success"]  # the one failure first
    assert [e["episode"]["reward"] for e in worst[1:]] == sorted(e["episode"]["reward"] for e in worst[1:])
    html = clips_html(doc)
    clips = re.findall(r'src="data:video/webm;base64,([^"]+)"', html)
    assert len(clips) == 3
    video = tmp_path / "clip.webm"
    video.write_bytes(base64.b64decode(clips[0]))
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    with open_episode(worst[0]["path"]) as ep:
        assert len(frames) == ep.num_steps
        scale = imaging.upscale_factor(ep.info.cameras[0].width, 192)
        last = ep.num_steps - 1
        recorded = {s: imaging.upscale(ep.frame("top", step=s).rgb, scale).astype(np.float64)
                    for s in (0, last)}  # fmt: skip
        for step, other in ((0, last), (last, 0)):
            left = frames[step][:, : recorded[step].shape[1]].astype(np.float64)
            assert left.shape == recorded[step].shape
            same, wrong = np.abs(left - recorded[step]).mean(), np.abs(left - recorded[other]).mean()
            assert same < 0.6 * wrong, (step, same, wrong)  # VP8 is lossy: nearest, not equal
    assert f"seed {worst[0]['episode']['seed']}: failure" in html


def test_long_episodes_are_sampled_evenly() -> None:
    assert list(clip_steps(5, 10)) == [0, 1, 2, 3, 4]
    steps = clip_steps(1001, 120)
    assert len(steps) == 120 and steps[0] == 0 and steps[-1] == 1000
    assert np.ptp(np.diff(steps)) <= 1
