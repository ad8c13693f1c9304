"""What planners, frame controllers and agents return is checked where it enters the stack.

By class: wrong types (dict, str, None), bool / complex / str elements and
dtypes, wrong shapes, NaN / inf, absurd magnitudes, edge values that must
pass.  On the paper's stack with a world and no FMU (the planner is called
through ``PaperController.step``), and on the frame loop with a fake plant.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from gaavoid_cosim.controllers.stack import PaperController
from gaavoid_cosim.core.boundary import (
    MAX_PLAN_SPEED,
    BoundaryError,
    checked_inputs,
    checked_velocity,
    who,
)
from gaavoid_cosim.core.loop import FrameLoop
from gaavoid_cosim.core.protocols import FrameCommand
from gaavoid_cosim.core.signals import RobotState
from gaavoid_cosim.experiments.config import RunConfig
from gaavoid_cosim.world import World, load_scenario

GOOD = {"tau_fl": 1.0, "tau_fr": 1.0, "tau_rl": 1.0, "tau_rr": 1.0, "tau_brake": 0.0}
GOOD = GOOD | {"delta_cmd": 0.5}


class Returns:
    """A planner that returns ``value`` every frame."""

    def __init__(self, value: object) -> None:
        self.value = value

    def reset(self, seed: int) -> None:
        pass

    def step(self, t: float, inputs: object) -> object:
        return self.value


def plan(value: object) -> object:
    """What the paper's stack makes of a planner returning ``value``: a command or the error."""
    ctrl = PaperController(RunConfig().stack_config(), planner=Returns(value))
    ctrl.reset(0)
    world = World(load_scenario("paper"), seed=0)
    state = RobotState(x=5.0, y=1.0, psi=0.0, v=0.0, course=math.pi / 2, delta=math.pi / 2)
    return ctrl.step(0.0, state, world, None)


# ------------------------------------------------------------------- planners


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        (np.array([True, False]), r"dtype bool is not real numbers"),
        (np.array([1 + 2j, 0j]), r"dtype complex128 is not real numbers"),
        (np.array(["1.0", "2.0"]), r"dtype <U3 is not real numbers"),
        (np.array([1.0, 2.0], dtype=object), r"dtype object is not real numbers"),
        ([True, 1.0], r"True \(bool\) is not a real number"),
        ((1j, 0.0), r"1j \(complex\) is not a real number"),
        (["1", "2"], r"'1' \(str\) is not a real number"),
        ([1.0, None], r"None \(NoneType\) is not a real number"),
        (np.zeros(3), r"shape \(3,\) is not \(2,\)"),
        (np.zeros((1, 2)), r"shape \(1, 2\) is not \(2,\)"),
        (np.float64(1.0), r"a float64 is not a velocity"),
        ([1.0, 2.0, 3.0], r"3 items, not 2"),
        ({"vx": 1.0, "vy": 0.0}, r"a dict is not a velocity"),
        ("fast", r"a str is not a velocity"),
        (None, r"a NoneType is not a velocity"),
        (np.array([math.nan, 1.0]), r"a value that is not finite"),
        (np.array([1.0, -math.inf]), r"a value that is not finite"),
        (np.array([1e300, 0.0]), r"a speed of 1e\+300 m/s, above the 100 m/s"),
        ([0.0, -101.0], r"a speed of 101 m/s, above the 100 m/s"),
    ],
)
def test_a_planner_returning_the_wrong_thing_is_named_with_what_it_returned(value, problem):
    with pytest.raises(BoundaryError) as err:
        plan(value)
    text = str(err.value)
    assert text.startswith(f"planner Returns ({__name__}) returned ")
    assert "at t = 0 s" in text
    assert re.search(problem, text), text
    assert "a planner must return a velocity [vx, vy] in m/s" in text
    assert isinstance(err.value, TypeError) and isinstance(err.value, ValueError)


