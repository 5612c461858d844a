"""An evaluation in memory: controllers x cases (trajectory, plant, repeat seed) -> runs and metrics.

An :class:`Experiment` is data: its *arms* (each controller with its label, the group whose
training seeds it pools with, and the model it is given) and its *cases* (each a trajectory, a
plant and a disturbance seed). :meth:`Experiment.run` puts every arm in the closed loop
(:func:`asvctl.loop.run_tracking`) on every case under common random numbers: every arm of a case
faces the same disturbance and noise draws. The result holds one row of metrics per run and the
logs. ``asvctl compare``, training's held-out evaluation and selection, the sweep's evaluation and
the benchmarks all evaluate through it; writing a compare folder is
:func:`asvctl.folders.write_compare`, a separate step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import pandas as pd

from . import interrupts
from .controllers import Controller
from .disturbances import Scenario, load_scenario
from .model import VesselParams
from .sim import DT
from .trajectories import Trajectory


#: base seeds from here on are *selection* seeds (the sweep's evaluation, tune): below it, *reporting* seeds
#: (compare's --seed, the docs' tables). Disjoint ranges by construction, recorded in every compare folder,
#: so a number chosen on one set is never reported on it (docs/statistics.md)
SELECTION_SEED_BASE = 1_000_000


def seed_purpose(seed: int) -> str:
    """``"selection"`` or ``"reporting"``: what a base seed's repeats are for."""
    return "selection" if seed >= SELECTION_SEED_BASE else "reporting"


def repeat_seed(seed: int, repeat: int) -> int:
    """The disturbance/noise seed of one repeat; every controller of the repeat gets the same one."""
    return int(np.random.SeedSequence([seed, repeat]).generate_state(1)[0])


@dataclass
class Arm:
    """One controller of an experiment.

    controller : a :class:`Controller` (reset before every run) or a function giving a fresh one per run
    label : what tables and folders call it
    group : the group whose members (training seeds of one policy) are pooled; the label when None
    model : the model it is given; the experiment's model when None
    """

    controller: Controller | Callable[[], Controller]
    label: str
    group: str | None = None
    model: VesselParams | None = None

    def make(self) -> Controller:
        return self.controller if isinstance(self.controller, Controller) else self.controller()


@dataclass(frozen=True)
class Case:
    """One situation every arm faces: a trajectory, a plant and the seed of its disturbances and noise."""

    trajectory: Trajectory
    trajectory_name: str
    plant: VesselParams
    seed: int
    repeat: int = 0
    plant_name: str = "plant"


@dataclass
class ExperimentResult:
    """One row per run (``runs``: trajectory, plant, controller, group, repeat, seed, then the metrics),
    the logs by ``(label, trajectory_name, plant_name, repeat)``, and whether Ctrl-C stopped it; ``failed``:
    the run that raised and what it raised, when ``run(keep_on_error=True)`` stopped there."""

    runs: pd.DataFrame
    logs: dict = field(default_factory=dict)
    interrupted: bool = False
    failed: tuple | None = None  # (key, exception)


@dataclass
class Experiment:
    """Controllers x cases under common random numbers (see the module).

    arms, cases : what runs on what (each arm on each case)
    model : the model every arm is given unless it has its own
    scenario : disturbances and measurement noise
    duration : seconds per run (each trajectory's default when None)
    estimator : name, spec or :class:`asvctl.estimators.Estimator` between measurement and controller
    dt : control period [s]
    """

    arms: list[Arm]
    cases: list[Case]
    model: VesselParams | None = None
    scenario: Scenario | str = "paper"
    duration: float | None = None
    estimator: Any = "none"
    dt: float = DT

    @classmethod
    def grid(cls, arms: list[Arm], trajectories: dict[str, Trajectory], *, plants: dict[str, VesselParams],
             repeats: int, seed: int, **kwargs) -> "Experiment":
        """Every trajectory x plant x repeat (repeat ``r`` seeded by :func:`repeat_seed`), repeat-major within each."""
        cases = [Case(traj, tname, plant, repeat_seed(seed, r), r, pname)
                 for tname, traj in trajectories.items() for pname, plant in plants.items() for r in range(repeats)]
        return cls(arms, cases, **kwargs)

    def run(self, progress: Callable[[dict], None] | None = None, keep_logs: bool = True,
            on_log: Callable[[tuple, Any], None] | None = None, keep_on_error: bool = False) -> ExperimentResult:
        """Every arm on every case; Ctrl-C ends it early with the runs that finished (``interrupted``).
        ``keep_on_error``: so does a run that raises (``failed`` says which and what; else it propagates).

        ``on_log(key, log)`` gets each run's log as it finishes (a folder writer streams it to disk;
        ``key`` is ``(label, trajectory_name, plant_name, repeat)``); ``keep_logs`` keeps them in the
        result too. ``progress(row)`` is called after each run with its row and ``done`` / ``total`` counts.
        """
        from .loop import run_tracking
        from .metrics import log_metrics

        sc = load_scenario(self.scenario)
        rows: list[dict] = []
        logs: dict = {}
        total = len(self.cases) * len(self.arms)
        interrupted = False
        signals = interrupts.received()
        try:
            for case in self.cases:
                for arm in self.arms:
                    interrupts.check_since(signals)  # a Ctrl-C some library swallowed still stops here
                    model = arm.model or self.model or case.plant
                    try:
                        log = run_tracking(arm.make(), case.trajectory, plant=case.plant, model=model, scenario=sc,
                                           seed=case.seed, duration=self.duration, dt=self.dt,
                                           estimator=self.estimator)
                    except Exception as exc:
                        if not keep_on_error:
                            raise
                        key = (arm.label, case.trajectory_name, case.plant_name, case.repeat)
                        return ExperimentResult(pd.DataFrame(rows), logs, True, (key, exc))
                    row = {"trajectory": case.trajectory_name, "plant": case.plant_name, "controller": arm.label,
                           "group": arm.group or arm.label, "repeat": case.repeat, "seed": case.seed,
                           **log_metrics(log).as_dict()}
                    key = (arm.label, case.trajectory_name, case.plant_name, case.repeat)
                    if on_log is not None:
                        on_log(key, log)
                    rows.append(row)
                    if keep_logs:
                        logs[key] = log
                    if progress:
                        progress({**row, "done": len(rows), "total": total})
        except KeyboardInterrupt:
            interrupted = True
        return ExperimentResult(pd.DataFrame(rows), logs, interrupted)


def mean_figures(runs: pd.DataFrame) -> dict[str, float]:
    """The held-out figures of training's evaluation: mean error and mean E_ave over the runs, in run order."""
    return {"eval_mean_error": float(np.mean(runs["mean_error"].to_list())),
            "eval_e_ave": float(np.mean(runs["e_ave"].to_list()))}
