import os

import matplotlib

matplotlib.use("Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")

#: the long tests (seconds on 2 cores, measured), run first so that pytest-xdist's workers end together;
#: each is long for a reason written in its file: the README run end to end, Ray starting, a coverage study
SLOW_FIRST = ("test_readme.py::test_every_readme_command_runs_as_written",
              "test_sweep.py::test_smoke_sweep_then_a_failing_run_is_recorded_and_the_others_finish",
              "test_sweep.py::test_killing_the_driver_and_rerunning_trains_no_run_twice",
              "test_identify.py::test_intervals_cover_the_truth_under_the_paper_disturbances",
              "test_tune.py::test_a_tune_writes_its_best_trial_which_compare_reproduces_and_a_rerun_resumes",
              "test_sim_to_real.py::test_time_budget_stops_training_cleanly",
              "test_sim_to_real.py::test_randomised_training_records_the_spec_and_evaluates_perturbed_plants",
              "test_rl.py::test_ctrl_c_leaves_a_usable_checkpoint")


def pytest_collection_modifyitems(config, items):
    def rank(item):
        for k, name in enumerate(SLOW_FIRST):
            if item.nodeid.endswith(name):
                return k
        return len(SLOW_FIRST)

    items.sort(key=rank)  # stable: the rest keep their order


import pytest  # noqa: E402

#: a training config for tests whose subject is not learning (faults, budgets, records): 3 s held-out
#: evaluations instead of 30 s, gradient steps after 100 env steps instead of 1000
TINY_TRAIN = "[train]\neval_duration = 3.0\nlearning_starts = 100\n"


@pytest.fixture
def tiny_train(tmp_path) -> list[str]:
    """``["--config", FILE]`` for ``asvctl train``: the TINY_TRAIN budget."""
    path = tmp_path / "tiny-train.toml"
    path.write_text(TINY_TRAIN)
    return ["--config", str(path)]