@pytest.mark.parametrize(
    "value",
    [
        np.array([0.0, 3.5]),
        np.array([0, 1]),  # ints are real numbers
        np.array([0.0, 1.0], dtype=np.float32),
        [0.0, 1.0],
        (np.float32(0.5), np.int64(1)),
        np.array([0.0, MAX_PLAN_SPEED]),  # the edge is allowed
        np.array([-0.0, 0.0]),
    ],
)
def test_a_planner_returning_two_real_numbers_is_followed(value):
    command = plan(value)
    assert isinstance(command, FrameCommand)
    assert command.record["v_plan_y"] == float(np.asarray(value, dtype=float)[1])


def test_a_planner_made_from_a_name_is_named_by_it_too():
    assert who(Returns(0), "mypkg.plans:factory") == (
        f"Returns ({__name__}, made by 'mypkg.plans:factory')"
    )


def test_the_check_keeps_a_float_array_as_it_is():
    v = np.array([1.0, 2.0])
    assert checked_velocity(v, "p", 0.0) is v


# --------------------------------------------------------------- frame commands


@pytest.mark.parametrize(
    ("inputs", "problem"),
    [
        ({"tau_fl": 1.0}, r"the inputs lacks tau_fr, tau_rl, tau_rr, tau_brake, delta_cmd"),
        (GOOD | {"tau_x": 1.0}, r"has unknown inputs 'tau_x'"),
        (GOOD | {"tau_brake": -0.1}, r"tau_brake = -0.1 N.m is negative"),
        (GOOD | {"tau_fl": "1.0"}, r"tau_fl = '1.0' \(str\) is not a real number"),
        (GOOD | {"tau_fr": True}, r"tau_fr = True \(bool\) is not a real number"),
        (GOOD | {"delta_cmd": 1j}, r"delta_cmd = 1j \(complex\) is not a real number"),
        (GOOD | {"tau_rl": np.array([1.0])}, r"tau_rl = array\(\[1\.\]\) .* is not a real"),
        (GOOD | {"tau_rr": math.nan}, r"tau_rr = nan is not finite"),
        (GOOD | {"delta_cmd": math.inf}, r"delta_cmd = inf is not finite"),
        ([1.0] * 6, r"inputs must be a dict, got \[1.0, .*\(list\)"),
    ],
)
def test_a_bad_frame_command_is_refused_naming_the_input(inputs, problem):
    with pytest.raises(BoundaryError, match=problem):
        FrameCommand(inputs)


def test_a_good_frame_command_holds_floats():
    command = FrameCommand(GOOD | {"tau_fl": np.float32(2.0), "tau_fr": 3})
    assert command.inputs["tau_fl"] == 2.0 and type(command.inputs["tau_fl"]) is float
    assert type(command.inputs["tau_fr"]) is float
    assert checked_inputs(GOOD | {"tau_brake": 0.0}) == GOOD


@pytest.mark.parametrize(
    ("record", "problem"),
    [
        ({"kp": "fast"}, r"record 'kp' = 'fast' \(str\) is not a real number"),
        ({"kp": 1j}, r"record 'kp' = 1j \(complex\)"),
        ({3: 1.0}, r"record key 3 is not a column name"),
        ([("kp", 1.0)], r"record must be a dict"),
    ],
)
def test_a_bad_record_is_refused(record, problem):
    with pytest.raises(BoundaryError, match=problem):
        FrameCommand(GOOD, record)


# ------------------------------------------------------------ frame controllers


class StillPlant:
    info = "still plant"

    def reset_pose(self, x0: float, y0: float, course0: float) -> dict[str, float]:
        self.out = {"x": x0, "y": y0, "psi": 0.0, "v": 0.0, "course": course0, "delta": 0.0}
        return dict(self.out)

    def step(self, h: float, inputs: dict[str, float]) -> dict[str, float]:
        return dict(self.out)

    def speed_sensitivity(self, h: float) -> None:
        return None


class Controller:
    """Returns ``value`` from frame ``at`` on, a good command before."""

    def __init__(self, value: object, at: int = 0) -> None:
        self.value, self.at, self.k = value, at, 0

    def reset(self, seed: int) -> None:
        self.k = 0

    def step(self, t, state, world, sensitivity):
        self.k += 1
        if self.k > self.at:
            return self.value() if callable(self.value) else self.value
        return FrameCommand(GOOD)


