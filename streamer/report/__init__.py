"""Pictures of results (matplotlib's Agg canvas, no display): :mod:`.timeline` (a session's true
units, labels and primitives) and :mod:`.confusion` (confusion matrices). Inputs are plain
arrays and intervals; outputs PNG bytes, written by the caller (atomically)."""
from __future__ import annotations

import io


def png_bytes(fig) -> bytes:
    """A figure as a palette PNG (≤ 256 colours: flat plots lose nothing visible, files are a
    third of the truecolour size)."""
    from PIL import Image
    fig.canvas.draw()
    rgba = fig.canvas.buffer_rgba()
    img = Image.frombuffer("RGBA", fig.canvas.get_width_height(), rgba, "raw", "RGBA", 0, 1).convert("RGB")
    buf = io.BytesIO()
    img.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(buf, format="PNG",
                                                                                      optimize=True)
    return buf.getvalue()
