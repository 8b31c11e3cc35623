"""The mouse-data loader on the shipped real episodes, the conversion rules, and malformed-file errors."""
import gzip
import json

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis import metrics as M
from cellworld.mouse import MouseDataError, fixture_paths, load_mouse, parse_name, read_json, transitions
from cellworld.world import World

WORLD = World.load("21_05")
MMM14 = "PEEK_20230126_1355_MMM14_21_05_RT2_episode_015.json.gz"
MMM11 = "PEEK_20221129_1124_MMM11_21_05_RT8_episode_8.json.gz"


@pytest.fixture(scope="module")
def mice():
    return load_mouse()


def fixture(name):
    return next(p for p in fixture_paths() if p.name == name)


def _index(tr, subject):
    return [i["subject"] for i in tr.meta["episodes"]].index(subject)


def test_fixture_mmm14(mice):
    assert {p.name for p in fixture_paths()} == {MMM14, MMM11}
    e = _index(mice, "MMM14")
    assert int(mice.length[e]) == 58  # 14.7 s of ~90 Hz tracking → 58 steps of 0.25 s (docs/PAPER.md §Offline RL)
    assert bool(M.success(mice)[e]) and int(M.goal_step(mice)[e]) == 58
    assert int(mice["puffed"][e].sum()) == 0
    assert mice.meta["episodes"][e]["captures"] == []
    xy = mice["prey_pose"][e, 0, :2]
    assert torch.allclose(xy, torch.tensor([0.0185185, 0.499306]), atol=1e-6)
    assert mice.meta["dt_s"] == 0.25 and mice.meta["source"] == "mouse"
    assert mice.units()[e] == "MMM14"


def test_fixture_mmm11(mice):
    e = _index(mice, "MMM11")
    assert int(mice.length[e]) == 53 and bool(M.success(mice)[e]) and int(mice["puffed"][e].sum()) == 0
    assert mice.meta["episodes"][e]["phase"] == "RT"


def test_observation_layouts_and_actions(mice):
    m = mice.mask
    o10, o11 = mice["observation"], mice["observation_full11"]
    assert o10.shape[-1] == 10 and o11.shape[-1] == 11
    assert torch.equal(o10[..., :7], o11[..., :7]) and torch.equal(o10[..., 7:], o11[..., 8:])
    vis = mice["predator_visible"] & m
    hidden = ~mice["predator_visible"] & m
    assert bool((o10[..., 3:6][hidden] == 0).all()) and bool((o11[..., 7][hidden] == 1).all())
    assert torch.allclose(o10[..., 3:5][vis], mice["predator_pose"][..., :2][vis])
    assert torch.allclose(o11[..., 7][vis], (mice["predator_pose"][..., :2] - mice["prey_pose"][..., :2])[vis].norm(dim=-1),
                          atol=1e-5)
    goal_d = (mice["prey_pose"][..., :2] - torch.tensor([1.0, 0.5])).norm(dim=-1)
    assert torch.allclose(o10[..., 6][m], goal_d[m], atol=1e-6)
    assert bool((o10[..., 9][m] == mice["goal_reached"][m].float()).all())
    # action at k = free cell of sample k + 1; the last sample has none
    for e in range(len(mice)):
        n = int(mice.length[e])
        assert torch.equal(mice["action"][e, :n], mice["cell"][e, 1:n + 1])
        assert int(mice["action"][e, n]) == -1
    td = transitions(mice)
    assert td.batch_size[0] == int(mice.length.sum())
    assert td["observation"].shape[-1] == 10 and td["observation_full11"].shape[-1] == 11
    assert bool(((td["action"] >= 0) & (td["action"] < 295)).all())
    assert int(td["next", "terminated"].sum()) == 2 and int(td["next", "reward"].sum()) == 2
    centre = WORLD.centres[WORLD.free_ids[td["action"]]].float()
    assert torch.allclose(td["action_centre"], centre)
    td11 = transitions(mice, layout="full11")
    assert td11["observation"].shape[-1] == 11 and torch.equal(td11["observation"], td["observation_full11"])


