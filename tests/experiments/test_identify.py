"""Identification of a plant's model by experiment (experiments/identify.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from support.builds import shared_dir

from gaavoid_cosim.core.kinematics import Kinematics
from gaavoid_cosim.experiments.identify import IdentificationError, identify_plant
from gaavoid_cosim.fmi.plant import Plant


def _reference_truth() -> tuple[float, float, float]:
    m, r_w, J_w, c_rr, g, b_v = 38.0, 0.1, 0.005, 0.015, 9.81, 4.0
    m_eff = m + 4 * J_w / r_w**2
    return b_v / m_eff, 1 / (r_w * m_eff), c_rr * m * g / m_eff


def test_reference_plant_identified_exactly(plants) -> None:
    with Plant(plants["reference"].path) as plant:
        ident = identify_plant(plant)
    a, b, c = _reference_truth()
    assert (ident.a, ident.b, ident.c) == pytest.approx((a, b, c), rel=1e-3)
    assert ident.brake_ratio == pytest.approx(-1.0, abs=1e-3)
    assert ident.w_max == pytest.approx(math.pi / 2, rel=1e-3)
    assert ident.tau_steer == pytest.approx(0.02, rel=0.2)
    assert ident.servo == "tanh"  # the reference plant's servo form
    assert ident.kinematics == Kinematics("all_wheel_steer", source="identified")  # no limit
    p = ident.parameters()  # the reference plant's names, the same dynamics
    assert p["r_w"] == 1.0 and p["J_w"] == 0.0
    assert 1 / (p["r_w"] * p["m"]) == pytest.approx(b, rel=1e-3)
    assert p["b_v"] / p["m"] == pytest.approx(a, rel=1e-3)
    assert p["c_rr"] * p["g"] == pytest.approx(c, rel=1e-3)


def test_car_layouts_identified(plants) -> None:
    """The bicycle (CasADi, contract names) and the rate car (foreign, own frame, no units)."""
    for name, mass, radius, inertia, rolling, drag in (
        ("bicycle", 38.0, 0.1, 0.005, 0.015, 4.0),
        ("rate_car", 45.0, 0.12, 0.006, 0.02, 5.0),
    ):
        with Plant(plants[name].path) as plant:
            ident = identify_plant(plant)
        k = ident.kinematics
        assert (k.kind, k.source) == ("front_steer", "identified"), name
        assert k.wheelbase == pytest.approx(0.6, rel=1e-3), name
        assert k.lever == pytest.approx(0.5, abs=1e-3), name
        limit = math.radians(35.0) if name == "bicycle" else 0.6  # the FMU's delta_max, max_steer
        assert k.steer_max == pytest.approx(limit, rel=1e-6), name
        m_eff = mass + 4 * inertia / radius**2
        assert ident.b == pytest.approx(1 / (radius * m_eff), rel=1e-3), name
        assert ident.a == pytest.approx(drag / m_eff, rel=1e-3), name
        assert ident.c == pytest.approx(rolling * mass * 9.81 / m_eff, rel=2e-3), name
        assert ident.speed_point == "centre", name  # their drive moves the body centre
    assert ident.w_max == pytest.approx(1.2, rel=1e-6)  # the rate car's own limit


def test_a_declared_class_is_kept(plants) -> None:
    """The declared class and geometry stay; a steering limit it leaves out is measured."""
    declared = Kinematics("front_steer", wheelbase=0.5, rear_axle=0.1, source="declared")
    with Plant(plants["rate_car"].path) as plant:
        kept = identify_plant(plant, declared=declared).kinematics
    assert kept == replace(declared, steer_max=kept.steer_max)
    assert kept.steer_max == pytest.approx(0.6, rel=1e-6)  # the FMU's max_steer
    limited = replace(declared, steer_max=0.4)
    with Plant(plants["rate_car"].path) as plant:
        assert identify_plant(plant, declared=limited).kinematics is limited


def test_a_plant_that_does_not_move_is_one_clear_error() -> None:
    class Stuck:
        info = None

        def reset_pose(self, x0, y0, course0):
            return {"x": x0, "y": y0, "psi": 0.0, "v": 0.0, "course": course0, "delta": 0.0}

        def step(self, h, inputs):
            return {"x": 0.0, "y": 0.0, "psi": 0.0, "v": 0.0, "course": 0.0, "delta": 0.0}

        def speed_sensitivity(self, h):
            return None

    with pytest.raises(IdentificationError, match=r"reached only 0 m/s .*too slow to identify"):
        identify_plant(Stuck())


# ------------------------------------------------------------------ what a run uses


def test_stack_for_the_reference_plant_is_todays(plants) -> None:
    """Identified all-wheel steering, the model from the FMU's parameters: the same stack."""
    from gaavoid_cosim.controllers.rollout import VehicleModel
    from gaavoid_cosim.controllers.stack import StackConfig
    from gaavoid_cosim.experiments.identify import plant_model, stack_for_plant

    base = StackConfig.paper(planner_mode="rollout")
    with Plant(plants["reference"].path) as plant:
        stack = stack_for_plant(base, plant, 1 / 30)
        model = plant_model(plant, 1 / 30)
        assert plant_model(plant, 1 / 30) is model  # measured once per plant and process
    assert model.vehicle_source == "fmu parameters" and model.problems == ()
    assert stack.vehicle == VehicleModel.reference()
    assert stack.kinematics == Kinematics("all_wheel_steer", source="identified")
    # only where each came from differs from the stack built without the plant
    assert replace(stack, vehicle=None, kinematics=Kinematics()) == base
    # what the caller set itself is kept
    own = Kinematics("front_steer", wheelbase=0.5, source="declared")
    with Plant(plants["reference"].path) as plant:
        assert stack_for_plant(replace(base, kinematics=own), plant, 1 / 30).kinematics is own


