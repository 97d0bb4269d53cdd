"""Today's per-primitive synthetic renderer (datasets/synthetic/render.py and canvas.py as of
GENERATOR_VERSION 2), frozen here as the oracle the array renderer is tested against pixel for pixel
(tests/test_synthetic_render.py). Only the two per-frame modules are copied: the route, the
traversals and the looks are the package's own, unchanged."""
from .render import render_frame

__all__ = ["render_frame"]
