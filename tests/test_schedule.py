"""The loops' calendar: logging, validation and checkpoints fall on their periods and at the last step, a resumed
run picks the next due step up from its checkpoint's step, and the time limit stops training."""
from training.schedule import Schedule

CFG = {"total_steps": 100, "log_every": 10, "eval": {"every": 25}, "checkpoint": {"every": 40}}


def calendar(cfg, start, stride):
    """The steps at which each period fires, stepping ``stride`` env steps per loop pass from ``start``."""
    sched, step, fired = Schedule(cfg, start), start, {"log": [], "eval": [], "checkpoint": []}
    while sched.running(step, 0.0):
        step += stride
        for what in fired:
            if sched.due(what, step):
                fired[what].append(step)
    return fired


def test_periods_and_last_step():
    fired = calendar(CFG, 0, 5)
    assert fired["log"] == list(range(10, 101, 10))
    assert fired["eval"] == [25, 50, 75, 100]
    assert fired["checkpoint"] == [40, 80, 100]           # the last step too, off the period


def test_resume_continues_the_calendar():
    whole, resumed = calendar(CFG, 0, 5), calendar(CFG, 40, 5)
    for what in whole:
        assert resumed[what] == [s for s in whole[what] if s > 40]


def test_time_limit_stops_training():
    sched = Schedule({**CFG, "time_limit_s": 60}, 0)
    assert sched.running(10, 59.9) and not sched.running(10, 60.0)
    assert not Schedule(CFG, 0).running(100, 0.0)
