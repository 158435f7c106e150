"""Opening benchmark: cold open + first frame, and full decode, against raw `mcap` reads.

Run: `.venv/bin/python bench/open_bench.py [--repeats 15] [--steps 10000] [--decode-steps 2000]`.
Ours and raw run interleaved (ours, raw, ours, raw, ...) on the same file; the figures
are medians and ratios ours/raw (lower is better; the targets are <= 1.5x and
<= 1.2x). The page cache is warm for both: "cold" means a fresh open, not a cold disk.

The baselines do what a reader using `mcap` directly would do, no more:
- open + first frame: `make_reader(f)` (seeking reader: footer, summary with the chunk
  indexes), `iter_messages(topics=[rgb, segmentation], starting_at=t, ending_before=t + 1)`
  (decompresses only the chunks whose time range holds t), protobuf parse, then
  `simplejpeg.decode_jpeg` of the RGB image and `np.frombuffer` of the label mask. Raw is
  handed the time of the step; ours is handed the step (`Episode.frame(step=)`), so it also
  reads the step topic's message index. Raw checks no CRC; ours is timed with its default
  `verify="full"` (summary and whole-file data-section CRC at open) and with
  `verify="chunks"` (summary CRC, then the CRC of each chunk it decompresses).
- full decode: `make_reader(f, decoder_factories=[mcap_protobuf DecoderFactory()])
  .iter_decoded_messages()` over every message, plus the image decode (JPEG to (H, W, 3)
  uint8, RawImage to an (H, W) array). Ours: `Episode.iter_records()` (every message to
  its typed record: `Step`, `BodyPoses`, images, `Latent`, ..., in time order, one pass);
  also shown: `records(topic)` topic after topic (a pass per topic, so each chunk is
  decompressed once per topic) and what analysis calls (steps, poses(i), iter_frames,
  latents).
Episodes are synthetic (`tests.fakes.episodes`): 128 px JPEG RGB + uint16 label mask (no
depth), a 7-d latent per step, joint state and poses; 1 MiB zstd chunks.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import simplejpeg  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

from analysis.replay import open_episode  # noqa: E402
from recorder.mcap_sink import EpisodeWriter  # noqa: E402
from recorder.records import Latent  # noqa: E402
from tests.fakes.episodes import make_info, make_records, make_scene, summary_for  # noqa: E402

SIZE = 128
RGB, SEG = "/camera/front/rgb", "/camera/front/segmentation"


def _write(path: Path, num_steps: int) -> int:
    """Writes a synthetic episode; returns its step period in ns."""
    info, scene = make_info(size=SIZE), make_scene()
    base = list(make_records(info, scene, min(num_steps, 500), depth=False))
    period = base[1][0].sim_time_ns
    latent = Latent("mlp_vae", np.zeros(7, np.float32), np.zeros(7, np.float32))
    with EpisodeWriter(path, info, scene, image_format="jpeg", chunk_size=1 << 20) as w:
        for i in range(num_steps):
            step, poses, frames = base[i % len(base)]
            step = type(step)(**{**step.__dict__, "index": i, "sim_time_ns": i * period})
            w.write_step(step, poses, frames)
            w.write_latent(step.sim_time_ns, latent)
        w.finish(summary_for(num_steps))
    return period


def _image(msg: object) -> object:
    """What a raw reader does to an image message after protobuf parsing."""
    name = type(msg).__name__
    if name == "CompressedImage":
        return simplejpeg.decode_jpeg(msg.data, colorspace="RGB")  # type: ignore[attr-defined]
    if name == "RawImage":
        dtype = "<f4" if msg.encoding == "32FC1" else "<u2"  # type: ignore[attr-defined]
        return np.frombuffer(msg.data, dtype).reshape(msg.height, msg.width)  # type: ignore[attr-defined]
    return msg


def _raw_frame(path: Path, t: int) -> list[object]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = reader.iter_decoded_messages(topics=[RGB, SEG], starting_at=t, ending_before=t + 1)
        return [_image(m.decoded_message) for m in msgs]


def _raw_all(path: Path) -> int:
    n = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for m in reader.iter_decoded_messages():
            _image(m.decoded_message)
            n += 1
    return n


def _ours_all(path: Path) -> int:
    """Every message to its record, in time order, in one pass (like raw's iteration)."""
    n = 0
    with open_episode(path) as e:
        for _ in e.iter_records():
            n += 1
    return n


def _ours_per_topic(path: Path) -> int:
    """Every message to its record, a pass per topic."""
    n = 0
    with open_episode(path) as e:
        for topic in e.topics():
            for _ in e.records(topic):
                n += 1
    return n


def _ours_api(path: Path) -> int:
    """What analysis does: steps, poses per step, every frame (rgb + mask), latents."""
    with open_episode(path) as e:
        for _ in e.steps():
            pass
        for i in range(e.num_steps):
            e.poses(i)
        for _ in e.iter_frames("front"):
            pass
        for _ in e.iter_latents("mlp_vae"):
            pass
        return e.num_steps


def _interleaved(fns: dict[str, Callable[[int], object]], repeats: int) -> dict[str, float]:
    """Median seconds of each fn, run in turn each repeat (fn gets the repeat number)."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for r in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(r)
            times[name].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def _ratio(name: str, ours: float, raw: float, target: float, unit: str = "ms") -> None:
    scale = 1e3 if unit == "ms" else 1.0
    ok = "meets" if ours / raw <= target else "misses"
    print(f"  {name:<40} {ours * scale:9.2f} {unit}  raw {raw * scale:9.2f} {unit}"
          f"  ratio {ours / raw:5.2f}x ({ok} <= {target}x)")  # fmt: skip


def main() -> int:
    """Writes the episodes, runs both comparisons and prints medians and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--steps", type=int, default=10_000, help="steps of the open file")
    parser.add_argument("--decode-steps", type=int, default=2_000, help="steps of the decode file")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="rolldeck-open-bench-"))

    big = tmp / "ep_big.mcap"
    period = _write(big, args.steps)
    picks = np.random.default_rng(0).integers(0, args.steps, args.repeats)
    with open_episode(big) as e:  # same frame from both paths
        s = int(picks[0])
        ours_frame, raw_frame = e.frame("front", step=s), _raw_frame(big, s * period)
        assert np.array_equal(ours_frame.rgb, raw_frame[0])
        assert np.array_equal(ours_frame.segmentation, raw_frame[1])  # type: ignore[arg-type]

    def ours_frame_with(verify: str) -> Callable[[int], object]:
        def run(r: int) -> object:
            with open_episode(big, verify=verify) as e:  # type: ignore[arg-type]
                return e.frame("front", step=int(picks[r]))
        return run

    print(f"1) cold open + first frame (rgb + mask) at a random step, {args.steps:,}-step file "
          f"({big.stat().st_size / 1e6:.1f} MB), {args.repeats} interleaved repeats")  # fmt: skip
    med = _interleaved({
        "ours": ours_frame_with("full"),
        "ours_chunks": ours_frame_with("chunks"),
        "raw": lambda r: _raw_frame(big, int(picks[r]) * period),
    }, args.repeats)  # fmt: skip
    _ratio("open_episode + frame(step=) [verify=full]", med["ours"], med["raw"], 1.5)
    _ratio("open_episode + frame(step=) [verify=chunks]", med["ours_chunks"], med["raw"], 1.5)

    ep = tmp / "ep_decode.mcap"
    _write(ep, args.decode_steps)
    n_ours, n_raw = _ours_all(ep), _raw_all(ep)
    print(f"2) full decode, {args.decode_steps:,}-step file ({ep.stat().st_size / 1e6:.1f} MB, "
          f"{n_raw} messages; ours decodes {n_ours}), {max(3, args.repeats // 3)} interleaved repeats")  # fmt: skip
    med = _interleaved({
        "ours": lambda r: _ours_all(ep),
        "per_topic": lambda r: _ours_per_topic(ep),
        "api": lambda r: _ours_api(ep),
        "raw": lambda r: _raw_all(ep),
    }, max(3, args.repeats // 3))  # fmt: skip
    _ratio("iter_records() (every topic, time order)", med["ours"], med["raw"], 1.2, "s")
    _ratio("records(topic) for every topic", med["per_topic"], med["raw"], 1.2, "s")
    _ratio("steps + poses(i) + iter_frames + latents", med["api"], med["raw"], 1.2, "s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
