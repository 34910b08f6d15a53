"""What every figure shares: the headless backend, the palette, and how a figure is saved.

Every PNG carries its axes' titles and labels as text metadata (key ``comanip:axes``, a JSON
list of ``{"title", "xlabel", "ylabel"}``), so a test or a script can check what a figure
shows without looking at pixels (``PIL.Image.open(path).text``).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from comanip.utils import atomic_write  # noqa: E402

COLORS = {"min": "tab:blue", "nom": "tab:green", "max": "tab:red", "adaptive": "tab:purple"}
CONTROLLER_COLORS = {"fixed_min": "tab:blue", "fixed_nom": "tab:green", "fixed_max": "tab:red",
                     "ann": "tab:purple", "ddqn": "black"}  # fmt: skip
DPI = 110

__all__ = ["COLORS", "CONTROLLER_COLORS", "axes_labels", "plt", "save"]


def axes_labels(fig) -> list[dict[str, str]]:
    """Title and axis labels of every axes of ``fig`` (twin axes included)."""
    return [{"title": ax.get_title(), "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel()}
            for ax in fig.get_axes()]  # fmt: skip


def save(fig, path: Path, *, legend=None, dpi: int = DPI) -> Path:
    """Lay out (room for an outside ``legend``), write atomically with the axes' labels as
    metadata, close."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    meta = {"comanip:axes": json.dumps(axes_labels(fig))}
    extra = {"bbox_extra_artists": [legend], "bbox_inches": "tight"} if legend is not None else {}
    atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, format="png", metadata=meta, **extra))
    plt.close(fig)
    return path


def labels_of(path: Path) -> list[dict[str, str]]:
    """The ``comanip:axes`` metadata of a saved figure."""
    from PIL import Image

    with Image.open(path) as img:
        return json.loads(img.text["comanip:axes"])
