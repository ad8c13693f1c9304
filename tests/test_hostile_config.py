"""Hostile configuration: values at the edge of their range, wrong types, special files, huge.

The configuration is the subject here, so nothing steps an FMU: every case is
a scenario, mapping, reading or grid file, a :class:`RunConfig` or
:class:`RunLimits`, a plant input checked before the step, or a ``gaavoid``
command line that must be refused before anything runs.  Each refusal is one
:class:`ValueError` (or one ``gaavoid: error:`` line, exit 1) that names the
key or flag, the value and the range with its reason.

Classes (the ``CLASS`` marks in the ids): ``edge`` (just inside is accepted,
just outside refused), ``type`` (wrong types), ``special`` (FIFOs, devices,
folders, links, non-UTF-8 bytes), ``huge`` (deep nesting, big files, long
names, absurd numbers), ``cli`` (the same through the command line), ``plug``
(planner factories, FMU version and binary, warnings printed once).
"""

from __future__ import annotations

import math
import os
import re
import types
import warnings
import zipfile
from pathlib import Path

import pytest

from gaavoid_cosim.cli.common import CLI_RANGES, SLUG_MAX, join_negative_values, slug
from gaavoid_cosim.cli.main import _print_warnings, build_parser, main
from gaavoid_cosim.core import contract
from gaavoid_cosim.core.ranges import Range
from gaavoid_cosim.core.tomlfile import MAX_DEPTH, MAX_TOML_BYTES, TomlFileError, read_toml
from gaavoid_cosim.experiments.config import RUN_RANGES, RunConfig
from gaavoid_cosim.experiments.cosim import _contract_inputs
from gaavoid_cosim.experiments.limits import LIMIT_RANGES, RunLimits
from gaavoid_cosim.fmi.mapping import MAPPING_RANGES, MappingError, PlantMapping, load_mapping
from gaavoid_cosim.fmi.plant import PlantLoadError, check_platform, fmi_version_problem
from gaavoid_cosim.world import Scenario, ScenarioError, World, load_scenario
from gaavoid_cosim.world.geometry import footprint_disk_distance
from gaavoid_cosim.world.scenario import SCENARIO_RANGES

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "gaavoid_cosim" / "world" / "scenarios" / "paper.toml"


def _paper() -> dict:
    return load_scenario("paper").to_dict()


def _with(path: tuple, value) -> dict:
    data = _paper()
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return data


# ============================================================================ edge: scenario

TWO_PI = 2 * math.pi
SCENARIO_EDGES = [
    # (path, accepted value, refused value, key named)
    (("plane", "width"), 10_000.0, 10_000.5, "plane.width"),
    (("plane", "length"), 10_000.0, 1e308, "plane.length"),
    (("robot", "course"), TWO_PI, 6.3, "robot.course"),
    (("robot", "course"), -TWO_PI, -1e300, "robot.course"),
    (("robot", "footprint"), [0.01, 0.01], [0.009, 0.8], "robot.footprint"),
    (("obstacles", 0, "speeds"), [100.0], [100.5], "obstacles[0].speeds"),
    (("obstacles", 1, "speeds"), [1.0, 2.0], [1.0, 1e308], "obstacles[1].speeds"),
    (("obstacles", 0, "radius"), 0.001, 0.0009, "obstacles[0].radius"),
    (("spawn", "seed"), 2**32 - 1, 2**32, "spawn.seed"),
    (("run", "frame_rate"), 1.0, 0.99, "run.frame_rate"),
    (("run", "frame_rate"), 1000.0, 1000.1, "run.frame_rate"),
    (("perception", "range"), math.inf, -math.inf, "perception.range"),
    (("name",), "n" * 100, "n" * 101, "name"),
]


