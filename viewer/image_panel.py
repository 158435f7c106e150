"""A camera image in the viewer's GUI, sent at its own size and enlarged by the browser.

viser's image element shows an image at its natural size, so a 48 px camera frame had to
be upscaled on the server and re-encoded every step (a JPEG of the enlarged frame, ~15 KB,
for a ~1.6 KB recorded one). This panel is an HTML element instead: an `<img>` at the
panel's full width with `image-rendering: pixelated`, whose source is the image as a data
URI. RGB frames go as the recording holds them (`Episode.encoded_rgb`: the recorded JPEG or
PNG bytes, never decoded or re-encoded); label images (segmentation, depth colours, slot
overlays) are encoded as PNG at their own size.
"""

from __future__ import annotations

import base64

import cv2
import numpy as np
import viser

from viewer.markup import html_text

MEDIA = {"jpeg": "image/jpeg", "png": "image/png"}


class ImagePanel:
    """One labelled image in a GUI folder.

    Args:
        gui: The GUI API (inside the folder the panel belongs to).
        label: Shown above the image (the camera name).
        shape: (H, W) of the camera, for the blank first image.

    Attributes:
        image: The (H, W, 3) uint8 image last shown (what the browser is drawing).
        format: "jpeg" or "png": how it was sent.
    """

    def __init__(self, gui: viser.GuiApi, label: str, shape: tuple[int, int]) -> None:
        self.label = label
        self.image = np.zeros((*shape, 3), np.uint8)
        self.format = "png"
        self._sent: bytes = b""
        self._handle = gui.add_html(self._html("png", _png(self.image)))

    def _html(self, fmt: str, data: bytes) -> str:
        src = f"data:{MEDIA[fmt]};base64,{base64.b64encode(data).decode('ascii')}"
        label = html_text(self.label)  # a recorded camera name
        return (
            f'<div class="rolldeck-image"><div style="font-size: 0.85em">{label}</div>'
            f'<div><img alt="{label}" src="{src}" style="width: 100%; '
            'image-rendering: pixelated; display: block"></div></div>'
        )

    def show_encoded(self, image: np.ndarray, fmt: str, data: bytes) -> None:
        """Shows an image the recording already encoded (`fmt` "jpeg" or "png"), as it is."""
        if fmt not in MEDIA:  # some other format: encode the decoded image
            self.show_array(image)
            return
        self.image, self.format = image, fmt
        self._send(fmt, data)

    def show_array(self, image: np.ndarray) -> None:
        """Shows an (H, W, 3) uint8 image, PNG-encoded at its own size (lossless edges and text)."""
        self.image, self.format = image, "png"
        self._send("png", _png(image))

    def _send(self, fmt: str, data: bytes) -> None:
        if data != self._sent:
            self._sent = data
            self._handle.content = self._html(fmt, data)

    @property
    def bytes_sent(self) -> int:
        """Size of the encoded image last sent."""
        return len(self._sent)

    def remove(self) -> None:
        """Removes the panel from the GUI."""
        self._handle.remove()


def _png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(image, np.uint8), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("OpenCV could not encode the image as PNG")
    return buf.tobytes()
