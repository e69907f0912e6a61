"""Evolution of the parameters: ``dance evolve EXPERIMENT[,…] --budget RUNS [--population P]``.

CMA-ES (the ``cma`` package) over the parameters of a search definition (``evolve.toml``,
``imitation.search_config``: keys, bounds, log or linear scale, integers rounded) in their
normalised [0, 1] space, starting from the first experiment's own values. Each generation's
``population`` candidates are trained with seeds 0 … ``seeds``−1 on every experiment, as
Ray tasks (``imitation.engine``) into ``DIR/runs/<experiment>/g<G>-c<C>-s<seed>/``; a
candidate's fitness is the mean over its runs of the search's fitness (default:
feedback-off tracking / 10° + feedback share + (1 − NMI without the context)). The number of
generations is ``budget // (population × experiments × seeds)``. A candidate with a failed
or unscorable run gets the generation's worst fitness + 1 (so the search moves away from
it); a generation where every candidate fails ends the evolution with an error.

``DIR/evolve.csv``      one row per generation: best, median, best so far, CMA-ES's σ and the
                        decoded mean of its distribution;
``DIR/candidates.csv``  one row per candidate: its values, fitness and failed runs;
``DIR/runs.csv``        one row per run, as the sweep's sweep.csv;
``DIR/evolve.json``     the search's definition and every generation's points and fitness
                        (plain JSON, no pickle);
``DIR/best-<experiment>.toml``  the best candidate's full config for each experiment (a
                        config `dance train` takes);
``DIR/report.md``, ``parameters.png``, ``generations.png``, ``search.rrd``  (``imitation.search_report``).

Resumable like the sweep: CMA-ES samples with its own seeded generator, so a rerun replays
the recorded generations (asking for the same points, checked against evolve.json, and
telling it the recorded fitness) and goes on; runs already finished are read, not trained.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cma
import numpy as np

from dance.core.errors import InputError
from dance.core.files import atomic_write_json, atomic_write_text

from .config import load_config, resolve, to_toml
from .engine import RaySession, RunOutcome
from .search_config import SearchConfig, decode, encode, load_search, settings_of
from .search_report import write_report
from .sweep import SweepRun, parse_experiments, prepare_runs, run_search_batch, table_csv
from .targets import load_targets

__all__ = ["EvolveResult", "Generation", "evolve", "make_strategy"]

STATE, GENERATIONS, CANDIDATES, RUNS_TABLE = "evolve.json", "evolve.csv", "candidates.csv", "runs.csv"


@dataclass(frozen=True)
class Generation:
    """One generation as evolve.json keeps it: the points asked for and their fitness."""

    points: list[list[float]]
    fitness: list[float]
    sigma: float  # CMA-ES's step size when the points were asked for
    mean: list[float]  # the distribution's mean then (normalised space)


def make_strategy(x0: np.ndarray, search: SearchConfig, population: int) -> cma.CMAEvolutionStrategy:
    """CMA-ES in [0, 1]^n with its own seeded generator (no global random state, quiet, no files).

    Parameters
    ----------
    x0
        The starting point (normalised).
    search
        The search definition (σ0, seed).
    population
        Candidates per generation.

    Returns
    -------
    cma.CMAEvolutionStrategy
    """
    rng = np.random.default_rng(search.seed)
    options = {"popsize": population, "bounds": [0.0, 1.0], "seed": np.nan,
               "randn": lambda lam, n: rng.standard_normal((lam, n)), "verbose": -9, "verb_log": 0,
               "verb_disp": 0, "signals_filename": ""}
    return cma.CMAEvolutionStrategy(list(x0), search.sigma0, options)


def _candidate_runs(g: int, x: np.ndarray, search: SearchConfig, experiments: Sequence[str], seeds: int,
                    sets: Sequence[str], epochs: int | None) -> list[list[SweepRun]]:
    """The runs of every candidate of generation ``g``, each config validated."""
    out = []
    for c, point in enumerate(x):
        values = decode(search.parameters, point)
        settings = (*sets, *settings_of(values))
        runs = []
        for experiment in experiments:
            for seed in range(seeds):
                load_config(experiment, settings, epochs=epochs, seed=seed)
                runs.append(SweepRun(experiment, f"g{g:03d}-c{c:02d}", values, settings, seed))
        out.append(runs)
    return out


def _fitness(candidates: list[list[SweepRun]], rows: dict[str, dict]) -> list[float | None]:
    """Each candidate's mean fitness over its runs; None when a run failed or has none."""
    out = []
    for runs in candidates:
        scores = [rows[r.rel_dir].get("fitness") for r in runs]
        ok = all(rows[r.rel_dir]["status"] == "done" and s is not None for r, s in zip(runs, scores))
        out.append(float(np.mean(scores)) if ok else None)
    return out


