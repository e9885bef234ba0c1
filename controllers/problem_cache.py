"""Built DRHC problems shared across the episodes and controllers of one process.

Building one coupling pattern's problem costs milliseconds (a condensed QP: ~4 ms on tube_lti_6;
the hovercraft's CasADi NLP: ~80 ms), and every episode's controllers used to build the same ones
again: 0.95 s of a 1.5 s hovercraft_6 episode. Problems are now kept by a digest of everything
their build reads (:func:`shared_build`), and each controller gets its own ``clone()``: the
matrices and CasADi functions are shared and never written, the warm starts and counters are
its own, so a rollout is bit-identical whether its problems were built or reused.

At most :data:`MAX_PROBLEMS` are kept (least recently used first out); :func:`clear_problems`
empties the cache.
"""

from __future__ import annotations

import hashlib
import pickle
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Protocol, TypeVar

from drhc_env.spec import AgentSpec

MAX_PROBLEMS = 64


class Cloneable(Protocol):
    """A built problem that can hand out copies with their own solver state."""

    def clone(self) -> Any:
        """A copy sharing the built data, with fresh warm starts and counters."""
        ...


ProblemT = TypeVar("ProblemT", bound=Cloneable)

_PROBLEMS: OrderedDict[bytes, Any] = OrderedDict()


def shared_problem(key: tuple[Any, ...], build: Callable[[], ProblemT]) -> ProblemT:
    """A clone of the problem built for ``key`` (built with ``build()`` the first time).

    Args:
        key: Everything the build reads (picklable); a key that cannot be pickled is built
            without the cache.
        build: Builds the problem.
    """
    try:
        digest = hashlib.blake2b(pickle.dumps(key, protocol=5), digest_size=20).digest()
    except (pickle.PicklingError, TypeError, AttributeError):
        return build()
    proto = _PROBLEMS.get(digest)
    if proto is None:
        proto = _PROBLEMS[digest] = build()
        while len(_PROBLEMS) > MAX_PROBLEMS:
            _PROBLEMS.popitem(last=False)
    else:
        _PROBLEMS.move_to_end(digest)
    clone: ProblemT = proto.clone()
    return clone


def shared_build(cls: Callable[..., ProblemT], spec: AgentSpec, *args: Any) -> ProblemT:
    """A clone of ``cls(spec, *args)``, a DRHC problem, built once per process.

    Of ``spec`` a problem's build reads only the model, δ, N and Q, R, S (the discretization and
    :func:`~controllers.cost.cost_blocks`), so vehicles that differ only in their names and
    neighbours share their problems; ``args`` are part of the key as given.
    """
    key = (getattr(cls, "__qualname__", repr(cls)), spec.model, spec.dt, spec.horizon_steps,
           spec.Q, spec.R, spec.S, *args)  # fmt: skip
    return shared_problem(key, lambda: cls(spec, *args))


def clear_problems() -> None:
    """Forget every cached problem (the next controllers build theirs again)."""
    _PROBLEMS.clear()


def cached_problems() -> int:
    """How many problems the cache holds."""
    return len(_PROBLEMS)
