"""Tests of gaavoid_cosim.experiments.sweep: grids, executors, resumable results, faults."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from support.fakes import InlineExecutor, fake_row, stub_fmu

from gaavoid_cosim.core.paper_numbers import TABLE2 as PAPER_TABLE2
from gaavoid_cosim.experiments import executor, sweep
from gaavoid_cosim.experiments.sweep import (
    COLUMNS,
    GridFileError,
    ResultsFileError,
    SweepError,
    SweepSpec,
    holds_results_of,
    list_sweeps,
    load_sweep,
    read_results,
    run_sweep,
)

SHORT = 2.0  # s simulated per run in the fast tests


def mini_spec(duration: float = SHORT, seeds=(0, 1), periods=(5, 10)) -> SweepSpec:
    return SweepSpec(
        "mini",
        base=(("duration", duration),),
        grid=(("period", tuple(periods)), ("seed", tuple(seeds))),
    )


def write_grid(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def data_lines(path: Path) -> list[str]:
    return path.read_text().splitlines()[1:]


# ----------------------------------------------------------------------------- named sweeps


def test_named_sweeps_are_the_papers_grids():
    assert {"alpha", "table3", "table5"} <= set(list_sweeps())
    assert list_sweeps() == sorted(list_sweeps())
    t3 = load_sweep("table3")
    axes = t3.axes
    assert len(t3) == 150
    assert axes["period"] == (5, 10, 15, 30, 50)
    assert axes["weights"] == tuple(PAPER_TABLE2[k] for k in range(1, 7))
    assert tuple(axes["seed"]) == (0, 1, 2, 3, 4)
    assert {c.pid for c in t3.configs()} == {"adaptive"}

    t5 = load_sweep("table5")
    assert t5.axes["pid"] == ("fixed", "adaptive")
    assert len(t5.axes["seed"]) >= 20
    # Paired: every seed runs under both PIDs with the same other settings.
    configs = t5.configs()
    fixed = {(c.seed, c.period, c.weights) for c in configs if c.pid == "fixed"}
    adaptive = {(c.seed, c.period, c.weights) for c in configs if c.pid == "adaptive"}
    assert fixed == adaptive

    al = load_sweep("alpha")
    alphas = [w[0] for w in al.axes["weights"]]
    assert len(al.axes["seed"]) >= 20
    assert alphas == sorted(alphas) and len(alphas) >= 5
    assert all(abs(sum(w) - 1.0) < 1e-12 for w in al.axes["weights"])


def test_unknown_sweep_name_lists_the_known_ones():
    with pytest.raises(
        GridFileError, match=r"unknown sweep 'tabel3' \(known: alpha, .*table3, .*table5"
    ):
        load_sweep("tabel3")


def test_grid_order_is_last_axis_fastest_and_ids_are_stable():
    spec = mini_spec()
    configs = spec.configs()
    assert [(c.period, c.seed) for c in configs] == [(5, 0), (5, 1), (10, 0), (10, 1)]
    ids = [ident for ident, _ in spec.runs()]
    assert len(set(ids)) == 4
    assert ids == [ident for ident, _ in mini_spec().runs()]
    # The identifier depends on the values the spec sets, not on RunConfig's other defaults.
    assert sweep.run_id({"period": 5, "seed": 0, "duration": SHORT}) == ids[0]


def test_with_seeds_and_replaced():
    spec = load_sweep("table5").with_seeds(3)
    assert tuple(spec.axes["seed"]) == (0, 1, 2) and len(spec) == 6
    short = spec.replaced(duration=1.5)
    assert {c.duration for c in short.configs()} == {1.5}
    assert spec.to_dict() != short.to_dict()
    with pytest.raises(GridFileError, match="nothing left to vary"):
        SweepSpec("x", grid=(("seed", (0,)),)).replaced(seed=1)


# ----------------------------------------------------------------------------- grid files


def test_grid_file_round_trip(tmp_path):
    path = write_grid(
        tmp_path / "mine.toml",
        """