def test_predator_match_after_and_clean():
    alt = load_mouse([fixture(MMM14)], predator_match="after")
    assert int(alt.length[0]) == 58
    # the MMM11 file repeats the robot's frame 0 with a bogus late time stamp: clean=False exposes it
    with pytest.raises(MouseDataError, match="not monotonic"):
        load_mouse([fixture(MMM11)], clean=False)


def test_parse_name():
    d = parse_name(MMM14)
    assert d["subject"] == "MMM14" and d["world"] == "21_05" and d["phase"] == "RT" and d["iteration"] == 2
    assert d["episode"] == 15
    assert parse_name("whatever.json") is None
    assert parse_name("PEEK_20230126_1355_MMM14_21_05_RT2_experiment.json")["episode"] is None


# ---------------------------------------------------------------------------------------------- synthetic files
def sample(t, agent, x, y, rot=0.0, frame=1):
    return {"time_stamp": t, "agent_name": agent, "frame": frame, "location": {"x": x, "y": y}, "rotation": rot,
            "data": ""}


def write(tmp_path, obj, name="ep.json"):
    p = tmp_path / name
    p.write_text(json.dumps(obj))
    return p


def test_puff_rule_and_cooldown(tmp_path):
    # prey and robot side by side in the open (0.05 apart, visible) at 0.25-s ticks starting at t = 1 s
    samples = []
    for k in range(10):
        t = 1.0 + 0.25 * k
        samples += [sample(t, "prey", 0.3, 0.14), sample(t, "predator", 0.35, 0.14, frame=k + 1)]
    tr = load_mouse([write(tmp_path, {"trajectories": samples})])
    assert bool(tr["predator_visible"][0, :10].all())
    assert torch.nonzero(tr["puffed"][0]).squeeze(-1).tolist() == [0, 3, 6, 9]  # > 0.5 s since the last puff
    cd = tr["observation"][0, :, 8]
    assert cd[0].item() == pytest.approx(0.5) and cd[1].item() == pytest.approx(0.25) and cd[2].item() == 0.0
    orig = load_mouse([tmp_path / "ep.json"], cooldown="original")
    assert orig["observation"][0, 0, 8].item() == 0.0
    assert tr["reward"][0, 3].item() == -1.0 and tr["reward"][0, 0].item() == 0.0


def test_visibility_blocked_by_occluder(tmp_path):
    c = WORLD.occluder_centres[0].tolist()
    samples = [sample(0.0, "prey", c[0] - 0.05, c[1]), sample(0.0, "predator", c[0] + 0.05, c[1]),
               sample(0.3, "prey", c[0] - 0.05, c[1] + 0.001), sample(0.3, "predator", c[0] + 0.05, c[1], frame=2)]
    tr = load_mouse([write(tmp_path, {"trajectories": samples})])
    assert tr["predator_visible"][0, :2].tolist() == [False, False]
    assert bool((tr["observation"][0, :2, 3:6] == 0).all())


def test_resampling_first_frame_at_or_after_tick(tmp_path):
    ts = [0.0, 0.1, 0.2, 0.26, 0.3, 0.52, 0.74, 0.8]
    samples = [sample(t, "prey", 0.1 + 0.01 * i, 0.5) for i, t in enumerate(ts)] + [sample(0.0, "predator", 0.5, 0.14)]
    tr = load_mouse([write(tmp_path, {"trajectories": samples})])
    # ticks 0, 0.25, 0.5, 0.75 → samples 0 (0.0), 3 (0.26), 5 (0.52), 7 (0.8); tick 1.0 has none
    assert int(tr.length[0]) == 3
    assert tr["prey_pose"][0, :4, 0].tolist() == pytest.approx([0.1, 0.13, 0.15, 0.17])


