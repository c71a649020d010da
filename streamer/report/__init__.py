"""Pictures of results (matplotlib's Agg canvas, no display): :mod:`.timeline` (a session's true
units, labels and primitives) and :mod:`.confusion` (confusion matrices). Inputs are plain
arrays and intervals; outputs PNG bytes, written by the caller (atomically)."""
from __future__ import annotations

import io
import logging
import re
import warnings

log = logging.getLogger(__name__)


def png_bytes(fig) -> bytes:
    """A figure as a palette PNG (≤ 256 colours: flat plots lose nothing visible, files are a
    third of the truecolour size). Characters the font lacks (CJK names in DejaVu Sans) are
    one warning line, not matplotlib's warning per glyph."""
    from PIL import Image
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fig.canvas.draw()
    lacking = sorted({chr(int(m.group(1))) for w in caught if (m := re.match(r"Glyph (\d+) ", str(w.message)))})
    for w in caught:
        if not re.match(r"Glyph \d+ ", str(w.message)):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if lacking:
        log.warning("plot: the font has no glyph for %s: names holding them show as boxes in the picture "
                    "(the JSON, CSV and ELAN files keep them)", " ".join(lacking[:10]) + (" …" if len(lacking) > 10 else ""))
    rgba = fig.canvas.buffer_rgba()
    img = Image.frombuffer("RGBA", fig.canvas.get_width_height(), rgba, "raw", "RGBA", 0, 1).convert("RGB")
    buf = io.BytesIO()
    img.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(buf, format="PNG",
                                                                                      optimize=True)
    return buf.getvalue()