[sweep]
name = "mine"
description = "two periods"
[base]
duration = 2.0
weights = [0.5, 0.5, 0.0]
[grid]
period = [5, 10]
seed = {start = 3, count = 2}
""",
    )
    spec = load_sweep(path)
    assert spec.name == "mine" and len(spec) == 4
    assert [(c.period, c.seed, c.weights) for c in spec.configs()][1] == (5, 4, (0.5, 0.5, 0.0))
    assert SweepSpec.from_sidecar(spec.to_dict(), "x") == spec


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[grid]\nperod = [5]\n", r"unknown key 'perod' .*did you mean 'period'"),
        ("[base]\nseeds = 3\n[grid]\nperiod = [5]\n", r"\[base\]: unknown key 'seeds'"),
        ("[grids]\nperiod = [5]\n", r"unknown key 'grids' \(known: base, grid, sweep\)"),
        ("[sweep]\ntitle = 'x'\n[grid]\nperiod = [5]\n", r"\[sweep\]: unknown key 'title'"),
        ("[grid]\nseed = {first = 0, count = 2}\n", r"grid\]\.seed: unknown key 'first'"),
    ],
)
def test_grid_file_unknown_keys(tmp_path, text, message):
    with pytest.raises(GridFileError, match=message):
        load_sweep(write_grid(tmp_path / "g.toml", text))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[grid]\nperiod = ['5']\n", r"period = '5': must be an integer"),
        ("[grid]\nweights = [[0.5, 0.5]]\n", r"must be three numbers"),
        ("[grid]\nperiod = []\n", r"non-empty list"),
        ("[grid]\nweights = [[0.5, 0.6, 0.0]]\n", r"weights = \(0.5, 0.6, 0.0\): .*sum to 1"),
        ("[grid]\npid = ['fuzzy']\n", r"pid = 'fuzzy': must be one of"),
        ("[base]\nperiod = 5\n[grid]\nperiod = [5]\n", r"'period' is set twice"),
        ("[base]\nperiod = 5\n", r"\[grid\] needs at least one axis"),
        ("[grid\nperiod = [5]\n", r"not valid TOML"),
    ],
)
def test_grid_file_bad_values(tmp_path, text, message):
    with pytest.raises(GridFileError, match=message):
        load_sweep(write_grid(tmp_path / "g.toml", text))


def test_grid_file_missing(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_sweep(tmp_path / "nope.toml")


def test_grid_file_paths_are_relative_to_the_file(tmp_path):
    sub = tmp_path / "grids"
    sub.mkdir()
    path = write_grid(sub / "g.toml", '[base]\nscenario = "../my.toml"\n[grid]\nseed = [0]\n')
    with pytest.raises(GridFileError, match=r"g.toml: sweep 'g', seed = 0: scenario .*my.toml"):
        load_sweep(path)  # the scenario file is read up front: it does not exist yet
    paper = Path(sweep.__file__).parent.parent / "world" / "scenarios" / "paper.toml"
    (tmp_path / "my.toml").write_text(paper.read_text())
    (config,) = load_sweep(path).configs()
    assert Path(config.scenario) == (tmp_path / "my.toml").resolve()
    # A packaged scenario name stays a name.
    path = write_grid(sub / "h.toml", '[base]\nscenario = "dense"\n[grid]\nseed = [0]\n')
    assert load_sweep(path).configs()[0].scenario == "dense"


# ----------------------------------------------------------------------------- executors


@pytest.mark.slow
def test_same_numbers_serial_pool_and_dask(tmp_path, reference_fmu):
    """Same seeds -> same table serially, in a process pool, on a LocalCluster, on a joined one."""
    distributed = pytest.importorskip("distributed")
    spec = mini_spec(duration=3.0)
    kw = {"plant": reference_fmu, "progress": False}
    serial = run_sweep(spec, tmp_path / "serial", jobs=1, **kw)
    pool = run_sweep(spec, tmp_path / "pool", jobs=2, **kw)
    own = run_sweep(spec, tmp_path / "dask", jobs=2, dask=True, **kw)
    # The LocalCluster's scratch folder went with it.
    scratch = f"gaavoid-dask-p{os.getpid()}-"
    assert not [p for p in os.listdir(tempfile.gettempdir()) if p.startswith(scratch)]
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        joined = run_sweep(spec, tmp_path / "join", dask_scheduler=cluster.scheduler_address, **kw)
    assert [r["status"] for r in serial.rows] == ["ok"] * 4
    assert serial.complete
    assert serial.comparable() == pool.comparable() == own.comparable() == joined.comparable()
    # The runs differ from each other (the test would pass trivially otherwise).
    assert len({r["path_length"] for r in serial.rows}) == 4
    # The pool ran in other processes than this one.
    assert {r["worker"].split(":")[1] for r in pool.rows} != {str(os.getpid())}
    assert read_results(tmp_path / "pool").comparable() == serial.comparable()


def test_unreachable_scheduler_is_one_clear_error(tmp_path, reference_fmu, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(executor, "DASK_CONNECT_TIMEOUT", 1.0)
    with pytest.raises(SweepError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        run_sweep(
            mini_spec(),
            tmp_path,
            dask_scheduler="tcp://127.0.0.1:9",
            plant=reference_fmu,
            progress=False,
        )


def test_an_executor_that_cannot_start_writes_no_file(tmp_path, reference_fmu, monkeypatch):
    # A Dask cluster that does not start (here: refused at once, as by a missing
    # scheduler) leaves nothing behind, so the same command can be given again.
    def refuse(self):
        raise executor.ExecutorError("cannot reach the Dask scheduler at tcp://nowhere:1")

    monkeypatch.setattr(executor.Executor, "_dask", refuse)
    out = tmp_path / "out"
    for _ in range(2):  # the retry is refused for the same reason, not for the folder
        with pytest.raises(SweepError, match="cannot reach the Dask scheduler"):
            run_sweep(mini_spec(), out, dask=True, plant=reference_fmu, progress=False)
        assert not out.exists()
    # a resume of a sweep whose executor does not start leaves its files as they were
    _, write_files = sweep._prepare(out, mini_spec(), None, False, False)
    write_files()  # sweep.json and the header, as a sweep that started writes them
    with open(out / "results.csv", "a") as fh:
        fh.write("0,torn")  # a row cut short: a resume that runs truncates it
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(SweepError, match="cannot reach the Dask scheduler"):
        run_sweep(mini_spec(), out, dask=True, plant=reference_fmu, progress=False, resume=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_failed_run_is_recorded_and_the_sweep_goes_on(tmp_path, reference_fmu, capsys):
    spec = SweepSpec(
        "faults",
        base=(("duration", 1.0),),
        grid=(("scenario", ("paper", str(tmp_path / "missing.toml"))), ("seed", (0,))),
    )
    res = run_sweep(spec, tmp_path / "out", plant=reference_fmu, progress=True)
    ok, bad = res.rows
    assert ok["status"] == "ok" and ok["frames"] == 30
    assert bad["status"] == "failed" and "missing.toml" in bad["error"]
    assert bad["control_error_paper"] is None
    err = capsys.readouterr().err
    assert "run 1 (seed 0) failed: FileNotFoundError" in err
    assert "faults: 100%" in err and "2/2" in err  # the progress bar
    # The failure is on disk too, and retry_failed runs only it again.
    assert [r["status"] for r in read_results(tmp_path / "out").rows] == ["ok", "failed"]
    n_lines = len(data_lines(tmp_path / "out" / "results.csv"))
    again = run_sweep(
        spec, tmp_path / "out", resume=True, retry_failed=True, plant=reference_fmu, progress=False
    )
    assert len(data_lines(tmp_path / "out" / "results.csv")) == n_lines + 1
    assert len(again) == 2 and again.rows[1]["status"] == "failed"


def test_bad_options(tmp_path, reference_fmu):
    with pytest.raises(SweepError, match="jobs must be an integer >= 1"):
        run_sweep(mini_spec(), tmp_path, jobs=0, plant=reference_fmu)
    with pytest.raises(SweepError, match="exclude each other"):
        run_sweep(mini_spec(), tmp_path, resume=True, overwrite=True, plant=reference_fmu)
    with pytest.raises(SweepError, match="does not exist"):
        run_sweep(mini_spec(), tmp_path, plant=tmp_path / "none.fmu")


# ----------------------------------------------------------------------------- resume


@pytest.fixture(scope="module")
def finished_once(tmp_path_factory, reference_fmu):
    """A finished 4-run sweep on the reference FMU, run once for this module."""
    out = tmp_path_factory.mktemp("finished") / "done"
    run_sweep(mini_spec(), out, plant=reference_fmu, progress=False)
    return out


@pytest.fixture
def finished(tmp_path, finished_once):
    """A copy of the finished 4-run sweep in tmp_path/done (the tests edit it), read back."""
    shutil.copytree(finished_once, tmp_path / "done")
    return read_results(tmp_path / "done")


def test_resume_skips_finished_runs(tmp_path, reference_fmu, finished, monkeypatch):
    def must_not_run(*args):
        raise AssertionError("a finished run was run again")

    monkeypatch.setattr(sweep, "execute_run", must_not_run)
    again = run_sweep(
        mini_spec(), tmp_path / "done", resume=True, plant=reference_fmu, progress=False
    )
    assert again.rows == finished.rows
    assert len(data_lines(tmp_path / "done" / "results.csv")) == 4


def test_existing_results_need_resume_or_overwrite(tmp_path, reference_fmu, finished):
    with pytest.raises(
        SweepError, match=r"already holds sweep results: pass --resume \(resume=True\)"
    ):
        run_sweep(mini_spec(), tmp_path / "done", plant=reference_fmu)
    res = run_sweep(
        mini_spec(seeds=(0,)),
        tmp_path / "done",
        overwrite=True,
        plant=reference_fmu,
        progress=False,
    )
    assert len(res) == 2 and len(data_lines(tmp_path / "done" / "results.csv")) == 2


def test_resume_of_another_sweep_is_refused(tmp_path, reference_fmu, finished):
    with pytest.raises(ResultsFileError, match=r"different sweep \(grid axis 'seed': \[0, 1\]"):
        run_sweep(mini_spec(seeds=(0, 1, 2)), tmp_path / "done", resume=True, plant=reference_fmu)


def test_resume_with_another_plant_is_refused(tmp_path, reference_fmu, finished):
    other = tmp_path / "other.fmu"
    other.write_bytes(reference_fmu.read_bytes() + b"\0")
    with pytest.raises(ResultsFileError, match="another plant FMU"):
        run_sweep(mini_spec(), tmp_path / "done", resume=True, plant=other)


def test_resume_after_a_reading_changed_meaning_is_refused(tmp_path, reference_fmu):
    # A reading file (like a re-calibrated preset) can mean other options on the next run.
    mine = tmp_path / "mine.toml"
    mine.write_text("[options]\nbrake_gain = 2\n")
    spec = SweepSpec(
        "mini-reading",
        base=(("duration", SHORT), ("reading", str(mine))),
        grid=(("seed", (0,)),),
    )
    run_sweep(spec, tmp_path / "out", plant=reference_fmu, progress=False)
    meta = json.loads((tmp_path / "out" / "sweep.json").read_text())
    assert meta["readings"] == {str(mine): "brake_gain=2"}
    # Unchanged: the resume is accepted.
    run_sweep(spec, tmp_path / "out", resume=True, plant=reference_fmu, progress=False)
    assert holds_results_of(tmp_path / "out", spec)
    mine.write_text("[options]\nbrake_gain = 4\n")
    assert not holds_results_of(tmp_path / "out", spec)
    with pytest.raises(ResultsFileError, match=r"reading .*mine.toml' = 'brake_gain=2'; it is now"):
        run_sweep(spec, tmp_path / "out", resume=True, plant=reference_fmu)
    # A description written before readings were recorded cannot be trusted either.
    del meta["readings"]
    (tmp_path / "out" / "sweep.json").write_text(json.dumps(meta))
    with pytest.raises(ResultsFileError, match="does not record what its readings"):
        run_sweep(spec, tmp_path / "out", resume=True, plant=reference_fmu)


def test_torn_last_line_is_dropped_and_rerun(tmp_path, reference_fmu, finished):
    path = tmp_path / "done" / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    torn = read_results(tmp_path / "done")
    assert len(torn) == 3 and not torn.complete
    resumed = run_sweep(
        mini_spec(), tmp_path / "done", resume=True, plant=reference_fmu, progress=False
    )
    assert resumed.comparable() == finished.comparable()
    assert path.read_text().endswith("\n") and len(data_lines(path)) == 4


def test_corrupt_results_are_one_clear_error(tmp_path, finished):
    out = tmp_path / "done"
    path = out / "results.csv"
    good = path.read_text()
    lines = good.splitlines(keepends=True)

    path.write_text(lines[0] + lines[1] + "1,2,3\n" + lines[2])
    with pytest.raises(ResultsFileError, match=r"corrupt at line 3: 3 fields, expected"):
        read_results(out)

    fields = lines[1].rstrip("\n").split(",")
    fields[COLUMNS.index("seed")] = "zero"
    path.write_text(lines[0] + ",".join(fields) + "\n")
    with pytest.raises(ResultsFileError, match=r"corrupt at line 2, column 'seed'"):
        read_results(out)

    path.write_text("not,a,sweep\n")
    with pytest.raises(ResultsFileError, match="not a sweep results file"):
        read_results(out)

    path.write_bytes(b"\xff\xfe garbage")
    with pytest.raises(ResultsFileError, match="corrupt"):
        read_results(out)

    path.write_text(good)
    (out / "sweep.json").write_text("{not json")
    with pytest.raises(ResultsFileError, match="sweep.json is not valid JSON"):
        read_results(out)
    (out / "sweep.json").unlink()
    with pytest.raises(ResultsFileError, match="sweep.json is missing"):
        read_results(out)
    with pytest.raises(ResultsFileError, match="no sweep results"):
        read_results(tmp_path / "empty")


def test_rows_of_another_sweep_are_refused(tmp_path, reference_fmu, finished):
    other = run_sweep(
        mini_spec(periods=(15,)), tmp_path / "other", plant=reference_fmu, progress=False
    )
    assert len(other) == 2
    target = tmp_path / "done" / "results.csv"
    target.write_text(target.read_text() + data_lines(tmp_path / "other" / "results.csv")[0] + "\n")
    with pytest.raises(ResultsFileError, match="is not a run of sweep 'mini'"):
        read_results(tmp_path / "done")


def test_sidecar_describes_the_sweep(tmp_path, finished):
    meta = json.loads((tmp_path / "done" / "sweep.json").read_text())
    assert meta["runs"] == 4 and meta["columns"] == list(COLUMNS)
    assert meta["sweep"] == mini_spec().to_dict()
    assert len(meta["plant_sha256"]) == 64


def test_every_row_names_the_plant_and_its_mapping(tmp_path, finished, reference_fmu):
    import hashlib

    sha = hashlib.sha256(reference_fmu.read_bytes()).hexdigest()
    rows = read_results(tmp_path / "done").rows
    assert {(r["plant_file"], r["plant_sha256"]) for r in rows} == {(reference_fmu.name, sha)}
    assert {(r["plant_map_file"], r["plant_map_sha256"]) for r in rows} == {("none", "none")}


def test_plant_columns_of_a_mapping_and_of_a_sidecar(tmp_path, reference_fmu):
    import hashlib
    import shutil

    from gaavoid_cosim.experiments.config import RunConfig

    fmu = Path(shutil.copyfile(reference_fmu, tmp_path / "robot.fmu"))
    mapping = tmp_path / "mine.toml"
    mapping.write_text("version = 2\n[parameters]\nb_v = 3.0\n")
    sha = {f: hashlib.sha256(f.read_bytes()).hexdigest() for f in (fmu, mapping)}
    row = sweep.plant_columns(RunConfig(plant=fmu, plant_map=mapping))
    assert row == {
        "plant_file": "robot.fmu",
        "plant_sha256": sha[fmu],
        "plant_map_file": "mine.toml",
        "plant_map_sha256": sha[mapping],
    }
    side = Path(shutil.copyfile(mapping, tmp_path / "robot.map.toml"))  # picked up by the adapter
    row = sweep.plant_columns(RunConfig(plant=fmu))
    assert (row["plant_map_file"], row["plant_map_sha256"]) == (side.name, sha[mapping])
    missing = sweep.plant_columns(RunConfig(plant=tmp_path / "gone.fmu"))
    assert missing["plant_file"] == "gone.fmu" and missing["plant_sha256"] is None


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_uninterrupted_table(tmp_path, reference_fmu):
    """A sweep killed mid-way loses only the run in flight; --resume completes it."""
    grid = write_grid(
        tmp_path / "kill.toml",
        "[base]\nduration = 2.0\n[grid]\nperiod = [5, 10, 15, 30]\nseed = [0, 1, 2]\n",
    )
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "gaavoid_cosim.cli",
        "sweep",
        str(grid),
        "--jobs",
        "2",
        "--plant",
        str(reference_fmu),
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(
        cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    results = out / "results.csv"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and len(data_lines(results)) >= 3:
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its pool workers
    finally:
        proc.wait(timeout=30)
    recorded = len(data_lines(results))
    assert 3 <= recorded < 12, recorded

    spec = load_sweep(grid)
    resumed = run_sweep(spec, out, resume=True, jobs=1, plant=reference_fmu, progress=False)
    whole = run_sweep(spec, tmp_path / "whole", jobs=1, plant=reference_fmu, progress=False)
    assert resumed.complete
    assert resumed.comparable() == whole.comparable()
    assert len(data_lines(results)) == 12  # nothing recorded twice


# ----------------------------------------------------------------------------- bench


@pytest.mark.slow
def test_bench_sweep_prints_ratios(tmp_path, reference_fmu, capsys):
    pytest.importorskip("distributed")
    grid = write_grid(tmp_path / "b.toml", "[base]\nduration = 1.0\n[grid]\nseed = [0, 1]\n")
    times = sweep.bench_sweep(str(grid), jobs=2, plant=reference_fmu)
    out = capsys.readouterr().out
    assert set(times) >= {"serial", "pool", "dask"} and times["identical"] == 1.0
    assert "vs serial" in out and "same numbers on all three executors: yes" in out
    assert out.count("x\n") == 3


# ----------------------------------------------------------------------------- checksums and scale


@pytest.mark.parametrize(
    ("column", "value"),
    [("travel_time", "7.1"), ("collisions", "0"), ("status", "failed"), ("seed", "1")],
)
def test_a_hand_edited_row_is_found_on_resume(tmp_path, reference_fmu, finished, column, value):
    """A plausible edit (a number that parses) still does not match the row's checksum."""
    out = tmp_path / "done"
    path = out / "results.csv"
    lines = path.read_text().splitlines(keepends=True)
    fields = lines[2].rstrip("\n").split(",")
    if fields[COLUMNS.index(column)] == value:
        value = value + "1"
    fields[COLUMNS.index(column)] = value
    path.write_text("".join([lines[0], lines[1], ",".join(fields) + "\n", *lines[3:]]))
    message = r"results.csv line 3 \(run 1\) does not match its checksum: a value in it was changed"
    with pytest.raises(ResultsFileError, match=message):
        run_sweep(mini_spec(), out, resume=True, plant=reference_fmu, progress=False)
    with pytest.raises(ResultsFileError, match=message):
        read_results(out)


