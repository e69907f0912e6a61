"""The command line tells the truth: one `error:` line for usage mistakes and for the operating
system's failures (a real full tmpfs, a real read-only bind mount, an immutable folder), nothing
left behind by a failed command, Ctrl-C that says where the run stopped and how to resume it,
a finished run resumed without a change, and derived outputs older than the run's checkpoint
refused or left out.

The file-system tests mount a small tmpfs / a read-only bind mount, which needs root (CI runs as
root); they skip with the reason where mounting is not allowed.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from _helpers import cli, dance_command, dance_env
from click.testing import CliRunner

from dance.cli import main
from dance.core.compat_numba import compiled_on_disk, ensure_disk_cache
from dance.core.errors import InputError
from dance.core.files import OutputSet
from dance.core.rrd import close_rrd, open_rrd
from imitation.config import load_config
from imitation.evaluate import evaluate
from imitation.rundir import RunDir
from imitation.trainer import train, train_experiment

RAW_YMCA = Path(__file__).resolve().parents[1] / "data" / "raw" / "ymca.tsv"
KS = ["train", "ks", "--epochs", "30", "--set", "run.checkpoint_every=10", "--detail-every", "10"]


#: the notice of the very first training of an install (numba compiles, then caches on disk)
COMPILING = "compiling the training kernels"


def one_error_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith(COMPILING)]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    return lines[0]


def last_line_error(stderr: str) -> str:
    """The error line ending the output of a command with a progress bar (on stderr too)."""
    assert "Traceback" not in stderr, stderr
    line = stderr.splitlines()[-1]
    assert line.startswith("error: "), stderr
    return line


def _mount(args: list[str], where: Path) -> None:
    where.mkdir()
    done = subprocess.run(["mount", *args, str(where)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount ({done.stderr.strip() or 'not root'}): the test needs a real small file system")


@pytest.fixture
def small_fs(tmp_path):
    """A real 300 kB tmpfs (a full disk in a moment)."""
    where = tmp_path / "small"
    _mount(["-t", "tmpfs", "-o", "size=300k", "tmpfs"], where)
    yield where
    subprocess.run(["umount", str(where)], check=False)


@pytest.fixture
def read_only_fs(tmp_path):
    """A real read-only file system: a read-only bind mount of a folder."""
    source, where = tmp_path / "source", tmp_path / "ro"
    source.mkdir()
    _mount(["--bind", str(source)], where)
    done = subprocess.run(["mount", "-o", "remount,bind,ro", str(where)], capture_output=True, text=True)
    if done.returncode != 0:
        subprocess.run(["umount", str(where)], check=False)
        pytest.skip(f"cannot make a read-only bind mount ({done.stderr.strip()})")
    yield where
    subprocess.run(["umount", str(where)], check=False)


# ------------------------------------------------------------------------- usage errors
@pytest.mark.parametrize("args, says", [
    (["train", "ks", "--epochs", "-5"], "'--epochs'"),
    (["analyze", "runs/x", "--format", "svg"], "'svg'"),
    (["synth", "abc"], "'abc'"),
    (["train", "ks", "--bogus"], "--bogus"),
    (["analyze"], "RUN_DIR"),
])
def test_usage_errors_are_one_line_exit_2(args, says):
    code, stderr = cli(*args)
    assert code == 2
    assert says in one_error_line(stderr)


def test_help_still_works_and_a_real_process_prints_one_line():
    result = CliRunner().invoke(main, ["train", "--help"])
    assert result.exit_code == 0 and "--resume" in result.output
    done = subprocess.run(dance_command("train", "ks", "--epochs", "-5"), env=dance_env(), capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert "-5 is not in the range" in one_error_line(done.stderr)


# ---------------------------------------------------------------- the operating system
def test_a_failed_ingest_leaves_no_out_folder(tmp_path):
    bad = tmp_path / "bad.tsv"
    bad.write_text("not a capture\n")
    code, stderr = cli("ingest", bad, "--out", tmp_path / "new" / "out")
    assert code == 2 and "not a QTM TSV" in one_error_line(stderr)
    assert not (tmp_path / "new").exists()


def test_full_disk_is_one_line_and_leaves_nothing(small_fs):
    code, stderr = cli("ingest", RAW_YMCA, "--out", small_fs / "out")
    assert code == 2
    line = one_error_line(stderr)
    assert str(small_fs / "out") in line and "No space left on device" in line
    assert list(small_fs.iterdir()) == []  # not even the folder it made


def test_a_full_disk_under_rerun_is_the_same_one_line(small_fs):
    """A recording's failed write is the OSError of our own write of its file, at once."""
    import rerun as rr

    t0 = time.perf_counter()
    full_disk = r"points\.rrd: cannot write \(No space left on device\)"
    with pytest.raises(InputError, match=full_disk), OutputSet(small_fs / "rec") as out:
        rec = open_rrd(out.path("points.rrd"), application_id="dance_test", recording_id="full-disk")
        for i in range(100):
            rec.set_time("step", sequence=i)
            rec.log("points", rr.Points3D(np.random.default_rng(i).random((500, 3))))
        close_rrd(rec)
    assert list(small_fs.iterdir()) == []
    assert time.perf_counter() - t0 < 10.0  # no wait for a writer that stopped


