"""Sound recordings for the fuzzer to damage: small, real, and of every kind readers meet.

Each corpus item is a run folder holding one episode and its `run.json`: the committed
`push_1obj` fixture (a real MuJoCo episode), a copy of it with perception outputs (slots,
affordances, a latent), and an unfinished `.partial` copy (what a killed recording leaves).
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

from recorder.run import RunWriter
from tests.fakes.perception import copy_with_perception

RECORDINGS = Path(__file__).resolve().parents[2] / "recordings"
SOURCE = RECORDINGS / "push_1obj" / "episode_0000.mcap"


@dataclasses.dataclass(frozen=True)
class CorpusItem:
    """One sound run folder.

    Attributes:
        name: "plain", "perception" or "partial".
        run: The folder (episode + run.json).
        episode: Its episode file.
    """

    name: str
    run: Path
    episode: Path


def build_corpus(root: Path) -> list[CorpusItem]:
    """Writes the corpus under `root` (a new folder) and returns its items."""
    from analysis.replay import open_episode

    with open_episode(SOURCE) as ep:
        info, summary = ep.info, ep.summary
    assert summary is not None
    items = []
    for name in ("plain", "perception", "partial"):
        run = RunWriter(root / name, {"task": info.task, "episodes": 1, "seed": info.seed})
        path = run.episode_path(0)
        if name == "plain":
            shutil.copyfile(SOURCE, path)
        else:
            copy_with_perception(SOURCE, path, camera="top", num_slots=4, finish=name != "partial")
        if name == "partial":  # killed mid-write: no summary, no footer, a cut record at the end
            path = path.with_name(path.name + ".partial")
            data = path.read_bytes()
            path.write_bytes(data[: len(data) * 2 // 3])
        else:
            run.add_episode(0, summary, info.seed)
        items.append(CorpusItem(name, root / name, path))
    return items
