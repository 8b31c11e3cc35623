"""The compact trajectory form (cellworld.trajectory_codec): bit-for-bit round trips, approximations only where a
writer asks for them (on a fixed grid, or float16), every metric unchanged, older versions still read, malformed
files rejected, and the committed runs converted without changing what any metric reads."""
import json
import lzma
import math
import pathlib

import pytest
import torch

from analysis.metrics import population_metrics, reference
from analysis.spawn import spawn_cells
from cellworld import BotEvadeEnv
from cellworld.trajectory import Trajectories, from_episodes, record_episodes
from cellworld.trajectory_codec import (APPROXIMATE_ROLLOUT, GRID_ACTION, GRID_HEADING, GRID_XY, VERSION,
                                        tensor_digest)
from cellworld.world import World

ROOT = pathlib.Path(__file__).resolve().parents[1]
FINGERPRINTS = ROOT / "tests" / "data" / "stored_trajectories.json"
#: a version-2 file (written by the codec before version 3) and its tensors' digests
V2_FILE = ROOT / "tests" / "data" / "trajectories_v2.traj.pt"
V2_DIGESTS = ROOT / "tests" / "data" / "trajectories_v2.json"
WORLD = World.load("21_05")
#: what the metrics read: kept bit for bit whatever a writer approximates (``prey_xy``: the prey pose's x, y)
METRIC_INPUTS = ("prey_xy", "predator_visible", "puffed", "goal_reached", "mask", "done", "reward", "length",
                 "episode_id", "seed", "env_index", "meta")
#: the most a stored run's committed files may take (bytes): 50 runs add at most 15 MB to a clone
RUN_BYTES = 300_000


def _get(tr, k):
    return tr["prey_pose"][..., :2].contiguous() if k == "prey_xy" else tr[k]


def _random_policy(n, seed):
    g = torch.Generator().manual_seed(seed)

    def policy(td):
        td.set("action", torch.rand(n, 3, generator=g))
        return td
    return policy


@pytest.fixture(scope="module")
def rollouts():
    """A random walker in both episode modes: fixed-length episodes (a frozen tail after the goal) and
    terminating ones, with the predator seen and puffing."""
    out = []
    for mode, seed in (("fixed_length", 0), ("terminate", 1)):
        env = BotEvadeEnv(num_envs=4, max_steps=60, episode_mode=mode)
        out.append(record_episodes(env, _random_policy(4, seed), 6, seed=seed, condition=mode))
    return out


def _same_bits(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and tensor_digest(a) == tensor_digest(b)


def _metrics_equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in
                                        ((a[k], b[k]) for k in a))


def test_exact_round_trip_and_size(rollouts, tmp_path):
    for tr in rollouts:
        p = tr.save(tmp_path / "x.traj.pt")
        back = Trajectories.load(p)
        assert list(back.steps.keys()) == list(tr.steps.keys())
        for k in list(tr.steps.keys()) + list(tr.episodes.keys()):
            assert _same_bits(tr[k], back[k]), k
        assert back.meta == json.loads(json.dumps(tr.meta))
        torch.save(tr.blob(), tmp_path / "v1.traj.pt")      # the version-1 form: every tensor whole
        assert p.stat().st_size < (tmp_path / "v1.traj.pt").stat().st_size / 2


def _within(got, want, step, mask):
    """``got`` is ``want`` on a grid of ``step``: at most half a step away (and a float32 rounding) on the valid
    rows, zero on the padding."""
    err = (got.double() - want.double()).abs()
    return bool((err[mask] <= step / 2 * (1 + 1e-6) + 1e-6).all()) and not bool(got[~mask].any())


def test_approximate_columns_are_on_their_grid_and_every_metric_is_unchanged(rollouts, tmp_path):
    mice = reference(rollouts[0], WORLD)
    for tr in rollouts:
        back = Trajectories.load(tr.save(tmp_path / "a.traj.pt", approximate=APPROXIMATE_ROLLOUT))
        for k in METRIC_INPUTS[:-1]:
            assert _same_bits(_get(tr, k), _get(back, k)), k
        m = tr.mask
        pred, back_pred = tr["predator_pose"], back["predator_pose"]
        assert _within(back_pred[..., :2], pred[..., :2], GRID_XY, m.unsqueeze(-1).expand(-1, -1, 2))
        assert _within(back_pred[..., 2], pred[..., 2], GRID_HEADING, m)
        assert _within(back["prey_pose"][..., 2], tr["prey_pose"][..., 2], GRID_HEADING, m)
        assert not torch.equal(back_pred, pred)                     # approximated, not merely copied
        # the action: its wait flag as 1 / 0; x, y on their grid where the prey does not wait, else 0
        act, back_act = tr["action"], back["action"]
        wait = (act[..., 2] > 0.5) & m
        assert bool(wait.any()) and bool((~wait & m).any())
        assert torch.equal(back_act[..., 2], wait.float())
        assert _within(back_act[..., :2], torch.where(wait.unsqueeze(-1), torch.zeros(()), act[..., :2]), GRID_ACTION,
                       m.unsqueeze(-1).expand(-1, -1, 2))
        # the observation: the shown predator pose (fields 3-5) and the prey heading (field 2) follow their
        # approximations; every other field is exact
        obs, vis = tr["observation"], tr["predator_visible"]
        assert bool(vis.any()) and bool((~vis & tr.mask).any())
        assert torch.equal(obs[..., 3:6], torch.where(vis.unsqueeze(-1), pred, torch.zeros(())))
        want = obs.clone()
        want[..., 3:6] = torch.where(vis.unsqueeze(-1), back_pred, torch.zeros(()))
        want[..., 2] = torch.where(obs[..., 2] != 0, back["prey_pose"][..., 2], torch.zeros(()))
        assert _same_bits(back["observation"], want)
        assert _same_bits(back["observation"][..., [0, 1, 6, 7, 8, 9]], obs[..., [0, 1, 6, 7, 8, 9]])
        assert _metrics_equal(population_metrics(tr, mice, WORLD, 4), population_metrics(back, mice, WORLD, 4))
        assert torch.equal(spawn_cells(tr, WORLD), spawn_cells(back, WORLD))