@pytest.mark.parametrize(
    ("path", "good", "bad", "key"),
    SCENARIO_EDGES,
    ids=[f"edge-{e[3]}-{e[2]!r:.12}" for e in SCENARIO_EDGES],
)
def test_scenario_values_at_the_edge_of_their_range(path, good, bad, key) -> None:
    Scenario.from_dict(_with(path, good))
    with pytest.raises(ScenarioError) as info:
        Scenario.from_dict(_with(path, bad))
    text = str(info.value)
    assert info.value.key == key and key in text
    if key != "name":
        # the range and its reason are in the message
        base = key.split("[")[0] + key.split("]")[-1] if "[" in key else key
        rng = SCENARIO_RANGES[base]
        assert rng.text() in text and rng.why in text


def test_the_longest_run_a_scenario_may_have_is_exactly_the_frame_bound() -> None:
    ok = _with(("run",), {"timeout": 1_000_000.0, "frame_rate": 1.0})
    ok["spawn"]["start_free_time"] = 0.0
    assert Scenario.from_dict(ok).run.timeout == 1e6
    bad = _with(("run",), {"timeout": 1_000_000.0, "frame_rate": 1.5})
    with pytest.raises(ScenarioError, match=r"1,500,000 frames, more than the 1,000,000"):
        Scenario.from_dict(bad)


@pytest.mark.parametrize("seed", range(12))
def test_no_obstacle_spawns_on_the_robot_whatever_the_clearance(seed: int) -> None:
    """A start pose overlapping obstacles is never built, even with spawn.clearance = 0."""
    data = _with(("spawn", "clearance"), 0.0)
    data["robot"]["start"] = [5.0, 3.0]
    data["obstacles"][0]["count"] = 60  # crowded, so that some would land on the robot
    scenario = Scenario.from_dict(data)
    world = World(scenario, seed=seed)
    obs = world.obstacles()
    x, y = scenario.robot.start
    d = footprint_disk_distance(
        x, y, scenario.robot.course, scenario.robot.half_extents, obs.positions, obs.radii
    )
    assert d.min() > 0.0


def test_the_spawn_rule_leaves_the_packaged_worlds_as_they_were() -> None:
    """clearance 1.5 m exceeds the footprint's circumscribed radius: the new rule never bites."""
    scenario = load_scenario("paper")
    points = World(scenario, seed=5).obstacles().positions
    r = 0.25
    plain = scenario.spawn_admissible(points, r)
    far = (
        (points[:, 0] - scenario.robot.start[0]) ** 2
        + (points[:, 1] - scenario.robot.start[1]) ** 2
    ) ** 0.5 >= r + scenario.spawn.clearance
    assert (plain == (far & plain)).all()


# ============================================================================ edge: mapping

MAP_EDGES = [
    # (toml body, accepted value, refused value, key in the message)
    ("[outputs]\nv = {{ variable = 'v', scale = {} }}\n", "1e9", "1.1e9", "outputs.v.scale"),
    ("[outputs]\nv = {{ variable = 'v', scale = {} }}\n", "-1e-9", "9e-10", "outputs.v.scale"),
    ("[outputs]\nx = {{ variable = 'x', offset = {} }}\n", "-1e6", "1.1e6", "outputs.x.offset"),
    ("[frame]\nrotation = {}\n", "6.283185307179586", "7.0", "frame.rotation"),
    ("[frame]\noffset = [{}, 0.0]\n", "1e7", "1e300", "frame.offset"),
    (
        "[plant]\nkinematics = 'all_wheel_steer'\nsteer_rate_max = {}\n",
        "100.0",
        "101.0",
        "plant.steer_rate_max",
    ),
    (
        "[plant]\nkinematics = 'front_steer'\nwheelbase = {}\n",
        "100.0",
        "1e300",
        "plant.wheelbase",
    ),
    (
        "[plant]\nkinematics = 'all_wheel_steer'\nsteer_max = {}\n",
        "3.141592653589793",
        "4.0",
        "plant.steer_max",
    ),
    (
        "[plant]\nkinematics = 'all_wheel_steer'\nsteer_rate_max = 1.0\n"
        "[inputs]\ndelta_cmd = {{ variable = 'r', command = 'rate', time_constant = {} }}\n",
        "60.0",
        "61.0",
        "inputs.delta_cmd.time_constant",
    ),
    (
        "[[fan_in]]\nvariable = 'u'\nsources = ['tau_fl', 'tau_fr']\nweights = [{}, 1.0]\n",
        "-1e6",
        "2e6",
        "fan_in.0.weights",
    ),
]