def test_experiment_json(tmp_path):
    ep = read_json(fixture(MMM14))
    exp = {"name": "PEEK_20230126_1355_MMM14_21_05_RT2", "world_configuration_name": "hexagonal",
           "world_implementation_name": "canonical", "occlusions": "21_05", "subject_name": "MMM14",
           "episodes": [ep, {"trajectories": []}, ep]}
    p = tmp_path / "PEEK_20230126_1355_MMM14_21_05_RT2_experiment.json.gz"
    with gzip.open(p, "wt") as f:
        json.dump(exp, f)
    tr = load_mouse([tmp_path])
    assert len(tr) == 2 and tr.length.tolist() == [58, 58] and tr.units() == ["MMM14", "MMM14"]
    assert len(tr.meta["skipped"]) == 1
    exp["occlusions"] = "10_03"
    with gzip.open(p, "wt") as f:
        json.dump(exp, f)
    with pytest.raises(MouseDataError, match="world '10_03'"):
        load_mouse([p])


@pytest.mark.parametrize("content, match", [
    ("{not json", "not a valid JSON"),
    ('{"foo": 1}', "neither a cellworld Episode"),
    ('{"trajectories": 3}', "must be a list"),
    ('{"trajectories": [{"agent_name": "prey", "time_stamp": 0}]}', "sample 0 is malformed"),
    ('{"trajectories": [{"agent_name": "cat", "time_stamp": 0, "location": {"x": 0.1, "y": 0.5}}]}',
     "unknown agent_name 'cat'"),
    ('{"trajectories": [{"agent_name": "predator", "time_stamp": 0, "location": {"x": 0.1, "y": 0.5}}]}',
     "no 'prey' samples"),
    ('{"trajectories": [{"agent_name": "prey", "time_stamp": 0, "location": {"x": 0.1, "y": 0.5}}]}',
     "no 'predator' samples"),
    ('{"trajectories": [{"agent_name": "prey", "time_stamp": "NaN", "location": {"x": 0.1, "y": 0.5}}]}',
     "time_stamp must be a number"),
    ('{"trajectories": [{"agent_name": "prey", "time_stamp": NaN, "location": {"x": 0.1, "y": 0.5}}]}',
     "time_stamp must be finite"),
    ('{"trajectories": [{"agent_name": "prey", "time_stamp": 0, "location": {"x": true, "y": 0.5}}]}',
     "location.x must be a number"),
    ('{"trajectories": [{"agent_name": "prey", "time_stamp": 0, "location": [0.1, 0.5]}]}', "location must be"),
    ('{"trajectories": [{"agent_name": ["prey"], "time_stamp": 0, "location": {"x": 0.1, "y": 0.5}}]}',
     "unknown agent_name"),
    ('[[[[[[[[[[' * 20000, "not a valid JSON"),
])
def test_malformed_files(tmp_path, content, match):
    p = tmp_path / "bad.json"
    p.write_text(content)
    with pytest.raises(MouseDataError, match=match):
        load_mouse([p])


def test_time_going_backwards_outside_arena_and_wrong_world(tmp_path):
    back = [sample(0.0, "prey", 0.1, 0.5), sample(0.5, "prey", 0.2, 0.5), sample(0.4, "prey", 0.3, 0.5),
            sample(0.0, "predator", 0.5, 0.14)]
    with pytest.raises(MouseDataError, match="prey time stamps are not monotonic: sample 2"):
        load_mouse([write(tmp_path, {"trajectories": back})])
    rig = [sample(0.0, "prey", 120.0, 500.0), sample(0.0, "predator", 0.5, 0.14)]
    with pytest.raises(MouseDataError, match="outside the arena"):
        load_mouse([write(tmp_path, {"trajectories": rig})])
    ok = [sample(0.0, "prey", 0.1, 0.5), sample(0.0, "predator", 0.5, 0.14)]
    p = write(tmp_path, {"trajectories": ok}, "PEEK_20230126_1355_MMM14_10_03_RT2_episode_001.json")
    with pytest.raises(MouseDataError, match="file name says world '10_03'"):
        load_mouse([p])
    assert len(load_mouse([p], world="10_03")) == 1
    tr = load_mouse([write(tmp_path, {"trajectories": ok[:1]}, "solo.json")], allow_missing_predator=True)
    assert not bool(tr["predator_visible"].any())
    with pytest.raises(FileNotFoundError):
        load_mouse([tmp_path / "missing.json"])


