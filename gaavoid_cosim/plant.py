"""Plant adapter: one FMU, stepped through fmpy, spoken to by contract name.

This is the only module that talks FMI.  It loads an FMU of FMI 2.0 or 3.0,
Model Exchange (ME) or Co-Simulation (CS), checks it against the plant
interface contract (:mod:`gaavoid_cosim.contract`) and steps it one
communication interval at a time:

* **ME** is integrated with fmpy's CVode solver.  The inputs are held constant
  over a communication step and change at its end, so the solver is
  re-initialised at every step (otherwise its history spans the input jump
  and the error grows by orders of magnitude).
* **CS** is advanced with ``doStep``.

Every fault becomes one :class:`PlantError` subclass whose message names the
FMU and the variable or call at fault.
"""

from __future__ import annotations

import math
import shutil
import sys
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gaavoid_cosim import contract


class PlantError(Exception):
    """Base class of every plant fault; the message is meant for the user."""


class PlantLoadError(PlantError):
    """The file is missing, not an FMU, or cannot run on this platform."""


class ContractError(PlantError):
    """The FMU does not satisfy the plant interface contract.

    Attributes
    ----------
    problems : list of str
        One line per missing or wrong variable.
    """

    def __init__(self, path: Path, problems: list[str]) -> None:
        self.problems = problems
        lines = "\n".join(f"  - {p}" for p in problems)
        super().__init__(f"{path}: does not satisfy plant contract v1:\n{lines}")


class PlantStepError(PlantError):
    """A step failed: bad input, an error status from the FMU, or NaN outputs."""


@dataclass(frozen=True)
class PlantInfo:
    """What the adapter learned from ``modelDescription.xml``.

    Attributes
    ----------
    path : pathlib.Path
        The FMU file.
    fmi_version : str
        ``"2.0"`` or ``"3.0"``.
    kind : str
        ``"ME"`` or ``"CS"``: the interface the adapter uses.
    model_name : str
        The model's name.
    generation_tool : str
        The tool that exported the FMU, if declared.
    directional_derivatives : bool
        Whether the interface provides directional derivatives.
    can_get_set_state : bool
        Whether FMU state save/restore is supported.
    """

    path: Path
    fmi_version: str
    kind: str
    model_name: str
    generation_tool: str
    directional_derivatives: bool
    can_get_set_state: bool


class _HeldInputs:
    """Stand-in for fmpy's input object: inputs are set once per step and held."""

    def apply(self, time: float, continuous: bool = True, discrete: bool = True) -> None:
        return None


def _fmpy():
    import fmpy

    return fmpy


def _read_description(path: Path):
    """Read and sanity-check an FMU's model description, or raise PlantLoadError."""
    if not path.exists():
        raise PlantLoadError(f"{path}: no such FMU file")
    if not path.is_file():
        raise PlantLoadError(f"{path}: is not a file")
    if not zipfile.is_zipfile(path):
        raise PlantLoadError(f"{path}: is not an FMU (not a zip archive)")
    with zipfile.ZipFile(path) as zf:
        if "modelDescription.xml" not in zf.namelist():
            raise PlantLoadError(f"{path}: is not an FMU (no modelDescription.xml in the archive)")
    from fmpy.model_description import read_model_description

    try:
        md = read_model_description(str(path), validate=True)
    except Exception as exc:  # fmpy raises plain Exception / lxml errors
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PlantLoadError(f"{path}: invalid modelDescription.xml: {first}") from exc
    if md.fmiVersion not in ("2.0",) and not str(md.fmiVersion).startswith("3."):
        raise PlantLoadError(f"{path}: FMI {md.fmiVersion} is not supported (FMI 2.0 and 3.0 are)")
    return md


