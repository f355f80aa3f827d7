"""Figures of the bench scripts, written small: the tracked tree travels with every GPU call under 64 MiB.

A matplotlib figure saved as a 64-colour palette PNG (Pillow's median cut) is about a third of the full-colour file for
the line plots of bench/results/ (session 30: 1.32 MB -> 0.42 MB for the ten committed PNGs), with no visible change.
"""

from __future__ import annotations

import io

from hot_warp.assets.atomic import atomic_write_bytes

COLORS = 64
"""Palette size of the saved PNGs."""


def save_png(fig, path: str, dpi: int) -> None:
    """Write ``fig`` to ``path`` as a palette PNG of :data:`COLORS` colours (atomically)."""
    from PIL import Image  # noqa: PLC0415  (Pillow: matplotlib's own dependency, loaded with the figure)

    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    buf.seek(0)
    image = Image.open(buf).convert("RGB").quantize(colors=COLORS, method=Image.Quantize.MEDIANCUT)
    out = io.BytesIO()
    image.save(out, format="png", optimize=True)
    atomic_write_bytes(path, out.getvalue())