@pytest.mark.parametrize(
    "make",
    [
        lambda: load_sweep("table3", seeds=10**12),
        lambda: SweepSpec.from_dict({"grid": {"seed": {"start": 0, "count": 10**12}}}),
        lambda: SweepSpec("big", grid=(("seed", range(10**6)), ("period", tuple(range(1, 101))))),
    ],
    ids=["--seeds", "seed count in a grid file", "product of axes"],
)
def test_absurd_grids_are_refused_with_their_size(make):
    with pytest.raises(
        GridFileError,
        match=r"the grid would have [\d,]+ runs, more than the "
        r"10,000,000 a sweep may have \(at one second per run: [\d,.e+]+ years\)",
    ):
        make()


class _Stop(BaseException):
    """Ends the fake sweep below (not an Exception: the executor records those as failures)."""


def _fake_sweep(spec, out, monkeypatch, stop_after, **kwargs):
    """Run ``spec`` with a fake run (no co-simulation) for ``stop_after`` runs; calls, s, bytes."""
    import tracemalloc

    calls = []

    def fake_run(index, config, ident, limits=None):
        calls.append(index)
        if len(calls) > stop_after:
            raise _Stop
        return fake_row(index, config, ident)

    monkeypatch.setattr(sweep, "execute_run", fake_run)
    fmu = stub_fmu(out.parent)  # never opened: the fake run does not run it
    spec.config_at(0)  # imports done before measuring
    tracemalloc.start()
    # CPU time of this process: the work done before the first run, whatever the load of
    # the machine (another process's work does not count).
    t0 = time.process_time()
    with pytest.raises(_Stop):
        sweep.execute_sweep(spec, out, plant=fmu, progress=False, **kwargs)
    elapsed = time.process_time() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return calls, elapsed, peak


