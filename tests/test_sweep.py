"""Sweeps and evolution on a local Ray with 2 workers (issue 16): real trainings of Ks (20 epochs),
a failed run recorded, a killed driver resumed with nothing lost or run twice, CMA-ES resumed.

Ray starts once for the module (``cluster`` in conftest.py: seconds); every search here uses it
(``RaySession`` takes an instance that is running), and the killed driver is a subprocess connected to
it by ``--address``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import pandas as pd
import pytest
from _helpers import dance_command, dance_env
from click.testing import CliRunner

from dance.cli import main
from dance.core.errors import InputError
from imitation.config import load_config
from imitation.engine import _check_reachable
from imitation.evolve import evolve
from imitation.search_config import decode, encode, load_search
from imitation.sweep import parse_grid, sweep

EPOCHS = 20


def _stamps(out):
    return {p.parent.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in out.glob("runs/*/*/summary.json")}


def test_sweep_writes_rows_records_a_failed_run_and_a_rerun_skips(cluster, tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "sw"
    grid = ["architecture.error_proportion=5,8", "architecture.rp_net=2-2-1,3-2-1"]  # 3-2-1 fails: Ks has 2 contexts
    result = sweep("ks", grid, 1, epochs=EPOCHS, out=out, rrd=False, progress=False)
    table = pd.read_csv(out / "sweep.csv")
    assert len(table) == 4 and table["status"].tolist() == ["done", "failed", "done", "failed"]
    assert table["point"].tolist()[:2] == ["error_proportion5_rp_net2-2-1", "error_proportion5_rp_net3-2-1"]
    assert "does not fit 2 contexts" in table.loc[1, "error"] and "\n" not in table.loc[1, "error"]
    for column in ("fitness", "tracking_mae_deg", "nmi_winner_context", "H1_holds", "architecture.error_proportion"):
        assert column in table.columns
    done = table[table["status"] == "done"]
    for _, row in done.iterrows():
        summary = json.loads((out / row["run_dir"] / "summary.json").read_text())
        assert summary["epochs"] == EPOCHS and summary["tracking_mae_deg"] == pytest.approx(row["tracking_mae_deg"])
    assert "4 runs (2 trained or resumed, 0 already finished, 2 failed)" in result.summary_lines()[0]
    report = (out / "report.md").read_text()
    assert "## The best points" in report and "## Failed runs" in report
    assert "fallback" not in report  # the summaries have every field of the default fitness
    assert (out / "parameters.png").read_bytes()[:4] == b"\x89PNG"
    store = RrdReader(out / "search.rrd").stream().collect()
    entities = {chunk.entity_path for chunk in store.stream()}
    assert {"/runs/fitness", "/points/fitness", "/parameters/architecture.error_proportion"} <= entities
    stamps = _stamps(out)
    again = CliRunner().invoke(main, ["sweep", "ks", *(a for g in grid for a in ("--grid", g)), "--seeds", "1",
                                      "--epochs", str(EPOCHS), "--out", str(out), "--no-rrd"])
    assert again.exit_code == 0, again.output
    assert "4 runs (0 trained or resumed, 2 already finished, 2 failed)" in again.output
    assert _stamps(out) == stamps
    other = CliRunner().invoke(main, ["sweep", "ks", *(a for g in grid for a in ("--grid", g)), "--seeds", "1",
                                      "--epochs", str(EPOCHS + 1), "--out", str(out)])
    assert other.exit_code == 2 and "other settings" in other.output


def test_a_killed_driver_is_resumed_with_nothing_lost_or_run_twice(cluster, tmp_path):
    out = tmp_path / "killed"
    grid = "architecture.error_proportion=2,3,4,5"
    args = ["sweep", "ks", "--grid", grid, "--seeds", "1", "--epochs", str(EPOCHS), "--out", str(out), "--no-rrd",
            "--address", cluster, "--workers", "1"]  # one cold worker of its own: the cheapest driver to kill
    driver = subprocess.Popen(dance_command(*args), env=dance_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    table = out / "sweep.csv"
    deadline = time.monotonic() + 180  # a cold worker compiles first; slow on a loaded machine
    while not (table.exists() and len(table.read_text().splitlines()) >= 2):  # the first finished run
        assert driver.poll() is None and time.monotonic() < deadline, "the driver ended before its first run"
        time.sleep(0.05)
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    before = _stamps(out)
    assert 1 <= len(before) < 4
    result = sweep("ks", [grid], 1, epochs=EPOCHS, out=out, rrd=False, progress=False)
    rows = pd.read_csv(table)
    assert len(rows) == 4 and rows["run_dir"].is_unique and (rows["status"] == "done").all()
    assert len(list(out.glob("runs/ks/*/summary.json"))) == 4 == sum(p.is_dir() for p in out.glob("runs/ks/*"))
    trained = {o.task.name.rsplit("/", 1)[-1] for o in result.outcomes if o.trained}
    assert trained.isdisjoint(before) and len(trained) == 4 - len(before)
    after = _stamps(out)
    assert {name: after[name] for name in before} == before  # finished runs untouched, not run again


def test_evolve_two_generations_then_resumes_and_goes_on(cluster, tmp_path):
    search = tmp_path / "search.toml"
    search.write_text("population = 3\nseeds = 1\nepochs = 20\nsigma0 = 0.3\nseed = 1\n\n"
                      "[[parameters]]\nkey = \"architecture.learning_rate\"\nlow = 0.01\nhigh = 0.5\nscale = \"log\"\n\n"
                      "[[parameters]]\nkey = \"architecture.modules\"\nlow = 2\nhigh = 3\ninteger = true\n\n"
                      "[[fitness]]\nfield = \"tracking_mae_deg\"\nweight = 0.1\n\n"
                      "[[fitness]]\nfield = \"nmi_winner_context\"\ntransform = \"one_minus\"\n")
    out = tmp_path / "evo"
    first = evolve("ks", 6, out=out, search=search, progress=False)
    gens = pd.read_csv(out / "evolve.csv")
    assert gens["generation"].tolist() == [0, 1] and len(pd.read_csv(out / "runs.csv")) == 6
    candidates = pd.read_csv(out / "candidates.csv")
    assert len(candidates) == 6 and set(candidates["architecture.modules"]) <= {2, 3}
    assert first.trained == 6 and gens["best_so_far"].iloc[-1] == pytest.approx(candidates["fitness"].min())
    best = load_config(out / "best-ks.toml")  # a config `dance train` takes
    row = candidates.loc[candidates["fitness"].idxmin()]
    assert best.architecture.modules == row["architecture.modules"] and best.run.epochs == EPOCHS
    assert best.architecture.learning_rate == pytest.approx(row["architecture.learning_rate"])
    state = json.loads((out / "evolve.json").read_text())
    assert len(state["generations"]) == 2 and not list(out.rglob("*.pkl")) and not list(out.rglob("*.pickle"))
    assert (out / "generations.png").exists() and "## Generations" in (out / "report.md").read_text()
    stamps = _stamps(out)
    again = evolve("ks", 9, out=out, search=search, progress=False)  # replays 2 generations, trains a third
    assert again.trained == 3 and _stamps(out).items() >= stamps.items()
    assert pd.read_csv(out / "evolve.csv").iloc[:2].equals(gens)
    with pytest.raises(InputError, match="another search"):
        evolve("ks", 6, out=out, search=search, population=4, progress=False)
    with pytest.raises(InputError, match="less than one generation"):
        evolve("ks", 2, out=tmp_path / "small", search=search, progress=False)


def test_grid_values_search_space_and_bad_definitions(tmp_path):
    assert parse_grid(["targets.movement_steps=[40,40],[60,60]", "architecture.sigma=0.1, 0.2"], "ks") == [
        ("targets.movement_steps", ["[40,40]", "[60,60]"]), ("architecture.sigma", ["0.1", "0.2"])]
    for bad, message in (("architecture.sigma", "expected KEY=VALUE"), ("architecture.nothing=1", "unknown key"),
                         ("architecture.sigma=-1,1", "must be > 0"), ("architecture.sigma=1,1", "twice")):
        with pytest.raises(InputError, match=message) as err:
            parse_grid([bad], "ks")
        assert err.value.source == "--grid"
    search = load_search()
    assert [p.key for p in search.parameters][:2] == ["architecture.sigma", "architecture.error_proportion"]
    values = {p.key: p.low for p in search.parameters} | {"architecture.sigma": 0.2}
    x = encode(search.parameters, values)
    assert decode(search.parameters, x) == pytest.approx(values) and np.all((x >= 0) & (x <= 1))
    bad = tmp_path / "bad.toml"
    bad.write_text("[[parameters]]\nkey = \"architecture.variant\"\n\n[[fitness]]\nfield = \"x\"\n")
    with pytest.raises(InputError, match="only numbers can be searched") as err:
        load_search(bad)
    assert err.value.line == 2
    bad.write_text("[[parameters]]\nkey = \"architecture.sigma\"\nlow = 0\nscale = \"log\"\n\n[[fitness]]\nfield = \"x\"\n")
    with pytest.raises(InputError, match="log scale needs low > 0"):
        load_search(bad)
    out = CliRunner().invoke(main, ["evolve", "ks", "--experiment", "ks", "--budget", "4"])
    assert out.exit_code == 2 and "either as the argument or as --experiment" in out.output
    with pytest.raises(InputError, match="cannot reach the Ray cluster's head at 127.0.0.1:1"):
        _check_reachable("127.0.0.1:1")  # in seconds: Ray itself waits for minutes
