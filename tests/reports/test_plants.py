"""``gaavoid report plants`` and analysis/compare_plants.py on short runs."""

from __future__ import annotations

import csv
import importlib.util
import math
import re
from pathlib import Path

import pytest
from support.builds import catalogue

from gaavoid_cosim.cli import main as gaavoid
from gaavoid_cosim.reports.plants import (
    PLANT_NAMES,
    ForeignBuildError,
    PlantsReportConfig,
    build_python_fmus,
    prepare_plants,
    run_plants_report,
)

SCRIPT = Path(__file__).resolve().parents[2] / "analysis" / "compare_plants.py"


@pytest.fixture(scope="session")
def work_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The plant work directory every worker of the run shares, filled once per run."""
    entries = catalogue(tmp_path_factory)  # every plant, built already: reports reuse them
    return next(iter(entries.values())).path.parent


@pytest.mark.slow  # about 15 s: six plants and their prediction errors
def test_report_on_every_plant(tmp_path: Path, work_dir: Path) -> None:
    config = PlantsReportConfig(
        seeds=(3,), duration=2.0, out_dir=tmp_path, work_dir=work_dir, planners=("rollout",)
    )
    report = run_plants_report(config)
    assert [r["plant"] for r in report.rows] == list(PLANT_NAMES)
    assert all(r["seed"] == 3 and r["frames"] == 60 and r["error"] == "" for r in report.rows)
    assert all(r["planner"] == "rollout" for r in report.rows)
    assert all(not r["success"] for r in report.rows)  # 2 s is too short for 18 m
    # every plant got going; none stood still for 2 s (the rollout planner may wait a while),
    # but the 300 kg heavy_awd, which the rollout holds at the start (fmu/README.md section 7.1)
    light = [r for r in report.rows if r["plant"] != "heavy_awd"]
    assert all(r["standstill"] < 2.0 and r["path_length"] > 0.2 for r in light)
    assert [s["runs"] for s in report.summary] == [1] * len(PLANT_NAMES)
    # Markdown: the summary table with every plant, and the command that made it
    md = report.markdown.read_text()
    assert "| plant | planner | success | travel time (s) |" in md
    for name in PLANT_NAMES:
        assert f"| {name} | rollout | 0/1 |" in md
    assert (
        "gaavoid report plants --seeds 1 --first-seed 3 --scenario paper --pid adaptive "
        "--planners rollout "
        "--duration 2"
    ) in md
    # the rollout's one-second prediction, per plant, with the model it used
    errors = {r["plant"]: r for r in report.prediction}
    assert list(errors) == list(PLANT_NAMES)
    for name in ("reference", "cs2_robot"):  # the model's own class and parameters
        assert errors[name]["position"] < 3e-3 and errors[name]["speed"] < 1e-2, errors[name]
    for name in ("bicycle", "rate_car"):  # the cars: a kinematic bicycle (about 4 mm)
        assert errors[name]["position"] < 1e-2 and errors[name]["speed"] < 1e-2, errors[name]
    assert errors["bicycle"]["kinematics"].startswith("front_steer, L 0.6 m, l_r 0.3 m")
    assert errors["rate_car"]["kinematics"].endswith("(declared)")
    for name in ("tyre", "cs3_rover"):  # slipping tyres, a motor lag: outside the model
        assert errors[name]["position"] < 0.15, errors[name]
    assert errors["rate_car"]["model_source"] == "identified"  # foreign parameter names
    for name in ("bicycle", "rate_car"):  # untold, the cars are predicted as all-wheel steering
        assert errors[name]["before_position"] > 0.1, errors[name]
    assert errors["reference"]["model_source"] == "fmu parameters"
    assert "| plant | kinematic class the rollout predicts with | its speed and steering" in md
    # HTML: self-contained, the figures embedded
    page = report.html.read_text()
    assert len(re.findall(r'src="data:image/png;base64,', page)) == len(report.figures) == 2
    assert not re.search(r'src="(?!data:)', page)
    assert all(f.is_file() and f.stat().st_size > 1000 for f in report.figures)
    with report.csv.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(PLANT_NAMES) and rows[0]["plant"] == "reference"


def test_summary_counts_successes_and_faults(tmp_path: Path, work_dir: Path) -> None:
    config = PlantsReportConfig(
        seeds=(0, 1),
        plants=("reference", "cs2_robot"),
        out_dir=tmp_path,
        work_dir=work_dir,
        planners=("paper",),
        prediction=False,
    )
    report = run_plants_report(config)
    for s in report.summary:
        mine = [r for r in report.rows if r["plant"] == s["plant"]]
        assert s["success"] == sum(bool(r["success"]) for r in mine) == 2
        times = [r["travel_time"] for r in mine]
        assert s["travel_time"] == pytest.approx(sum(times) / 2)
        assert s["faults"] == 0
    # the same equations through two exporters: the same outcome
    ref, cs2 = report.summary
    assert cs2["travel_time"] == pytest.approx(ref["travel_time"], abs=0.5)


def test_the_analysis_script(tmp_path: Path, work_dir: Path) -> None:
    spec = importlib.util.spec_from_file_location("compare_plants", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    report = module.main(
        tmp_path, [0], plants=["bicycle"], duration=1.0, work_dir=work_dir, show_plot=False
    )
    assert report.html.is_file() and report.markdown.is_file()
    assert [(r["plant"], r["planner"]) for r in report.rows] == [
        ("bicycle", "paper"),
        ("bicycle", "rollout"),
    ]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seeds": ()}, "seeds"),
        ({"seeds": (-1,)}, "seeds"),
        ({"plants": ("reference", "nope")}, "plants"),
        ({"pid": "both"}, "pid"),
        ({"duration": 0.0}, "duration"),
        ({"workers": 0}, "workers"),
        ({"planners": ()}, "planners"),
        ({"planners": ("paper", "nope")}, "planners"),
        ({"planners": ("paper", "paper")}, "planners"),
    ],
)
def test_config_is_validated(kwargs, message: str) -> None:
    with pytest.raises(ValueError, match=f"PlantsReportConfig.{message}"):
        PlantsReportConfig(**kwargs)


def test_prepare_reuses_fresh_fmus(work_dir: Path) -> None:
    before = {p.name: p.stat().st_mtime_ns for p in work_dir.glob("*.fmu")}
    entries = prepare_plants(work_dir)
    assert {p.name: p.stat().st_mtime_ns for p in work_dir.glob("*.fmu")} == before
    mapped = {e.name: e.mapping for e in entries}
    mapped_foreign = ("cs3_rover", "rate_car", "heavy_awd")  # the ones that ship a mapping
    for name in mapped_foreign:
        assert mapped[name] == work_dir / f"{name}.map.toml"
    assert all(mapped[n] is None for n in PLANT_NAMES if n not in mapped_foreign)
    with pytest.raises(ValueError, match="unknown plants"):
        prepare_plants(work_dir, ["reference", "unicycle"])


def test_a_broken_python_plant_is_one_build_error(tmp_path: Path) -> None:
    script = tmp_path / "broken_plant.py"
    script.write_text("def broken(:\n")
    with pytest.raises(ForeignBuildError, match=r"broken_plant.py: export failed: .*SyntaxError"):
        build_python_fmus(
            [{"script": script, "dest": tmp_path / "x.fmu", "tool": "pythonfmu", "state": False}]
        )
    with pytest.raises(ForeignBuildError, match="unknown exporter"):
        build_python_fmus([{"script": script, "dest": tmp_path / "x.fmu", "tool": "x", "state": 0}])


def test_the_command(tmp_path: Path, work_dir: Path, capsys) -> None:
    # the command builds into out/fmus; point it at the shared directory instead
    (tmp_path / "fmus").symlink_to(work_dir, target_is_directory=True)
    code = gaavoid(
        ["report", "plants", "--seeds", "1", "--first-seed", "5", "--plants", "tyre"]
        + ["--duration", "1"]
        + ["--out", str(tmp_path), "--no-prediction"]
    )
    assert code == 0
    captured = capsys.readouterr()
    for planner in ("paper", "rollout"):  # side by side
        assert re.search(rf"^tyre\s+{planner}\s+0/1\s", captured.out, re.M), captured.out
    assert f"report {tmp_path}" in captured.out
    assert "plants: 100%" in captured.err and "2/2" in captured.err  # the progress bar
    assert gaavoid(["report", "plants", "--plants", "nope"]) == 1
    assert "--plants must be one of reference, " in capsys.readouterr().err


def test_longest_standstill_counts_frames_before_the_goal() -> None:
    from gaavoid_cosim.reports.plants import longest_standstill

    h = 0.1
    t = [k * h for k in range(10)]
    v = [0.0, 0.0, 0.0, 0.5, 0.01, 0.02, 0.6, 0.0, 0.0, 0.0]
    assert longest_standstill(t, v, None) == pytest.approx(0.3)
    assert longest_standstill(t, v, 0.75) == pytest.approx(0.3)  # the last three are after it
    assert longest_standstill(t, [1.0] * 10, None) == 0.0


def test_targets_judge_each_plant_against_the_reference() -> None:
    from gaavoid_cosim.reports.plants import target_rows, target_table

    def row(plant, planner, success, collisions, standstill, faults=0):
        return {
            "plant": plant,
            "planner": planner,
            "runs": 20,
            "success": success,
            "collisions": collisions,
            "standstill": standstill,
            "faults": faults,
        }

    summary = [
        row("reference", "paper", 10, 3.0, 9.0),  # another planner: not judged
        row("reference", "rollout", 20, 0.1, 1.5),
        row("bicycle", "rollout", 19, 0.2, 1.9),  # 95 %, twice the reference's: met
        row("tyre", "rollout", 18, 0.0, 0.5),  # 90 %: missed
        row("cs2_robot", "rollout", 20, 0.25, 0.5),  # more than twice the contacts
        row("rate_car", "rollout", 20, 0.0, 2.5),  # stood still 2.5 s
        row("cs3_rover", "rollout", 20, 0.0, 0.5, faults=1),
    ]
    rows = target_rows(summary)
    assert [(r["plant"], r["met"]) for r in rows] == [
        ("reference", True),
        ("bicycle", True),
        ("tyre", False),
        ("cs2_robot", False),
        ("rate_car", False),
        ("cs3_rover", False),
    ]
    # cs2_robot: 5 onsets against the reference's 2 in 20 runs each: above twice, not shown to be
    assert (rows[3]["contacts"], rows[3]["verdict"]) == ("undecided", "undecided")
    assert rows[3]["contact_p"] == pytest.approx(0.5706, abs=1e-4)
    table = target_table(rows)
    assert table[2] == ["bicycle", "95 %", "0.20", "0.05–0.51", "0.10", "met", "1.90", "met"]
    assert table[4][5] == "undecided (p = 0.57)" and table[4][7] == "undecided"
    assert target_rows(summary, "orca") == []


def test_contacts_against_a_reference_without_any_are_judged_by_the_exact_test() -> None:
    """Reference 0 onsets in 20 runs: 7 onsets are undecided, 8 are shown above twice its rate."""
    from gaavoid_cosim.reports.plants import target_rows

    def row(plant, onsets):
        return {
            "plant": plant,
            "planner": "rollout",
            "runs": 20,
            "success": 20,
            "collisions": onsets / 20,
            "standstill": 1.0,
            "faults": 0,
            "onsets": onsets,
            "counted": 20,
        }

    rows = target_rows([row("reference", 0), row("a", 0), row("b", 7), row("c", 8)])
    assert [(r["contacts"], r["verdict"], r["met"]) for r in rows] == [
        ("met", "met", True),
        ("met", "met", True),
        ("undecided", "undecided", False),
        ("missed", "missed", False),
    ]
    assert rows[2]["contact_p"] == pytest.approx((2 / 3) ** 7)
    assert rows[3]["contact_p"] == pytest.approx((2 / 3) ** 8)
    assert rows[1]["collisions_interval"][0] == 0.0
    assert rows[1]["collisions_interval"][1] == pytest.approx(3.689 / 20, abs=1e-3)


def test_contact_ratio_p_is_the_conditional_binomial_tail() -> None:
    from gaavoid_cosim.studies.plants import contact_ratio_p

    assert contact_ratio_p(0, 20, 0, 20) == 1.0
    assert contact_ratio_p(3, 20, 0, 100) == pytest.approx((40 / 140) ** 3)
    # 2 against 1 in equal runs is exactly the ratio: P(X >= 2 | k = 3, p = 2/3)
    assert contact_ratio_p(2, 10, 1, 10) == pytest.approx(3 * (2 / 3) ** 2 / 3 + (2 / 3) ** 3)
    assert math.isnan(contact_ratio_p(0, 0, 0, 20))
    with pytest.raises(ValueError, match="onsets must be an integer"):
        contact_ratio_p(-1, 20, 0, 20)
    with pytest.raises(ValueError, match="ratio must be finite"):
        contact_ratio_p(1, 20, 0, 20, ratio=0.0)


@pytest.mark.slow  # about 15 s: three plants, identified
def test_your_own_plants_beside_the_packaged_ones(tmp_path: Path, work_dir: Path, capsys) -> None:
    """``--plant FILE.fmu [--map FILE.toml]``, repeatable: each runs beside the packaged ones."""
    import shutil

    (tmp_path / "fmus").symlink_to(work_dir, target_is_directory=True)
    mine = tmp_path / "mine"
    mine.mkdir()
    car = Path(shutil.copyfile(work_dir / "rate_car.fmu", mine / "my_car.fmu"))
    car_map = Path(shutil.copyfile(work_dir / "rate_car.map.toml", mine / "car.toml"))
    robot = Path(shutil.copyfile(work_dir / "cs2_robot.fmu", mine / "reference.fmu"))
    broken = mine / "broken.fmu"
    broken.write_bytes(b"not an archive")
    code = gaavoid(
        ["report", "plants", "--seeds", "1", "--plants", "reference", "--duration", "1"]
        + ["--plant", str(car), "--map", str(car_map), "--plant", str(robot)]
        + ["--plant", str(broken)]
        + ["--planners", "rollout", "--out", str(tmp_path / "out"), "--no-prediction"]
        + ["--no-progress"]
    )
    out = capsys.readouterr().out
    assert code == 0, out
    for name in ("reference", "my_car", "reference-2", "broken"):  # a taken name: a suffix
        assert re.search(rf"^{re.escape(name)}\s+rollout\s+0/1\s", out, re.M), out
    md = (tmp_path / "out" / "report.md").read_text()
    assert f"- **my_car**: your plant: {car}, mapping {car_map}." in md
    assert f"- **reference-2**: your plant: {robot}, no mapping." in md
    assert f"--plant {car} --map {car_map} --plant {robot}" in md  # the command that made it
    rows = list(csv.DictReader((tmp_path / "out" / "runs.csv").open()))
    told = {r["plant"]: r["kinematics"] for r in rows}
    assert told["my_car"].startswith("front_steer") and told["my_car"].endswith("(declared)")
    errors = {r["plant"]: r["error"] for r in rows}
    assert "broken.fmu" in errors["broken"] and not errors["my_car"]  # the others went on


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--map", "x.toml"], "--map x.toml: give it after the --plant it maps"),
        (["--plant", "nowhere.fmu"], "--plant nowhere.fmu: plant FMU nowhere.fmu does not exist"),
    ],
)
def test_your_own_plant_given_wrong_is_one_clear_error(args, message, capsys) -> None:
    assert gaavoid(["report", "plants", *args]) == 1
    err = capsys.readouterr().err
    assert f"gaavoid: error: {message}" in err, err


def test_user_plants_are_checked_and_named(tmp_path: Path) -> None:
    from gaavoid_cosim.reports.plants import UserPlant, user_entries

    fmu = tmp_path / "robot.fmu"
    fmu.write_bytes(b"not opened here")
    side = tmp_path / "robot.map.toml"
    assert UserPlant(fmu).mapping is None
    side.write_text("version = 2\n[parameters]\nm = 50.0\n")
    assert UserPlant(fmu).mapping == side  # the sidecar, as a run would pick it up
    bad = tmp_path / "bad.toml"
    bad.write_text("version = 2\n[nonsense]\n")
    with pytest.raises(ValueError, match="bad.toml"):
        UserPlant(fmu, bad)
    with pytest.raises(ValueError, match=r"mapping file .*gone.toml \(for robot.fmu\) does not"):
        UserPlant(fmu, tmp_path / "gone.toml")
    names = [e.name for e in user_entries([UserPlant(fmu)] * 3, ["robot", "reference"])]
    assert names == ["robot-2", "robot-3", "robot-4"]
