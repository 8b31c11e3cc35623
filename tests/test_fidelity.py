"""Fidelity of the arena against recorded traces of the original cellworld_gym / cellworld_game (world 21_05)."""
import json
import pathlib
import random

import pytest
import torch

from cellworld.config import BotEvadeConfig
from cellworld.engine import BotEvadeEngine

torch.set_num_threads(1)
DATA = pathlib.Path(__file__).parent / "data"


def _load(name):
    return json.loads((DATA / name).read_text())


def _pose(eng, body):
    s = eng.state
    return [s[f"{body}_xy"][0, 0].item(), s[f"{body}_xy"][0, 1].item(), s[f"{body}_heading"][0].item()]


def test_prey_only_kinematics_bit_exact_with_drifting_clock():
    """Six fixed-destination runs replayed in order on one env (the clock carries over): every pose matches."""
    trace = _load("botevade_21_05_prey_only_fixed_destinations.json")
    eng = BotEvadeEngine(BotEvadeConfig(predator=False, substeps="drift", carry_controls_across_reset=True), 1)
    for r, run in enumerate(trace["runs"]):
        if r:
            eng.reset(torch.ones(1, dtype=torch.bool))
        dest = eng.snap(torch.tensor([run["destination"]], dtype=torch.float64))
        rows = run["prey_xy_dir_per_step"]
        assert _pose(eng, "prey") == pytest.approx(rows[0], abs=1e-12)
        for row in rows[1:]:
            eng.step(dest)
            assert _pose(eng, "prey") == pytest.approx(row, abs=1e-9)
        assert bool(eng.state["finished"][0]) == run["terminated"]
        assert eng.state["clock"][0].item() == pytest.approx(run["model_time_end"], abs=1e-12)


@pytest.mark.parametrize("substeps", [10, 11])
def test_prey_only_kinematics_fixed_clock_close(substeps):
    """With a fixed substep count the poses stay within the issue's 1e-3 tolerance only where the original ran
    the same count; the first run's first step has 11 substeps in the trace (fresh process)."""
    trace = _load("botevade_21_05_prey_only_fixed_destinations.json")
    run = trace["runs"][0]
    eng = BotEvadeEngine(BotEvadeConfig(predator=False, substeps=substeps), 1)
    eng.step(eng.snap(torch.tensor([run["destination"]], dtype=torch.float64)))
    err = max(abs(a - b) for a, b in zip(_pose(eng, "prey")[:2], run["prey_xy_dir_per_step"][1][:2]))
    assert (err < 1e-9) == (substeps == 11)


def test_predator_trace_replay_with_python_rng():
    """With the original's RNG (Python's random, seeded before reset) the predator episodes replay: spawn,
    the prey pose at every step, and the predator pose, visibility and puff count for the first 40 steps of
    episode 0 are exact; the puff totals of both episodes match the recording."""
    trace = _load("botevade_21_05_random_predator.json")
    eng = BotEvadeEngine(BotEvadeConfig(substeps="drift", rng="python", carry_controls_across_reset=True), 1)
    for e, ep in enumerate(trace["episodes"]):
        eng.python_rng.streams[0] = random.Random(ep["python_random_seed"])
        eng.reset(torch.ones(1, dtype=torch.bool))
        assert _pose(eng, "pred") == pytest.approx(ep["reset_state"]["predator"], abs=1e-12)
        assert eng.state["clock"][0].item() == pytest.approx(ep["reset_state"]["model_time"], abs=1e-9)
        for t, st in enumerate(ep["steps"]):
            eng.step(eng.snap(torch.tensor([st["action"]], dtype=torch.float64)))
            assert _pose(eng, "prey") == pytest.approx(st["state"]["prey"], abs=1e-9)
            if e == 0 and t < 40:
                assert _pose(eng, "pred") == pytest.approx(st["state"]["predator"], abs=1e-9)
                assert bool(eng.state["visible"][0]) == st["state"]["visible"]
                assert int(eng.state["puff_count"][0]) == st["state"]["puff_count"]
        assert int(eng.state["puff_count"][0]) == ep["steps"][-1]["state"]["puff_count"]
