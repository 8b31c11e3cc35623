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
    """With a fixed substep count the poses stay within a 1e-3 tolerance only where the original ran
    the same count; the first run's first step has 11 substeps in the trace (fresh process)."""
    trace = _load("botevade_21_05_prey_only_fixed_destinations.json")
    run = trace["runs"][0]
    eng = BotEvadeEngine(BotEvadeConfig(predator=False, substeps=substeps), 1)
    eng.step(eng.snap(torch.tensor([run["destination"]], dtype=torch.float64)))
    err = max(abs(a - b) for a, b in zip(_pose(eng, "prey")[:2], run["prey_xy_dir_per_step"][1][:2]))
    assert (err < 1e-9) == (substeps == 11)


def _replay_predator(visibility, episodes, steps):
    """Replay the predator recording (Python's random seeded as recorded, the drifting clock, the original's
    reset carry-over); returns the first (episode, step) whose state differs from the recording, or None. The
    prey pose must match at every step in any case (it depends only on the actions and the clock)."""
    trace = _load("botevade_21_05_random_predator.json")
    eng = BotEvadeEngine(BotEvadeConfig(substeps="drift", rng="python", carry_controls_across_reset=True,
                                        visibility=visibility), 1)
    for e, ep in enumerate(trace["episodes"][:episodes]):
        eng.python_rng.streams[0] = random.Random(ep["python_random_seed"])
        eng.reset(torch.ones(1, dtype=torch.bool))
        assert _pose(eng, "pred") == pytest.approx(ep["reset_state"]["predator"], abs=1e-12)  # the spawn draw
        for t, st in enumerate(ep["steps"][:steps]):
            eng.step(eng.snap(torch.tensor([st["action"]], dtype=torch.float64)))
            assert _pose(eng, "prey") == pytest.approx(st["state"]["prey"], abs=1e-9)
            if (_pose(eng, "pred") != pytest.approx(st["state"]["predator"], abs=1e-9)
                    or bool(eng.state["visible"][0]) != st["state"]["visible"]
                    or int(eng.state["puff_count"][0]) != st["state"]["puff_count"]):
                return e, t
    return None


def test_exact_visibility_parts_from_the_recording_at_step_40():
    """True line of sight differs from the original's visibility polygons in an edge case in step 38 (see
    docs/ENVIRONMENT.md); the predator replay is exact up to there."""
    assert _replay_predator("exact", 1, 60) == (0, 40)


def test_original_visibility_replays_both_predator_episodes_bit_for_bit():
    """With the original's visibility polygons both recorded episodes replay exactly: every predator pose,
    visibility flag and puff count of all 600 steps."""
    assert _replay_predator("original", 2, 300) is None