def test_full_disk_in_training_resumes_from_its_checkpoint(small_fs, tmp_path):
    run = small_fs / "run"  # the first checkpoints fit, the last detail files and the recording do not
    code, stderr = cli(*KS, "--out", run)
    assert code == 2
    line = last_line_error(stderr)
    assert "cannot write (No space left on device); checkpoint.npz holds" in line
    assert f"resume with `dance train --resume {run}`" in line
    assert RunDir(run).epochs_done() >= 10 and not (run / "summary.json").exists()
    assert not [p for p in run.rglob(".dance-tmp-*")]
    moved = tmp_path / "moved"
    shutil.copytree(run, moved)  # room again: the same run finishes from its checkpoint
    result = train_experiment(resume_dir=moved, progress=False)
    assert result.summary.complete and result.summary.epochs == 30


def test_a_run_that_fails_before_its_first_checkpoint_leaves_no_folder(tmp_path):
    where = tmp_path / "tiny"
    _mount(["-t", "tmpfs", "-o", "size=8k", "tmpfs"], where)  # config.toml fits, the checkpoint does not
    try:
        code, stderr = cli("train", "ks", "--epochs", "2", "--out", where / "run")
        assert code == 2 and "checkpoint.npz: cannot write (No space left on device)" in one_error_line(stderr)
        assert list(where.iterdir()) == []
    finally:
        subprocess.run(["umount", str(where)], check=False)


def test_read_only_file_system_is_one_line(read_only_fs):
    for args in (["ingest", RAW_YMCA, "--out", read_only_fs / "out"], ["synth", "ymca", "--out", read_only_fs],
                 ["train", "ks", "--epochs", "2", "--out", read_only_fs / "run"]):
        code, stderr = cli(*args)
        assert code == 2 and "Read-only file system" in one_error_line(stderr), args


def test_permission_denied_is_one_line(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    if os.geteuid() == 0:  # root passes permission checks: an immutable folder refuses it (EPERM)
        if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
            pytest.skip("running as root and chattr +i is not available: no folder refuses a write")
        reason = "Operation not permitted"
    else:
        folder.chmod(0o555)
        reason = "Permission denied"
    try:
        code, stderr = cli("synth", "ymca", "--out", folder)
        assert code == 2
        line = one_error_line(stderr)
        assert str(folder) in line and reason in line
    finally:
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
        folder.chmod(0o755)


# ----------------------------------------------------------------- Ctrl-C and resuming
def test_ctrl_c_says_where_and_resumes_to_the_same_run(tmp_path):
    run = tmp_path / "run"
    done = subprocess.run(dance_command(*KS, "--out", run), cwd=tmp_path, capture_output=True, text=True,
                          env=dance_env(DANCE_TEST_KILL_AT="int:2:checkpoint.npz"), timeout=120)  # at epoch 10's
    assert done.returncode == 130, done.stderr[-2000:]
    assert "interrupted after epoch 9 (10 of 30 epochs done): checkpoint.npz holds 10 epochs" in done.stderr
    assert f"resume with: dance train --resume {run}" in done.stderr
    assert "Traceback" not in done.stderr
    summary = json.loads((run / "summary.json").read_text())
    assert summary["complete"] is False and summary["epochs"] == 10 and summary["epochs_planned"] == 30
    assert summary["hypotheses_epoch"] == 0  # the last detail epoch done
    assert RunDir(run).epochs_done() == 10
    from rerun.chunk import RrdReader  # lazy import: only this test reads a recording back

    entities = {chunk.entity_path for chunk in RrdReader(run / "recording.rrd").stream()}
    assert entities  # readable: the epochs done so far
    assert not RunDir(run).is_complete()

    evaluate(run, rrd=False)  # made from epoch 10: the resume removes it, as the run trains past it
    result = train_experiment(resume_dir=run, progress=False)
    assert result.summary.complete and result.summary.epochs == 30
    assert not (run / "eval.json").exists() and not (run / "eval").exists()
    whole = train(load_config("ks", ["run.checkpoint_every=10"], epochs=30, detail_every=10), tmp_path / "whole",
                  progress=False).dir
    for name in ("checkpoint.npz", "metrics.csv", "epochs/epoch_00020.parquet", "epochs/epoch_00029.parquet"):
        assert (run / name).read_bytes() == (whole / name).read_bytes(), name

    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in run.rglob("*") if p.is_file()}
    result = CliRunner().invoke(main, ["train", "--resume", str(run)])
    assert result.exit_code == 0
    assert result.stdout.strip() == f"{run} is complete (30 epochs); nothing to do"
    assert {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in run.rglob("*") if p.is_file()} == before


