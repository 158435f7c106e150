"""Camera images of one environment step, rendered on first read.

Rendering is 80-94% of a recorded step, and most steps of most rollouts need no image: a
scripted expert reads the simulation state, a learned policy looks at one frame per chunk,
an evaluation may keep every k-th frame. So `PandaTaskEnv` renders nothing until someone
reads an image, and then only the passes read (RGB, depth, segmentation each cost a GL
pass). The observation's `images` and the info's `segmentation` are these mappings. They
hold the images of the step that returned them whenever they are read: one still alive when
the environment steps or resets renders what it lacks first. So a caller that wants the
saving drops the observation before the next step (as `pipelines.rollout` does).
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np


class FrameCache:
    """Rendered passes of the current state, per camera; `clear` on every state change.

    Args:
        render: Renders some passes of one camera of the current state:
            (camera, passes) -> {pass: image}.
        available: Passes the rig renders ("rgb", and "depth"/"segmentation" if configured).
    """

    def __init__(self, render: Callable[[str, tuple[str, ...]], dict[str, np.ndarray]],
                 available: tuple[str, ...]) -> None:
        self._render = render
        self.available = available
        self._images: dict[str, dict[str, np.ndarray]] = {}
        self._open: list[weakref.ref[StepImages]] = []
        self.rendered: dict[str, int] = dict.fromkeys(available, 0)
        """Passes rendered since construction, per pass (what a benchmark counts)."""

    def clear(self) -> None:
        """Forgets every image (the state is about to change), after rendering what the
        step mappings still alive lack."""
        for ref in self._open:
            images = ref()
            if images is not None:
                images.values()
        self._open = []
        self._images.clear()

    def step_images(self, cameras: tuple[str, ...], passes: tuple[str, ...],
                    pick: Callable[[dict[str, np.ndarray]], Any]) -> StepImages:
        """A mapping of the current state's `passes` per camera, `pick`ed, rendered when read."""
        images = StepImages(self, cameras, passes, pick)
        self._open.append(weakref.ref(images))
        return images

    def get(self, camera: str, passes: tuple[str, ...]) -> dict[str, np.ndarray]:
        """The `passes` of `camera` (each rendered at most once per state)."""
        have = self._images.setdefault(camera, {})
        missing = tuple(p for p in passes if p in self.available and p not in have)
        if missing:
            have.update(self._render(camera, missing))
            for p in missing:
                self.rendered[p] += 1
        return {p: have[p] for p in passes if p in have}


class StepImages(dict):  # a dict, so gymnasium's Dict space accepts it
    """`{camera: value}` for one step, rendering a camera's passes when its value is read.

    Args:
        cache: The environment's frame cache.
        cameras: The configured cameras (the keys).
        passes: The passes a value needs.
        pick: Builds the value from the rendered passes.
    """

    def __init__(self, cache: FrameCache, cameras: tuple[str, ...], passes: tuple[str, ...],
                 pick: Callable[[dict[str, np.ndarray]], Any]) -> None:
        super().__init__(dict.fromkeys(cameras))
        self._cache, self._passes, self._pick = cache, passes, pick
        self._values: dict[str, Any] = {}

    def __getitem__(self, camera: str) -> Any:
        if camera not in self._values:
            if not dict.__contains__(self, camera):
                raise KeyError(camera)
            self._values[camera] = self._pick(self._cache.get(camera, self._passes))
        return self._values[camera]

    def __iter__(self) -> Iterator[str]:  # overriding it sends dict(x) and {**x} through __getitem__
        return dict.__iter__(self)

    def get(self, camera: str, default: Any = None) -> Any:
        return self[camera] if dict.__contains__(self, camera) else default

    def values(self) -> list[Any]:  # type: ignore[override]
        return [self[k] for k in self]

    def items(self) -> list[tuple[str, Any]]:  # type: ignore[override]
        return [(k, self[k]) for k in self]

    def __repr__(self) -> str:
        return f"StepImages({list(self)}, passes={self._passes})"
