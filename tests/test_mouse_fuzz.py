"""Mouse loaders always end: every Episode JSON loads within a fixed time and memory or raises the loader's own
:class:`MouseDataError` naming the file (a Hypothesis fuzz over generated files; part of the default suite)."""
from __future__ import annotations

import json
import pathlib
import resource
import tempfile
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cellworld.mouse import MouseDataError, load_mouse

SECONDS = 2.0        # per file (a real episode loads in ~0.05 s)
MEGABYTES = 200      # growth of the peak resident size over the whole fuzz run
BIG = "__BIG_INT_{}__"


def _load(obj, name="ep.json", big=()):
    """Write ``obj`` as JSON (``BIG`` placeholders become integer literals of the given digit counts) and load it."""
    text = json.dumps(obj)
    for i, digits in enumerate(big):
        text = text.replace(json.dumps(BIG.format(i)), "9" * digits)
    d = pathlib.Path(tempfile.mkdtemp())
    (d / name).write_text(text)
    return load_mouse([d / name]), d / name


def _episode(t0, steps, dt_each=0.1, xy=(0.3, 0.5)):
    out, t = [], t0
    for k in range(steps):
        for agent in ("prey", "predator"):
            out.append({"agent_name": agent, "time_stamp": t, "frame": k, "rotation": 0.0,
                        "location": {"x": xy[0] + 0.01 * k, "y": xy[1]}})
        t += dt_each
    return {"trajectories": out}


@pytest.mark.parametrize("t0", [1e16, 1e300, -1e16, 2.0 ** 52 * 0.25])
def test_time_stamps_beyond_the_tick_resolution_are_refused(t0):
    t = time.perf_counter()
    with pytest.raises(MouseDataError, match="cannot resolve at the 0.25 s tick"):
        _load(_episode(t0, 40))
    assert time.perf_counter() - t < SECONDS


def test_the_offline_dataset_path_refuses_them_too(tmp_path):
    """``agent=iql data.paths=[...]`` reads mouse files through the same loader."""
    from replay.offline import build_offline_dataset

    _, path = _load(_episode(1e9, 40))
    bad = path.with_name("bad.json")
    bad.write_text(json.dumps(_episode(1e16, 40)))
    t = time.perf_counter()
    with pytest.raises(MouseDataError, match="bad.json: prey time stamps reach 1e\\+16 s"):
        build_offline_dataset([path, bad])
    assert time.perf_counter() - t < SECONDS


def test_large_stamps_within_resolution_still_load():
    tr, _ = _load(_episode(1e9, 40))
    assert len(tr) == 1 and int(tr.length[0]) >= 10


@pytest.mark.parametrize("digits", [400, 5000])
@pytest.mark.parametrize("field", ["time_stamp", "frame", "x"])
def test_huge_json_integers_are_the_loaders_error(digits, field):
    ep = _episode(0.0, 5)
    sample = ep["trajectories"][3]
    if field == "x":
        sample["location"]["x"] = BIG.format(0)
    else:
        sample[field] = BIG.format(0)
    name = field.split("_")[0]
    with pytest.raises(MouseDataError, match=rf"ep\.json: sample 3 is malformed .*{name}.* must be finite"):
        _load(ep, big=[digits])


_number = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 20, 10 ** 20),
                    st.sampled_from([0.0, 0.5, 1e16, -1e16, 1e300, 2.0 ** 52 * 0.25, 1e-300]),
                    st.integers(0, 2).map(lambda i: BIG.format(i)))
_junk = st.recursive(st.one_of(st.none(), st.booleans(), st.text(max_size=5), _number),
                     lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=3), c, max_size=3),
                     max_leaves=8)


@st.composite
def episodes(draw):
    """Mostly well-formed episodes (so that the resampler is reached) with fuzzed stamps, steps and fields."""
    t0 = draw(st.one_of(_number, st.floats(-1e20, 1e20)))
    n = draw(st.integers(1, 60))
    steps = draw(st.lists(st.one_of(st.floats(0, 5), st.sampled_from([0.0, 1e-12, 0.25, 1e6])), min_size=n,
                          max_size=n))
    samples, t = [], t0
    for k in range(n):
        for agent in draw(st.sampled_from([("prey", "predator"), ("prey",), ("predator", "prey")])):
            s = {"agent_name": agent, "time_stamp": t, "frame": k,
                 "location": {"x": draw(st.floats(0.0, 1.0)), "y": draw(st.floats(0.2, 0.8))},
                 "rotation": draw(st.floats(-360, 360))}
            if draw(st.integers(0, 20)) == 0:                        # a fuzzed field
                key = draw(st.sampled_from(["time_stamp", "frame", "rotation", "agent_name", "location"]))
                s[key] = draw(_junk)
            samples.append(s)
        if isinstance(t, (int, float)) and not isinstance(t, bool):
            t = t + steps[k]
    ep = {"trajectories": samples}
    if draw(st.booleans()):
        ep["captures"] = draw(st.lists(_number, max_size=3))
    return ep, draw(st.lists(st.sampled_from([19, 400, 5000]), min_size=3, max_size=3))


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(episodes())
def test_every_episode_loads_in_bounded_time_and_memory_or_is_refused(case):
    ep, big = case
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    try:
        tr, _ = _load(ep, big=big)
        assert len(tr) == 1
    except MouseDataError as e:
        assert "ep.json" in str(e)
    assert time.perf_counter() - t < SECONDS
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss < MEGABYTES * 1024