def make_loop() -> FrameLoop:
    world = World(load_scenario("paper"), seed=0)
    loop = FrameLoop(StillPlant(), world, frame_period=0.1, n_frames=20, start=(5.0, 1.0, 1.0))
    loop.reset()
    return loop


@pytest.mark.parametrize(
    ("value", "what"),
    [
        ({"inputs": GOOD}, r"returned \{'inputs': .*\} \(dict\)"),
        (None, r"returned None \(NoneType\)"),
        (GOOD, r"returned \{'tau_fl': 1.0, .*\} \(dict\)"),
    ],
)
def test_a_controller_returning_no_frame_command_is_named(value, what):
    loop = make_loop()
    with pytest.raises(BoundaryError) as err:
        loop.run(Controller(value, at=3))
    text = str(err.value)
    assert text.startswith(f"frame controller Controller ({__name__}) ")
    assert re.search(what, text) and "at t = 0.3 s, not a FrameCommand" in text
    assert "must return FrameCommand(inputs, record)" in text
    assert len(loop.log()) == 3  # the frames before it are kept


def test_a_controller_building_a_bad_command_is_named_with_the_input():
    loop = make_loop()
    with pytest.raises(BoundaryError) as err:
        loop.run(Controller(lambda: FrameCommand(GOOD | {"tau_brake": -1.0}), at=2))
    assert str(err.value).startswith(
        f"frame controller Controller ({__name__}) at t = 0.2 s: FrameCommand: "
        "input tau_brake = -1.0 N.m is negative"
    )
    assert len(loop.log()) == 2


def test_the_loop_refuses_a_step_that_is_not_a_frame_command():
    loop = make_loop()
    with pytest.raises(BoundaryError, match=r"the frame loop was given \{'tau_fl': 1.0\} \(dict\)"):
        loop.step({"tau_fl": 1.0})  # type: ignore[arg-type]


def test_a_planner_factory_returning_no_planner_is_named() -> None:
    from gaavoid_cosim.controllers.registry import (
        PlannerFactoryError,
        register_planner,
        unregister_planner,
    )

    register_planner("returns_a_dict", lambda stack: {"step": 1})
    try:
        with pytest.raises(PlannerFactoryError) as err:
            PaperController(RunConfig(planner="returns_a_dict").stack_config())
    finally:
        unregister_planner("returns_a_dict")
    assert str(err.value).startswith("planner 'returns_a_dict': its factory ")
    assert "returned dict {'step': 1}, which has no reset()" in str(err.value)


# ------------------------------------------------------------------ gym actions


@pytest.mark.parametrize(
    ("action", "problem"),
    [
        (np.array([True, False]), r"dtype bool is not real numbers"),
        (np.array([1j, 0j]), r"dtype complex128 is not real numbers"),
        (["0.5", "1"], r"'0.5' \(str\) is not a real number"),
        (np.zeros((1, 2), dtype=np.float32), r"shape \(1, 2\) is not \(2,\)"),
        (np.array([math.nan, 0.0], dtype=np.float32), r"is not finite"),
        ([math.inf, 0.0], r"is not finite"),
        ({"vx": 1.0}, r"a dict is not a velocity"),
    ],
)
def test_a_bad_gym_action_is_refused_saying_what_it_was(action, problem):
    from gaavoid_cosim.gym import PaperObstaclesEnv

    with pytest.raises(BoundaryError, match=r"^the action .*" + problem + ".*an action must be"):
        PaperObstaclesEnv._checked(action)


@pytest.mark.parametrize(
    "action",
    [np.array([0.5, -1.0], dtype=np.float32), [0.5, -1], (np.float64(1e300), 0.0)],
)
def test_a_real_gym_action_passes_and_is_clipped_later(action):
    from gaavoid_cosim.gym import PaperObstaclesEnv

    vx, vy = PaperObstaclesEnv._checked(action)
    assert type(vx) is float and type(vy) is float