@pytest.mark.parametrize(
    ("body", "good", "bad", "key"), MAP_EDGES, ids=[f"edge-map-{e[3]}-{e[2]}" for e in MAP_EDGES]
)
def test_mapping_values_at_the_edge_of_their_range(tmp_path, body, good, bad, key) -> None:
    path = tmp_path / "m.toml"
    path.write_text("version = 2\n" + body.format(good))
    load_mapping(path)
    path.write_text("version = 2\n" + body.format(bad))
    with pytest.raises(MappingError) as info:
        load_mapping(path)
    text = str(info.value)
    assert str(path) in text and f"[{key}]" in text and "must" in text
    assert re.search(r"\[[-\d.e,+ ]+\]|\([-\d.e,+ ]+\]", text), text  # the range is shown


@pytest.mark.parametrize("version", ["2.0", "'2'", "true", "1.5", "[2]", "3", "0"])
def test_a_mapping_version_is_the_integer_1_or_2(tmp_path, version: str) -> None:
    path = tmp_path / "m.toml"
    path.write_text(f"version = {version}\n")
    with pytest.raises(MappingError, match=r"\[version\] (must be the integer 1 or 2|is \d)"):
        load_mapping(path)


# ============================================================================ edge: run config

RUN_EDGES = [
    ("seed", 2**32 - 1, 2**32),
    ("period", 1_000_000, 1_000_000_001),
    ("rtol", 1e-12, 1e-13),
    ("rtol", 1e-2, 0.5),
    ("duration", 1e6, 1e300),
    ("population", 10_000, 10_001),
    ("generations", 10_000, 10**9),
]


@pytest.mark.parametrize(
    ("field", "good", "bad"), RUN_EDGES, ids=[f"edge-run-{f}-{b}" for f, _, b in RUN_EDGES]
)
def test_run_config_values_at_the_edge_of_their_range(field, good, bad) -> None:
    assert getattr(RunConfig(**{field: good}), field) == good
    with pytest.raises(ValueError, match=rf"RunConfig\.{field} must be") as info:
        RunConfig(**{field: bad})
    assert RUN_RANGES[field].text() in str(info.value) and RUN_RANGES[field].why in str(info.value)


@pytest.mark.parametrize(
    ("weights", "message"),
    [
        ((-1.0, 1.0, 1.0), r"weights must be a number in \[0, 1\]"),
        ((1.5, -0.5, 0.0), r"weights must be a number in \[0, 1\]"),
        ("abc", r"weights must be three numbers"),
        ((0.5, 0.5), r"weights must be three numbers .*got 2"),
        ((math.nan, 0.5, 0.5), r"weights must be a number in \[0, 1\]"),
    ],
    ids=["edge-weight-neg", "edge-weight-gt1", "type-weights-str", "type-weights-2", "type-nan"],
)
def test_bad_weights_are_named(weights, message) -> None:
    with pytest.raises(ValueError, match=message):
        RunConfig(weights=weights)


@pytest.mark.parametrize(
    ("field", "value"),
    [("period", 10.0), ("period", "10"), ("period", True), ("population", 2.5), ("rtol", "1e-6")],
    ids=lambda v: f"type-{v}",
)
def test_run_config_wrong_types_are_refused(field, value) -> None:
    with pytest.raises(ValueError, match=rf"RunConfig\.{field} must be (an integer|a number)"):
        RunConfig(**{field: value})


def test_a_period_longer_than_the_run_is_refused_before_it_starts() -> None:
    """The filter's memory is bounded by the run's frames; the paper's M = 50 is always fine."""
    from gaavoid_cosim.experiments.cosim import CoSimulation

    sc = load_scenario("paper")
    with pytest.raises(ValueError, match=r"period = 1,000 frames is longer than the run's 30"):
        CoSimulation(RunConfig(period=1000, duration=1.0), scenario=sc, plant=object())