def _penalised(fitness: list[float | None], g: int, candidates, rows) -> list[float]:
    finite = [f for f in fitness if f is not None]
    if not finite:
        first = next((rows[r.rel_dir]["error"] for runs in candidates for r in runs if rows[r.rel_dir]["error"]),
                     "no run could be scored")
        raise InputError(None, f"every candidate of generation {g} failed (first error: {first}); see runs.csv")
    worst = max(finite) + 1.0
    return [worst if f is None else f for f in fitness]


def _read_state(path: Path, definition: dict) -> list[Generation]:
    if not path.is_file():
        return []
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data["definition"] != definition:
            raise InputError(path, "was made by another search (other experiments, parameters, fitness, seeds or "
                                   "epochs); choose another --out or delete it")
        return [Generation(**g) for g in data["generations"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(path, f"damaged evolution state ({type(exc).__name__}: {exc})") from None


def _start_values(experiment: str, sets: Sequence[str], search: SearchConfig) -> dict[str, float]:
    """The searched parameters' values in the experiment's resolved config (unset ones: their low bound)."""
    config = load_config(experiment, sets)
    config = resolve(config, load_targets(config))  # derived values ("auto") as numbers
    out = {}
    for p in search.parameters:
        table, key = p.key.split(".")
        value = getattr(getattr(config, table), key)
        out[p.key] = p.low if value is None else value
    return out


def _write_best(out: Path, names: Sequence[str], sets: Sequence[str], epochs: int | None, best: dict) -> list[Path]:
    """best-<experiment>.toml for every experiment: its whole config with the best values."""
    files = []
    for name in names:
        config = load_config(name, (*sets, *settings_of(best["values"])), epochs=epochs)
        path = out / f"best-{SweepRun(name, '', {}, (), 0).exp_name}.toml"
        note = f"(dance evolve: {best['point']}, fitness {best['fitness']:.4g})"
        atomic_write_text(path, to_toml(replace(config, description=f"{config.description} {note}".strip())))
        files.append(path)
    return files


@dataclass
class EvolveResult:
    """A finished evolution: its folder, generations, the best candidate and where its configs went."""

    dir: Path
    generations: list[dict]
    best: dict
    best_files: list[Path]
    trained: int

    def summary_lines(self) -> list[str]:
        """What `dance evolve` prints."""
        values = ", ".join(f"{k}={v}" for k, v in self.best["values"].items())
        return [f"{len(self.generations)} generations ({self.trained} runs trained or resumed now); "
                f"best fitness {self.best['fitness']:.4g} ({self.best['point']}: {values})",
                f"wrote {self.dir / GENERATIONS}, {self.dir / 'report.md'} and "
                + ", ".join(str(p) for p in self.best_files)]


def _generation_row(g: int, fitness: list[float], gen: Generation, best_so_far: float, search: SearchConfig) -> dict:
    return {"generation": g, "best": min(fitness), "median": statistics.median(fitness), "best_so_far": best_so_far,
            "sigma": gen.sigma, **{f"mean_{k}": v for k, v in decode(search.parameters, np.array(gen.mean)).items()}}


def evolve(experiments: str, budget: int, *, population: int | None = None, seeds: int | None = None,
           epochs: int | None = None, out: str | Path | None = None, sets: Sequence[str] = (),
           address: str | None = None, workers: int | None = None, search: str | Path | None = None,
           rrd: bool = False, progress: bool = True) -> EvolveResult:
    """`dance evolve`: CMA-ES over a search definition's parameters, every candidate trained on Ray.

    Long because it is the evolution's one loop: plan a generation, run it, score it, record it.

    Parameters
    ----------
    experiments
        Comma-separated shipped names or CONFIG.toml files.
    budget
        Training runs in all (candidates × experiments × seeds over the generations).
    population
        Candidates per generation (None: the definition's).
    seeds
        Seeds per candidate and experiment (None: the definition's).
    epochs
        Epochs of every run (None: the definition's, or the experiment's when it says 0).
    out
        The evolution's folder (default ``evolve/<first experiment>``).
    sets
        ``KEY=VALUE`` overrides of every run.
    address
        A Ray cluster's address (None: a local instance).
    workers
        Runs at once (None: every CPU).
    search
        An ``evolve.toml`` (None: the shipped one).
    rrd
        Write each run's recording.rrd.
    progress
        Show a progress bar per generation.

    Returns
    -------
    EvolveResult

    Raises
    ------
    InputError
        For bad arguments, a budget below one generation, a folder of another search,
        an unreachable cluster, or a generation where every candidate failed.
    """
    names = parse_experiments(experiments)
    definition = load_search(search)
    population = population or definition.population
    seeds = seeds or definition.seeds
    epochs = epochs or definition.epochs or None
    if population < 2:
        raise InputError("--population", f"must be at least 2, got {population}")
    per_generation = population * len(names) * seeds
    generations = budget // per_generation
    if generations < 1:
        raise InputError("--budget", f"{budget} runs are less than one generation ({population} candidates × "
                                     f"{len(names)} experiments × {seeds} seeds = {per_generation} runs)")
    out = Path(out) if out is not None else Path("evolve") / SweepRun(names[0], "", {}, (), 0).exp_name
    state_id = json.loads(json.dumps({"experiments": names, "sets": list(sets), "seeds": seeds, "epochs": epochs,
                                      "population": population, "search": definition.definition()}))
    recorded = _read_state(out / STATE, state_id)
    es = make_strategy(encode(definition.parameters, _start_values(names[0], sets, definition)), definition, population)
    rows: dict[str, dict] = {}
    done_gens: list[Generation] = []
    gen_rows: list[dict] = []
    candidate_rows: list[dict] = []
    trained = 0
    best: dict | None = None
    with RaySession(address, workers) as session:
        for g in range(generations):
            x = np.asarray(es.ask())
            if g < len(recorded) and not np.allclose(x, np.array(recorded[g].points), rtol=0, atol=1e-12):
                raise InputError(out / STATE, f"generation {g} does not replay (another cma version?); choose another --out")
            candidates = _candidate_runs(g, x, definition, names, seeds, sets, epochs)
            flat = [r for runs in candidates for r in runs]
            prepare_runs(flat, out, epochs)
            extra = {r.rel_dir: {"generation": g, "candidate": c} for c, runs in enumerate(candidates) for r in runs}
            outcomes: list[RunOutcome] = run_search_batch(flat, out, out / RUNS_TABLE, session, definition, epochs=epochs,
                                                          rrd=rrd, progress=progress, rows=rows, extra=extra,
                                                          desc=f"generation {g}")
            trained += sum(o.trained for o in outcomes)
            fitness = _fitness(candidates, rows)
            told = _penalised(fitness, g, candidates, rows)
            gen = Generation(x.tolist(), told, float(es.sigma), list(map(float, es.mean)))
            es.tell(list(x), told)
            done_gens.append(gen)
            for c, (runs, f) in enumerate(zip(candidates, fitness)):
                row = {"generation": g, "candidate": c, "point": runs[0].point, **runs[0].values, "fitness": f,
                       "failed_runs": sum(rows[r.rel_dir]["status"] != "done" for r in runs)}
                candidate_rows.append(row)
                if f is not None and (best is None or f < best["fitness"]):
                    best = {"point": runs[0].point, "values": runs[0].values, "fitness": f}
            gen_rows.append(_generation_row(g, told, gen, best["fitness"] if best else min(told), definition))
            atomic_write_json(out / STATE, {"definition": state_id, "generations": [g_.__dict__ for g_ in done_gens]})
            atomic_write_text(out / GENERATIONS, table_csv(gen_rows))
            atomic_write_text(out / CANDIDATES, table_csv(candidate_rows))
    assert best is not None  # a generation without a scored candidate raised above
    best_files = _write_best(out, names, sets, epochs, best)
    keys = [p.key for p in definition.parameters]
    table_rows = list(rows.values())
    write_report(out, "evolution", table_rows, keys, definition, title=f"`dance evolve {experiments}`",
                 generations=[{k: r[k] for k in ("generation", "best", "median", "best_so_far", "sigma")}
                              for r in gen_rows])
    return EvolveResult(out, gen_rows, best, best_files, trained)