def test_stale_evaluation_is_refused_and_left_out(tmp_path):
    run = train(load_config("ks", ["run.checkpoint_every=5"], epochs=10, detail_every=5), tmp_path / "run",
                progress=False).dir
    evaluate(run, rrd=False)
    report = json.loads((run / "eval.json").read_text())
    report["trained_epochs"] = 5  # as a resumed run leaves an evaluation of its earlier checkpoint
    (run / "eval.json").write_text(json.dumps(report))
    stale = f"{run / 'eval.json'} is from epoch 5, the run is at 10: run `dance run {run}` again"
    assert RunDir(run).stale_evaluation() == stale
    code, stderr = cli("analyze", run, "--epoch", "eval")
    assert code == 2 and one_error_line(stderr) == f"error: {stale}"
    code, stderr = cli("video", run, "--epoch", "eval")
    assert code == 2 and one_error_line(stderr) == f"error: {stale}"
    result = CliRunner().invoke(main, ["analyze", str(run)])
    assert result.exit_code == 0, result.output
    assert stale in result.stdout and "action generation" not in result.stdout
    assert json.loads((run / "figures" / "figures.json").read_text())["run_epochs_done"] == 10


# ----------------------------------------------------------------------- compile notice
def test_compiled_on_disk_sees_a_cold_and_a_warm_cache(tmp_path, monkeypatch):
    source = tmp_path / "tiny_kernel.py"
    source.write_text("import numba\n\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    spec = importlib.util.spec_from_file_location("tiny_kernel", source)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "tiny_kernel", module)
    spec.loader.exec_module(module)
    assert not compiled_on_disk(module.twice)  # a fresh clone: nothing on disk
    assert module.twice(np.int64(3)) == 6
    assert compiled_on_disk(module.twice)
    later = time.time() + 10
    os.utime(source, (later, later))  # an edited source: numba recompiles, and so says the check
    assert not compiled_on_disk(module.twice)


def test_a_read_only_install_still_caches_its_kernels(read_only_fs, monkeypatch):
    import numba

    source = read_only_fs.parent / "source" / "ro_kernel.py"  # seen read-only through the mount
    source.write_text("import numba\n\n\n@numba.njit(cache=True)\ndef thrice(x):\n    return 3 * x\n")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(read_only_fs))
    monkeypatch.setenv("XDG_CACHE_HOME", str(read_only_fs / "cache"))
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    ensure_disk_cache(read_only_fs / "ro_kernel.py")
    assert numba.config.CACHE_DIR.startswith(tempfile.gettempdir())
    spec = importlib.util.spec_from_file_location("ro_kernel", read_only_fs / "ro_kernel.py")
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "ro_kernel", module)
    spec.loader.exec_module(module)  # without a writable cache folder numba refuses cache=True here
    assert module.thrice(np.int64(2)) == 6 and compiled_on_disk(module.thrice)


_REFUSE_BEFORE_IMPORTS = r"""
import json, sys
from dance.cli import main
cases = json.loads(sys.argv[1])
codes = [main.main(args, standalone_mode=False) for args in cases]
heavy = sorted(m for m in ("scipy", "rerun", "numba", "mujoco", "matplotlib", "pandas") if m in sys.modules)
print(json.dumps({"codes": codes, "heavy": heavy}))
"""


def test_wrong_inputs_are_refused_before_the_stage_is_imported(tmp_path):
    """A wrong name, path, config value or --set is refused by the stage's own cheap check (one line, exit 2) before the
    command imports SciPy, Rerun, Numba, MuJoCo, matplotlib or pandas: a fraction of a second, not
    the 2–3 s those imports take. One subprocess, so that no other test's imports count."""
    missing = tmp_path / "missing"
    cases = [["ingest", str(missing / "walk.c3d")], ["ingest", str(Path(__file__))],
             ["angles", "no-such-recording"], ["export", "no-such-recording", "--format", "trc"],
             ["train", "no-such-experiment"], ["train", str(missing / "mine.toml")],
             ["compare", "no-such-experiment", "--variants", "anneal"],
             ["train", "ks", "--set", "architecture.sigma=-1"], ["train", "ks", "--set", "architecture.nope=1"],
             ["compare", "ks", "--variants", "anneal", "--set", "run.epochs=0"],
             ["scorecard", "ks", "--set", "architecture.variant=nope"],
             ["compare", "ks", "--variants", "anneal+sigma=-1"], ["compare", "ks", "--variants", "anneal,nope"],
             *([command, str(tmp_path)] for command in ("run", "recognize", "analyze", "video", "compose"))]
    done = subprocess.run([sys.executable, "-c", _REFUSE_BEFORE_IMPORTS, json.dumps(cases)], capture_output=True,
                          text=True, env=dance_env(), cwd=tmp_path, timeout=60)
    report = json.loads(done.stdout)
    errors = done.stderr.splitlines()
    assert report["codes"] == [2] * len(cases)
    assert len(errors) == len(cases) and all(line.startswith("error: ") for line in errors), errors
    assert "unknown file type .py" in errors[1] and "not a run directory" in errors[-1]
    assert "architecture.sigma (σ) must be > 0" in errors[7] and "unknown key 'architecture.nope'" in errors[8]
    assert "must be > 0" in errors[11] and "unknown variant 'nope'" in errors[12]
    assert report["heavy"] == [], f"imported before the input was checked: {report['heavy']}"