def test_keys_named_approximate_are_float16(rollouts, tmp_path):
    """``approximate=`` naming keys (the version-2 writers' form) rounds their every column to float16."""
    tr = rollouts[1]
    back = Trajectories.load(tr.save(tmp_path / "h.traj.pt", approximate=("predator_pose", "action")))
    for k in ("predator_pose", "action"):
        assert _same_bits(back[k], tr[k].half().float()), k
    assert _same_bits(back["prey_pose"], tr["prey_pose"])


def test_a_version_2_file_still_loads():
    """A file of the version-2 codec (float16 approximations, the layout as plain lists) decodes to what it held."""
    assert torch.load(V2_FILE, weights_only=True)["version"] == 2 < VERSION
    tr = Trajectories.load(V2_FILE)
    got = {k: tensor_digest(v) for k, v in tr.steps.items()} | {k: tensor_digest(v) for k, v in tr.episodes.items()}
    assert got == json.loads(V2_DIGESTS.read_text())


def test_odd_contents_round_trip(tmp_path):
    """Discrete actions, float64 and extra keys, NaN / -0.0 values, padding that is not zero, a mask that is not
    the lengths' and columns that copy nothing: all stored whole where needed, bit for bit."""
    g = torch.Generator().manual_seed(3)
    eps = []
    for n in (4, 9, 0):
        pose = torch.rand(n + 1, 3, generator=g)
        eps.append({"prey_pose": pose, "predator_pose": torch.rand(n + 1, 3, generator=g),
                    "predator_visible": torch.rand(n + 1, generator=g) < 0.5,
                    "puffed": torch.rand(n + 1, generator=g) < 0.2,
                    "goal_reached": torch.zeros(n + 1, dtype=torch.bool),
                    "observation": torch.cat([pose, torch.randn(n + 1, 8, generator=g)], -1),
                    "action": torch.randint(0, 295, (n + 1,), generator=g), "reward": -torch.zeros(n + 1),
                    "extra": torch.randn(n + 1, 2, generator=g, dtype=torch.float64)})
    tr = from_episodes(eps, {"source": "test", "not_a_number": float("nan")})
    tr.steps.get("extra")[1, 3, 1] = float("nan")
    tr.steps.get("observation")[0, 1, 5] = -0.0
    tr.steps.get("extra")[0, 7, 1] = 2.0                    # non-zero padding: "extra" is stored whole
    back = Trajectories.load(tr.save(tmp_path / "o.traj.pt", approximate=("action",)))
    for k in list(tr.steps.keys()) + list(tr.episodes.keys()):
        assert _same_bits(tr[k], back[k]), k      # an integer action is exact even when named approximate


def _column(fields, which):
    return next(c for f in fields for c in f.get("columns", []) if which in c)


@pytest.mark.parametrize("edit, match", [
    (lambda b, f: b.update(payload=b["payload"][:-9]), "corrupted"),
    (lambda b, f: f[0].update(at=[0, 10 ** 9]), "do not fit"),
    (lambda b, f: f[0].update(dtype="Tensor"), "corrupted"),
    (lambda b, f: _column(f, "at").update(store="object"), "storage type"),
    (lambda b, f: _column(f, "grid").update(store="float32"), "storage type"),
    (lambda b, f: _column(f, "grid").update(order=3), "grid order"),
    (lambda b, f: _column(f, "grid").update(grid=-1.0), "grid step"),
    (lambda b, f: _column(f, "changed").update(n=_column(f, "changed")["n"] - 1), "do not fit|bitmap"),
    (lambda b, f: b.update(batch_size=[2, -1]), "batch_size"),
    (lambda b, f: b.update(meta_json=torch.zeros(5, dtype=torch.uint8)), "corrupted"),
    (lambda b, f: b.update(layout_json=torch.zeros(5, dtype=torch.uint8)), "corrupted"),
])
def test_malformed_compact_files_raise(rollouts, tmp_path, edit, match):
    p = rollouts[0].save(tmp_path / "m.traj.pt", approximate=APPROXIMATE_ROLLOUT)
    blob = torch.load(p, weights_only=True)
    layout = json.loads(lzma.decompress(blob["layout_json"].numpy().tobytes()))
    edit(blob, layout["fields"])
    if blob["layout_json"].numel() > 5:
        raw = lzma.compress(json.dumps(layout).encode())
        blob["layout_json"] = torch.frombuffer(bytearray(raw), dtype=torch.uint8)
    torch.save(blob, p)
    with pytest.raises(ValueError, match=match) as err:
        Trajectories.load(p)
    assert str(p) in str(err.value)