def test_a_million_run_grid_starts_at_once_with_flat_memory(tmp_path, monkeypatch):
    small = SweepSpec("small", base=(("duration", 1.0),), grid=(("seed", range(10**3)),))
    big = SweepSpec("million", base=(("duration", 1.0),), grid=(("seed", range(10**6)),))
    assert len(big) == 10**6
    # 50 runs each: the same runs on both grids, so the difference is the grid's own memory
    _, _, peak_small = _fake_sweep(small, tmp_path / "small", monkeypatch, 50)
    calls, elapsed, peak_big = _fake_sweep(big, tmp_path / "big", monkeypatch, 50)
    rows = data_lines(tmp_path / "big" / "results.csv")
    assert len(rows) == 50 and calls[:3] == [0, 1, 2]
    assert elapsed < 10.0, elapsed  # no expansion of the grid before the first run
    # 1000 times the runs, about the same memory: one status byte per run (1 MB), no configs
    assert peak_big - peak_small < 3e6, (peak_small, peak_big)
    assert len((tmp_path / "big" / "sweep.json").read_text()) < 2000  # the seed axis as a range
    # a resume reads the 50 rows back and goes on from run 50
    calls, _, _ = _fake_sweep(big, tmp_path / "big", monkeypatch, 10, resume=True)
    assert calls[0] == 50


