"""Monte-Carlo robustness: one controller, many draws of the plant's true parameters, the controller's
settings or the scenario's numbers.

``aero-twin sweep`` draws named numbers (:mod:`twin.analysis.sweep_draws`):

* ``--vary NAME=P%``: each draw takes ``NAME`` uniformly in ``[1 - P/100, 1 + P/100]`` times its
  nominal value, independently of the others: a parameter of the twin's true set (``--vary Jp=20%``),
  while the controller keeps believing its own set; a field of the swept controller's table in the
  scenario, spelled as the scenario file spells it (``--vary pid.omega[0]=20%``); a field of the
  scenario's ``reference``, ``initial_state`` or ``disturbance`` tables (``--vary reference.amplitude_deg=10%``);
* ``--from-calibration FILE``: the parameters a calibration fitted, from a multivariate Gaussian with
  the fit's covariance, clipped to physical values.

Each draw is the run ``aero-twin run`` would make with that draw's numbers: its parameter set and its
scenario, read back from the scenario's document with the drawn numbers in it. Every draw is one
rollout of the batch engine (:mod:`twin.sim.batch_loop`, ``--engine batch``) or one compiled single run
(:mod:`twin.sim.kernel`, ``--engine compiled``, the default where the compiled loop builds). A batch
runs one controller configuration and one reference for all its rollouts; so a sweep that draws
controller or scenario fields, or runs a controller that takes one rollout at a time (a learned policy),
runs single runs, one per draw (:func:`single_runs_reason`; ``--engine batch`` is then refused).

Draws are reproducible per index from ``--seed`` (:mod:`twin.analysis.sweep_draws`), so the table does
not depend on the executor, the number of workers or the chunks. The draws run in chunks
(:mod:`twin.analysis.sweep_executors`) made lazily and handed back in order, on a local process pool or
as Ray tasks; statistics are accumulated chunk by chunk in bounded memory
(:mod:`twin.analysis.sweep_stats`). A nominal rollout (no variation) runs as one more rollout of the
first chunk and is in the summary for comparison. :func:`run_sweep` keeps every draw's numbers in
memory (for a program's use of a small sweep); ``aero-twin sweep`` streams them to ``draws.csv`` chunk
by chunk (:mod:`twin.present.sweep_report` writes the files).

A draw *fails* when its commanded voltage or its state becomes non-finite (or MuJoCo resets an
unstable state): its RMS figures are NaN in the table and left out of the statistics, and the
summary counts the failures with the reason and their times. A sweep in which every draw fails has
nothing to summarize: :func:`check_some_ran` refuses it in one sentence.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from controllers.registry import entry, make_controller
from twin.analysis.sweep_draws import (  # noqa: F401
    AXES,
    SCENARIO_TABLES,
    SCENARIO_UNIT,
    CalibrationPrior,
    Normal,
    Variation,
    draw_scenarios,
    draw_sets,
    draw_values,
    expand_variations,
    is_scenario_field,
    load_calibration,
    nominal_value,
    parse_vary,
    scenario_numbers,
    unit_of,
    varied_tables,
    varies,
)
from twin.analysis.sweep_executors import Job, Layout, execute, layout, run_job, run_metrics  # noqa: F401
from twin.analysis.sweep_stats import FAILURE_REASON, SweepStats, json_float, worst_draws  # noqa: F401
from twin.core import params as paramsets
from twin.core.errors import UserError
from twin.core.params import ParamSet
from twin.plants.batch_plants import batch_refusal
from twin.sim.experiment import controller_for
from twin.sim.kernel import KernelUnavailable, load
from twin.sim.scenarios import Scenario, to_dict

EXECUTORS = ("local", "ray")
#: How each chunk of draws runs: the batch engine (:mod:`twin.sim.batch_loop`, mujoco.batch), or one compiled
#: single run per draw (:mod:`twin.sim.kernel`); ``auto`` takes the compiled loop where it builds.
ENGINES = ("auto", "batch", "compiled")
#: Figures written per draw, in column order, after the varied parameters.
FIGURES = ("rms_error_deg_total", "rms_error_deg_pitch", "rms_error_deg_yaw", "max_abs_error_deg_pitch",
           "max_abs_error_deg_yaw", "max_abs_voltage_pitch", "max_abs_voltage_yaw", "saturation_fraction",
           "failed", "fail_time_s")


#: How a refused ``--resume`` names what differs, by the key of :meth:`SweepPlan.identity`.
OPTION_OF = {"scenario": "--scenario", "scenario_digest": "--scenario (its contents)", "controller": "--controller",
             "plant": "--plant", "params": "--params", "params_digest": "--params (its numbers)",
             "controller_params": "--controller-params", "duration_s": "--duration", "n": "--n", "seed": "--seed",
             "vary": "--vary", "from_calibration": "--from-calibration", "engine": "--engine"}


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass(eq=False)
class SweepPlan:
    """Everything a sweep's chunks are made from, checked (:func:`plan_sweep`): chunk ``k`` is
    :meth:`job` ``(k)``, the same whenever it is made.

    Attributes
    ----------
    scenario : Scenario
        The nominal scenario (with the policy the sweep runs, if any).
    controller, plant : str
    nominal, belief : ParamSet
        The nominal true set the draws vary (a calibration's set with ``prior``) and the controller's belief.
    variations : list of Variation
        ``--vary``'s, expanded (:func:`expand_variations`).
    prior : CalibrationPrior or None
        ``--from-calibration``'s.
    n, seed : int
    duration : float
        s per draw.
    engine : str
        ``batch`` or ``compiled``.
    single : str or None
        Why the draws run as single runs (None: the engine's choice).
    executor : str
    workers : int
        Local processes (Ray: the chunks are sized as for this many).
    ray_address : str or None
    layout : Layout
    """

    scenario: Scenario
    controller: str
    plant: str
    nominal: ParamSet
    belief: ParamSet
    variations: list
    prior: CalibrationPrior | None
    n: int
    seed: int
    duration: float
    engine: str
    single: str | None
    executor: str
    workers: int
    ray_address: str | None
    layout: Layout

    @property
    def columns(self) -> list:
        """The drawn columns: ``variations``, then the calibration's parameters."""
        return list(self.variations) + (list(self.prior.normals) if self.prior is not None else [])

    @property
    def nominals(self) -> list[float]:
        """Each column's nominal value (a calibration's parameter: its calibrated value)."""
        return ([nominal_value(v, self.nominal, self.scenario) for v in self.variations]
                + ([v.mean for v in self.prior.normals] if self.prior is not None else []))

    def values(self, draws: range) -> np.ndarray:
        """The drawn numbers of ``draws`` (:func:`draw_values`), a column per entry of :attr:`columns`."""
        return draw_values(self.nominal, self.variations, len(draws), self.seed, scenario=self.scenario,
                           start=draws.start, prior=self.prior)

    def job(self, k: int) -> Job:
        """Chunk ``k``'s job, its draws' sets and scenarios checked (the nominal rollout rides in chunk 0, index -1).

        Raises
        ------
        UserError
            For a draw that is not a valid set or scenario, or whose controller refuses its numbers.
        """
        draws = self.layout.chunk(k)
        values = self.values(draws)
        cols = self.columns
        sets = draw_sets(self.nominal, cols, values, indices=draws)
        drawn = draw_scenarios(self.scenario, cols, values, indices=draws)
        check_controllers(self.scenario, self.controller, self.belief, drawn, cols, values, indices=draws)
        lead = k == 0
        sc = self.scenario
        return Job((-1,) * lead + tuple(draws), (self.nominal,) * lead + tuple(sets), sc, self.controller, self.plant,
                   self.belief, self.duration, self.engine, () if drawn is None else (sc,) * lead + tuple(drawn))

    def jobs(self, ks):
        """The jobs of chunks ``ks``, made one at a time as the executor asks for them."""
        for k in ks:
            yield self.job(k)

    def stats(self) -> SweepStats:
        """Empty statistics for this sweep's draws."""
        return SweepStats(self.columns, self.nominals, self.n)

    def split(self, indices, metrics: dict) -> tuple[np.ndarray, np.ndarray, dict, dict | None]:
        """A chunk's result as ``(draws, values, metrics, nominal)``: the nominal rollout's figures apart (None
        in chunks without it)."""
        idx = np.asarray(indices)
        own = idx >= 0
        nominal = {k: float(v[~own][0]) for k, v in metrics.items()} if not own.all() else None
        draws = idx[own]
        values = self.values(range(int(draws[0]), int(draws[-1]) + 1)) if draws.size else np.empty((0, 0))
        return draws, values, {k: np.asarray(v)[own] for k, v in metrics.items()}, nominal

    def identity(self) -> dict:
        """What makes this sweep's rows the rows they are (``sweep.json`` records it; ``--resume`` compares it)."""
        sc = self.scenario
        return {"scenario": sc.name, "scenario_digest": _digest(to_dict(sc)),
                "controller": controller_label(sc, self.controller), "plant": self.plant,
                "params": self.nominal.name, "params_digest": _digest(self.nominal.flat_values()),
                "controller_params": self.belief.name, "duration_s": self.duration, "n": self.n, "seed": self.seed,
                "vary": [f"{v.name}={100 * v.fraction:g}%" for v in self.variations],
                "from_calibration": None if self.prior is None else
                {"file": self.prior.path, "digest": _digest(self.prior.to_json()["parameters"])},
                "engine": self.engine}


def resume_refusal(recorded: dict, plan: SweepPlan, where: str) -> str | None:
    """The sentence refusing to continue the sweep ``recorded`` (its :meth:`SweepPlan.identity`) with
    ``plan``, or None when they agree."""
    now = plan.identity()
    for key, option in OPTION_OF.items():
        if recorded.get(key) != now.get(key):
            was, new = recorded.get(key), now.get(key)
            if key in ("scenario_digest", "params_digest") or (isinstance(was, dict) and isinstance(new, dict)
                                                              and was.get("file") == new.get("file")):
                return (f"--resume {where}: the numbers of {option.split()[0]} changed since that sweep ran; give "
                        f"the ones it ran with to continue it, or another --out for a new sweep.")
            return (f"--resume {where}: that sweep ran with {option} {_shown(recorded.get(key))}, this one with "
                    f"{_shown(now.get(key))}; give the options it ran with to continue it, or another --out for a new "
                    f"sweep.")
    return None


def _shown(x) -> str:
    """A recorded option's value as a refusal names it."""
    if x is None or x == []:
        return "none"
    if isinstance(x, list):
        return " ".join(map(str, x))
    if isinstance(x, dict):
        return str(x.get("file", json.dumps(x)))
    return str(x)


def plan_sweep(sc: Scenario, controller: str, variations: list[Variation], n: int, seed: int, *,
               plant: str = "mujoco", params: str | None = None, controller_params: str | None = None,
               duration: float | None = None, executor: str = "local", workers: int | None = None,
               ray_address: str | None = None, engine: str = "auto", policy: str | None = None,
               policy_rate_hz: float | None = None, calibration: str | None = None,
               chunks: Layout | None = None) -> SweepPlan:
    """Check a sweep's set-up and make its :class:`SweepPlan` (the arguments are :func:`run_sweep`'s).

    ``calibration``: a set ``aero-twin calibrate`` wrote (:func:`twin.analysis.sweep_draws.load_calibration`),
    whose fitted parameters the draws take from its uncertainty; it is the nominal set unless ``params``
    names it too. ``chunks``: the layout of a sweep being resumed (default: :func:`layout`'s).

    Raises
    ------
    UserError
        For a bad choice or value, named.
    """
    if sc.excitation is not None:
        raise UserError(f"scenario '{sc.name}' is an open-loop excitation; a sweep needs a closed-loop scenario.")
    if not variations and calibration is None:
        raise UserError("a sweep needs at least one --vary NAME=PERCENT% or --from-calibration FILE.")
    if n < 1:
        raise UserError(f"--n must be a positive number of draws, got {n}.")
    if executor not in EXECUTORS:
        raise UserError(f"unknown executor '{executor}' (choose from {', '.join(EXECUTORS)}).")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise UserError(f"--workers must be at least 1, got {workers}.")
    explicit = engine
    engine = resolve_engine(engine, None if controller == "policy" else controller)
    sc = with_policy(sc, policy, policy_rate_hz)
    variations = expand_variations(list(variations), sc, controller)
    prior = None
    if calibration is not None:
        calibrated, prior = load_calibration(calibration)
        if params is not None and paramsets.load(params).flat_values() != calibrated.flat_values():
            raise UserError(f"--params {params} and --from-calibration {calibration} name two different sets; the "
                            f"draws vary the calibrated set: leave --params out.")
    nominal = calibrated if prior is not None else paramsets.load(params or sc.params)
    belief = paramsets.load(controller_params or sc.controller_params)
    single = single_runs_reason(sc, controller, belief, variations, nominal, plant)
    if single is not None:
        if explicit == "batch":
            raise UserError(f"--engine batch: {single}; use --engine compiled or auto (one single run per draw).")
        engine = "compiled"   # single runs: the compiled loop where it runs the plant and controller, else Python
    plan = SweepPlan(sc, controller, plant, nominal, belief, variations, prior, int(n), int(seed),
                     float(duration or sc.duration_s), engine, single, executor, workers, ray_address,
                     chunks or layout(int(n), workers, engine))
    plan.values(range(0, 1))           # refuses repeats and zero nominal values before any work
    return plan


def resolve_engine(engine: str, controller: str | None = None) -> str:
    """``batch`` or ``compiled`` for the sweep's ``engine`` (``auto``: compiled where the kernel builds and
    has C for ``controller``; a controller without it, e.g. the thesis family, runs its draws as one batch)."""
    if engine not in ENGINES:
        raise UserError(f"unknown sweep engine '{engine}' (choose from {', '.join(ENGINES)}).")
    if engine != "auto":
        return engine
    if controller is not None:
        if entry(controller).kernel_code is None:
            return "batch"
    try:
        load()
    except KernelUnavailable:
        return "batch"
    return "compiled"


@dataclass
class SweepResult:
    """A finished sweep, every draw's numbers in memory (:func:`run_sweep`).

    Attributes
    ----------
    values : ndarray (n, k)
        The drawn numbers of each draw (SI for the parameter set's, the scenario file's units for its
        fields), a column per entry of ``variations`` then of the calibration's parameters.
    metrics : dict of ndarray (n,)
    nominal : dict of float
        The figures of the nominal rollout.
    summary : dict
        What ``summary.json`` holds.
    files : dict of Path
    variations : list of Variation
        What was varied, expanded (:func:`expand_variations`).
    scenario : Scenario or None
        The nominal scenario the draws varied (with the policy the sweep ran, if any).
    plan : SweepPlan or None
    stats : SweepStats or None
    """

    values: np.ndarray
    metrics: dict
    nominal: dict
    summary: dict
    files: dict = field(default_factory=dict)
    variations: list = field(default_factory=list)
    scenario: Scenario | None = None
    plan: SweepPlan | None = None
    stats: SweepStats | None = None

    def to_json(self) -> dict:
        """What ``summary.json`` holds (the summary; the draws' rows are ``draws.csv``'s)."""
        return self.summary


def run_sweep(sc: Scenario, controller: str, variations: list[Variation], n: int, seed: int, *,
              plant: str = "mujoco", params: str | None = None, controller_params: str | None = None,
              duration: float | None = None, executor: str = "local", workers: int | None = None,
              ray_address: str | None = None, progress: Callable[[float, str], None] | None = None,
              engine: str = "auto", policy: str | None = None, policy_rate_hz: float | None = None,
              calibration: str | None = None) -> SweepResult:
    """Run ``n`` draws of the true parameters, the controller's or the scenario's numbers through ``sc``
    with ``controller``.

    Parameters
    ----------
    sc : Scenario
    controller : str
        A registered controller (:data:`controllers.registry.NAMES`): one that runs with its defaults, or
        ``policy`` with ``policy`` named.
    variations : list of Variation
        As parsed (may be empty with ``calibration``) (:func:`parse_vary`); pairs and both-axes names are expanded here
        (:func:`expand_variations`).
    n : int
        Number of draws.
    seed : int
        Seed of the draws.
    plant : {'mujoco', 'analytic'}
    params, controller_params : str, optional
        The nominal true set and the belief (default: the scenario's).
    duration : float, optional
        Seconds per rollout (default: the scenario's).
    executor : {'local', 'ray'}
    workers : int, optional
        Processes for ``local`` (default: all cores).
    ray_address : str, optional
        Address of the Ray cluster for ``ray``.
    progress : callable, optional
        ``progress(draws_done, note)``.
    engine : {'auto', 'batch', 'compiled'}
        How each chunk runs (:func:`run_job`): ``auto`` is ``compiled`` where the compiled loop
        builds (faster on both plants, docs/performance.md §3), else ``batch``. The figures agree to
        round-off either way. A sweep that draws controller or scenario fields, or runs a controller
        that takes one rollout at a time (a learned policy), runs single runs (``compiled``, on the
        Python loop where the compiled one does not run the controller): a batch runs one controller
        configuration and one reference for all its rollouts.
    policy, policy_rate_hz : optional
        The learned policy of the ``policy`` controller (``module:function`` or ``file.py:function``, loaded
        in each worker) and its rate, as ``--policy`` and ``--policy-rate`` give them.
    calibration : str, optional
        A set ``aero-twin calibrate`` wrote: its fitted parameters are drawn from its uncertainty
        (:func:`plan_sweep`).

    Raises
    ------
    UserError
        For a bad choice or value, named.
    """
    plan = plan_sweep(sc, controller, variations, n, seed, plant=plant, params=params,
                      controller_params=controller_params, duration=duration, executor=executor, workers=workers,
                      ray_address=ray_address, engine=engine, policy=policy, policy_rate_hz=policy_rate_hz,
                      calibration=calibration)
    stats = plan.stats()
    values = np.empty((plan.n, len(plan.columns)))
    metrics: dict = {}
    nominal: dict = {}

    def done(indices, m):
        draws, vals, own, nom = plan.split(indices, m)
        if nom is not None:
            nominal.update(nom)
        values[draws] = vals
        for k, v in own.items():
            metrics.setdefault(k, np.full(plan.n, np.nan))[draws] = v
        stats.add(draws, vals, own)
        if progress is not None:
            progress(stats.count, f"{stats.count}/{plan.n} draws")

    start = time.perf_counter()
    execute(plan.jobs(range(plan.layout.count)), done, executor=plan.executor, workers=plan.workers,
            ray_address=plan.ray_address)
    summary = summarize_sweep(plan, stats, nominal, time.perf_counter() - start)
    return SweepResult(values, metrics, nominal, summary, variations=plan.variations, scenario=plan.scenario,
                       plan=plan, stats=stats)


def with_policy(sc: Scenario, policy=None, policy_rate_hz: float | None = None) -> Scenario:
    """``sc`` with its ``[policy]`` table naming ``policy`` (and its rate), as ``--policy`` overrides it."""
    if policy is None and policy_rate_hz is None:
        return sc
    config = sc.config_for("policy")
    return sc.replace(policy=dataclasses.replace(config, **({"policy": policy} if policy is not None else {}),
                                                 **({"rate_hz": policy_rate_hz} if policy_rate_hz is not None else {})))


def single_runs_reason(sc: Scenario, controller: str, belief: ParamSet, variations: list[Variation],
                       nominal: ParamSet, plant: str = "mujoco") -> str | None:
    """Why this sweep must run one single run per draw rather than batches, or None if it need not.

    A batch (:mod:`twin.sim.batch_loop`) runs one controller configuration and one reference for all its
    rollouts, with a controller made for ``n`` rollouts, on a batch plant that takes the set
    (:func:`twin.plants.batch_plants.batch_refusal`: the analytic one the paper-fidelity model only).

    Raises
    ------
    UserError
        If the controller cannot be built as the scenario configures it (e.g. no policy named).
    """
    drawn = [v.name for v in variations if is_scenario_field(v.name)]
    if (refusal := batch_refusal([nominal], plant)) is not None:
        return refusal
    if drawn:
        return (f"--vary {', '.join(drawn)} draws the controller's or the scenario's numbers per draw, and a batch "
                f"runs one controller configuration and one reference for all its rollouts")
    if sc.added_disturbances:
        return "the scenario adds disturbances (a payload, added friction), which a batch does not model"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        controller_for(sc, controller, belief, sc.control_period)      # the one sentence for a bad configuration
        try:
            make_controller(controller, belief, sc.control_period, sc.config_for(controller), n=1)
        except UserError as exc:
            return str(exc).rstrip(".")
    return None


def check_controllers(sc: Scenario, controller: str, belief: ParamSet, drawn: list[Scenario] | None,
                      variations: list, values: np.ndarray, indices=None) -> None:
    """Build the controller of every draw whose controller table is drawn, before the draws run
    (``indices``: the draws' numbers, default ``0 ... len(values) - 1``).

    Raises
    ------
    UserError
        For the first draw whose controller refuses its numbers (a PID whose poles the belief cannot
        place, a policy rate that does not divide the loop's), naming the draw and its values.
    """
    own = [j for j, v in enumerate(variations) if v.name.split(".", 1)[0] == controller]
    if drawn is None or not own:
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for r, (i, sci) in enumerate(zip(range(len(drawn)) if indices is None else indices, drawn)):
            try:
                controller_for(sci, controller, belief, sc.control_period)
            except UserError as exc:
                vals = ", ".join(f"{variations[j].name}={values[r, j]:.6g}" for j in own)
                raise UserError(f"draw {i} ({vals}): the {controller} controller refuses it: {exc}") from None


def check_some_ran(result, sc: Scenario, params: str | None = None) -> None:
    """Refuse a sweep in which every draw failed: there is nothing to summarize.

    ``result``: a :class:`SweepResult` or the :class:`twin.analysis.sweep_stats.SweepStats` of a streamed sweep.

    Raises
    ------
    UserError
        Saying how many failed, why and from when.
    """
    stats = result.stats if isinstance(result, SweepResult) else result
    if stats.failed < stats.count or not stats.count:
        return
    f = stats.failures()
    when = f", the first at t = {f['fail_time_s']['min']:.4g} s" if "fail_time_s" in f else ""
    raise UserError(f"every one of the {stats.count} draws failed ({FAILURE_REASON}{when}): a sweep with no run to "
                    f"summarize is an error; try smaller --vary ranges or check the scenario with "
                    f"'aero-twin run --scenario {sc.name} --params {params or sc.params}'.")


def summarize_sweep(plan: SweepPlan, stats: SweepStats, nominal_metrics: dict, wall: float,
                    resumed_rows: int = 0) -> dict:
    """The content of ``summary.json`` (JSON-ready; angles in degrees, voltages in volts)."""
    sc = plan.scenario
    figures = [k for k in FIGURES if k in (stats.figures or ())] + [k for k in stats.figures or () if k.startswith("final_")]
    nv = len(plan.variations)
    out = {
        "scenario": sc.name, "controller": controller_label(sc, plan.controller), "plant": plan.plant,
        "params": plan.nominal.name, "controller_params": plan.belief.name, "duration_s": plan.duration,
        "n": plan.n, "seed": plan.seed,
        "vary": {v.name: {"distribution": "uniform", "fraction": v.fraction, "varies": varies(v),
                          "nominal": nominal_value(v, plan.nominal, sc), "unit": unit_of(v),
                          "min_drawn": float(stats.drawn_min[j]), "max_drawn": float(stats.drawn_max[j])}
                 for j, v in enumerate(plan.variations)},
        "executor": plan.executor, "workers": plan.workers if plan.executor == "local" else None,
        "wall_time_s": wall,
        "failed": stats.failed, "failures": stats.failures(),
        "nominal": {k: json_float(nominal_metrics.get(k)) for k in figures},
        "statistics": stats.statistics(),
        "statistics_of": ("every draw" if stats.exact else
                          f"count, mean, std, min and max of every draw; the percentiles of every {stats.stride}th "
                          f"draw ({len(stats.kept()[0])} draws, 0, {stats.stride}, ...)"),
        "worst_draws": stats.worst(),
        "drivers": stats.drivers(),
        "engine": plan.engine,
        "chunks": plan.layout.to_json(),
    }
    if plan.prior is not None:
        cal = plan.prior.to_json()
        for j, v in enumerate(plan.prior.normals):
            cal["parameters"][v.name].update(min_drawn=float(stats.drawn_min[nv + j]),
                                             max_drawn=float(stats.drawn_max[nv + j]),
                                             clipped_draws=int(stats.clipped[nv + j]))
        out["from_calibration"] = cal
    if plan.single is not None:
        out["engine_note"] = f"single runs: {plan.single}"
    if resumed_rows:
        out["resumed"] = {"draws_before": int(resumed_rows),
                          "note": f"draws 0 ... {resumed_rows - 1} ran before, in the sweep this one resumed; "
                                  f"wall_time_s is this run's"}
    return out


def controller_label(sc: Scenario, controller: str) -> str:
    """The controller's name as a record gives it: a learned policy with the callable it runs."""
    if controller == "policy":
        policy = sc.config_for("policy").policy
        if policy is not None:
            return f"policy ({policy if isinstance(policy, str) else getattr(policy, '__qualname__', policy)})"
    return controller

