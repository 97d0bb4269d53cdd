"""The settings a cell is scored with, in one typed object, checked once where it is made.

The run's options (``matcher.*``, ``single_confidence``, ``metrics.recall_at``, the dataset's
``metrics.recall_over`` and ``metrics.soft_ground_truth``) are resolved by the engine into one
:class:`CellSettings`; :func:`vprbench.scoring.cell_scoring.evaluate_cell` and every matcher and metric
read them from it, never as loose arguments.
"""
from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Any, Callable, ContextManager

from vprbench.errors import ConfigError
from vprbench.scoring.matching import SeqSLAMConfig
from vprbench.scoring.metric_columns import DEFAULT_RECALL_AT
from vprbench.scoring.metrics import RECALL_OVER
from vprbench.scoring.soft_ground_truth import SOFT_MODES

#: Single-image confidences (``single_confidence``): ``1 - d_best/d_second`` or ``-d_best``.
SINGLE_CONFIDENCES = ("ratio", "distance")


@dataclass(frozen=True)
class CellSettings:
    """How one (reference, query) cell is matched and scored.

    Attributes:
        matcher: SeqSLAM parameters (``matcher.*``); also what a plugin matcher reads of them.
        single_confidence: single-image confidence, one of :data:`SINGLE_CONFIDENCES`.
        recall_at: recall@N values besides 1 and 5 (``metrics.recall_at``).
        recall_over: recall@N's denominator, ``matchable`` (Q⁺) or ``all`` (``metrics.recall_over``).
        soft_ground_truth: what a best match on a soft-only reference means (``mask``, ``hard``,
            ``skip``; :mod:`vprbench.scoring.soft_ground_truth`).
        memory_mb: extra memory (MB) a tiled cell may use (None: from the machine).
        workers: processes scoring cells at once (``--jobs``): they share the budget taken from
            the machine where ``memory_mb`` is None.
        device: where tiled SeqSLAM runs (``cpu``, ``cuda``).
        matchers: the matchers a cell is scored with (``--matchers``), or None: every registered
            default one (``seqslam``, ``single`` and plugins').
        matcher_configs: ``((name, config), …)``, each matcher's own parameters (``--set NAME.KEY=…``);
            a matcher with a config class and no entry gets its defaults (:meth:`config_of`).

    Raises:
        ConfigError: a value is not one the field takes (names the field and the choices).
    """

    matcher: SeqSLAMConfig = field(default_factory=SeqSLAMConfig)
    single_confidence: str = "ratio"
    recall_at: tuple[int, ...] = DEFAULT_RECALL_AT
    recall_over: str = "matchable"
    soft_ground_truth: str = "mask"
    memory_mb: float | None = None
    workers: int = 1
    device: str = "cpu"
    matchers: tuple[str, ...] | None = None
    matcher_configs: tuple[tuple[str, Any], ...] = ()

    def config_of(self, name: str) -> Any:
        """Matcher ``name``'s parameters: its entry of :attr:`matcher_configs`, else its config
        class's defaults (None for a matcher without one)."""
        for held, config in self.matcher_configs:
            if held == name:
                return config
        from vprbench.scoring.registry import matcher_spec

        spec = matcher_spec(name)
        return spec.config() if spec is not None and spec.config is not None else None

    def __post_init__(self) -> None:
        for name, value, choices in (("single_confidence", self.single_confidence, SINGLE_CONFIDENCES),
                                     ("recall_over", self.recall_over, RECALL_OVER),
                                     ("soft_ground_truth", self.soft_ground_truth, SOFT_MODES)):
            if value not in choices:
                raise ConfigError(f"{name}={value!r}; use one of {', '.join(choices)}")
        if not isinstance(self.matcher, SeqSLAMConfig):
            raise ConfigError(f"matcher: expected SeqSLAMConfig, got {type(self.matcher).__name__}")
        try:
            ns = tuple(int(n) for n in self.recall_at)
        except (TypeError, ValueError):
            raise ConfigError(f"recall_at={self.recall_at!r}; give whole numbers >= 1, e.g. (10, 20)") from None
        if any(n < 1 for n in ns):
            raise ConfigError(f"recall_at={self.recall_at!r}; give whole numbers >= 1, e.g. (10, 20)")
        object.__setattr__(self, "recall_at", ns)
        if self.matchers is not None:
            object.__setattr__(self, "matchers", tuple(self.matchers))


def no_timer(name: str) -> ContextManager[Any]:
    """The default timer of :func:`~vprbench.scoring.cell_scoring.evaluate_cell`: times nothing."""
    return nullcontext()


#: A timer: ``timer(stage_name)`` is a context manager around that stage's work (the engine passes
#: :func:`vprbench.stages.stage`).
Timer = Callable[[str], ContextManager[Any]]