def test_declared_class_beats_identified_and_the_model_is_identified(plants) -> None:
    from gaavoid_cosim.controllers.stack import StackConfig
    from gaavoid_cosim.experiments.identify import plant_model, stack_for_plant

    entry = plants["rate_car"]
    with Plant(entry.path, mapping=entry.mapping) as plant:
        model = plant_model(plant, 1 / 30)
        stack = stack_for_plant(StackConfig.paper(), plant, 1 / 30, model=model)
    k = model.kinematics
    assert (k.kind, k.source, k.wheelbase, k.rear_axle) == ("front_steer", "declared", 0.6, 0.3)
    assert (k.steer_max, k.steer_rate_max) == (0.6, 1.2)  # the mapping's limits
    assert stack.kinematics == k
    # foreign parameter names: the rollout's model comes from the experiment
    assert model.vehicle_source == "identified" and model.identity is not None
    m_eff = 45.0 + 4 * 0.006 / 0.12**2
    v = stack.vehicle
    assert v is not None and 1 / (v.r_w * v.m_eff) == pytest.approx(1 / (0.12 * m_eff), rel=1e-3)
    assert v.b_v / v.m_eff == pytest.approx(5.0 / m_eff, rel=1e-3)
    assert v.w_max == pytest.approx(1.2, rel=1e-6)
    record = model.record()
    assert record["kinematics"] == k.describe() and record["vehicle_source"] == "identified"


def test_a_plant_that_cannot_be_identified_warns_and_keeps_the_defaults() -> None:
    from gaavoid_cosim.controllers.rollout import VehicleModel
    from gaavoid_cosim.controllers.stack import StackConfig
    from gaavoid_cosim.experiments.identify import IdentificationWarning, stack_for_plant

    class Faulty:
        info = None

        def reset_pose(self, x0, y0, course0):
            raise RuntimeError("the licence server is down")

        def step(self, h, inputs):  # pragma: no cover - never reached
            raise AssertionError

        def speed_sensitivity(self, h):  # pragma: no cover
            return None

    with pytest.warns(IdentificationWarning) as seen:
        stack = stack_for_plant(StackConfig.paper(), Faulty(), 1 / 30)
    (warning,) = seen
    text = str(warning.message)
    assert text.startswith(
        "Faulty: the speed and steering experiments stopped at a plant fault: RuntimeError: "
        "the licence server is down; the turn experiment skipped;"
    )
    assert text.count("licence server") == 1  # the fault's own words, once
    assert stack.kinematics == Kinematics()
    assert stack.vehicle == VehicleModel.reference()


def test_every_run_uses_it_and_says_so(plants) -> None:
    """``run`` on the bicycle: the stack steers a front_steer plant; the metrics JSON says it."""
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.cosim import CoSimulation

    config = RunConfig(plant=plants["bicycle"].path, duration=0.5)
    with CoSimulation(config) as sim:
        assert sim.controller.config.kinematics.kind == "front_steer"  # type: ignore[attr-defined]
        sim.reset()
        described = sim.run().describe()
    record = described["plant_model"]
    assert record["kinematics"] == "front_steer, L 0.6 m, l_r 0.3 m, |delta| <= 35 deg (identified)"
    assert record["vehicle_source"] == "fmu parameters"


class _Still:
    """A plant object that never moves (every experiment fails, none faults)."""

    info = None
    resets = 0

    def reset_pose(self, x0, y0, course0):
        type(self).resets += 1
        return {"x": x0, "y": y0, "psi": 0.0, "v": 0.0, "course": course0, "delta": 0.0}

    def step(self, h, inputs):
        return {"x": 5.0, "y": 5.0, "psi": 0.0, "v": 0.0, "course": 0.0, "delta": 0.0}

    def speed_sensitivity(self, h):  # pragma: no cover
        return None