# ------------------------------------------------------------------ first seed, interface


def test_first_seed_moves_the_seed_block():
    grid_seeds = len(load_sweep("table3").axes["seed"])
    spec = load_sweep("table3", seeds=3, first_seed=1000)
    assert spec.axes["seed"] == range(1000, 1003)
    assert spec.seed_block() == {"first_seed": 1000, "count": 3, "contiguous": True}
    kept = load_sweep("table3", first_seed=500)  # the grid's own count of seeds
    assert kept.axes["seed"] == range(500, 500 + grid_seeds)
    assert [k for k, _ in kept.grid] == [k for k, _ in load_sweep("table3").grid]
    assert {c.seed for c in mini_spec().with_first_seed(7).configs()} == {7, 8}
    assert load_sweep("table3").seed_block()["first_seed"] == 0


@pytest.mark.parametrize(
    "first,count,message",
    [
        (-1, 3, "first seed must be an integer >= 0, got -1"),
        (2**32 - 2, 3, "seeds 4294967294 .. 4294967296 go past the bound 2\\*\\*32"),
        (0, 0, "needs at least one seed"),
    ],
)
def test_a_bad_first_seed_is_refused(first, count, message):
    with pytest.raises(GridFileError, match=message):
        load_sweep("table3").with_first_seed(first, count)


