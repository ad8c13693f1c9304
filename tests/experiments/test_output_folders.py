"""Output folders a run owns: the lock, the manifest, files renamed into place, a full disk."""

from __future__ import annotations

import errno
import json
import os
import re
from pathlib import Path

import pytest

from gaavoid_cosim.cli.main import main
from gaavoid_cosim.experiments.outfolder import (
    LOCK_NAME,
    MANIFEST_NAME,
    FolderBusyError,
    FolderTakenError,
    OutputFolder,
    OutputWriteError,
    read_manifest,
    written,
)


def _run(fmu: Path, out: Path, *args: str) -> list[str]:
    return ["run", "--plant", str(fmu), "--duration", "0.3", "--no-progress", "--pid", "fixed"] + [
        "--out",
        str(out),
        *args,
    ]


def _simulate(fmu: Path, out: Path, *args: str) -> list[str]:
    return ["simulate", "--plant", str(fmu), "--duration", "0.3", "--out", str(out), *args]


# ------------------------------------------------------------------ the lock


def test_a_second_holder_is_refused_at_once_naming_the_first(tmp_path: Path) -> None:
    out = tmp_path / "o"
    with OutputFolder(out, "simulate", command=["gaavoid", "simulate", "--out", "o"]):
        holder = json.loads((out / LOCK_NAME).read_text())
        assert holder["pid"] == os.getpid() and holder["command"] == "gaavoid simulate --out o"
        with pytest.raises(FolderBusyError) as caught:
            OutputFolder(out, "run").open()
        text = str(caught.value)
        assert f"{out} is in use by another gaavoid command (pid {os.getpid()}, started " in text
        assert "gaavoid simulate --out o" in text and "give another --out" in text
        assert read_manifest(out)["state"] == "incomplete"  # the holder's, untouched
    assert not (out / LOCK_NAME).exists()  # a clean end removes the lock file


def test_the_cli_refuses_a_folder_another_command_holds(
    reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "o"
    with OutputFolder(out, "run", command=["gaavoid", "run", "--out", "o"]):
        assert main(_simulate(reference_fmu, out)) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is in use by another gaavoid command" in err[0], err
    assert not (out / "log.csv").exists()


# ------------------------------------------------------------------ one run per folder


def test_run_then_simulate_into_one_folder_is_refused_either_way(
    reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    ran, simulated = tmp_path / "r", tmp_path / "s"
    assert main(_run(reference_fmu, ran)) == 0
    assert main(_simulate(reference_fmu, simulated)) == 0
    manifest = read_manifest(ran)
    assert manifest is not None and manifest["kind"] == "run" and manifest["state"] == "complete"
    assert set(manifest["files"]) == {p.name for p in ran.iterdir()} - {MANIFEST_NAME}
    capsys.readouterr()
    before = {p.name: p.read_bytes() for p in ran.iterdir()}
    assert main(_simulate(reference_fmu, ran)) == 1
    err = capsys.readouterr().err
    assert re.search(r"already holds the outputs of a run \(log_fixed_pid.csv, .*written by `", err)
    assert {p.name: p.read_bytes() for p in ran.iterdir()} == before  # nothing touched
    assert main(_run(reference_fmu, simulated)) == 1
    assert "already holds the outputs of a run (log.csv, manifest.json" in capsys.readouterr().err
    assert sorted(p.name for p in simulated.iterdir()) == ["log.csv", MANIFEST_NAME]
    # --overwrite: the folder then holds the new run only, not a mix
    assert main(_simulate(reference_fmu, ran, "--overwrite")) == 0
    assert sorted(p.name for p in ran.iterdir()) == ["log.csv", MANIFEST_NAME]
    assert read_manifest(ran)["kind"] == "simulate"


def test_files_gaavoid_did_not_write_are_refused_and_never_removed(
    reference_fmu: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(_simulate(reference_fmu, out)) == 1
    err = capsys.readouterr().err
    assert "already holds files gaavoid did not write (notes.txt)" in err
    assert main(_simulate(reference_fmu, out, "--overwrite")) == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert read_manifest(out)["files"] == ["log.csv"]


def test_an_empty_out_is_refused(tmp_path: Path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--out", "", "--duration", "0.3"]) == 1
    assert "--out: the folder name is empty" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_sweep_folder_keeps_its_own_results_for_resume_only(tmp_path: Path) -> None:
    out = tmp_path / "w"
    out.mkdir()
    (out / "results.csv").write_text("index\n")
    with OutputFolder(out, "sweep", ("results.csv", "sweep.json"), earlier="keep") as folder:
        assert folder.files == ["results.csv"]
    assert (out / "results.csv").read_text() == "index\n"
    with pytest.raises(FolderTakenError, match="another sweep run|outputs of a run"):
        OutputFolder(out, "run", earlier="keep").open()


# ------------------------------------------------------------------ renamed into place, full disk


def test_a_failed_write_leaves_the_earlier_file_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "metrics.json"
    target.write_text("earlier")
    with pytest.raises(OutputWriteError, match=r"cannot write .*metrics.json: No space left"):
        with written(target) as tmp:
            tmp.write_text("half")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert target.read_text() == "earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_a_full_disk_names_the_file_and_marks_the_folder_incomplete(
    reference_fmu: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    out = tmp_path / "o"
    real = Path.write_text

    def full(self: Path, data: str, *args, **kwargs) -> int:
        if "metrics_" in self.name:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full)
    assert main(_run(reference_fmu, out)) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert f"cannot write {out / 'metrics_fixed_pid.json'}: No space left on device" in err[0]
    manifest = read_manifest(out)
    assert manifest["state"] == "incomplete" and "metrics_fixed_pid.json" in manifest["error"]
    assert not any(p.name.startswith(".partial-") for p in out.iterdir())
    assert not (out / LOCK_NAME).exists()
    # every frame of the run is in its log (streamed, then rewritten whole)
    assert len((out / "log_fixed_pid.csv").read_text().splitlines()) == 1 + 9


def test_a_full_disk_under_the_streamed_log_ends_the_run_naming_it(
    reference_fmu: Path, tmp_path: Path, capsys, monkeypatch
) -> None:
    from gaavoid_cosim.core import loop

    out = tmp_path / "o"
    real, rows = loop._write_all, []

    def full(fd: int, data: bytes) -> None:
        rows.append(data)
        if len(rows) > 4:  # the header and three rows fit
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd, data)

    monkeypatch.setattr(loop, "_write_all", full)
    assert main(_simulate(reference_fmu, out)) == 1
    err = capsys.readouterr().err
    assert f"cannot write the log file {out / 'log.csv'}: No space left on device" in err
    assert "frame 3" in err
    assert len((out / "log.csv").read_text().splitlines()) == 4
    assert read_manifest(out)["state"] == "failed"