class Plant:
    """A plant FMU behind the contract names.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.fmu`` file.
    kind : {"auto", "ME", "CS"}
        Interface to use; ``"auto"`` prefers Co-Simulation when the FMU offers
        both, since the exporter then chose its own solver.
    rtol : float
        Relative tolerance of the CVode solver for Model Exchange (absolute
        tolerance is ``rtol`` times each state's nominal value).
    instance_name : str
        Name given to the FMU instance.

    Raises
    ------
    PlantLoadError
        The file is missing, corrupt or has no binary for this platform.
    ContractError
        Contract variables are missing or have the wrong causality or unit.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        kind: str = "auto",
        rtol: float = 1e-6,
        instance_name: str = "plant",
    ) -> None:
        self.path = Path(path)
        if kind not in ("auto", "ME", "CS"):
            raise ValueError(f"Plant: kind must be 'auto', 'ME' or 'CS', got {kind!r}")
        if not (0 < rtol < 1):
            raise ValueError(f"Plant: rtol must be in (0, 1), got {rtol!r}")
        self.rtol = float(rtol)
        self._instance_name = instance_name
        self._md = _read_description(self.path)
        self.info = self._choose_interface(kind)
        self._check_platform()
        self._vars = {v.name: v for v in self._md.modelVariables}
        self._inputs, self._outputs = self._check_contract()
        self._in_vrs = [self._inputs[n].valueReference for n in contract.INPUTS]
        self._out_vrs = [self._outputs[n].valueReference for n in contract.OUTPUTS]
        self._unzip_dir = tempfile.mkdtemp(prefix="gaavoid-fmu-")
        try:
            _fmpy().extract(str(self.path), unzipdir=self._unzip_dir)
        except Exception as exc:
            shutil.rmtree(self._unzip_dir, ignore_errors=True)
            raise PlantLoadError(f"{self.path}: cannot extract the archive: {exc}") from exc
        self._fmu: Any = None
        self._solver: Any = None
        self._time = 0.0
        self._held = np.zeros(len(contract.INPUTS))
        self._sens = self._sensitivity_plan()

    # ------------------------------------------------------------------ loading

    def _choose_interface(self, kind: str) -> PlantInfo:
        md = self._md
        offers = {"ME": md.modelExchange, "CS": md.coSimulation}
        if kind == "auto":
            kind = "CS" if offers["CS"] is not None else "ME"
        iface = offers[kind]
        if iface is None:
            available = [k for k, v in offers.items() if v is not None] or ["none"]
            raise PlantLoadError(
                f"{self.path}: has no {kind} interface (offers: {', '.join(available)})"
            )
        return PlantInfo(
            path=self.path,
            fmi_version="3.0" if str(md.fmiVersion).startswith("3.") else "2.0",
            kind=kind,
            model_name=md.modelName or "",
            generation_tool=md.generationTool or "",
            directional_derivatives=self._declares_directional_derivatives(kind),
            can_get_set_state=bool(getattr(iface, "canGetAndSetFMUstate", False)),
        )

    def _declares_directional_derivatives(self, kind: str) -> bool:
        """Read the flag from the XML: fmpy 0.3.32 maps only FMI 2.0's spelling."""
        import xml.etree.ElementTree as ET

        with zipfile.ZipFile(self.path) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        element = root.find("ModelExchange" if kind == "ME" else "CoSimulation")
        if element is None:
            return False
        flag = element.get("providesDirectionalDerivatives") or element.get(
            "providesDirectionalDerivative", "false"
        )
        return flag.strip().lower() == "true"

    def _check_platform(self) -> None:
        import sysconfig

        fmpy = _fmpy()
        iface = self._md.modelExchange if self.info.kind == "ME" else self._md.coSimulation
        folder = fmpy.platform_tuple if self.info.fmi_version == "3.0" else fmpy.platform
        suffix = sysconfig.get_config_var("SHLIB_SUFFIX") or ".so"
        if sys.platform == "darwin":
            suffix = ".dylib"
        elif sys.platform == "win32":
            suffix = ".dll"
        wanted = f"binaries/{folder}/{iface.modelIdentifier}{suffix}"
        with zipfile.ZipFile(self.path) as zf:
            names = zf.namelist()
        if wanted not in names:
            have = sorted(
                {n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2}
            )
            raise PlantLoadError(
                f"{self.path}: no binary for this platform (expected {wanted}); "
                f"binaries in the FMU: {', '.join(have) or 'none'}"
            )

    def _check_contract(self) -> tuple[dict[str, Any], dict[str, Any]]:
        problems: list[str] = []
        found: dict[str, dict[str, Any]] = {"input": {}, "output": {}}
        for causality, table in (("input", contract.INPUTS), ("output", contract.OUTPUTS)):
            for name, unit in table.items():
                var = self._vars.get(name)
                if var is None:
                    problems.append(f"{name}: missing (contract {causality}, unit {unit})")
                    continue
                if var.causality != causality:
                    problems.append(
                        f"{name}: causality is {var.causality}, contract says {causality}"
                    )
                    continue
                if var.type not in ("Real", "Float64", "Float32"):
                    problems.append(f"{name}: type is {var.type}, contract needs a real number")
                    continue
                declared = var.unit or (var.declaredType.unit if var.declaredType else None)
                if not contract.unit_matches(unit, declared):
                    problems.append(f"{name}: unit is {declared!r}, contract says {unit!r}")
                    continue
                found[causality][name] = var
        if problems:
            raise ContractError(self.path, problems)
        return found["input"], found["output"]

    def has_variable(self, name: str) -> bool:
        """Whether the FMU declares a variable of this name."""
        return name in self._vars

    # ---------------------------------------------------------------- lifecycle

    def reset(
        self, start_values: Mapping[str, float] | None = None, start_time: float = 0.0
    ) -> dict[str, float]:
        """Create a fresh instance, apply start values and initialise it.

        Parameters
        ----------
        start_values : mapping of str to float, optional
            Values for parameters or states by FMU variable name (e.g. ``x0``).
        start_time : float
            Simulation time at the start, s.

        Returns
        -------
        dict
            The contract outputs after initialisation.
        """
        self._free_instance()
        start_values = dict(start_values or {})
        unknown = sorted(set(start_values) - set(self._vars))
        if unknown:
            raise PlantError(f"{self.path}: no variables named {', '.join(unknown)}")
        for name, value in start_values.items():
            if not math.isfinite(float(value)):
                raise PlantError(f"{self.path}: start value of {name} is {value}")
        self._held = np.zeros(len(contract.INPUTS))
        try:
            self._instantiate()
            self._initialise(start_values, start_time)
        except PlantError:
            self._free_instance()
            raise
        except Exception as exc:
            self._free_instance()
            raise PlantError(f"{self.path}: initialisation failed: {exc}") from exc
        self._time = float(start_time)
        return self.outputs()

    def _instantiate(self) -> None:
        fmpy = _fmpy()
        iface = self._md.modelExchange if self.info.kind == "ME" else self._md.coSimulation
        cls: Any
        if self.info.fmi_version == "3.0":
            from fmpy.fmi3 import FMU3Model, FMU3Slave

            cls = FMU3Model if self.info.kind == "ME" else FMU3Slave
        else:
            from fmpy.fmi2 import FMU2Model, FMU2Slave

            cls = FMU2Model if self.info.kind == "ME" else FMU2Slave
        del fmpy
        fmu = cls(
            guid=self._md.guid if self.info.fmi_version == "2.0" else self._md.instantiationToken,
            unzipDirectory=self._unzip_dir,
            modelIdentifier=iface.modelIdentifier,
            instanceName=self._instance_name,
        )
        self._fmu = fmu
        try:
            fmu.instantiate(logMessage=self._log_message())
        except Exception as exc:
            raise PlantLoadError(f"{self.path}: the FMU could not be instantiated: {exc}") from exc

    def _log_message(self):
        """A logger callback that keeps the FMU's messages instead of printing them."""
        self.messages: list[str] = []
        messages = self.messages

        if self.info.fmi_version == "3.0":

            def log3(env, status, category, message):
                messages.append(message.decode("utf-8", "replace"))

            return log3

        def log2(env, instance_name, status, category, message):
            messages.append(message.decode("utf-8", "replace"))

        return log2

    def _set_start_values(self, start_values: Mapping[str, float]) -> None:
        for name, value in start_values.items():
            var = self._vars[name]
            self._set_reals([var.valueReference], [float(value)])

    def _initialise(self, start_values: Mapping[str, float], start_time: float) -> None:
        fmu = self._fmu
        fmi3 = self.info.fmi_version == "3.0"
        self._set_start_values(start_values)
        if fmi3:
            fmu.enterInitializationMode(startTime=start_time)
        else:
            fmu.setupExperiment(startTime=start_time)
            fmu.enterInitializationMode()
        self._set_reals(self._in_vrs, list(self._held))
        fmu.exitInitializationMode()
        if self.info.kind == "ME":
            if fmi3:
                needs, terminate = True, False
                while needs and not terminate:
                    needs, terminate, *_ = fmu.updateDiscreteStates()
            else:
                needs, terminate = True, False
                while needs and not terminate:
                    needs, terminate, *_ = fmu.newDiscreteStates()
            fmu.enterContinuousTimeMode()
            self._solver = self._make_solver(start_time)

    def _make_solver(self, start_time: float):
        from fmpy.sundials import CVodeSolver

        fmu = self._fmu
        fmi3 = self.info.fmi_version == "3.0"
        return CVodeSolver(
            nx=self._md.numberOfContinuousStates,
            nz=self._md.numberOfEventIndicators,
            get_x=fmu.getContinuousStates,
            set_x=fmu.setContinuousStates,
            get_dx=fmu.getContinuousStateDerivatives if fmi3 else fmu.getDerivatives,
            get_z=fmu.getEventIndicators,
            get_nominals=fmu.getNominalsOfContinuousStates,
            set_time=fmu.setTime,
            input=_HeldInputs(),
            startTime=start_time,
            relativeTolerance=self.rtol,
            maxNumSteps=5000,
        )

    def close(self) -> None:
        """Free the instance and remove the extracted files."""
        self._free_instance()
        if getattr(self, "_unzip_dir", None):
            shutil.rmtree(self._unzip_dir, ignore_errors=True)
            self._unzip_dir = ""

    def _free_instance(self) -> None:
        fmu, self._fmu, self._solver = getattr(self, "_fmu", None), None, None
        if fmu is None:
            return
        try:
            fmu.terminate()
        except Exception:
            pass
        try:
            fmu.freeInstance()
        except Exception:
            pass
        try:
            fmu.freeLibrary()
        except Exception:
            pass

    def __enter__(self) -> Plant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ----------------------------------------------------------------- stepping

    @property
    def time(self) -> float:
        """Current simulation time, s."""
        return self._time

    def _require_instance(self) -> None:
        if self._fmu is None:
            raise PlantError(f"{self.path}: call reset() before stepping the plant")

    def _set_reals(self, vrs: list[int], values: list[float]) -> None:
        if self.info.fmi_version == "3.0":
            self._fmu.setFloat64(vrs, values)
        else:
            self._fmu.setReal(vrs, values)

    def _get_reals(self, vrs: list[int]) -> list[float]:
        if self.info.fmi_version == "3.0":
            return self._fmu.getFloat64(vrs)
        return self._fmu.getReal(vrs)

    def set_inputs(self, inputs: Mapping[str, float]) -> None:
        """Set contract inputs; those not given keep their held value.

        Raises
        ------
        PlantStepError
            An unknown input name, or a value that is NaN or infinite.
        """
        self._require_instance()
        names = list(contract.INPUTS)
        for name, value in inputs.items():
            if name not in contract.INPUTS:
                raise PlantStepError(
                    f"{self.path}: {name!r} is not a contract input (inputs: {', '.join(names)})"
                )
            value = float(value)
            if not math.isfinite(value):
                raise PlantStepError(
                    f"{self.path}: input {name} is {value} at t = {self._time:g} s"
                )
            self._held[names.index(name)] = value
        self._call("set inputs", self._set_reals, self._in_vrs, list(self._held))

    def _call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except PlantError:
            raise
        except Exception as exc:
            detail = f"; FMU says: {self.messages[-1]}" if getattr(self, "messages", None) else ""
            raise PlantStepError(
                f"{self.path}: {what} failed at t = {self._time:g} s: {exc}{detail}"
            ) from exc

    def step(self, h: float, inputs: Mapping[str, float] | None = None) -> dict[str, float]:
        """Advance one communication step with the inputs held constant.

        Parameters
        ----------
        h : float
            Communication step, s (> 0).
        inputs : mapping, optional
            Contract inputs to apply before the step.

        Returns
        -------
        dict
            The contract outputs at the end of the step.
        """
        self._require_instance()
        if not (h > 0 and math.isfinite(h)):
            raise PlantStepError(f"{self.path}: communication step must be > 0 s, got {h}")
        if inputs:
            self.set_inputs(inputs)
        t0, t1 = self._time, self._time + h
        if self.info.kind == "ME":
            self._call("integration", self._step_me, t0, t1)
        else:
            self._call("doStep", self._step_cs, t0, h)
        self._time = t1
        return self.outputs()

    def _step_me(self, t0: float, t1: float) -> None:
        fmu = self._fmu
        self._solver.reset(t0)
        _, _, t_ret = self._solver.step(t0, t1)
        if not math.isclose(t_ret, t1, rel_tol=0, abs_tol=1e-9 * max(1.0, abs(t1))):
            raise PlantStepError(
                f"{self.path}: the solver stopped at t = {t_ret:g} s, not {t1:g} s"
            )
        fmu.setTime(t1)
        if self.info.fmi_version == "3.0":
            _, terminate = fmu.completedIntegratorStep()
        else:
            _, terminate = fmu.completedIntegratorStep()
        if terminate:
            raise PlantStepError(f"{self.path}: the FMU asked to terminate at t = {t1:g} s")

    def _step_cs(self, t0: float, h: float) -> None:
        result = self._fmu.doStep(currentCommunicationPoint=t0, communicationStepSize=h)
        if self.info.fmi_version == "3.0" and result is not None and len(result) >= 2:
            if result[1]:
                raise PlantStepError(f"{self.path}: the FMU asked to terminate at t = {t0 + h:g} s")

    def outputs(self) -> dict[str, float]:
        """The contract outputs now.

        Raises
        ------
        PlantStepError
            An output is NaN or infinite.
        """
        self._require_instance()
        values = self._call("reading outputs", self._get_reals, self._out_vrs)
        out = dict(zip(contract.OUTPUTS, (float(v) for v in values), strict=True))
        bad = [f"{k} = {v}" for k, v in out.items() if not math.isfinite(v)]
        if bad:
            raise PlantStepError(
                f"{self.path}: the plant returned non-finite outputs at t = {self._time:g} s: "
                + ", ".join(bad)
            )
        return out

    # -------------------------------------------------------------- sensitivity

    def _sensitivity_plan(self) -> dict[str, Any] | None:
        """Value references for dv/du from directional derivatives, if possible."""
        if self.info.kind != "ME" or not self.info.directional_derivatives:
            return None
        v_var = self._outputs["v"]
        der = next(
            (
                d
                for d in self._md.modelVariables
                if d.derivative is not None and d.derivative is v_var
            ),
            None,
        )
        if der is None:
            return None
        return {
            "der_v": der.valueReference,
            "v": v_var.valueReference,
            "tau": [self._inputs[n].valueReference for n in contract.WHEEL_TORQUES],
        }

    @property
    def sensitivity_source(self) -> str:
        """Where :meth:`speed_sensitivity` takes its number from."""
        return "directional derivatives" if self._sens else "unavailable"

    def speed_sensitivity(self, h: float) -> float | None:
        """One-step sensitivity of the speed to the total drive torque, (m/s)/(N.m).

        The total torque ``u`` is split equally over the four wheels.  With
        ``a = d(dv/dt)/dv`` and ``b = d(dv/dt)/du`` from the FMU's directional
        derivatives at the current point, the zero-order-hold response of the
        scalar speed dynamics over one step is ``b (e^{a h} - 1) / a``.

        Returns
        -------
        float or None
            The sensitivity, or ``None`` when the FMU provides no directional
            derivatives (the caller then uses the plant's parameters).
        """
        if self._sens is None:
            return None
        self._require_instance()
        s = self._sens
        b = self._call(
            "directional derivative",
            self._fmu.getDirectionalDerivative,
            [s["der_v"]],
            s["tau"],
            [0.25] * 4,
        )[0]
        a = self._call(
            "directional derivative",
            self._fmu.getDirectionalDerivative,
            [s["der_v"]],
            [s["v"]],
            [1.0],
        )[0]
        if not (math.isfinite(a) and math.isfinite(b)):
            return None
        if abs(a * h) < 1e-9:
            return b * h
        return b * math.expm1(a * h) / a

    # ------------------------------------------------------------ state handling

    def get_state(self) -> Any:
        """Save the FMU state (requires ``canGetAndSetFMUstate``)."""
        self._require_instance()
        if not self.info.can_get_set_state:
            raise PlantError(f"{self.path}: the FMU cannot save its state")
        return (self._call("getFMUState", self._fmu.getFMUState), self._time, self._held.copy())

    def set_state(self, state: Any) -> None:
        """Restore a state saved by :meth:`get_state`."""
        self._require_instance()
        fmu_state, t, held = state
        self._call("setFMUState", self._fmu.setFMUState, fmu_state)
        self._time, self._held = t, held.copy()
        if self._solver is not None:
            self._fmu.setTime(t)

    def free_state(self, state: Any) -> None:
        """Release a state saved by :meth:`get_state`."""
        if self._fmu is not None:
            self._call("freeFMUState", self._fmu.freeFMUState, state[0])