def test_the_budgets_count_plant_calls_and_simulated_time() -> None:
    """Past a budget no further experiment runs; where it stops is the same on any machine."""
    from gaavoid_cosim.experiments.identify import IdentificationWarning, plant_model

    with pytest.warns(IdentificationWarning, match=r"need more than 30 plant calls"):
        model = plant_model(_Still(), 1 / 30, calls=30)
    assert model.problems[1] == "the turn experiment skipped"
    assert model.plant_calls == 30 and model.vehicle_source == "default"
    with pytest.warns(IdentificationWarning, match=r"more than 0.5 s of simulated time"):
        model = plant_model(_Still(), 1 / 30, simulated=0.5)
    assert model.simulated_time == pytest.approx(15 / 30)  # 15 frames fit, the 16th does not
    # within the budgets every experiment runs to its end (a body that does not move): the
    # speed experiment's first phase at 1, 2, 4 and 8 N.m per wheel, then all of it at 16
    # (PROBE_MAX); it fails, the servo is not run; the turn experiment on its own
    with pytest.warns(IdentificationWarning, match=r"16 N.m per wheel, the largest probe") as seen:
        model = plant_model(_Still(), 1 / 30)
    assert "moved 0 m in the turn experiment" in str(seen[0].message)
    assert model.plant_calls == 4 * (1 + 45) + (1 + 85) + (1 + 44)


def test_a_plant_fault_is_reported_in_its_own_words_once() -> None:
    from gaavoid_cosim.experiments.identify import IdentificationWarning, plant_model
    from gaavoid_cosim.fmi.plant import PlantStepError

    class Crashes(_Still):
        def step(self, h, inputs):
            raise PlantStepError("Crashes: doStep failed at t = 0 s: the plant process died")

    Crashes.resets = 0
    with pytest.warns(IdentificationWarning) as seen:
        model = plant_model(Crashes(), 1 / 30)
    (warning,) = seen
    assert str(warning.message).startswith(
        "Crashes: the speed and steering experiments stopped at a plant fault: doStep failed at "
        "t = 0 s: the plant process died; the turn experiment skipped;"
    )
    assert str(warning.message).count("process died") == 1
    assert Crashes.resets == 1  # no experiment after the fault
    assert model.kinematics == Kinematics() and model.vehicle_source == "default"


def test_a_watchdog_of_the_plant_is_a_plant_fault_named_once() -> None:
    """An isolated plant's step watchdog: the experiments stop, its words in one warning."""
    from gaavoid_cosim.experiments.identify import IdentificationWarning, plant_model
    from gaavoid_cosim.fmi.isolated import PlantTimeoutError

    said = "Hangs: the plant did not answer within 10 s (step_timeout)"

    class Hangs(_Still):
        def step(self, h, inputs):
            raise PlantTimeoutError(said)

    with pytest.warns(IdentificationWarning) as caught:
        model = plant_model(Hangs(), 1 / 30)
    texts = [str(w.message) for w in caught]
    assert len(texts) == 1 and texts[0].count("did not answer within 10 s") == 1, texts
    assert "stopped at a plant fault" in texts[0]
    assert model.vehicle_source == "default"


class _JumpingClock:
    """A clock that moves ``per_call`` seconds each time it is read (a machine under load)."""

    def __init__(self, per_call: float) -> None:
        self.now, self.per_call = 0.0, per_call

    def __call__(self) -> float:
        self.now += self.per_call
        return self.now


def _fresh_model(monkeypatch, plant, clock=None):
    """``plant_model`` measured anew (the process cache emptied), under ``clock`` if given."""
    from gaavoid_cosim.experiments import identify

    monkeypatch.setattr(identify, "_MODELS", {})
    if clock is not None:
        monkeypatch.setattr(identify, "_clock", clock)
    return identify.plant_model(plant, 1 / 30)


@pytest.mark.parametrize("name", ["cs3_rover", "rate_car", "bicycle"])
def test_the_same_model_at_any_load(plants, monkeypatch, name) -> None:
    """A clock that jumps 0.25 s per plant call (57 s in all on cs3_rover, 11 times the 5 s budget).

    Below WALL_GUARD (120 s): cs3_rover's 229 calls at 0.5 s would pass it."""
    entry = plants[name]
    with Plant(entry.path, mapping=entry.mapping) as plant:
        quiet = _fresh_model(monkeypatch, plant)
        loaded = _fresh_model(monkeypatch, plant, _JumpingClock(0.25))
    assert quiet.problems == () and loaded.problems == ()
    assert loaded.record() == quiet.record()
    assert quiet.plant_calls > 40  # the experiments ran, at 0.5 s a call: tens of seconds