@pytest.mark.parametrize(
    ("field", "good", "bad"),
    [("step_timeout", 0.1, 1e-9), ("start_timeout", 1.0, 0.5), ("wall_limit", 1.0, 0.01)],
    ids=lambda v: f"edge-limits-{v}",
)
def test_run_limits_at_the_edge_of_their_range(field, good, bad) -> None:
    RunLimits(**{field: good})
    with pytest.raises(ValueError, match=rf"RunLimits\.{field} must be a number in") as info:
        RunLimits(**{field: bad})
    assert LIMIT_RANGES[field].why in str(info.value)


@pytest.mark.parametrize(
    ("name", "good", "bad"),
    [
        ("tau_fl", -10_000.0, -1e308),
        ("tau_rr", 10_000.0, 10_000.5),
        ("tau_brake", 10_000.0, 1e5),
        ("delta_cmd", 3 * TWO_PI, 1e12),  # unwrapped: more than a turn is a command
    ],
    ids=lambda v: f"edge-input-{v}",
)
def test_plant_inputs_are_bounded_before_the_step_naming_the_input(name, good, bad) -> None:
    assert _contract_inputs({name: good})[name] == good
    with pytest.raises(ValueError, match=rf"plant input {name} must be a number in") as info:
        _contract_inputs({name: bad})
    assert contract.INPUT_RANGES[name].why in str(info.value)


def test_the_plant_refuses_a_huge_torque_naming_it(reference_fmu: Path) -> None:
    """The FMU adapter's own check (a plant stepped without the co-simulation's)."""
    from gaavoid_cosim.fmi.plant import Plant, PlantStepError

    with Plant(reference_fmu, kind="ME") as plant:
        plant.reset()
        with pytest.raises(PlantStepError, match=r"input tau_fl = 1e\+308 at t = 0 s refused"):
            plant.step(1 / 30, {"tau_fl": 1e308})


# ============================================================================ type

SCENARIO_TYPES = [
    (("robot", "course"), "north", "must be a number"),
    (("robot", "course"), True, "must be a number"),
    (("robot", "course"), [1.0], "must be a number"),
    (("obstacles", 0, "speeds"), ["1"], "elements must be numbers"),
    (("spawn", "seed"), 1.0, "must be an integer"),
    (("run", "frame_rate"), {"hz": 30}, "must be a number"),
    (("name",), "a\nb", "printable"),
    (("name",), "   ", "printable"),
    (("description",), "d" * 10_001, "10,000 a description may have"),
]


@pytest.mark.parametrize(
    ("path", "value", "message"), SCENARIO_TYPES, ids=[f"type-{p[-1]}" for p, *_ in SCENARIO_TYPES]
)
def test_scenario_wrong_types_are_named(path, value, message) -> None:
    with pytest.raises(ScenarioError, match=re.escape(message)):
        Scenario.from_dict(_with(path, value))


# ============================================================================ special files


def _fifo(tmp_path: Path) -> Path:
    path = tmp_path / "pipe.toml"
    os.mkfifo(path)
    return path


def _folder(tmp_path: Path) -> Path:
    path = tmp_path / "folder.toml"
    path.mkdir()
    return path


def _link_to_fifo(tmp_path: Path) -> Path:
    link = tmp_path / "link.toml"
    link.symlink_to(_fifo(tmp_path))
    return link


SPECIAL = {
    "fifo": (_fifo, "is a named pipe (FIFO), not a regular file"),
    "dev-zero": (lambda tmp: Path("/dev/zero"), "is a character device, not a regular file"),
    "folder": (_folder, "is a folder, not a regular file"),
    "link-to-fifo": (_link_to_fifo, "is a named pipe (FIFO), not a regular file"),
}


