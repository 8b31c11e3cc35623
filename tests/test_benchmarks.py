"""Benchmark scripts run end to end (smoke only: no timing assertions)."""
import importlib.util
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_tdmpc2_speed_smoke(tmp_path):
    bench = _load("tdmpc2_speed")
    out = tmp_path / "speed.json"
    result = bench.main(["--presets", "tiny", "--batch", "4", "--repeats", "1", "--warmup", "1", "--min-time", "0",
                         "--samples", "16", "--iterations", "1", "--elites", "2", "--pi-trajs", "2", "--envs", "1", "2",
                         "--vp-presets", "tiny", "--json", str(out)])
    rows = result["rows"]
    for section in ("updates/s", "plans/s"):
        impls = {r["impl"] for r in rows if r["section"] == section}
        assert {"ours", "torchrl"} <= impls, (section, impls)
    assert all(r["rate"] is not None and r["rate"] > 0 for r in rows), [r for r in rows if not r["rate"]]
    assert {r["setting"].split()[0] for r in rows if r["section"] == "plans/s"} == {"N=1", "N=2"}
    assert len([r for r in rows if r["section"] == "VP cost"]) == len(bench.VP_VARIANTS)
    table = result["table"]
    assert "| updates/s | tiny |" in table and "| torchrl |" in table and "threads=1" in table
    assert out.exists() and "rows" in out.read_text()
