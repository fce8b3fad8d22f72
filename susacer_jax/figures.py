"""PNG figures drawn off screen, written atomically: what the report's plots and the benchmarks' plots share."""

import io
from pathlib import Path

from susacer_jax.files import write_atomic


def figure(width: float, height: float):
    """A matplotlib Figure drawn off screen (no pyplot state, safe in threads)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def finish_axes(ax, title: str) -> None:
    """Title, a light grid and the legend."""
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="best")


def write_png(fig, path: Path) -> Path:
    """Lay the figure out and write it to ``path`` as a PNG, atomically."""
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png")
    return write_atomic(path, png.getvalue())
