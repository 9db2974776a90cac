"""vservo from Python: cameras, trackers, detectors, control laws and MCAP recordings of the
vservo visual-servoing toolkit, with NumPy arrays in and out, and batches on Ray.

    import vservo
    tracker = vservo.BlobTracker(preset="white_dots")

Frames are ``uint8`` arrays ``H x W`` (grey) or ``H x W x 3`` (RGB). A C-contiguous array is read
in place by ``detect_tags``; the trackers copy the pixels once into their frame buffer; any other
strides are copied in logical order. A wrong type or dtype raises ``TypeError``, a wrong shape
``ValueError``. Parameters are dicts with the fields of the Rust serde structs (the TOML / JSON
config files); results are plain dicts, lists and arrays. Errors reported by vservo raise
``vservo.Error`` (a ``ValueError``) with the command line's one-line message.
"""

from __future__ import annotations

import os
import tempfile
from typing import Any

from ._native import (
    BlobTracker,
    Camera,
    Chain,
    Error,
    FeatureEstimator,
    MeLineTracker,
    TagDetector,
    depth_independent_interaction,
    detect_tags,
    ibvs_step,
    line_interaction_px,
    measure_object,
    point_interaction,
    point_interaction_px,
    read_image,
    render_plug,
    scenario_dict,
    vanishing_point,
)
from ._native import run_pre_align as _run_pre_align
from . import batch, mcap

__all__ = [
    "BlobTracker",
    "Camera",
    "Chain",
    "Error",
    "FeatureEstimator",
    "MeLineTracker",
    "TagDetector",
    "batch",
    "depth_independent_interaction",
    "detect_tags",
    "ibvs_step",
    "line_interaction_px",
    "mcap",
    "measure_object",
    "point_interaction",
    "point_interaction_px",
    "read_image",
    "render_plug",
    "run",
    "scenario_dict",
    "vanishing_point",
]


def run(scenario: Any = "pre-align", seed: int = 1, out: str | os.PathLike | None = None) -> dict:
    """One ``vservo demo pre-align`` run: ``scenario`` is a built-in name (``"pre-align"``,
    ``"plug-socket"``), a scenario file (JSON, as ``--print-scenario`` writes) or a dict of the
    same content (``vservo.scenario_dict()`` to start from). Returns ``summary.json`` as a dict.
    The run folder (summary, steps.csv, plots, run.mcap) is written to ``out`` when given, else to
    a temporary folder that is removed."""
    if out is not None:
        return _run_pre_align(scenario, seed, os.fspath(out))
    with tempfile.TemporaryDirectory(prefix="vservo-run-") as d:
        return _run_pre_align(scenario, seed, d)
