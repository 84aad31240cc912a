"""Method protocol, the registry of methods by name, `resolve()` and the stateful `Resolver`.

Names are the same everywhere: library, `flow_optimizer`'s `method` parameter, experiment files,
bags. Method modules register themselves on import (see `hydroarm_control.resolution.__init__`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel, as_vector
from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.resolution.base import Resolution, ResolutionParams
from hydroarm_control.resolution.errors import ResolutionArgumentError


class UnknownMethodError(HydroarmError, KeyError):
    """A method name that is not registered; the message lists the available ones."""

    def __init__(self, name: str, available: list[str]) -> None:
        self.name = name
        self.available = available
        super().__init__(f"unknown resolution method {name!r}; available: {', '.join(available)}")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


class Method(Protocol):
    """One redundancy-resolution method: q, xdot -> joint velocities for one control step.

    `previous` is the joint velocity commanded at the previous step (None for a single step): the
    joint acceleration limits refer to it, and the optimal method smooths towards it. `limit_q`
    is the position the joint position limits refer to (None: q; the optimizer node passes its
    setpoint). Inputs are already validated when `solve` is called.
    """

    @property
    def name(self) -> str: ...

    def solve(self, model: ArmModel, q: FloatArray, xdot: FloatArray, params: ResolutionParams,
              previous: FloatArray | None = None, limit_q: FloatArray | None = None
              ) -> Resolution: ...


_METHODS: dict[str, Method] = {}


def register(method: Method) -> Method:
    if method.name in _METHODS:
        raise ResolutionArgumentError(f"resolution method {method.name!r} registered twice")
    _METHODS[method.name] = method
    return method


def methods() -> Mapping[str, Method]:
    """Registered methods by name (read-only view)."""
    return dict(_METHODS)


def get_method(name: str) -> Method:
    try:
        return _METHODS[name]
    except KeyError:
        raise UnknownMethodError(name, sorted(_METHODS)) from None


def _validated(model: ArmModel, q: object, xdot: object) -> tuple[FloatArray, FloatArray]:
    return as_vector(q, model.n, "q"), as_vector(xdot, 3, "xdot")


def resolve(model: ArmModel, q: object, xdot: object, method: str,
            params: ResolutionParams | None = None, previous: object | None = None) -> Resolution:
    """Resolve one control step: endpoint velocity `xdot` [m/s] at joints `q` [rad].

    `params` default to the model's config. Raises InputError on NaN/inf/wrong-length input and
    UnknownMethodError on a bad name; never returns NaN.
    """
    qv, xv = _validated(model, q, xdot)
    prev = None if previous is None else as_vector(previous, model.n, "previous")
    p = params if params is not None else ResolutionParams.from_config(model.config)
    return get_method(method).solve(model, qv, xv, p, prev)


class Resolver:
    """Stateful resolver for control loops: remembers the last commanded q_dot (warm start,
    smoothing) and lets the method change at run time."""

    def __init__(self, model: ArmModel, method: str, params: ResolutionParams | None = None
                 ) -> None:
        self.model = model
        self.params = params if params is not None else ResolutionParams.from_config(model.config)
        self._method = get_method(method)
        self.previous: FloatArray | None = None
        self.fallback_count = 0  # steps whose method fell back (Resolution.fallback), for nodes
        # What a receding-horizon method (`preview`) carries between steps; created on demand.
        self.memory: Any = None

    @property
    def method(self) -> str:
        return self._method.name

    @method.setter
    def method(self, name: str) -> None:
        self._method = get_method(name)
        self.memory = None

    @property
    def uses_preview(self) -> bool:
        """The method looks ahead along a `Preview` of the path when one is given."""
        return bool(getattr(self._method, "uses_preview", False))

    def reset(self) -> None:
        self.previous = None
        self.memory = None

    def step(self, q: object, xdot: object, limit_q: object | None = None,
             preview: Any = None) -> Resolution:
        """One step at measured `q`; `limit_q` (default q) is where the joint limits are held.
        `preview` (a `resolution.preview.Preview`, the predicted path ahead) is used by methods
        that look ahead and ignored by the others."""
        qv, xv = _validated(self.model, q, xdot)
        lq = None if limit_q is None else as_vector(limit_q, self.model.n, "limit_q")
        if self.uses_preview:
            if self.memory is None:
                self.memory = self._method.new_memory()  # type: ignore[attr-defined]
            result = self._method.solve_ahead(  # type: ignore[attr-defined]
                self.model, qv, xv, self.params, self.previous, preview, self.memory, lq)
        else:
            result = self._method.solve(self.model, qv, xv, self.params, self.previous, lq)
        self.previous = np.array(result.qdot, copy=True)
        if result.fallback:
            self.fallback_count += 1
        return result
