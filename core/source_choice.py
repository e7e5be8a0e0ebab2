"""Which of a view's ranked sources the network sees; ``pva-infer`` and training share the rule.

``select_sources(pairs, num, scores=None, min_score=0.0) -> (sources, note)``

``pairs`` lists a reference's sources best first (pair.txt's order), ``scores``
their view-selection scores (MVSNet's, :mod:`pvamvs.core.view_score`). The network
takes the first ``num`` that score at least ``min_score`` times the best one; with
fewer, those are repeated in order to fill ``num`` (the released VA-MVSNet
aggregation averages over sources, so a repeated source is a sound stand-in).
Unknown or non-finite scores, all-zero scores and ``min_score`` 0 keep the public
code's rule: the first ``num`` whatever their scores. ``note`` says what was left out
or repeated ("" when neither).

Why: in a sparse ring a view's next-but-one neighbour, at twice the angle, scores
under 1% of its neighbour and sees little of the reference at a useful angle;
the trained models match worse with it than with the good sources repeated.
"""
from __future__ import annotations

import math

# pva-infer's default share of the best source's score a source needs
MIN_SOURCE_SCORE = 0.05


def select_sources(pairs: list[int], num: int, scores: list[float] | None = None, min_score: float = 0.0) -> tuple[list[int], str]:
    if not pairs:
        return [], "no source views"
    left_out: list[int] = []
    if min_score > 0 and scores is not None and len(scores) == len(pairs) and all(map(math.isfinite, scores)) and max(scores) > 0:
        floor = min_score * max(scores)
        left_out = [p for p, sc in zip(pairs[:num], scores) if sc < floor]
        pairs = [p for p, sc in zip(pairs, scores) if sc >= floor]
    if len(pairs) >= num:
        return pairs[:num], ""
    chosen = [pairs[i % len(pairs)] for i in range(num)]
    if left_out:
        why = f"source{'s' if len(left_out) > 1 else ''} {', '.join(map(str, left_out))} scored under {min_score * 100:g}% of the best one's"
        return chosen, f"{why}; {len(pairs)} used, repeated to fill {num}"
    return chosen, f"only {len(pairs)} sources, repeated to fill {num}"