def test_interface_is_a_column_and_a_grid_key():
    assert "interface" in COLUMNS
    spec = load_sweep("table3", seeds=1, interface="me")
    assert {c.interface for c in spec.configs()} == {"me"} and spec.interfaces() == ["me"]
    assert load_sweep("table3").interfaces() == ["auto"]
    with pytest.raises(GridFileError, match="interface = 'ME': must be one of auto, me, cs"):
        load_sweep("table3", interface="ME")


def test_sweep_records_seeds_and_interface_and_refuses_to_mix_them(tmp_path, reference_fmu):
    spec = mini_spec(periods=(5,)).with_first_seed(40, 1).replaced(interface="me")
    res = run_sweep(spec, tmp_path / "s", plant=reference_fmu, progress=False)
    assert [(r["seed"], r["interface"], r["status"]) for r in res.rows] == [(40, "me", "ok")]
    meta = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert meta["interfaces"] == {"me": "ME"}
    assert meta["seeds"] == {"first_seed": 40, "count": 1, "contiguous": True}
    other_seed = mini_spec(periods=(5,)).with_first_seed(41, 1).replaced(interface="me")
    with pytest.raises(ResultsFileError, match="first seed 40 there, 41 here"):
        run_sweep(other_seed, tmp_path / "s", resume=True, plant=reference_fmu)
    other_iface = mini_spec(periods=(5,)).with_first_seed(40, 1).replaced(interface="auto")
    with pytest.raises(ResultsFileError, match="interface: 'me' there, 'auto' here"):
        run_sweep(other_iface, tmp_path / "s", resume=True, plant=reference_fmu)
    again = run_sweep(spec, tmp_path / "s", resume=True, plant=reference_fmu, progress=False)
    assert again.rows == res.rows


