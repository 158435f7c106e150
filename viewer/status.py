"""The status lines under the camera images: what is shown, compared and aligned.

Every recorded string in them (keys, task, policy, latent and event names) is escaped
(`viewer.markup.markdown_text`).
"""

from __future__ import annotations

from viewer.compared import STEP_ALIGN, ComparedPanes
from viewer.episode_view import GHOST_NAMES
from viewer.markup import markdown_text
from viewer.pane import EpisodePane


def status_markdown(a: EpisodePane, compared: ComparedPanes) -> str:
    """Markdown naming episode A (task, seed, policy, outcome, perception) and each compared one."""
    view = a.view
    ep = view.ep
    s = ep.summary
    outcome = "never finished" if s is None else f"{'success' if s.success else 'failure'}, reward {s.reward:g}"
    perception = []
    if view.has_slots:
        perception.append("slots")
    if view.has_affordances:
        perception.append("affordances")
    perception += [f"latent {markdown_text(n)}" for n in view.latent_names]
    lines = [
        f"**{markdown_text(a.key)}** — {markdown_text(ep.info.task)}, seed {markdown_text(ep.info.seed)}, "
        f"{markdown_text(ep.info.policy)}: {outcome}",
        f"perception: {', '.join(perception) if perception else 'none recorded'}",
    ]
    for slot, pane in compared.shown():
        where = (f"ghost {list(GHOST_NAMES.values())[slot]}" if compared.layout == "ghost"
                 else "beside, +y")  # fmt: skip
        aligned = ""
        if compared.align != STEP_ALIGN:
            aligned = f", aligned on {markdown_text(compared.align)} ({compared.offset(a, pane):+d} steps)"
        lines.append(f"compared with **{markdown_text(pane.key)}** ({where}{aligned})")
    return "  \n".join(lines)
