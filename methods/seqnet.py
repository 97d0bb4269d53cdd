"""SeqNet: a learned sequence descriptor over any image method's descriptors (Garg & Milford,
*SeqNet: Learning Descriptors for Sequence-Based Hierarchical Place Recognition*, RA-L 2021).

The model is the authors' (oravus/seqNet ``seqNet.py`` and ``get_models.py`` @ ``6b83d36``): a 1-D
temporal convolution ``Conv1d(D, dim, kernel_size=w)`` over the ``L`` consecutive ``D``-dimensional
descriptors around a frame, the mean over the ``L - w + 1`` outputs, then L2 normalisation. A
frame's sequence is the authors' ``getSeqInds``: frames ``i - L//2 … i + L - L//2 - 1`` of its
traversal, slid inwards (never padded) at the ends (:func:`sequence_windows`).

Training (:func:`fit_seqnet`) uses the *training split's* descriptors of the same method only: one
sequence per training frame, within its condition, in place order; the project's place term
(:mod:`vprbench.methods.place_loss`: multi-similarity loss and miner over P×K place batches whose
frames cross conditions) instead of the authors' triplet loss; the validation slice every learned
method holds out (:func:`vprbench.plugins.diagnostics.validation_split`, the last share of the
training places), on which the epoch with the best single-image AUC is kept (the authors keep the
epoch with the best validation recall@5, ``main.py``'s ``model_best``). Seeded: the same seed and
descriptors give the same weights.

The hierarchical use (:func:`rerank_by_sequence`): SeqNet's top ``K`` references per query are
re-ranked by the authors' sequence score (``test.py`` ``aggregateMatchScores``): the mean of the
single-image distances along the constant-velocity diagonal of the two sequences,
``mean_k D[r_k, q_k]`` over the ``L`` frames of ``sequence_windows``.

Arrays in, arrays out: ``(N, D)`` float descriptors, ``(N,)`` int64 places and conditions.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vprbench.errors import ConfigError, MethodError
from vprbench.params import check, param

#: The authors' defaults (``main.py``): ``--seqL 5``, ``--w 3``; their top-K short-list (``test.py``: 20).
DEFAULT_WINDOW, DEFAULT_KERNEL, DEFAULT_K = 5, 3, 20


@dataclass
class SeqNetConfig:
    """``seqnet.*`` (``--set seqnet.window=5``): the model and its training.

    Attributes:
        window: ``L``, frames per sequence (the authors' ``--seqL``, 5).
        kernel: ``w``, the temporal convolution's width (``--w``, 3), at most ``window``.
        dim: output dimension (``--outDims``); 0: the image descriptor's (the authors' 4096 → 4096).
        epochs: passes over the training places.
        lr: Adam's learning rate.
        places_per_batch: ``P`` of the P×K place batches (K: every condition).
        exclude_within: no two places of a batch within this many places.
        validation_share: the last share of the training places held out to choose the epoch.
    """

    window: int = param(DEFAULT_WINDOW, ge=1, le=1000, doc="L: frames per sequence")
    kernel: int = param(DEFAULT_KERNEL, ge=1, le=1000, doc="w: temporal convolution width (at most window)")
    dim: int = param(0, ge=0, le=65536, doc="output dimension (0: the image descriptor's)")
    epochs: int = param(10, ge=1, le=1000, doc="training epochs")
    lr: float = param(1e-3, gt=0, le=1.0, doc="Adam learning rate")
    places_per_batch: int = param(16, ge=2, le=4096, doc="P: places per batch")
    exclude_within: int = param(2, ge=0, le=1000, doc="no two places of a batch this close")
    validation_share: float = param(0.15, ge=0, lt=0.5, doc="share of training places held out to choose the epoch")

    def __post_init__(self) -> None:
        name = "seqnet-seqslam" if isinstance(self, SeqNetSeqSLAMConfig) else "seqnet"
        check(self, name)
        if self.kernel > self.window:
            raise ConfigError(f"{name}.kernel={self.kernel} is wider than {name}.window={self.window}; "
                              f"give kernel <= window (the authors: window 5, kernel 3)")

    def fit_key(self) -> tuple:
        """What the training reads (every field of :class:`SeqNetConfig`): equal keys, one fit."""
        return tuple((f.name, getattr(self, f.name)) for f in dataclasses.fields(SeqNetConfig))


@dataclass
class SeqNetSeqSLAMConfig(SeqNetConfig):
    """``seqnet-seqslam.*``: :class:`SeqNetConfig` and ``k``, the short-list re-ranked per query."""

    k: int = param(DEFAULT_K, ge=1, le=100_000, doc="K: SeqNet's top references per query re-ranked")


def SeqNet(in_dim: int, dim: int, kernel: int = DEFAULT_KERNEL) -> Any:
    """The model, an ``nn.Module``: ``(B, L, D)`` → ``(B, dim)`` unit vectors — ``Conv1d(D, dim, w)``,
    mean over time, L2 norm (torch is imported here, not with the module: ``vprbench list``)."""
    return _model_class()(in_dim, dim, kernel)


_CLASS: list[type] = []


def _model_class() -> type:
    if not _CLASS:
        import torch
        from torch import nn

        class SeqNetModule(nn.Module):
            def __init__(self, in_dim: int, dim: int, kernel: int) -> None:
                super().__init__()
                self.conv = nn.Conv1d(in_dim, dim, kernel_size=kernel)

            def forward(self, x: torch.Tensor) -> torch.Tensor:
                if x.ndim < 3:
                    x = x.unsqueeze(1)  # (B, D) is a sequence of one
                return nn.functional.normalize(self.conv(x.permute(0, 2, 1)).mean(-1), p=2, dim=1)

        _CLASS.append(SeqNetModule)
    return _CLASS[0]


def sequence_windows(n: int, window: int) -> np.ndarray:
    """``(n, L)`` int64: frame ``i``'s sequence ``i - L//2 … i + L - L//2 - 1`` of ``n`` frames,
    slid inwards at the ends (the authors' ``getSeqInds``); ``L`` is clipped to ``n``."""
    L = min(int(window), int(n))
    start = np.clip(np.arange(n) - L // 2, 0, max(n - L, 0))
    return start[:, None] + np.arange(L)[None, :]


def describe_sequences(model: Any, X: np.ndarray, window: int, *, batch: int = 512) -> np.ndarray:
    """``(N, dim)`` float32 SeqNet descriptors of one traversal's ``(N, D)`` descriptors."""
    import torch

    X = np.asarray(X, dtype=np.float32)
    if X.ndim != 2 or len(X) == 0:
        raise ValueError(f"SeqNet needs an (N, D) traversal, got shape {X.shape}")
    win = sequence_windows(len(X), window)
    xt = torch.from_numpy(X)
    model.eval()
    with torch.no_grad():
        return np.concatenate([model(xt[torch.from_numpy(win[a:a + batch])]).numpy()
                               for a in range(0, len(X), batch)]).astype(np.float32)


@dataclass
class FittedSeqNet:
    """A trained SeqNet and what its training recorded (``history``: per epoch ``loss``, ``val_auc``)."""

    model: Any  # the SeqNet module
    window: int
    epoch: int
    history: list[dict[str, float]] = field(default_factory=list)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return describe_sequences(self.model, X, self.window)


def _route_windows(idx: np.ndarray, places: np.ndarray, conditions: np.ndarray, window: int) -> np.ndarray:
    """``(len(idx), L)`` indices into the full arrays: each frame of ``idx``'s sequence among the
    frames of ``idx`` of its own condition, in place order."""
    out = np.empty((len(idx), min(window, max(len(idx), 1))), np.int64)
    pos = {int(i): k for k, i in enumerate(idx)}
    L = out.shape[1]
    for c in np.unique(conditions[idx]):
        mine = idx[conditions[idx] == c]
        mine = mine[np.argsort(places[mine], kind="stable")]
        if len(mine) < L:
            raise MethodError(f"seqnet: condition {int(c)} has {len(mine)} training frames, fewer than "
                              f"seqnet.window={L}; lower seqnet.window or train on more frames")
        for k, w in zip(mine, sequence_windows(len(mine), L)):
            out[pos[int(k)]] = mine[w]
    return out


def fit_seqnet(X: np.ndarray, places: np.ndarray, conditions: np.ndarray, config: SeqNetConfig, seed: int,
               metric: str = "cosine") -> FittedSeqNet:
    """Train SeqNet on training descriptors (see the module docstring).

    Args:
        X: ``(N, D)`` descriptors of the training frames of every condition (never the test split).
        places: ``(N,)`` place of each frame; conditions: ``(N,)`` condition label of each frame.
        seed: the unit's seed (weights, batches).

    Raises:
        MethodError: fewer than two conditions, or too few places for a batch (one line, the fix).
    """
    import torch

    from vprbench.methods.place_loss import PlaceBatchSampler, PlaceLoss
    from vprbench.plugins.diagnostics import retrieval_auc, validation_split
    from vprbench.plugins.method import TrainSet

    X = np.asarray(X, dtype=np.float32)
    places, conditions = np.asarray(places, np.int64), np.asarray(conditions, np.int64)
    if len(np.unique(conditions)) < 2:
        raise MethodError("seqnet: the place term needs training frames of at least two conditions (positives "
                          "cross conditions); use a dataset with two or more conditions")
    names = [str(c) for c in range(int(conditions.max()) + 1)]
    train = TrainSet(np.zeros((len(X), 1, 1, 1), np.uint8), conditions, names, places)
    fit_idx, val_idx = validation_split(train, config.validation_share)
    g = torch.Generator().manual_seed(int(seed))
    with torch.random.fork_rng(devices=[]):  # seeded weights, the process's own generator left as it was
        torch.manual_seed(int(seed))
        model = SeqNet(X.shape[1], config.dim or X.shape[1], config.kernel)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    loss_fn = PlaceLoss()
    sampler = PlaceBatchSampler(places[fit_idx], conditions[fit_idx], places_per_batch=config.places_per_batch,
                                exclude_within=config.exclude_within, owner="seqnet")
    fit_win = _route_windows(fit_idx, places, conditions, config.window)
    val_win = _route_windows(val_idx, places, conditions, config.window) if len(val_idx) else None
    xt = torch.from_numpy(X)
    best: tuple[float, int, Any] | None = None
    history = []
    for epoch in range(config.epochs):
        model.train()
        losses = []
        for idx, labels in sampler.batches(g):
            term = loss_fn(model(xt[torch.from_numpy(fit_win[idx])]), torch.from_numpy(labels))
            opt.zero_grad(set_to_none=True)
            term.loss.backward()
            opt.step()
            losses.append(float(term.loss.detach()))
        if not losses:
            raise MethodError(f"seqnet: no batch of {config.places_per_batch} places at least {config.exclude_within + 1} "
                              f"places apart could be drawn from {len(sampler.eligible)} training places; lower "
                              "seqnet.places_per_batch or seqnet.exclude_within")
        row = {"loss": float(np.mean(losses))}
        if val_win is not None:
            model.eval()
            with torch.no_grad():
                v = model(xt[torch.from_numpy(val_win)]).numpy()
            row["val_auc"] = retrieval_auc(v, conditions[val_idx], places[val_idx], metric)["single"]
        history.append(row)
        score = row.get("val_auc", float(epoch))  # no validation slice: the last epoch
        if best is None or score > best[0]:
            best = (score, epoch, {k: t.detach().clone() for k, t in model.state_dict().items()})
    model.load_state_dict(best[2])
    model.eval()
    return FittedSeqNet(model, config.window, best[1], history)


def rerank_by_sequence(D: np.ndarray, shortlist: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """The authors' sequence score of each query's short-listed references, and the best of them.

    Args:
        D: ``(n_ref, n_query)`` single-image distances of the image method.
        shortlist: ``(n_query, K)`` reference indices (SeqNet's nearest first).
        window: ``L``, frames per sequence (:func:`sequence_windows` of each traversal).

    Returns:
        ``(scores, order)``: ``(n_query, K)`` float64 ``mean_k D[r_k, q_k]`` of each candidate, and
        ``(n_query, K)`` its candidates sorted by it (ties: the short-list's order).
    """
    n_ref, n_q = D.shape
    L = min(int(window), n_ref, n_q)
    rw, qw = sequence_windows(n_ref, L), sequence_windows(n_q, L)
    scores = np.stack([np.asarray(D, np.float64)[rw[shortlist[q]], qw[q][None, :]].mean(axis=1) for q in range(n_q)]) \
        if n_q else np.zeros((0, shortlist.shape[1]))
    order = np.argsort(scores, axis=1, kind="stable")
    return scores, np.take_along_axis(shortlist, order, axis=1)


# ------------------------------------------------------------------------------- the matchers
def _fit(X: np.ndarray, conditions: np.ndarray, places: np.ndarray, config: SeqNetConfig, seed: int) -> FittedSeqNet:
    """:attr:`~vprbench.scoring.registry.MatcherSpec.fit` of both matchers: :func:`fit_seqnet`."""
    return fit_seqnet(X, places, conditions, config, seed)


def _confidence(d1: np.ndarray, d2: np.ndarray, kind: str) -> np.ndarray:
    """The run's single-image confidence from the best and second-best distances (float64)."""
    from vprbench.scoring.matching import ratio_confidence

    return -d1 if kind == "distance" else ratio_confidence(d1, d2)


def seqnet_match(Ds: np.ndarray, settings, D: np.ndarray):
    """Each query's nearest reference by cosine distance of SeqNet descriptors (the authors match
    L2-normalised SeqNet descriptors by L2 distance: the same order), the run's confidence."""
    from vprbench.scoring.matching import single_image

    return single_image(Ds, settings.single_confidence, settings.matcher.r_window)


def seqnet_seqslam_match(Ds: np.ndarray, settings, D: np.ndarray):
    """SeqNet's top ``k`` references per query re-ranked by the authors' sequence score on the
    method's own distances ``D`` (:func:`rerank_by_sequence`); the confidence compares the best
    and second-best re-ranked scores (``distance``: minus the best)."""
    from vprbench.scoring.matching import MatchResult, top_k

    config = settings.config_of("seqnet-seqslam")
    shortlist = top_k(Ds, config.k)
    scores, order = rerank_by_sequence(D, shortlist, config.window)
    ranked = np.sort(scores, axis=1, kind="stable")
    d2 = ranked[:, 1] if ranked.shape[1] > 1 else np.full(len(ranked), np.inf)
    return MatchResult(order[:, 0].astype(np.int64), _confidence(ranked[:, 0], d2, settings.single_confidence))


def _register() -> None:
    from vprbench.scoring.registry import register_matcher

    register_matcher("seqnet", title="SeqNet sequence descriptors (cosine nearest neighbour)", default=False,
                     config=SeqNetConfig, fit=_fit, distance="cosine")(seqnet_match)
    register_matcher("seqnet-seqslam", title="SeqNet short-list, sequence re-ranking", default=False,
                     config=SeqNetSeqSLAMConfig, fit=_fit, distance="cosine")(seqnet_seqslam_match)


_register()
