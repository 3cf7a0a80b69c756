"""The seams, as Python protocols: any object with these methods plugs into
:class:`ssmg.Navigator`. An exception raised by a model, or an answer of the wrong kind,
does not stop the navigator: it reports a ``PerceptionFailed`` or ``ReasonerFailed``
recovery event whose ``detail`` carries the exception's type and message, and goes on
without that model's answer for the step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Protocol, Sequence, Tuple, runtime_checkable

import numpy as np

from ._ssmg import Observation


@dataclass
class Detection:
    """One detection: ``category``, ``score`` in [0, 1], ``box`` ``(u_min, v_min, u_max,
    v_max)`` in pixels (the max exclusive), and an optional ``mask`` ``(H, W) bool``
    (the box is filled when it is left out). A dict with the same keys also works."""

    category: str
    score: float
    box: Tuple[int, int, int, int]
    mask: Optional[np.ndarray] = None


@runtime_checkable
class Detector(Protocol):
    """An open-vocabulary detector (Grounding DINO + SAM, YOLO, ...). Return an empty
    list when nothing is seen; raise only when the model itself failed."""

    def detect(self, obs: Observation) -> Sequence[Detection]: ...


@runtime_checkable
class Scorer(Protocol):
    """Image-text relevance for the value map (BLIP-2 ITM, CLIP): a finite float."""

    def score(self, obs: Observation, text: str) -> float: ...


@runtime_checkable
class Captioner(Protocol):
    """A caption of the observation, kept with each object view."""

    def caption(self, obs: Observation) -> str: ...


@runtime_checkable
class ChatModel(Protocol):
    """A vision-language chat model. ``messages`` is a list of dicts ``{"role":
    "system" | "user" | "assistant", "content": [part, ...]}``, each part ``{"type":
    "text", "text": str}`` or ``{"type": "image", "png": bytes}``; return the answer's
    text. ssmg builds the prompts and parses the answers (a garbled answer falls back
    to a neutral belief)."""

    def complete(self, messages: list[dict[str, Any]]) -> str: ...
