"""Recorder benchmark: writer vs plain `mcap` writer, seek time, replay vs raw iteration, CRC cost.

Run: `.venv/bin/python bench/recorder_bench.py [--repeats 5]`. Prints medians side by side.
Episodes are synthetic (`tests.fakes.episodes`): 128 px JPEG RGB + uint16 label mask (no
depth), a 7-d latent per step and the joint state.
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

from mcap.reader import make_reader  # noqa: E402
from mcap.writer import CompressionType, Writer  # noqa: E402

from analysis.replay import open_episode  # noqa: E402
from recorder import convert  # noqa: E402
from recorder.mcap_sink import EpisodeWriter  # noqa: E402
from recorder.records import Latent  # noqa: E402
from tests.fakes.episodes import make_info, make_records, make_scene, summary_for  # noqa: E402

SIZE = 128


def _median(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _records(n: int) -> list:
    info, scene = make_info(size=SIZE), make_scene()
    return list(make_records(info, scene, n, depth=False))


def _write(path: Path, records: list, *, chunk_size: int = 1 << 20) -> None:
    info, scene = make_info(size=SIZE), make_scene()
    path.unlink(missing_ok=True)
    latent = Latent("mlp_vae", np.zeros(7, np.float32), np.zeros(7, np.float32))
    with EpisodeWriter(path, info, scene, image_format="jpeg", chunk_size=chunk_size) as w:
        for step, poses, frames in records:
            w.write_step(step, poses, frames)
            w.write_latent(step.sim_time_ns, latent)
        w.finish(summary_for(len(records)))


def _payloads(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data) for _s, c, m in make_reader(f).iter_messages()]


def _plain_write(path: Path, payloads: list[tuple[str, int, bytes]]) -> None:
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start()
        channels: dict[str, int] = {}
        for topic, t, data in payloads:
            if topic not in channels:
                channels[topic] = w.register_channel(topic, "protobuf", 0)
            w.add_message(channels[topic], t, data, t)
        w.finish()


def _row(
    name: str, ours: float, base: float, unit: str = "s", base_name: str = "plain mcap"
) -> None:
    scale = 1e3 if unit == "ms" else 1.0
    print(
        f"  {name:<44} {ours * scale:9.3f} {unit}   {base_name:>14}: {base * scale:9.3f} {unit}"
        f"   ratio (base/ours) {base / ours:5.2f}x"
    )


def main() -> int:
    """Runs the three benchmarks and prints their medians."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seek-steps", type=int, default=10_000)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="rolldeck-bench-"))

    print("1) writer throughput, 1,000-step episode (128 px JPEG + label mask + latent + joints)")
    records = _records(1000)
    ep = tmp / "ep1000.mcap"
    t_writer = _median(lambda: _write(ep, records), args.repeats)
    payloads = _payloads(ep)
    nbytes = sum(len(d) for _, _, d in payloads)
    t_plain = _median(lambda: _plain_write(tmp / "plain.mcap", payloads), args.repeats)
    frames = [fr[0].rgb for _, _, fr in records]
    t_jpeg = _median(
        lambda: [convert.rgb_to_proto("front", im, 0, image_format="jpeg") for im in frames],
        args.repeats,
    )
    print(
        f"  payload {nbytes / 1e6:.1f} MB in {len(payloads)} messages, "
        f"file {ep.stat().st_size / 1e6:.1f} MB"
    )
    _row("EpisodeWriter (records -> file, incl. JPEG)", t_writer, t_plain)
    _row("EpisodeWriter minus JPEG encoding", t_writer - t_jpeg, t_plain)
    print(f"  (JPEG encoding alone: {t_jpeg:.3f} s)")

    print(f"2) seek: frame at a random step of a {args.seek_steps:,}-step file (1 MiB chunks)")
    big = tmp / "ep_big.mcap"
    base = _records(500)
    period = base[1][0].sim_time_ns
    many = []
    for i in range(args.seek_steps):
        step, poses, fr = base[i % len(base)]
        many.append(
            (type(step)(**{**step.__dict__, "index": i, "sim_time_ns": i * period}), poses, fr)
        )
    _write(big, many)
    rng = np.random.default_rng(0)
    picks = rng.integers(0, args.seek_steps, 50)
    with open_episode(big) as e:
        t0 = time.perf_counter()
        e.frame("front", step=int(picks[0]))
        first = time.perf_counter() - t0
        warm = []
        for s in picks[1:]:
            t0 = time.perf_counter()
            e.frame("front", step=int(s))
            warm.append(time.perf_counter() - t0)
    cold = []
    for s in picks[:10]:
        t0 = time.perf_counter()
        with open_episode(big) as e:
            e.frame("front", step=int(s))
        cold.append(time.perf_counter() - t0)
    raw = []
    with open(big, "rb") as f:
        reader = make_reader(f)
        reader.get_summary()
        for s in picks[1:]:
            t = int(s) * period
            t0 = time.perf_counter()
            list(
                reader.iter_messages(
                    topics=["/camera/front/rgb"], starting_at=t, ending_before=t + 1
                )
            )
            raw.append(time.perf_counter() - t0)
    print(f"  file {big.stat().st_size / 1e6:.0f} MB")
    _row(
        "frame(step) warm (indexes read), median",
        statistics.median(warm),
        statistics.median(raw),
        "ms",
        "raw mcap seek",
    )
    print(
        f"  first frame after open (reads the message indexes of the channels it uses): {first * 1e3:.2f} ms; "
        f"open + frame, median: {statistics.median(cold) * 1e3:.2f} ms"
    )

    print("3) replay steps vs raw mcap iteration (the 1,000-step file; decoding everything against "
          "raw + protobuf + image decode: bench/open_bench.py)")

    def raw_steps() -> None:
        with open(ep, "rb") as f:
            for _ in make_reader(f).iter_messages(topics=["/rolldeck/step"]):
                pass

    def ours_steps() -> None:
        with open_episode(ep) as e:
            for _ in e.steps():
                pass

    _row(
        "steps() -> Step records",
        _median(ours_steps, args.repeats),
        _median(raw_steps, args.repeats),
        "s",
        "raw iter bytes",
    )

    print("4) what verifying CRCs costs (the 1,000-step file; interleaved, medians)")

    def decode(verify: str) -> Callable[[], None]:
        def run() -> None:
            with open_episode(ep, verify=verify) as e:  # type: ignore[arg-type]
                for _ in e.steps():
                    pass
                for _ in e.iter_frames("front"):
                    pass
        return run

    def open_only(verify: str) -> Callable[[], None]:
        return lambda: open_episode(ep, verify=verify).close()  # type: ignore[arg-type]

    for label, make in (("open + decode steps and frames", decode), ("open only", open_only)):
        times: dict[str, list[float]] = {"none": [], "chunks": [], "full": []}
        for _ in range(max(args.repeats, 5)):
            for verify, samples in times.items():
                t0 = time.perf_counter()
                make(verify)()
                samples.append(time.perf_counter() - t0)
        none, chunks, full = (statistics.median(times[k]) for k in ("none", "chunks", "full"))
        print(f"  {label:<34} none {none * 1e3:8.2f} ms  chunks {chunks * 1e3:8.2f} ms ({chunks / none - 1:+.1%})"
              f"  full {full * 1e3:8.2f} ms ({full / none - 1:+.1%})")
    print(f"  (file size {ep.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
