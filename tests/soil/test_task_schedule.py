"""soil_mpm.step.TaskSchedule: the host's choice of k_step's task count by measured cost (pure Python; the bits
not depending on the count is tests/soil/test_threads.py's)."""
import pytest

from soil_mpm.step import TaskSchedule


def _drive(sched, cost_of, steps):
    """Run `steps` steps whose cost per unit of work is cost_of[T]; returns the task count of each step."""
    seen = []
    for _ in range(steps):
        seen.append(sched.tasks)
        sched.record(cost_of[sched.tasks] * 1000.0, 1000.0)
    return seen


def test_a_cheaper_single_task_is_found_and_kept():
    s = TaskSchedule(2, every=8, trial=3)
    seen = _drive(s, {1: 1.0, 2: 2.0}, 40)  # two tasks cost twice as much (a busy machine)
    assert seen[:8] == [2] * 8           # it starts with all the tasks
    assert seen[8:11] == [1, 1, 1]       # then tries one for `trial` steps
    assert s.current == 1 and seen[11] == 1
    assert 2 in seen[12:]                # and tries two again later, but keeps one
    assert seen[8:].count(1) > 2 * seen[8:].count(2)


def test_two_tasks_stay_when_they_are_cheaper_or_within_the_margin():
    s = TaskSchedule(2, every=8, trial=3, margin=0.05)
    seen = _drive(s, {1: 1.5, 2: 1.0}, 40)
    assert s.current == 2 and 0 < seen.count(1) <= 12  # tried (in trials of 3 steps), never kept
    s2 = TaskSchedule(2, every=8, trial=3, margin=0.05)
    _drive(s2, {1: 0.97, 2: 1.0}, 40)  # 3 % cheaper: inside the margin, no switch
    assert s2.current == 2


def test_one_task_only_never_probes_and_empty_steps_are_ignored():
    s = TaskSchedule(1)
    assert set(_drive(s, {1: 1.0}, 100)) == {1}
    s2 = TaskSchedule(2, every=4, trial=2)
    for _ in range(50):
        s2.record(1e-3, 0.0)  # no active particles: nothing measured, nothing changes
    assert s2.tasks == 2 and s2.current == 2


@pytest.mark.parametrize("kw", [{"t_max": 0}, {"t_max": 2, "every": 0}, {"t_max": 2, "trial": 0},
                                {"t_max": 2, "margin": 1.0}])
def test_bad_schedule_settings_are_named(kw):
    with pytest.raises(ValueError, match="TaskSchedule"):
        TaskSchedule(**kw)
