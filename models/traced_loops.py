"""Loops that an ONNX export keeps as loops: ``Scan`` and ``Loop`` nodes whose
body is traced once, instead of one copy of the body per iteration.

While the main graph is traced, :func:`traced_scan` and :func:`traced_loop` run
their step eagerly in Python (so everything after them is traced on real
values) and leave one placeholder node, ``pva.export::TracedLoop`` with a
``tag``; they record a :class:`LoopSpec` in the list of loops the exporter gives
(``DepthNet.traced_loops``; without it a trace unrolls the loop as before). The exporter (:mod:`pvamvs.export.loop_graph`)
then traces each step on its own and puts the Scan or Loop in the placeholder's
place.

- scan: ``step(states, x_k, *outer) -> (states, outputs)`` over the slices
  ``x[:, k]`` of a scan input [B, K, ...]; the placeholder's inputs are
  (x, *outer, *initial states), its outputs (*final states, *outputs as [K, ...]).
- loop: ``step(j, states, *outer) -> states`` for j = 0 .. len(count) - 1
  (``count`` a 1-D tensor whose length is the trip count, possibly 0); inputs
  (count, *outer, *initial states), outputs the final states.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

PLACEHOLDER = "TracedLoop"
PLACEHOLDER_DOMAIN = "pva.export"


def untraced(fn, *args):
    """``fn(*args)`` evaluated outside the trace while tracing: the result enters
    the graph as a constant (for weight transforms: one initializer instead of
    the ops that built it), and modules called inside push no scopes on the
    tracer (which a custom Function's forward, run under a paused tracer, cannot)."""
    if not torch.jit.is_tracing():
        return fn(*args)
    state = torch._C._get_tracing_state()
    torch._C._set_tracing_state(None)
    try:
        with torch.no_grad():
            out = fn(*args)
    finally:
        torch._C._set_tracing_state(state)
    if isinstance(out, (tuple, list)):
        return type(out)(None if t is None else t.detach() for t in out)
    return out.detach()


@dataclass
class LoopSpec:
    """What the exporter needs to trace one placeholder's body."""

    tag: str
    kind: str  # "scan" or "loop"
    step: Callable
    n_state: int
    example: tuple[torch.Tensor, ...]  # the body's example inputs: (*states, x_0, *outer) or (j, *states, *outer)


class _Placeholder(torch.autograd.Function):
    """Base of the per-call Function made by :func:`_apply` (the tracer records
    only tensors and numbers as a Function's arguments, so the step and the
    counts are class attributes)."""

    run: Callable
    tag: str
    n_out: int

    @classmethod
    def _symbolic(cls, g, *inputs):
        return g.op(f"{PLACEHOLDER_DOMAIN}::{PLACEHOLDER}", *inputs, tag_s=cls.tag, outputs=cls.n_out)


def _apply(tag: str, run: Callable, n_out: int, inputs: list[torch.Tensor]) -> list[torch.Tensor]:
    fn = type(PLACEHOLDER, (_Placeholder,), {
        "run": staticmethod(run), "tag": tag, "n_out": n_out,
        "forward": staticmethod(lambda ctx, *xs: tuple(untraced(run, *xs))),
        "symbolic": staticmethod(lambda g, *xs: fn._symbolic(g, *xs)),
    })
    out = fn.apply(*inputs)
    return list(out) if isinstance(out, tuple) else [out]


def traced_scan(loops: list | None, step: Callable, x: torch.Tensor, outer: list[torch.Tensor],
                states: list[torch.Tensor], n_out: int) -> list[torch.Tensor]:
    """``step`` over ``x[:, k]``; returns [*final states, *outputs stacked as [K, ...]].
    ``loops``: the exporter's list of traced loops; outside tracing, or with None,
    the plain Python loop (which a trace unrolls)."""
    n_outer = len(outer)

    def run(x_, *rest):
        outer_, st = list(rest[:n_outer]), list(rest[n_outer:])
        outs: list[list[torch.Tensor]] = [[] for _ in range(n_out)]
        for k in range(x_.shape[1]):
            st, step_outs = step(st, x_[:, k], *outer_)
            for acc, o in zip(outs, step_outs):
                acc.append(o)
        return tuple(st) + tuple(torch.stack(o, 0) for o in outs)

    if not torch.jit.is_tracing() or loops is None:  # eager, or a trace that unrolls
        return list(run(x, *outer, *states))
    tag = f"scan{len(loops)}"
    example = tuple(t.detach().clone() for t in [*states, x[:, 0], *outer])
    loops.append(LoopSpec(tag, "scan", step, len(states), example))
    return _apply(tag, run, len(states) + n_out, [x, *outer, *states])


def traced_loop(loops: list | None, step: Callable, count: torch.Tensor, outer: list[torch.Tensor],
                states: list[torch.Tensor]) -> list[torch.Tensor]:
    """``step(j, states, *outer)`` for j in range(len(count)); returns the final states."""
    n_outer = len(outer)

    def run(count_, *rest):
        outer_, st = list(rest[:n_outer]), list(rest[n_outer:])
        for j in range(count_.shape[0]):
            st = step(torch.tensor(j, dtype=torch.int64), st, *outer_)
        return tuple(st)

    if not torch.jit.is_tracing() or loops is None:
        return list(run(count, *outer, *states))
    tag = f"loop{len(loops)}"
    example = tuple(t.detach().clone() for t in [torch.tensor(0, dtype=torch.int64), *states, *outer])
    loops.append(LoopSpec(tag, "loop", step, len(states), example))
    return _apply(tag, run, len(states), [count, *outer, *states])


class LoopBody(torch.nn.Module):
    """A step as a module, for tracing a body on its own. ``owner``: the module
    whose submodules the step calls (their weights become the graph's parameters)."""

    def __init__(self, spec: LoopSpec, owner: torch.nn.Module):
        super().__init__()
        self.spec = spec
        self.owner = owner

    def forward(self, *args: torch.Tensor):
        n = self.spec.n_state
        if self.spec.kind == "scan":
            new, outs = self.spec.step(list(args[:n]), args[n], *args[n + 1:])
            return tuple(new) + tuple(outs)
        return tuple(self.spec.step(args[0], list(args[1:n + 1]), *args[n + 1:]))
