"""Progress bars: tqdm's notebook bar where it can be drawn, its text bar elsewhere."""

from __future__ import annotations

__all__ = ["progress_bar"]


def progress_bar(**kwargs):
    """A tqdm bar: the widget bar in Jupyter when ipywidgets is installed, else the text bar
    (also in Jupyter, on stderr; tqdm.auto would warn there without ipywidgets)."""
    try:
        import ipywidgets  # noqa: F401
        from tqdm.auto import tqdm
    except ImportError:
        from tqdm.std import tqdm
    return tqdm(**kwargs)
