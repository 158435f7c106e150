"""Whether a table's episodes were used to choose anything: the label every study table carries.

The folder's registration (`analysis.studies.registration`) lists every set used to choose
anything (decision thresholds, an encoder setting, a checkpoint), its members as episode
files relative to the folder (`runs/video/episode_0003.mcap`). A figure on episodes that
share a member with such a set is "used for selection" and never called held out; a folder
that recorded neither an evaluation nor a selection predates registration, so nothing is
known and nothing is called held out either.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from analysis.formatting import esc
from analysis.studies.registration import Registration

USED, HELD_OUT, UNKNOWN = "used for selection", "held out", "not recorded"
"""The statuses of a set of episodes."""


def selection_of(reg: Registration, items: Sequence[str]) -> dict[str, Any]:
    """What the registration says of `items` (episode files relative to the folder).

    Returns:
        `status` (USED, HELD_OUT or UNKNOWN) and `selections`: per recorded set sharing any of
        them, its `set`, what it `chose`, how many of the items it holds (`shared`) and `of`.
    """
    if reg.evaluated_at is None and not reg.selection:
        return {"status": UNKNOWN, "selections": []}
    hits = [{"set": s.set, "chose": s.chose, "shared": len(set(items) & set(s.items)), "of": len(items)}
            for s in reg.selected_on(items)]
    return {"status": USED if hits else HELD_OUT, "selections": hits}


def selection_note(sel: Mapping[str, Any] | None, what: str) -> str:
    """The HTML line saying whether `what` (the table's episodes, in words) chose anything."""
    sel = sel or {"status": UNKNOWN, "selections": []}
    if sel["status"] == UNKNOWN:
        return (f"<p class='note'><b>Selection</b>: this folder's registration records no evaluation and no set "
                f"used for selection (it predates registration), so whether {esc(what)} chose anything is unknown: "
                "not called held out.</p>")
    if sel["status"] == HELD_OUT:
        return (f"<p class='note'><b>Selection</b>: {esc(what)}: held out (no set the registration lists as used "
                "for selection shares them).</p>")
    items = "; ".join(f"{s['shared']} of {s['of']} are in “{esc(s['set'])}”, used to choose {esc(s['chose'])}"
                      for s in sel["selections"])
    return (f"<p class='note'><b>Selection</b>: {esc(what)} were <b>used for selection</b>, not held out: "
            f"{items}.</p>")
