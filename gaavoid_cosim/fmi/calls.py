"""The per-frame FMI calls through fmpy's low-level functions, with buffers made once.

fmpy's convenience methods (``setFloat64``, ``doStep``, ``getFloat64``,
``getDirectionalDerivative``) build new ctypes arrays on every call; at one call
per variable group per frame that costs more than a whole CoSimulation step of
the project's FMU.  :class:`FrameCalls` holds the value-reference arrays and the
value buffers of one instance, and calls the C functions fmpy bound when it
loaded the binary (with fmpy's argument types) on them, checking each status
as fmpy does: a status above ``warning`` raises fmpy's ``FMICallException``.
When fmpy's call logger is set, fmpy's own wrappers are called, so the log
stays complete.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["FrameCalls"]


def _array(ctype: Any, values: Sequence[float] | Sequence[int]) -> Any:
    return (ctype * max(1, len(values)))(*values)


def _checked(fmu: Any, name: str) -> Any:
    """The C function ``name`` of a loaded FMU, raising on a status above warning."""
    from fmpy.fmi1 import FMICallException

    if getattr(fmu, "fmiCallLogger", None) is not None:
        return getattr(fmu, name)  # fmpy's wrapper: it logs, checks and raises
    c_fun = fmu._functions[name]

    def call(*args: Any) -> int:
        status = c_fun(*args)
        if status > 1:  # fmi2/fmi3: 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal
            raise FMICallException(function=name, status=status)
        return status

    return call


class FrameCalls:
    """Set inputs, step, get outputs and directional derivatives of one FMU instance.

    Parameters
    ----------
    fmu : fmpy FMU object
        An instantiated ``FMU3Model``/``FMU3Slave``/``FMU2Model``/``FMU2Slave``.
    fmi_version : {"2.0", "3.0"}
    in_vrs, out_vrs : sequence of int
        Value references of the inputs set and the outputs read every frame.

    Notes
    -----
    :meth:`get` returns a view of the output buffer: copy it before the next
    call if it must be kept.
    """

    def __init__(
        self, fmu: Any, fmi_version: str, in_vrs: Sequence[int], out_vrs: Sequence[int]
    ) -> None:
        self._fmu = fmu
        self._fmi3 = fmi_version == "3.0"
        vr_type = ctypes.c_uint32 if self._fmi3 else ctypes.c_uint
        self._vr_type = vr_type
        self._n_in, self._n_out = len(in_vrs), len(out_vrs)
        self._in_vrs = _array(vr_type, in_vrs)
        self._out_vrs = _array(vr_type, out_vrs)
        self._in_buf = _array(ctypes.c_double, [0.0] * self._n_in)
        self._out_buf = _array(ctypes.c_double, [0.0] * self._n_out)
        self._in_view = np.frombuffer(self._in_buf, dtype=np.float64)[: self._n_in]
        self._out_view = np.frombuffer(self._out_buf, dtype=np.float64)[: self._n_out]
        self._flags = [ctypes.c_bool() for _ in range(3)] if self._fmi3 else []
        self._flag_refs = [ctypes.byref(f) for f in self._flags]
        self._last_time = ctypes.c_double()
        self._last_time_ref = ctypes.byref(self._last_time)
        self._directional: dict[tuple[tuple[int, ...], tuple[int, ...]], tuple[Any, ...]] = {}
        self._component = fmu.component
        prefix = "fmi3" if self._fmi3 else "fmi2"
        self._set_fn = _checked(fmu, f"{prefix}SetFloat64" if self._fmi3 else "fmi2SetReal")
        self._get_fn = _checked(fmu, f"{prefix}GetFloat64" if self._fmi3 else "fmi2GetReal")
        self._derivative_fn = _checked(fmu, f"{prefix}GetDirectionalDerivative")
        # Model Exchange instances have no doStep: looked up on first use
        self._step_fn: Any = None

    def set(self, values: np.ndarray) -> None:
        """Set the inputs (FMU units, order of ``in_vrs``)."""
        if not self._n_in:
            return
        self._in_view[:] = values
        if self._fmi3:
            self._set_fn(self._component, self._in_vrs, self._n_in, self._in_buf, self._n_in)
        else:
            self._set_fn(self._component, self._in_vrs, self._n_in, self._in_buf)

    def get(self) -> np.ndarray:
        """The outputs now (FMU units, order of ``out_vrs``), a view of the buffer."""
        if self._fmi3:
            self._get_fn(self._component, self._out_vrs, self._n_out, self._out_buf, self._n_out)
        else:
            self._get_fn(self._component, self._out_vrs, self._n_out, self._out_buf)
        return self._out_view

    def do_step(self, t: float, h: float) -> bool:
        """One CoSimulation step from ``t`` over ``h`` s; True if the FMU asks to terminate."""
        step = self._step_fn
        if step is None:
            step = self._step_fn = _checked(self._fmu, "fmi3DoStep" if self._fmi3 else "fmi2DoStep")
        if self._fmi3:
            refs = self._flag_refs
            step(self._component, t, h, True, refs[0], refs[1], refs[2], self._last_time_ref)
            return bool(self._flags[1].value)
        step(self._component, t, h, True)
        return False

    def directional(
        self, unknowns: Sequence[int], knowns: Sequence[int], seed: Sequence[float]
    ) -> np.ndarray:
        """``d(unknowns)/d(knowns) . seed`` (FMU units), a view of a buffer kept per query.

        The buffers of each (unknowns, knowns) pair are made on its first call.
        """
        key = (tuple(unknowns), tuple(knowns))
        bufs = self._directional.get(key)
        if bufs is None:
            n_u, n_k = len(unknowns), len(knowns)
            seed_buf = _array(ctypes.c_double, [0.0] * n_k)
            out_buf = _array(ctypes.c_double, [0.0] * n_u)
            bufs = self._directional[key] = (
                _array(self._vr_type, unknowns),
                n_u,
                _array(self._vr_type, knowns),
                n_k,
                seed_buf,
                np.frombuffer(seed_buf, dtype=np.float64)[:n_k],
                out_buf,
                np.frombuffer(out_buf, dtype=np.float64)[:n_u],
            )
        u_vrs, n_u, k_vrs, n_k, seed_buf, seed_view, out_buf, out_view = bufs
        seed_view[:] = seed
        if self._fmi3:
            self._derivative_fn(
                self._component, u_vrs, n_u, k_vrs, n_k, seed_buf, n_k, out_buf, n_u
            )
        else:
            self._derivative_fn(self._component, u_vrs, n_u, k_vrs, n_k, seed_buf, out_buf)
        return out_view

    def prepared_directional(
        self, unknown: int, knowns: Sequence[int], seed: Sequence[float]
    ) -> Callable[[], float]:
        """:meth:`directional` of one unknown with fixed knowns and seed, as a call of no arguments.

        The call returns ``d(unknown)/d(knowns) . seed`` (FMU units) as a float;
        its buffers are its own (made here, the seed written once).
        """
        n_k = len(knowns)
        u_vrs = _array(self._vr_type, [unknown])
        k_vrs = _array(self._vr_type, knowns)
        seed_buf = _array(ctypes.c_double, list(seed))
        out_buf = _array(ctypes.c_double, [0.0])
        fn, component = self._derivative_fn, self._component
        if self._fmi3:

            def call3() -> float:
                fn(component, u_vrs, 1, k_vrs, n_k, seed_buf, n_k, out_buf, 1)
                return out_buf[0]

            return call3

        def call2() -> float:
            fn(component, u_vrs, 1, k_vrs, n_k, seed_buf, out_buf)
            return out_buf[0]

        return call2
