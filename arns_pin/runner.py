"""Run a scenario: plan the runs, check them before any work, farm them out, keep every result.

The runner only orchestrates: :mod:`arns_pin.builders` turns the scenario into objects,
:mod:`arns_pin.store` writes the folder, :mod:`arns_pin.results.metrics` scores a run. The work
is a graph of tasks built from plain data (:func:`plan_tasks`), run by
:mod:`arns_pin.schedule` on worker processes (``jobs``), longest chain first: each
identification run and each ELM training once per (scenario, plan, seed), into the cache
folder (:mod:`arns_pin.identification`), then the runs that need them; runs that are the same
simulation under two names are simulated once. A run that fails at run time (a diverged
simulation, a solver error) is recorded with its error and the others go on; a failed training
fails the runs that need it, with its error; an interrupt stops the workers and keeps every
finished run.

Python front end::

    import arns_pin as ap
    scenario = ap.Scenario.load("paper_planar").replace(**{"sim.duration": 5.0})
    results = ap.run(scenario, variants=["free", "arns_inertial"], jobs=2)
    results.metrics                  # pandas DataFrame, one row per run
    results["arns_inertial"]         # the SimResult
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import sys
import tempfile
import traceback
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import identification, registry
from .builders import build_controller, build_planner, build_run
from .exceptions import ArnsPinError, ScenarioError, UsageError
from .results.metrics import compute_metrics
from .scenario import Scenario, load_scenario
from .schedule import Done, Task, execute
from .sim import SimResult, simulate
from .store import RunFolder, training_cache_dir

__all__ = [
    "Interrupted",
    "ResultSet",
    "RunOutcome",
    "RunSpec",
    "plan_runs",
    "plan_tasks",
    "run",
    "run_scenario",
    "run_variant",
]


@dataclass(frozen=True)
class RunSpec:
    """One run of a scenario: plain data, so it can be sent to a worker process."""

    scenario: Scenario
    name: str
    variant: str
    seed: int
    duration: float | None = None
    cache_dir: str | None = None  # identification data and trained ELMs (identification.py)


@dataclass(frozen=True)
class RunOutcome:
    """What one run gave: its metrics, or the error that stopped it.

    Attributes:
        name, variant, seed: Which run.
        metrics: :func:`~arns_pin.results.metrics.compute_metrics` of the run, or ``None``.
        error: ``"ErrorType: message"`` of a failed run, else ``None``.
        detail: The failed run's traceback (printed with ``-v``).
        result: The log, when kept in memory (``out=None``).
    """

    name: str
    variant: str
    seed: int
    metrics: dict | None
    error: str | None = None
    detail: str | None = None
    result: SimResult | None = None


class Interrupted(ArnsPinError):
    """Ctrl-C or SIGTERM stopped a scenario; the finished runs are kept."""

    def __init__(self, kept: int, total: int, where: str):
        super().__init__(f"interrupted: {kept} of {total} runs kept in {where}")
        self.kept, self.total, self.where = kept, total, where


def run_variant(spec: RunSpec, *, progress: bool = False) -> SimResult:
    """Build and simulate one run; the result's ``meta`` carries the metrics' inputs."""
    from .identification import train_for_scenario
    from .plugins import plugin_reports

    scenario = spec.scenario
    if spec.duration is not None:
        scenario = scenario.replace(**{"sim.duration": spec.duration})
    planner_name, controller_name = registry.parse_variant(spec.variant,
                                                           scenario.default_controller)
    objects = build_run(scenario)
    planner = build_planner(scenario, planner_name, objects.robot, objects.captured)
    trained, optimize_s, history = None, None, None
    if registry.controller_spec(controller_name).needs_training:
        trained, optimize_s, history = train_for_scenario(
            scenario, controller_name, planner_name, spec.seed, progress=progress,
            cache_dir=spec.cache_dir)
    controller = build_controller(scenario, controller_name, objects.robot, trained)
    bar = _progress_bar(spec.name, objects.config.steps) if progress else None
    result = simulate(objects.simulated, objects.payload, planner, controller, objects.config,
                      np.random.default_rng(spec.seed), q0=objects.q0, name=spec.name,
                      progress=bar)
    if bar is not None:
        bar(objects.config.steps, objects.config.steps)
    result.meta.update(scenario=scenario.name, variant=spec.variant, seed=spec.seed,
                       planner=planner_name, controller=controller_name,
                       robot=objects.robot.source, joint_names=list(objects.robot.joint_names),
                       repairs=[r.to_dict() for r in objects.robot.repairs],
                       scenario_path=scenario.path,
                       scenario_tables=scenario.data.model_dump(exclude_none=True))
    if hasattr(planner, "payload_report"):  # the identified target, beside the truth
        report = planner.payload_report()
        result.meta["payload_estimate"] = {k: np.asarray(v).tolist()
                                           for k, v in report._asdict().items()}
        result.meta["payload_true"] = objects.payload.spatial_inertia().toDynamicParameters(
            ).tolist()
    reports = plugin_reports(planner, controller)  # a plug-in's own record of the run
    if reports:
        result.meta["plugin_report"] = reports
    if optimize_s is not None:
        result.meta["optimize_s"] = optimize_s
        result.meta["optimizer"] = history
    return result


def _progress_bar(name: str, total: int):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=name, unit="step", leave=False, file=sys.stderr,
               disable=not sys.stderr.isatty())

    def update(k: int, steps: int) -> None:
        bar.n = k
        if k % 1000 == 0:
            bar.refresh()
        if k >= steps:
            bar.close()

    return update


def _run_one(spec: RunSpec, out_dir: str | None, progress: bool,
             same: tuple[RunSpec, ...] = ()) -> list[RunOutcome]:
    """One run in a worker, and the runs ``same`` that are the same simulation under other
    names (``arns_vffrls`` and ``arns_vffrls+pd`` when PD is the default): never raises, so a
    failure cannot take the pool down."""
    try:
        result = run_variant(spec, progress=progress)
        metrics = compute_metrics(result)  # of the signals only: the same for every name
        metrics["joint_names"] = result.meta["joint_names"]
        outcomes = []
        for each in (spec, *same):
            named = dataclasses.replace(result, name=each.name,
                                        meta={**result.meta, "variant": each.variant})
            if out_dir is not None:
                RunFolder.save_run_file(Path(out_dir), each.name, named)
                named = None
            outcomes.append(RunOutcome(each.name, each.variant, each.seed, dict(metrics),
                                       result=named))
        return outcomes
    except Exception as exc:  # recorded and reported by the parent, never lost
        error = f"{type(exc).__name__}: {exc}".splitlines()[0]
        return [RunOutcome(each.name, each.variant, each.seed, None, error=error,
                           detail=traceback.format_exc()) for each in (spec, *same)]


# -- planning and checking the runs -------------------------------------------------------------

def plan_runs(scenario: Scenario, variants: Iterable[str] | None = None,
              seeds: Iterable[int] | None = None, duration: float | None = None) -> list[RunSpec]:
    """The runs of ``scenario``: its variants (or ``variants``, any registered variant or run
    name) times its seeds (or ``seeds``)."""
    if duration is not None:
        scenario = scenario.replace(**{"sim.duration": duration})
    if seeds is not None:
        scenario = scenario.replace(seeds=[int(s) for s in seeds])
    runs = scenario.run_names()
    if variants is not None:
        wanted = list(variants)
        named = {name: (name, v, s) for name, v, s in runs}
        picked = []
        for item in wanted:
            if item in named:
                picked.append(named[item])
                continue
            registry.parse_variant(item, scenario.default_controller)
            picked += [(item if len(scenario.seeds) == 1 else f"{item}@{s}", item, s)
                       for s in scenario.seeds]
        runs = list(dict.fromkeys(picked))
    if not runs:
        raise ScenarioError(f"no run of {scenario.name} matches {variants}")
    return [RunSpec(scenario, name, variant, seed) for name, variant, seed in runs]


def _log_bytes(objects, n_runs: int) -> int:
    """Memory of the logs held at once [bytes] (one per worker, float64 while running)."""
    config, robot = objects.config, objects.robot
    rows = config.steps // config.log_stride + 2  # arithmetic: a huge run must not allocate
    return n_runs * SimResult.memory_bytes(rows, robot.nq, robot.nv, robot.n_joints)


def preflight(specs: list[RunSpec], jobs: int) -> int:
    """Build every run's robot, planner and controller before any work, and check the logs fit
    in memory: bad input fails here, once, with its one-line error. Returns the arm's number of
    joints (the scheduler's training costs need it, and the robot is loaded here anyway)."""
    scenario = specs[0].scenario
    objects = build_run(scenario)
    for spec in specs:
        planner, controller = registry.parse_variant(spec.variant, scenario.default_controller)
        build_planner(scenario, planner, objects.robot, objects.captured)
        if not registry.controller_spec(controller).needs_training:
            build_controller(scenario, controller, objects.robot)
    need = _log_bytes(objects, min(jobs, len(specs)))
    free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    if need > 0.8 * free:
        raise UsageError(
            f"{scenario.path}: sim.duration = {scenario.sim.duration}: the logs of "
            f"{min(jobs, len(specs))} concurrent run(s) need {need / 2**30:.1f} GiB, more than "
            f"the {free / 2**30:.1f} GiB free: shorten the run, lower sim.log_rate or --jobs"
        )
    return objects.robot.n_joints


# -- executing ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Step:
    """The payload of one task: an identification run, an ELM training or a run.

    Attributes:
        kind: ``"identify"``, ``"train"`` or ``"run"``.
        spec: The run it serves (scenario, seed, cache folder); for ``"run"``, the run itself.
        planner, controller: The plan and the ELM law trained for (``"identify"``, ``"train"``).
        same: Other runs that are the same simulation as ``spec`` (``"run"``): the variant
            names the default controller, or a run name repeats a variant.
    """

    kind: str
    spec: RunSpec
    planner: str = ""
    controller: str = ""
    same: tuple[RunSpec, ...] = ()


#: Expected CPU time of one simulated step per planner family [s] (a rank: the scheduler only
#: compares priorities). Measured with benchmarks/paper_run.py; the controllers cost little.
_STEP_COST = {"hold": 0.1e-3, "oracle": 0.13e-3, "arns": 0.15e-3, "inertial": 0.2e-3}
#: Expected CPU time of an ELM optimizer per iteration, individual, joint, sample and hidden
#: node [s] (same use; the SSADE and PSO trainings of paper_planar: ~15 s each).
_FIT_COST = 3e-9


def _run_cost(scenario: Scenario, planner: str, duration: float) -> float:
    family = registry.planner_spec(planner).family
    return duration / scenario.sim.dt * _STEP_COST.get(family, 0.5e-3)


def _training_cost(scenario: Scenario, method: str, n_joints: int) -> float:
    t = scenario.training
    if method == "random":
        return 0.1
    samples = max(t.duration - t.skip, 0.0) / scenario.sim.dt / t.stride
    return _FIT_COST * t.max_iter * t.pop_size * n_joints * samples * t.hidden_nodes


def plan_tasks(specs: list[RunSpec], n_joints: int) -> list[Task]:
    """The tasks of ``specs``: each identification run and ELM training once (those not in the
    cache yet), then every run after the training it needs."""
    tasks: dict[str, Task] = {}
    for group in _same_simulations(specs):
        spec = group[0]
        scenario = spec.scenario
        planner, controller = registry.parse_variant(spec.variant, scenario.default_controller)
        cost = _run_cost(scenario, planner, spec.duration or scenario.sim.duration)
        needs: tuple[str, ...] = ()
        if registry.controller_spec(controller).needs_training:
            needs = _training_tasks(tasks, spec, planner, controller, n_joints)
        tasks[f"run:{spec.name}"] = Task(f"run:{spec.name}", cost, needs,
                                         Step("run", spec, same=tuple(group[1:])))
    return list(tasks.values())


def _same_simulations(specs: list[RunSpec]) -> list[list[RunSpec]]:
    """``specs`` grouped by what their simulation depends on: scenario, planner, controller,
    seed, duration (the run name and the variant's spelling do not enter it)."""
    groups: dict[tuple, list[RunSpec]] = {}
    for spec in specs:
        scenario = spec.scenario
        key = (scenario.fingerprint(), *registry.parse_variant(
            spec.variant, scenario.default_controller), spec.seed,
            spec.duration or scenario.sim.duration)
        groups.setdefault(key, []).append(spec)
    return list(groups.values())


def _training_tasks(tasks: dict[str, Task], spec: RunSpec, planner: str, controller: str,
                    n_joints: int) -> tuple[str, ...]:
    """Add the identification and training tasks of one ELM run; the keys the run needs."""
    scenario, cache = spec.scenario, spec.cache_dir
    entries = identification.training_entries(scenario, controller, planner, spec.seed)
    train_key = f"train:{entries.elm_file}"
    if identification.cached(cache, entries.elm_file):
        return ()
    if train_key not in tasks:
        ident_key = f"identify:{entries.data_file}"
        needs: tuple[str, ...] = ()
        if not identification.cached(cache, entries.data_file):
            needs = (ident_key,)
            if ident_key not in tasks:
                cost = _run_cost(scenario, planner, scenario.training.duration)
                tasks[ident_key] = Task(ident_key, cost, (),
                                        Step("identify", spec, planner, controller))
        cost = _training_cost(scenario, entries.method, n_joints)
        tasks[train_key] = Task(train_key, cost, needs, Step("train", spec, planner, controller))
    return (train_key,)


def _work(step: Step, out_dir: str | None, progress: bool) -> list[RunOutcome] | None:
    """One task, in a worker or here; only a run returns something (its outcomes)."""
    spec = step.spec
    if step.kind == "identify":
        identification.prepare_training_data(spec.scenario, step.planner, step.controller,
                                             spec.seed, spec.cache_dir)
        return None
    if step.kind == "train":
        identification.train_for_scenario(spec.scenario, step.controller, step.planner,
                                          spec.seed, progress=progress,
                                          cache_dir=spec.cache_dir)
        return None  # the ELMs are in the cache: the run reads them, nothing to send back
    return _run_one(spec, out_dir, progress, step.same)


def _execute(specs: list[RunSpec], jobs: int, n_joints: int, out_dir: str | None,
             progress: bool, on_outcome: Callable[[RunOutcome], None],
             on_task: Callable[[Done], None] | None = None) -> None:
    """Run ``specs`` serially or on ``jobs`` processes; ``on_outcome`` as each run ends,
    ``on_task`` as each task (identification, training, run) ends. ``n_joints``: the arm's
    joints (from :func:`preflight`), for the scheduler's cost of a training."""
    with contextlib.ExitStack() as stack:
        if any(s.cache_dir is None for s in specs):  # the trainings pass through a cache
            cache = stack.enter_context(tempfile.TemporaryDirectory(prefix="arns-pin-cache-"))
            specs = [s if s.cache_dir else dataclasses.replace(s, cache_dir=cache)
                     for s in specs]
        tasks = plan_tasks(specs, n_joints)

        def done(item: Done) -> None:
            if on_task is not None:
                on_task(item)
            step = item.task.payload
            if step.kind != "run":
                return
            outcomes = item.value if item.error is None else [
                RunOutcome(s.name, s.variant, s.seed, None, error=item.error, detail=item.detail)
                for s in (step.spec, *step.same)]
            for outcome in outcomes:
                on_outcome(outcome)

        serial = jobs <= 1 or len(tasks) <= 1  # progress bars only in this process
        work = functools.partial(_work, out_dir=out_dir, progress=progress and serial)
        execute(tasks, work, jobs, done)


def run_scenario(
    scenario: Scenario,
    out_dir: str | os.PathLike,
    *,
    variants: list[str] | None = None,
    seeds: list[int] | None = None,
    duration: float | None = None,
    jobs: int = 1,
    resume: bool = False,
    progress: bool = False,
    on_done: Callable[[RunOutcome, int, int], None] | None = None,
    cache: bool = True,
) -> dict:
    """Run the scenario into ``out_dir``; returns the final ``metrics.json`` content.

    ``cache``: read and write the identification data and trained ELMs in the per-user
    training cache (:func:`~arns_pin.store.training_cache_dir`); ``False`` (``--no-cache``):
    train afresh, into a temporary cache this call deletes.

    Raises:
        Interrupted: On Ctrl-C or SIGTERM, after ``metrics.json`` lists the finished runs.
        ArnsPinError: On bad input, before any run starts.
    """
    specs = plan_runs(scenario, variants, seeds, duration)
    scenario = specs[0].scenario
    n_joints = preflight(specs, jobs)
    header = {"scenario": scenario.name, "source": scenario.path,
              "fingerprint": scenario.fingerprint()}
    folder = RunFolder(out_dir, header)
    with folder.locked():
        todo = _resume_or_clear(folder, specs, header["fingerprint"], resume)
        # The per-user training cache, shared by every folder; without it, a temporary one
        # (_execute): each training still runs once per command, not once per run.
        cache_dir = str(training_cache_dir()) if cache else None
        todo = [dataclasses.replace(s, cache_dir=cache_dir) for s in todo]
        total = len(specs)

        def finished(outcome: RunOutcome) -> None:
            failure = None if outcome.error is None else {
                "variant": outcome.variant, "seed": outcome.seed, "error": outcome.error}
            folder.record(outcome.name, outcome.metrics, failure)
            if on_done is not None:
                on_done(outcome, len(folder.runs) + len(folder.failed), total)

        records: list[dict] = []
        try:
            _execute(todo, jobs, n_joints, str(folder.path), progress, finished,
                     lambda done: records.append(task_record(done)))
        except KeyboardInterrupt:
            folder.write_metrics(complete=False, order=[s.name for s in specs])
            raise Interrupted(len(folder.runs), total, str(folder.path)) from None
        finally:
            folder.write_tasks(records)
        return folder.write_metrics(complete=not folder.failed, order=[s.name for s in specs])


def task_record(done: Done) -> dict:
    """The ``tasks.json`` record of one finished task."""
    step = done.task.payload
    return {"key": done.task.key, "kind": step.kind, "run": step.spec.name,
            "expected_s": done.task.cost, "error": done.error, "skipped": done.skipped,
            "pid": done.pid, "start": done.start, "end": done.end, "cpu_s": done.cpu_s,
            "peak_rss_mb": done.peak_rss_mb}


def _resume_or_clear(folder: RunFolder, specs: list[RunSpec], fingerprint: str,
                     resume: bool) -> list[RunSpec]:
    if not resume:
        folder.clear_foreign()
        return specs
    done = folder.finished_runs(fingerprint)
    folder.runs.update({s.name: done[s.name] for s in specs if s.name in done})
    return [s for s in specs if s.name not in done]


# -- the Python front end -----------------------------------------------------------------------

class ResultSet(Mapping):
    """The runs of one :func:`run`, a read-only mapping run name -> log (:class:`SimResult`),
    and ``.metrics`` (one row per run).

    Its keys are the runs that finished, in the scenario's order (``list(results)``,
    ``"free" in results``, ``results.items()``); a failed run is not a key, it is in
    :attr:`failed` and ``results[name]`` says why. A log written to a folder is read from
    it at each access.

    Attributes:
        scenario: The scenario that was run.
        outcomes: Every run's :class:`RunOutcome`, in the scenario's order.
        folder: The run folder, if the results were written to disk.
    """

    def __init__(self, scenario: Scenario, outcomes: list[RunOutcome], folder: Path | None):
        self.scenario, self.outcomes, self.folder = scenario, outcomes, folder
        self._by_name = {o.name: o for o in outcomes}

    @property
    def names(self) -> list[str]:
        """Every run's name, failed or not."""
        return [o.name for o in self.outcomes]

    @property
    def failed(self) -> dict[str, str]:
        """The failed runs: name -> error."""
        return {o.name: o.error for o in self.outcomes if o.error is not None}

    def __iter__(self):
        return (o.name for o in self.outcomes if o.error is None)

    def __len__(self) -> int:
        return sum(1 for o in self.outcomes if o.error is None)

    def __contains__(self, name) -> bool:
        outcome = self._by_name.get(name) if isinstance(name, str) else None
        return outcome is not None and outcome.error is None

    def __getitem__(self, name: str) -> SimResult:
        outcome = self._by_name.get(name) if isinstance(name, str) else None
        if outcome is None:
            raise KeyError(f"no run {name!r}; runs: {', '.join(self.names)}")
        if outcome.error is not None:
            raise KeyError(f"run {name!r} failed: {outcome.error}")
        if outcome.result is not None:
            return outcome.result
        return SimResult.load(self.folder / f"{name}.npz")

    @property
    def metrics(self):
        """A pandas DataFrame, one row per run; per-joint metrics as ``metric[joint]`` columns."""
        import pandas as pd

        rows = []
        for o in self.outcomes:
            planner, controller = registry.parse_variant(o.variant,
                                                         self.scenario.default_controller)
            row = {"run": o.name, "variant": o.variant, "planner": planner,
                   "controller": controller, "seed": o.seed, "error": o.error}
            row.update(_flatten(o.metrics or {}, (o.metrics or {}).get("joint_names")))
            rows.append(row)
        return pd.DataFrame(rows).set_index("run")

    def show(self, name: str | None = None, estimate: bool = True):
        """The meshcat replay of run ``name`` (default: the first finished), inline in
        Jupyter, with the planner's belief beside the truth (``estimate=False``: without)."""
        from .results.viewer import show

        return show(self[name or next(iter(self))], estimate=estimate)


def _flatten(metrics: dict, joint_names: list[str] | None) -> dict:
    out = {}
    for key, value in metrics.items():
        if key == "joint_names":
            continue
        if isinstance(value, list) and value and not isinstance(value[0], (list, dict)):
            names = joint_names if joint_names and len(joint_names) == len(value) else range(
                len(value))
            out.update({f"{key}[{j}]": v for j, v in zip(names, value)})
        elif not isinstance(value, (list, dict)):
            out[key] = value
    return out


def run(
    scenario: Scenario | str | os.PathLike,
    variants: Iterable[str] | None = None,
    seeds: Iterable[int] | None = None,
    *,
    jobs: int = 1,
    duration: float | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
) -> ResultSet:
    """Run a scenario (a :class:`Scenario`, a file or a registered name).

    Args:
        variants: Variants or run names (default: the scenario's).
        seeds: Seeds (default: the scenario's ``seeds``).
        jobs: Worker processes (1: in this process).
        duration: Override ``sim.duration`` [s].
        out: Write the run folder there (as ``arns-pin run``); default: keep results in memory.
        resume: With ``out``, run only what the folder is missing.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    specs = plan_runs(scenario, variants, seeds, duration)
    if out is not None:
        run_scenario(specs[0].scenario, out, variants=[s.name for s in specs],
                     jobs=jobs, resume=resume)
        data = RunFolder(out, {}).previous() or {}
        outcomes = [_outcome_from_folder(s, data) for s in specs]
        return ResultSet(specs[0].scenario, outcomes, Path(out))
    n_joints = preflight(specs, jobs)
    collected: dict[str, RunOutcome] = {}
    _execute(specs, jobs, n_joints, None, False, lambda o: collected.__setitem__(o.name, o))
    return ResultSet(specs[0].scenario, [collected[s.name] for s in specs], None)


def _outcome_from_folder(spec: RunSpec, data: dict) -> RunOutcome:
    failed = data.get("failed", {}).get(spec.name)
    metrics = data.get("runs", {}).get(spec.name)
    return RunOutcome(spec.name, spec.variant, spec.seed, metrics,
                      error=failed["error"] if failed else None)


TABLE_COLUMNS = (
    ("base_attitude_peak_rad", "peak att [rad]", "{:.4g}"),
    ("base_attitude_final_rad", "final att [rad]", "{:.4g}"),
    ("base_rate_rms", "rate rms [rad/s]", "{:.3g}"),
    ("momentum_drift_rel", "mom. drift", "{:.1e}"),
    ("coupling_error_rel_final", "map err", "{:.3g}"),
    ("H_error_rel_final", "H err", "{:.3g}"),
    ("wall_s", "wall [s]", "{:.1f}"),
)


def format_table(metrics: dict, joint_names: list[str] | None = None) -> str:
    """The comparison table printed by ``arns-pin run``, per-joint columns by joint name."""
    header = f"{'run':<24}" + "".join(f"{title:>17}" for _, title, _ in TABLE_COLUMNS)
    lines = [header, "-" * len(header)]
    for name, m in metrics["runs"].items():
        cells = [f"{'-' if m.get(k) is None else fmt.format(m[k]):>17}"
                 for k, _, fmt in TABLE_COLUMNS]
        lines.append(f"{name:<24}" + "".join(cells))
    for name, failure in metrics.get("failed", {}).items():
        lines.append(f"{name:<24} FAILED: {failure['error']}")
    first = next(iter(metrics["runs"].values()), {})
    names = joint_names or first.get("joint_names") or [
        f"j{i}" for i in range(len(first.get("tracking_rms_rad", [])))]
    lines += ["", f"tracking RMS [rad] and signed mean [rad] per joint: {', '.join(names)}"]
    for name, m in metrics["runs"].items():
        rms = " ".join(f"{x:.2e}" for x in m.get("tracking_rms_rad", []))
        mean = " ".join(f"{x:+.2e}" for x in m.get("tracking_mean_rad", []))
        lines.append(f"{name:<24} rms {rms}   mean {mean}")
    return "\n".join(lines)