@pytest.mark.parametrize("kind", sorted(SPECIAL), ids=lambda k: f"special-{k}")
def test_special_files_are_named_as_what_they_are(tmp_path: Path, kind: str) -> None:
    make, words = SPECIAL[kind]
    path = make(tmp_path)
    with pytest.raises(ScenarioError, match=re.escape(words)):
        load_scenario(str(path))
    with pytest.raises(MappingError, match=re.escape(words)):
        load_mapping(path)
    from gaavoid_cosim.experiments.readings import ReadingError, load_reading

    if path.suffix == ".toml":  # any other text is a preset name or option items
        with pytest.raises(ReadingError, match=re.escape(words)):
            load_reading(str(path))


@pytest.mark.parametrize("flag", ["--scenario", "--map"], ids=lambda f: f"special-cli{f}")
def test_special_files_on_the_command_line(tmp_path: Path, capsys, flag: str) -> None:
    path = _fifo(tmp_path)
    assert main(["run", flag, str(path), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"gaavoid: error: {flag}: {flag.strip('-').replace('map', 'mapping')} file "
        f"{path} is a named pipe (FIFO), not a regular file"
    ]
    assert not (tmp_path / "o").exists()


def test_a_dangling_link_does_not_exist(tmp_path: Path) -> None:
    link = tmp_path / "gone.toml"
    link.symlink_to(tmp_path / "nowhere.toml")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_scenario(str(link))


def test_bytes_that_are_not_utf8_are_named(tmp_path: Path) -> None:
    path = tmp_path / "latin.toml"
    path.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(ScenarioError, match=r"latin.toml: not valid TOML: not UTF-8 text"):
        load_scenario(str(path))


# ============================================================================ huge and deep


@pytest.mark.parametrize("depth", [40, 5_000, 200_000], ids=lambda d: f"huge-array-depth-{d}")
def test_deeply_nested_arrays_are_refused_not_a_recursion_error(tmp_path, depth) -> None:
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * depth + "]" * depth + "\n")
    with pytest.raises(ScenarioError, match=r"deep.toml: not read: its tables or arrays nest"):
        load_scenario(str(path))
    with pytest.raises(MappingError, match=r"deep.toml: not read: its tables or arrays nest"):
        load_mapping(path)


def test_deeply_nested_tables_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "tables.toml"
    path.write_text("[" + ".".join(["t"] * (MAX_DEPTH + 5)) + "]\nx = 1\n")
    with pytest.raises(TomlFileError, match=rf"nest more than {MAX_DEPTH} levels"):
        read_toml(path, "scenario file")