def _records() -> dict:
    return json.loads(FINGERPRINTS.read_text())


def test_committed_trajectories_are_compact_and_keep_every_metric_input():
    """Every committed ``*.traj.pt`` is in the current compact form; the converted ones decode to the recorded tensors,
    and what the metrics read is bit for bit what the original files held, the predator's spawn cells included."""
    records = _records()
    files = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "results").rglob("*.traj.pt"))
    assert files, "no committed trajectories found"
    for name in files:
        blob = torch.load(ROOT / name, weights_only=True)
        assert blob.get("version") == VERSION, (f"{name} is not in the current compact form: run "
                                                f"scripts/compact_trajectories.py on it")
    assert set(files) <= set(records), f"files without a record: {sorted(set(files) - set(records))}"
    assert set(records) <= set(files), f"recorded files missing: {sorted(set(records) - set(files))}"
    for name, rec in records.items():
        tr = Trajectories.load(ROOT / name)
        got = {k: tensor_digest(v) for k, v in tr.steps.items()} | {k: tensor_digest(v) for k, v in tr.episodes.items()}
        got["prey_xy"] = tensor_digest(_get(tr, "prey_xy"))
        for k, h in got.items():
            assert h == rec["stored"][k], f"{name}: {k!r} no longer decodes to what was stored"
        for k in METRIC_INPUTS:
            assert rec["stored"][k] == rec["original"][k], f"{name}: {k!r} changed in the conversion"
        assert spawn_cells(tr, WORLD).tolist() == rec["spawn_cells"], name
        assert set(rec["max_abs_change"]) <= {"predator_pose", "action", "observation", "prey_pose"}


def _run_dirs() -> list[pathlib.Path]:
    """Every stored run directory: ``results/**/runs/<run id>/`` (a study's store and its pilots')."""
    return sorted(r for r in (ROOT / "results").glob("**/runs/*") if r.is_dir())


def test_committed_runs_fit_the_bound():
    """Every stored run (``results/**/runs/<run id>/``) commits at most 300 KB."""
    runs = _run_dirs()
    assert any("pilot" in str(r) for r in runs) and len(runs) >= 20
    sizes = {str(r.relative_to(ROOT)): sum(p.stat().st_size for p in r.rglob("*") if p.is_file()) for r in runs}
    big = {r: s for r, s in sizes.items() if s > RUN_BYTES}
    assert not big, f"stored runs over {RUN_BYTES} bytes: {big}"


def _check_metrics(name: str) -> None:
    rec = _records()[name]
    tr = Trajectories.load(ROOT / name)
    got = population_metrics(tr, None, World.load(tr.meta.get("world", "21_05")), matched_n=len(tr))
    recorded = rec["metrics"]      # metrics added since the recording are new, not changed
    assert recorded.keys() <= got.keys(), name
    assert _metrics_equal({k: got[k] for k in recorded}, recorded), name


def _by_size() -> list[str]:
    records = {k: v for k, v in _records().items() if "metrics" in v}
    return sorted(records, key=lambda k: records[k]["bytes_after"])


def test_committed_metrics_unchanged():
    """population_metrics of a converted committed file (the smallest: a short test) equal those of its original,
    recorded before any conversion."""
    _check_metrics(_by_size()[0])


@pytest.mark.slow
def test_committed_metrics_unchanged_on_the_largest_file():
    """The same on the largest committed file (≈ 25,000 states of long failed episodes: about a minute)."""
    _check_metrics(_by_size()[-1])


def test_the_store_keeps_a_version_1_file_compact(rollouts, tmp_path):
    """A run trained by an older version wrote the version-1 form: its copy into the store is compact, with every
    metric input bit for bit and the file times kept."""
    import os

    from study.run_store import compact_copy

    tr = rollouts[0]
    src = tmp_path / "old.traj.pt"
    torch.save(tr.blob(), src)
    os.utime(src, (1_000_000_000, 1_000_000_000))
    compact_copy(src, tmp_path / "new.traj.pt")
    new = tmp_path / "new.traj.pt"
    assert torch.load(new, weights_only=True)["version"] == VERSION and new.stat().st_mtime == 1_000_000_000
    back = Trajectories.load(new)
    for k in METRIC_INPUTS[:-1]:
        assert _same_bits(_get(tr, k), _get(back, k)), k
    assert _within(back["predator_pose"][..., :2], tr["predator_pose"][..., :2], GRID_XY,
                   tr.mask.unsqueeze(-1).expand(-1, -1, 2))