def test_the_wall_clock_guard_fails_the_run_and_names_itself(plants, monkeypatch) -> None:
    """Past WALL_GUARD the experiments raise: no default model, one error naming the guard."""
    from gaavoid_cosim.experiments import identify

    entry = plants["cs3_rover"]
    with Plant(entry.path, mapping=entry.mapping) as plant:
        with pytest.raises(identify.IdentificationTimeout) as info:
            _fresh_model(monkeypatch, plant, _JumpingClock(identify.WALL_GUARD / 3))
    text = str(info.value)
    assert "stopped by its wall-clock fault guard (identify.WALL_GUARD = 120 s)" in text
    assert text.startswith(str(entry.path)) and "the run fails" in text
    assert identify._MODELS == {}  # nothing is kept for the next run


def test_a_run_fails_when_the_guard_fires(plants, monkeypatch) -> None:
    from gaavoid_cosim.experiments import identify
    from gaavoid_cosim.experiments.config import RunConfig
    from gaavoid_cosim.experiments.cosim import CoSimulation

    entry = plants["cs3_rover"]
    monkeypatch.setattr(identify, "_MODELS", {})
    monkeypatch.setattr(identify, "_clock", _JumpingClock(1000.0))
    config = RunConfig(plant=entry.path, plant_map=entry.mapping, planner="rollout")
    with pytest.raises(identify.IdentificationTimeout, match="wall-clock fault guard"):
        CoSimulation(config)


@pytest.mark.slow
def test_gaavoid_run_fails_when_the_guard_fires(plants, monkeypatch, tmp_path, capsys) -> None:
    from gaavoid_cosim.cli import main as gaavoid
    from gaavoid_cosim.experiments import identify

    entry = plants["cs3_rover"]
    monkeypatch.setattr(identify, "_MODELS", {})
    monkeypatch.setattr(identify, "_clock", _JumpingClock(1000.0))
    args = ["run", "--plant", str(entry.path), "--map", str(entry.mapping), "--duration", "0.2"]
    code = gaavoid([*args, "--planner", "rollout", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if ln.startswith("gaavoid: error:")]
    assert code == 1 and len(errors) == 1, err
    assert "wall-clock fault guard (identify.WALL_GUARD = 120 s)" in errors[0]
    assert "IdentificationWarning" not in err  # it did not go on with a default model


@pytest.mark.slow
def test_the_same_model_under_real_cpu_load(plants, tmp_path_factory, capsys) -> None:
    """analysis/identify_under_load.py: busy-loop processes on every core (about 15 s)."""
    import importlib.util
    import os
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "analysis" / "identify_under_load.py"
    spec = importlib.util.spec_from_file_location("identify_under_load", script)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert plants["cs3_rover"].path.is_file()
    names = ["cs3_rover", "rate_car", "heavy_awd"]
    with shared_dir(tmp_path_factory, "plants") as work:  # built already: reused
        assert module.main(names, 2 * (os.cpu_count() or 1), work) == 0
    out = capsys.readouterr().out
    assert out.count("the same model under load: yes") == 3, out
    assert out.count(" N.m per wheel (identified)") == 2  # heavy_awd's motor limit, both times
    assert "problems: none" in out and "identified;" in out


def test_a_motor_lag_does_not_bias_the_speed_fit(plants) -> None:
    """cs3_rover: the reference robot behind a 0.05 s motor lag and foreign names."""
    entry = plants["cs3_rover"]
    with Plant(entry.path, mapping=entry.mapping) as plant:
        ident = identify_plant(plant)
    a, b, c = _reference_truth()
    assert (ident.a, ident.b, ident.c) == pytest.approx((a, b, c), rel=0.03)
    assert ident.brake_ratio == pytest.approx(-1.0, abs=0.02)


def test_absurd_fmu_parameters_are_a_warning_not_a_crash(plants, tmp_path) -> None:
    """A mapping that sets b_v = 0: the rollout's model cannot come from it; identified instead."""
    from gaavoid_cosim.experiments.identify import IdentificationWarning, plant_model

    mapping = tmp_path / "zero.map.toml"
    mapping.write_text("version = 2\n[parameters]\nb_v = 0.0\n")
    with Plant(plants["reference"].path, mapping=mapping) as plant:
        with pytest.warns(
            IdentificationWarning, match=r"reading its parameters failed \(VehicleModel.b_v must"
        ):
            model = plant_model(plant, 1 / 30)
    assert model.vehicle_source == "identified"
    assert model.vehicle.b_v / model.vehicle.m_eff == pytest.approx(0.0, abs=1e-4)  # no drag