def test_an_interface_the_plant_lacks_is_refused_before_any_run(tmp_path, reference_fmu):
    from support.fmu_variants import without_interface

    me_only = without_interface(reference_fmu, "CS", tmp_path / "me_only.fmu")
    spec = mini_spec(periods=(5,), seeds=(0,)).replaced(interface="cs")
    with pytest.raises(SweepError, match=r"interface = 'cs': .*me_only.fmu: has no CoSimulation"):
        run_sweep(spec, tmp_path / "s", plant=me_only, progress=False)
    assert not (tmp_path / "s" / "results.csv").exists()


def test_results_of_an_earlier_version_are_not_held(tmp_path, finished):
    """Results written with other columns (before ``interface`` was one) are stale, not an error."""
    out = tmp_path / "done"
    assert holds_results_of(out, mini_spec())
    meta = json.loads((out / "sweep.json").read_text())
    meta["columns"] = [c for c in meta["columns"] if c != "interface"]
    (out / "sweep.json").write_text(json.dumps(meta))
    assert not holds_results_of(out, mini_spec())
    with pytest.raises(ResultsFileError, match="written with other columns"):
        read_results(out)


def test_the_summary_counts_how_the_runs_ended_and_the_outcome_column_reads_back(
    tmp_path, monkeypatch
):
    ends = ["goal", "left_plane", "goal", "timeout"]

    def fake_run(index, config, ident, limits=None):
        return fake_row(
            index,
            config,
            ident,
            outcome=ends[index],
            wall_contacts=int(index == 1),
            left_plane=index == 1,
        )

    monkeypatch.setattr(sweep, "execute_run", fake_run)
    fmu = stub_fmu(tmp_path)  # never opened: the fake run does not run it
    spec = SweepSpec("ends", base=(("duration", 1.0),), grid=(("seed", range(4)),))
    summary = sweep.execute_sweep(spec, tmp_path / "out", plant=fmu, progress=False)
    assert summary.outcomes == {"goal": 2, "left_plane": 1, "timeout": 1}
    assert summary.wall_contact_runs == 1
    rows = sweep.read_results(tmp_path / "out").rows
    assert [r["outcome"] for r in rows] == ends
    assert [r["left_plane"] for r in rows] == [False, True, False, False]


def test_a_given_executor_takes_the_pool_path_and_rows_stay_in_grid_order(tmp_path, monkeypatch):
    """Bookkeeping of a non-serial executor (window, futures, a failed task) on fakes."""

    def fake_run(index, config, ident, limits=None):
        if index == 2:
            raise RuntimeError("lost worker")  # as a future whose worker raised
        return fake_row(index, config, ident, outcome="goal")

    monkeypatch.setattr(sweep, "execute_run", fake_run)
    pool = InlineExecutor()
    spec = mini_spec()
    res = run_sweep(spec, tmp_path / "out", executor=pool, plant=stub_fmu(tmp_path))
    assert [args[0] for args in pool.submitted] == [0, 1, 2, 3]
    assert not pool.shut_down  # a given executor is the caller's to shut down
    assert [r["index"] for r in res.rows] == [0, 1, 2, 3]
    assert [r["run_id"] for r in res.rows] == [ident for ident, _ in spec.runs()]
    assert [r["status"] for r in res.rows] == ["ok", "ok", "failed", "ok"]
    assert "RuntimeError: lost worker" in res.rows[2]["error"]
    # the failed run is the only one a retry runs again
    pool = InlineExecutor()
    again = run_sweep(
        spec,
        tmp_path / "out",
        executor=pool,
        resume=True,
        retry_failed=True,
        plant=tmp_path / "stub.fmu",
        progress=False,
    )
    assert [args[0] for args in pool.submitted] == [2]
    assert [r["status"] for r in again.rows] == ["ok", "ok", "failed", "ok"]