def _two_agents(*prey_times):
    return {"trajectories": [sample(t, "prey", 0.1 + 0.01 * i, 0.5) for i, t in enumerate(prey_times)]
            + [sample(0.0, "predator", 0.5, 0.14)]}


def test_huge_time_stamps_are_refused_before_resampling(tmp_path):
    """A time stamp of 1e12 s would resample into ~4e12 ticks; the duration limit refuses it first."""
    with pytest.raises(MouseDataError, match="prey time stamps span 1e\\+12 s, more than max_duration_s"):
        load_mouse([write(tmp_path, _two_agents(0.0, 1e12))])
    assert len(load_mouse([write(tmp_path, _two_agents(0.0, 10.0))])) == 1
    with pytest.raises(MouseDataError, match="max_samples=2"):
        load_mouse([write(tmp_path, _two_agents(0.0, 0.1, 0.2))], max_samples=2)


@pytest.mark.parametrize("captures, ok", [("str", False), ({"a": 1}, False), ([1, "x"], False), ([True], False),
                                          (None, True), ([], True), ([3, 7.5], True)])
def test_captures_must_be_a_list_of_numbers(tmp_path, captures, ok):
    p = write(tmp_path, {**_two_agents(0.0, 0.3), "captures": captures})
    if ok:
        assert load_mouse([p]).meta["episodes"][0]["captures"] == (captures or [])
    else:
        with pytest.raises(MouseDataError, match="captures"):
            load_mouse([p])


def test_oversized_file_is_refused(tmp_path):
    p = write(tmp_path, _two_agents(*[0.1 * i for i in range(20)]))
    with pytest.raises(MouseDataError, match="larger than 100 bytes"):
        read_json(p, max_bytes=100)


_value = st.one_of(st.floats(0.0, 1.0), st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 10 ** 13),
                   st.booleans(), st.none(), st.text(max_size=3), st.lists(st.integers(), max_size=2))
_sample = st.fixed_dictionaries(
    {"agent_name": st.sampled_from(["prey", "prey", "predator", "cat", 3]), "time_stamp": _value,
     "location": st.one_of(st.fixed_dictionaries({"x": _value, "y": _value}), _value)},
    optional={"rotation": _value, "frame": _value})
_episode = st.fixed_dictionaries({"trajectories": st.lists(_sample, max_size=8)},
                                 optional={"captures": st.one_of(_value, st.lists(_value, max_size=3))})


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(episode=st.one_of(_episode, _value, st.fixed_dictionaries({"episodes": st.lists(_episode, max_size=2)})))
def test_fuzz_mouse_json_loads_or_fails_naming_the_file(tmp_path, episode):
    """Any JSON document: a consistent trajectory set with finite values, or MouseDataError naming the file."""
    p = write(tmp_path, episode, "fuzz.json")
    try:
        tr = load_mouse([p], allow_missing_predator=True)
    except MouseDataError as e:
        assert "fuzz.json" in str(e)
        return
    m = tr.mask
    assert bool(torch.isfinite(tr["prey_pose"][m]).all()) and bool(torch.isfinite(tr["observation"][m]).all())
    assert int(tr.length.max()) <= 3600 / 0.25 and all(isinstance(c, (int, float)) for i in tr.meta["episodes"]
                                                       for c in i["captures"])