def test_a_file_larger_than_any_configuration_is_not_read(tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    path.write_text("# " + "x" * MAX_TOML_BYTES + "\n")
    with pytest.raises(ScenarioError, match=r"big.toml: larger than the 1 MB a scenario file"):
        load_scenario(str(path))


def test_a_scenario_name_of_5000_characters_says_it_names_the_folder(tmp_path: Path) -> None:
    path = tmp_path / "long.toml"
    path.write_text(f'name = "{"x" * 5000}"\n' + PAPER.read_text().replace('name = "paper"\n', ""))
    with pytest.raises(ScenarioError, match=r"it names the run's output folder.*has 5,000"):
        load_scenario(str(path))


def test_folder_names_from_long_names_are_cut_and_stay_apart() -> None:
    a, b = slug("a" * 5000), slug("a" * 4999 + "b")
    assert len(a) <= SLUG_MAX and len(b) <= SLUG_MAX and a != b
    assert slug("paper") == "paper"  # short names unchanged


def test_a_too_long_out_folder_names_the_part(tmp_path: Path, capsys) -> None:
    out = tmp_path / ("y" * 300)
    assert main(["simulate", "--out", str(out), "--duration", "1"]) == 1
    err = capsys.readouterr().err
    assert "longer than the file system allows (255 bytes a name)" in err
    assert err.count("\n") == 1


# ============================================================================ cli

CLI = [
    (["run", "--period", "1000000000", "--duration", "1"], r"--period must be an integer in \[1, "),
    (["run", "--period", "100", "--duration", "1"], r"--period 100 is longer than the run: .*30 f"),
    (["run", "--weights", "-1,1,1"], r"--weights must be three numbers .* got '-1,1,1'"),
    (["run", "--weights", "-1e-3,0.5,0.501"], r"--weights must be three numbers"),
    (["run", "--seed", "4294967296"], r"--seed must be an integer in \[0, 4,294,967,296\)"),
    (["run", "--step-timeout", "1e-9"], r"--step-timeout must be a number in \[0.1, 86,400\] s"),
    (["run", "--wall-limit", "0.5"], r"--wall-limit must be a number in \[1, "),
    (["run", "--duration", "1e300"], r"--duration must be a number in \(0, 1,000,000\] s"),
    (["run", "--out", ""], r"--out: the folder name is empty"),
    (["simulate", "--out", "  "], r"--out: the folder name is empty"),
    (["simulate", "--torque", "1e308"], r"--torque must be a number in \[-10,000, 10,000\] N.m"),
    (["simulate", "--torque", "-1e308"], r"--torque must be a number in \[-10,000, 10,000\]"),
    (["simulate", "--delta", "90"], r"--delta must be a number in .* most likely in degrees"),
    (["simulate", "--brake", "1e9"], r"--brake must be a number in \[0, 10,000\] N.m"),
    (["simulate", "--brake-after", "1e300"], r"--brake-after must be a number in \[0, 1,000,000"),
    (["run", "--scenario", "/dev/zero"], r"--scenario: scenario file /dev/zero is a character"),
    (["sweep", "table3", "--jobs", "100000"], r"--jobs must be an integer in \[1, 1,024\]"),
    (["sweep", "table3", "--seeds", "100000000"], r"--seeds must be an integer in \[0, 10,000,"),
    (["sweep", "table3", "--duration", "1e300"], r"--duration must be a number in \(0, 1,000,"),
    (["check-fmu", "x.fmu", "--frames", "10000000"], r"--frames must be an integer in \[1, 1,0"),
    (["bench", "planner", "--seeds", "1e3"], r"--seeds must be an integer >= 1, got '1e3'"),
]


@pytest.mark.parametrize(("argv", "message"), CLI, ids=[f"cli-{' '.join(a[1:3])}" for a, _ in CLI])
def test_bad_flags_are_one_line_naming_the_flag_and_its_range(tmp_path, capsys, argv, message):
    cwd = os.getcwd()
    os.chdir(tmp_path)  # nothing may be written anywhere
    try:
        code = main(argv)
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    assert code == 1, err
    assert err.count("\n") == 1 and err.startswith("gaavoid: error: "), err
    assert re.search(message, err), err
    assert "Traceback" not in err and not list(tmp_path.iterdir())


def test_negative_values_reach_their_own_check() -> None:
    parser = build_parser(["run"])
    line = ["run", "--weights", "-1,1,1", "--seed", "-2", "--planner", "paper"]
    assert join_negative_values(parser, line) == [
        "run",
        "--weights=-1,1,1",
        "--seed=-2",
        "--planner",
        "paper",
    ]
    # a flag that takes no value is left alone, as is a value that is no number
    assert join_negative_values(parser, ["run", "--animate", "-5"]) == ["run", "--animate", "-5"]
    # only the named sub-command's options: sweep takes no --weights
    assert join_negative_values(parser, ["sweep", "--weights", "-1"]) == [
        "sweep",
        "--weights",
        "-1",
    ]


# ============================================================================ plug-ins, FMU files


@pytest.mark.parametrize(
    ("target", "words"),
    [("os:system", "cannot be called as factory(stack_config)"), ("math:sqrt", "cannot be called")],
    ids=["plug-os-system", "plug-math-sqrt"],
)
def test_an_import_path_to_the_wrong_callable_is_named(target: str, words: str) -> None:
    from gaavoid_cosim.controllers.registry import PlannerFactoryError, make_registered

    stack = RunConfig().stack_config()
    with pytest.raises(PlannerFactoryError, match=re.escape(f"planner {target!r}: its factory")):
        make_registered(target, stack)
    with pytest.raises(PlannerFactoryError, match=re.escape(words)):
        make_registered(target, stack)


def test_a_factory_returning_no_planner_is_named() -> None:
    from gaavoid_cosim.controllers.registry import (
        PlannerFactoryError,
        make_registered,
        register_planner,
        unregister_planner,
    )

    register_planner("returns-int", lambda stack: 42, replace=True)
    try:
        with pytest.raises(PlannerFactoryError, match=r"returned int 42, which has no reset\(\)"):
            make_registered("returns-int", RunConfig().stack_config())
    finally:
        unregister_planner("returns-int")


def test_a_fault_inside_a_factory_keeps_its_own_type() -> None:
    from gaavoid_cosim.controllers.registry import (
        make_registered,
        register_planner,
        unregister_planner,
    )

    def factory(stack):
        return len(stack)  # a bug in the factory's own code: a TypeError from inside it

    register_planner("buggy", factory, replace=True)
    try:
        with pytest.raises(TypeError, match="has no len"):
            make_registered("buggy", RunConfig().stack_config())
    finally:
        unregister_planner("buggy")


@pytest.mark.parametrize(
    ("version", "ok"),
    [
        ("2.0", True),
        ("3.0", True),
        ("3.0.2", True),
        ("3.1", False),
        (" 3.0 ", False),
        ("3.0 ", False),
        ("1.0", False),
        ("", False),
        ("3.0.1.1", False),
    ],
    ids=lambda v: f"plug-fmiVersion-{v!r}",
)
def test_fmi_versions_read_exactly(version: str, ok: bool) -> None:
    why = fmi_version_problem(version)
    assert (why is None) == ok
    if not ok:
        assert repr(version) in why
        if version.strip() in ("3.0", "2.0"):
            assert "without the spaces" in why


def test_a_folder_where_the_binary_should_be_is_said_to_be_one(tmp_path: Path) -> None:
    path = tmp_path / "f.fmu"
    md = types.SimpleNamespace(
        fmiVersion="3.0", modelExchange=types.SimpleNamespace(modelIdentifier="robot")
    )
    from gaavoid_cosim.fmi.plant import binary_path

    wanted = binary_path(md, "ME")
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", "<x/>")
        zf.writestr(wanted + "/inner.txt", "not a library")
    with pytest.raises(PlantLoadError, match=r"is a folder in the archive, not the shared library"):
        check_platform(path, md, "ME")


def test_a_warning_that_repeats_the_runs_error_is_printed_once(capsys) -> None:
    fault = "rover.fmu: the plant process crashed (SIGSEGV) in stage 'doStep' at t = 1 s"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        warnings.warn(f"rover.fmu: the turn experiment failed ({fault})", stacklevel=1)
        warnings.warn("rover.fmu: no steering limit declared", stacklevel=1)
        warnings.warn("rover.fmu: no steering limit declared", stacklevel=1)
    _print_warnings(caught, [fault])
    assert capsys.readouterr().err == "gaavoid: warning: rover.fmu: no steering limit declared\n"


# ============================================================================ docs list the ranges

DOCS = {
    "docs/scenarios.md": SCENARIO_RANGES,
    "fmu/README.md": MAPPING_RANGES,
    "README.md": {**RUN_RANGES, **LIMIT_RANGES, **CLI_RANGES},
}


@pytest.mark.parametrize("doc", sorted(DOCS))
def test_every_range_is_listed_in_the_docs(doc: str) -> None:
    text = (REPO / doc).read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    for key, rng in DOCS[doc].items():
        assert any(f"`{key}`" in row and rng.text() in row for row in rows), (key, rng.text())


def test_ranges_are_consistent() -> None:
    assert Range(0, 1, "", "x").problem(True) is not None
    for table in (SCENARIO_RANGES, MAPPING_RANGES, RUN_RANGES, LIMIT_RANGES, contract.INPUT_RANGES):
        for rng in table.values():
            assert rng.why and rng.lo <= rng.hi
            assert rng.problem(math.nan) is not None


def test_an_identity_mapping_still_reads(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text("version = 1\n")
    assert load_mapping(path) == PlantMapping(source=path, version=1)
