"""The parameters of every dataset kind, as typed dataclasses (see :mod:`vprbench.params`).

Kinds share names where they mean the same thing: ``train_frames`` / ``test_frames`` (split sizes
in frames per traversal), ``tolerance`` (frames either side that count as the same place),
``reference`` / ``conditions`` (which condition is the reference, and the order), ``seed``,
``name``. A parameter a kind does not have is an error that lists the ones it has. This module
imports nothing heavy: the registry reads it to check parameters before any dataset is opened.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from vprbench.params import MAX_FRAMES, MAX_SIDE, param


@dataclass
class FolderConfig:
    """A folder with one sub-folder of images per condition (``vprbench run --datasets PATH``)."""

    conditions: list[str] | None = param(None, doc="condition folders to use, in order (first = reference)")
    reference: str | None = param(None, doc="the reference condition (put first)")
    tolerance: int = param(1, ge=0, le=MAX_FRAMES, doc="frames either side that count as the same place")
    radius: float | None = param(10.0, gt=0, doc="metres, for positions.csv ground truth")
    train_frames: int | None = param(None, ge=0, le=MAX_FRAMES, doc="first frames of every traversal for training")
    test_frames: int | None = param(None, ge=1, le=MAX_FRAMES, doc="last frames of every traversal for testing (default all)")
    name: str | None = param(None, doc="dataset name in results (default: the folder name)")
    ordered: bool = param(True, doc="frames are in route order: score SeqSLAM too (false: single-image only)")
    check_names: bool = param(True, doc="index-aligned ground truth: the frame numbers in the file names must "
                              "agree at every position (false: frame i is the same place whatever the names)")


@dataclass
class VprBenchConfig:
    """A VPR-Bench folder: ``query/``, ``ref/`` and ``ground_truth_new.npy`` (test only)."""

    name: str | None = param(None, doc="dataset name in results (default: the folder name)")
    ordered: bool = param(True, doc="frames are in route order: score SeqSLAM too (false: single-image only)")


@dataclass
class NordlandConfig(FolderConfig):
    """Nordland with the MDFL paper's protocol (first 16885 train, last 1000 test, ±10 frames), or
    ``protocol = "full"``: every frame of the route after the training frames is a test frame."""

    root: str | None = param(None, doc="folder holding spring/ summer/ fall/ winter/ (or --data-root)")
    conditions: list[str] | None = param(None, doc="default spring, summer, fall, winter")
    tolerance: int = param(10, ge=0, le=MAX_FRAMES)
    protocol: Literal["paper", "full"] = param("paper", doc="paper: the last test_frames frames are tested; "
                                                             "full: every frame after the training frames")
    train_frames: int | None = param(16885, ge=0, le=MAX_FRAMES)
    test_frames: int | None = param(1000, ge=1, le=MAX_FRAMES, doc="test frames under protocol=paper (full: the rest of the route)")


@dataclass
class GTAVConfig(FolderConfig):
    """GTAV with the MDFL paper's protocol (first 9000 train, next 1000 test)."""

    root: str | None = param(None, doc="folder holding sunny/ rainy/ foggy/ (or --data-root)")
    conditions: list[str] | None = param(None, doc="default sunny, rainy, foggy")
    tolerance: int = param(10, ge=0, le=MAX_FRAMES)
    train_frames: int | None = param(9000, ge=0, le=MAX_FRAMES)
    test_frames: int | None = param(1000, ge=1, le=MAX_FRAMES)


@dataclass
class SyntheticConfig:
    """A procedurally rendered route (``synthetic-seasons``, ``synthetic-weather``)."""

    train_frames: int = param(600, ge=0, le=MAX_FRAMES, doc="frames of every traversal for training")
    test_frames: int = param(350, ge=1, le=MAX_FRAMES, doc="frames of every traversal for testing")
    train_used: int | None = param(None, ge=1, le=MAX_FRAMES, doc="train on the first N training frames only (default: all); "
                                   "the route and its test split stay those of train_frames (a size curve)")
    gap: int = param(20, ge=0, le=MAX_FRAMES, doc="unused frames between the splits")
    seed: int = param(0, ge=0, le=2**32 - 1, doc="route, camera paths, cars, clouds and noise")
    spacing_m: float = param(2.0, gt=0, le=1000, doc="nominal distance between frames (m)")
    width: int = param(320, ge=16, le=MAX_SIDE, doc="native render width (px)")
    height: int = param(192, ge=16, le=MAX_SIDE, doc="native render height (px)")
    tolerance: float = param(1.5, gt=0, doc="ground-truth radius in nominal frame spacings")
    viewpoint_scale: float = param(1.0, ge=0, le=100, doc="scales the lateral/yaw/pitch/height jitter")
    native_cache_mb: float = param(512.0, ge=0, le=2**30, doc="memory for rendered native frames")
    name: str | None = param(None, doc="dataset name in results")


@dataclass
class UtmLayoutConfig:
    """gmberton's VPR-datasets-downloader layout: ``images/<split>/database|queries*/@east@north@….jpg``."""

    radius: float = param(25.0, gt=0, doc="metres (UTM) within which a database image is a true match")
    split: Literal["test", "val"] = param("test", doc="images/<split>/ folder to evaluate on")
    reference: str | None = param(None, doc="the database folder (default: database, or gallery)")
    conditions: list[str] | None = param(None, doc="query folders to score (default: every queries* folder)")
    ordered: bool = param(False, doc="frames are in route order (by file name): score SeqSLAM too")
    name: str | None = param(None, doc="dataset name in results (default: the folder name)")


@dataclass
class GtMatrixConfig:
    """VPR_Tutorial-style ground truth: two image folders and ``GT.npz`` (``GThard``, ``GTsoft``)."""

    reference: str | None = param(None, doc="the database folder (default: ref*/database*/db*, else the first)")
    conditions: list[str] | None = param(None, doc="the two image folders, reference first")
    ordered: bool = param(True, doc="frames are in route order (by file name): score SeqSLAM too")
    name: str | None = param(None, doc="dataset name in results (default: the folder name)")
