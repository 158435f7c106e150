"""How values are written out: HTML-escaped text and strict JSON.

`esc` is for recorded strings too: besides HTML's special characters it writes control
and bidi characters as visible escapes (`analysis.terminal_text`; tab and newline stay), so a recorded name can
neither add markup to a page nor reorder the text around it.

Shared by the run report (`report`, `report_html`), `compare`, `regress` and the study
reports, so none of them imports another's page code (and `report` and `report_html`
do not import each other).
"""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np

from analysis.terminal_text import visible_controls


def json_safe(obj: Any) -> Any:
    """NaN and infinities become null (strict JSON); tuples become lists, numpy scalars plain."""
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def esc(x: Any) -> str:
    """HTML-escaped text of a value (floats to 4 significant digits, None as '-')."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return html.escape(f"{x:.4g}")
    return html.escape(visible_controls(str(x)))
