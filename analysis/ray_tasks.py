"""Running a function over many inputs on Ray: the one start, submit and wait loop.

Used by batch evaluation (`analysis.batch`) and by episode jobs (`pipelines.jobs`). Ray is
an optional extra: importing this module does not import it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from analysis.errors import AnalysisError


class RayUnavailableError(AnalysisError):
    """`--ray` was asked for but Ray is not installed or cannot connect."""


def ray_map(
    fn: Callable[..., Any],
    calls: Sequence[tuple[Any, ...]],
    address: str,
    on_result: Callable[[int, Any], None],
) -> None:
    """Runs `fn(*calls[k])` for every k on Ray, reporting each result as it lands.

    Connects to `address` unless Ray is already initialised in this process, and shuts down
    only what it started. "local" starts a new Ray instance for this process, always: a
    cluster left running on the machine (`ray start --head`, its address file, `RAY_ADDRESS`)
    is joined only when its address (or "auto") is given.

    Args:
        fn: A top-level (picklable) function.
        calls: One argument tuple per task.
        address: Ray address, e.g. "auto", "ray://host:10001" or "local".
        on_result: Called with (k, result) in completion order.

    Raises:
        RayUnavailableError: Ray is not installed or cannot be reached.
    """
    try:
        import ray
    except ImportError as err:
        raise RayUnavailableError(
            "--ray needs Ray: pip install 'rolldeck[ray]' (or pip install 'ray[default]')"
        ) from err
    started_here = False
    if not ray.is_initialized():
        try:
            ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
        except (ConnectionError, RuntimeError, ValueError) as err:
            raise RayUnavailableError(f"cannot connect to Ray at {address!r}: {err}") from err
        started_here = True
    try:
        remote = ray.remote(fn)
        refs = {remote.remote(*args): k for k, args in enumerate(calls)}
        waiting = list(refs)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for ref in ready:
                on_result(refs[ref], ray.get(ref))
    finally:
        if started_here:
            ray.shutdown()