# ----------------------------------------------------------------------------- logs, rescoring


def test_rescoring_the_kept_logs_reproduces_results_csv_exactly(tmp_path, finished):
    from gaavoid_cosim.experiments.rescore import rescore

    done = tmp_path / "done"
    logs = sorted(p.name for p in done.glob("log-*.npz"))
    assert logs == [f"log-{i}.npz" for i in range(4)]
    again = rescore(done)
    assert again.rows == finished.rows
    assert (tmp_path / "done-rescored" / "results.csv").read_bytes() == (
        done / "results.csv"
    ).read_bytes()
    meta = json.loads((tmp_path / "done-rescored" / "sweep.json").read_text())
    assert meta["rescored"] == {"from": str(done), "metric_options": "own"}


def test_rescoring_under_another_form_changes_only_the_control_error(tmp_path, finished):
    from gaavoid_cosim.experiments.metrics import ControlErrorForm, control_error
    from gaavoid_cosim.experiments.rescore import rescore
    from gaavoid_cosim.experiments.runstore import read_stored_run

    done = tmp_path / "done"
    vmax = rescore(done, "control_error=vmax", tmp_path / "vmax")
    for old, new in zip(finished.rows, vmax.rows, strict=True):
        stored = read_stored_run(done / f"log-{old['index']}.npz")
        assert new["control_error_paper"] == control_error(stored.log, ControlErrorForm("vmax"))[0]
        assert new["control_error_paper"] != old["control_error_paper"]
        changed = {k for k in COLUMNS if new[k] != old[k]}
        assert changed <= {"control_error_paper", "control_error_frames", "checksum"}
    meta = json.loads((tmp_path / "vmax" / "sweep.json").read_text())
    assert meta["rescored"]["metric_options"] == "control_error=vmax"
    # a second rescoring into the same folder needs --overwrite
    with pytest.raises(OSError, match="--overwrite"):
        rescore(done, "control_error=vmax", tmp_path / "vmax")


def test_rescoring_refuses_what_it_cannot_do(tmp_path, finished):
    from gaavoid_cosim.experiments.rescore import rescore

    done = tmp_path / "done"
    with pytest.raises(SweepError, match="changes the run itself: run the sweep again"):
        rescore(done, "control_error=vmax,wheel_radius=0.05")
    with pytest.raises(SweepError, match="--reading: option control_error"):
        rescore(done, "control_error=level")
    with pytest.raises(SweepError, match="cannot replace the sweep it reads"):
        rescore(done, out=done)
    from gaavoid_cosim.core.runlog import RunLog
    from gaavoid_cosim.experiments.runstore import read_stored_run, stored_run_bytes

    kept = (done / "log-3.npz").read_bytes()
    old = read_stored_run(done / "log-3.npz")
    short = RunLog(
        {k: v[:10] for k, v in old.log.columns.items()},
        old.log.obstacle_positions[:10],
        old.log.obstacle_radii,
    )
    (done / "log-3.npz").write_bytes(stored_run_bytes(short, None, None, None))
    with pytest.raises(SweepError, match=r"log-3\.npz holds 10 frames but run 3's row has"):
        rescore(done, out=tmp_path / "stale")
    (done / "log-3.npz").write_bytes(kept)
    (done / "log-2.npz").unlink()
    with pytest.raises(SweepError, match=r"log-2\.npz is missing: run 2 .*--no-logs"):
        rescore(done, out=tmp_path / "x")
    (done / "log-1.npz").write_bytes(b"not a zip")
    with pytest.raises(SweepError, match=r"log-1\.npz is damaged"):
        rescore(done, out=tmp_path / "y")


def test_no_logs_keeps_none(tmp_path, reference_fmu):
    spec = mini_spec(duration=0.5, seeds=(0,), periods=(5,))
    run_sweep(spec, tmp_path / "bare", plant=reference_fmu, progress=False, keep_logs=False)
    assert not list((tmp_path / "bare").glob("log-*"))


def test_gaavoid_sweep_rescore(tmp_path, finished, capsys):
    from gaavoid_cosim.cli.main import main

    done, out = tmp_path / "done", tmp_path / "pooled"
    args = ["sweep", "--rescore", str(done), "--reading", "control_error=ratio-pooled"]
    assert main([*args, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "4 runs of" in printed and "--reading control_error=ratio-pooled" in printed
    assert len(read_results(out)) == 4
    assert main(["sweep", "mini.toml", "--rescore", str(done)]) == 1
    assert "runs nothing: give it without a sweep name" in capsys.readouterr().err
    assert main([*args, "--out", str(out)]) == 1  # the folder is taken
    assert "--overwrite" in capsys.readouterr().err
