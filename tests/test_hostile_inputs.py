"""The probe list of hostile and careless inputs (issue 36): each bad input is fed in-process and its outcome
asserted: a refusal naming the key, the value and the allowed range (or the file), nothing run, nothing leaked,
nothing left behind. See docs/SECURITY.md."""
from __future__ import annotations

import pathlib
import sys

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

import training  # noqa: F401  (registers the schemas)
from training.checkpoint import CheckpointError
from cellworld.mouse import MouseDataError, load_mouse, read_json
from training.run_dir import RunDirError, check_overrides

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = ["debug=tiny", "agent=dqn"]


def _compose(*overrides):
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


@pytest.fixture(scope="module")
def tiny_cfg() -> dict:
    return OmegaConf.to_container(_compose(*TINY), resolve=True, enum_to_str=True)


@pytest.fixture
def marker_module(tmp_path, monkeypatch):
    """(module name, marker file): importing the module creates the marker."""
    marker = tmp_path / "imported"
    pkg = tmp_path / "site"
    pkg.mkdir()
    (pkg / "evil_probe_mod.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    monkeypatch.syspath_prepend(str(pkg))
    sys.modules.pop("evil_probe_mod", None)
    return "evil_probe_mod", marker


def _strip_targets(node):
    if isinstance(node, dict):
        return {k: _strip_targets(v) for k, v in node.items() if k not in ("_target_", "_partial_")}
    return node


def _run_dir(tmp_path, cfg, overrides, name="run") -> pathlib.Path:
    run = tmp_path / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(list(overrides)))
    return run


# ------------------------------------------------------------------------------------------ stored overrides
@pytest.mark.parametrize("override, why", [
    ("hydra.searchpath=[pkg://evil_probe_mod]", "'hydra' is not a key of the training config"),
    ("+hydra.job.env_set.X=1", "'hydra' is not a key"),
    ("seed=${oc.env:PROBE_SECRET}", "an interpolation"),
    ("seed='${oc.env:PROBE_SECRET}'", "an interpolation"),
    ("seed=0,1", "a sweep"),
    ("seed=range(3)", "a sweep"),
    ("~seed", "not a plain key=value"),
    ("hydra/launcher=local", "not a plain key=value"),
    ("nonsense.key=1", "'nonsense' is not a key"),
    pytest.param("seed=" + "[" * 5000 + "]" * 5000, "nested 5000 brackets deep", id="5000-deep"),
    ("seed=[[a]", "not a valid override"),
])
def test_stored_overrides_are_plain_key_values_of_training_keys(override, why, monkeypatch):
    monkeypatch.setenv("PROBE_SECRET", "s3cr3t-value")
    with pytest.raises(RunDirError, match="refusing the stored override") as e:
        check_overrides([override], "run/.hydra/overrides.yaml")
    assert why in str(e.value) and "run/.hydra/overrides.yaml" in str(e.value)
    assert "s3cr3t-value" not in str(e.value)
    check_overrides(["seed=0", "experiment=tisb", "data.paths=[a,b]", "+value.a=1"], "ok")   # plain ones pass


def test_resume_with_a_crafted_searchpath_imports_nothing(tmp_path, tiny_cfg, marker_module):
    from training.train import run

    name, marker = marker_module
    run_dir = _run_dir(tmp_path, tiny_cfg, [*TINY, f"hydra.searchpath=[pkg://{name}]"])
    for extra in ([], ["seed=1"]):          # a plain resume, and one whose extra override makes it recompose
        with pytest.raises(RunDirError, match=r"overrides.yaml: refusing the stored override 'hydra.searchpath"):
            run(OmegaConf.create(tiny_cfg), str(run_dir), extra)
    assert not marker.exists()


# ------------------------------------------------------------------------------------ old runs (no _target_)
@pytest.fixture(scope="module")
def old_run(tmp_path_factory, tiny_cfg) -> pathlib.Path:
    """A tiny run whose checkpoint config has no ``_target_`` keys (stored before the configs named classes)."""
    from training.trainer import Trainer

    run = tmp_path_factory.mktemp("old") / "run"
    Trainer({**tiny_cfg, "progress": False}, run).save()
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    state["config"] = _strip_targets(state["config"])
    torch.save(state, run / "checkpoint.pt")
    (run / ".hydra").mkdir()
    (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(TINY))
    return run


def test_old_runs_evaluate_inside_an_app(old_run):
    """training.evaluate and training.policy_kl load agents inside their own Hydra app: an old run's overrides
    are recomposed with that Hydra (before: "GlobalHydra is already initialized")."""
    from training.evaluate import load_agent
    from training.policy_kl import kl_table

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):   # as inside the apps
        cfg, agent = load_agent(old_run)
        assert cfg["agent"]["_target_"].endswith("DQNAgent")
        with pytest.raises(ValueError, match="is not an offline run"):              # loaded; then the KL's own check
            kl_table(str(old_run), [])
    cfg, _ = load_agent(old_run)                                                     # and outside one
    assert cfg["agent"]["_target_"].endswith("DQNAgent")


def test_old_runs_that_cannot_be_completed_are_refused_naming_the_run(tmp_path, old_run, marker_module):
    from training.evaluate import load_agent

    name, marker = marker_module
    state = torch.load(old_run / "checkpoint.pt", weights_only=True)
    crafted = _run_dir(tmp_path, {}, [*TINY, f"hydra.searchpath=[pkg://{name}]"], "crafted")
    torch.save(state, crafted / "checkpoint.pt")
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        with pytest.raises(CheckpointError, match=r"crafted/checkpoint.pt: .*older micebench.*refusing the stored "
                                                  r"override 'hydra.searchpath"):
            load_agent(crafted)
    assert not marker.exists()
    gone = _run_dir(tmp_path, {}, [*TINY, "agent=no_such_agent"], "gone")
    torch.save(state, gone / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"gone/checkpoint.pt: .*older micebench.*retrain it; its stored "
                                              r"overrides no longer compose"):
        load_agent(gone)
    layout = _run_dir(tmp_path, {}, TINY, "layout")
    torch.save({**state, "config": {**state["config"], "buffer": {"kind": "uniform"}}}, layout / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"layout/checkpoint.pt: .*earlier layout \(buffer.kind\)"):
        load_agent(layout)


# ----------------------------------------------------------------------------- values checked before writing
@pytest.mark.parametrize("override, message", [
    ("eval.every=0", r"eval.every=0 is outside its allowed range: an integer in \[1, "),
    ("checkpoint.every=0", r"checkpoint.every=0 is outside its allowed range: an integer in \[1, "),
    ("log_every=0", r"log_every=0 is outside its allowed range: an integer in \[1, "),
    ("discount=nan", r"discount=nan is outside its allowed range: a finite number in \(0, 1\] or null"),
    ("discount=2", r"discount=2.0 is outside its allowed range: a finite number in \(0, 1\]"),
    ("seed_steps=-1", r"seed_steps=-1 is outside its allowed range: an integer in \[0, "),
    ("pretrain_updates=-5", r"pretrain_updates=-5 is outside its allowed range: an integer in \[0, "),
    ("time_limit_s=-1", r"time_limit_s=-1.0 is outside its allowed range: a finite number in \(0, inf\) or null"),
    ("num_envs=1000000000000", r"num_envs=1000000000000 is outside its allowed range: an integer in \[1, 4,096\]"),
    ("buffer_capacity=1000000000000", r"buffer_capacity=1000000000000 is outside its allowed range"),
    ("model.mlp_dim=1000000000000", r"model.mlp_dim=1000000000000 is outside its allowed range: an integer in \[1, "
                                    r"65536\]"),
])
def test_cli_values_are_refused_with_key_value_and_range_before_anything_is_written(tmp_path, override, message):
    from training.train import LaunchError, run

    extra = ["agent=tdmpc2_lite"] if override.startswith("model") else []
    given = ["debug=tiny", *extra, override]
    with pytest.raises(LaunchError, match=message):
        run(_compose(*given), str(tmp_path / "run"), given)
    assert not (tmp_path / "run").exists()


def test_a_cli_value_out_of_range_is_one_error_line_and_no_run_directory(tmp_path):
    import subprocess

    res = subprocess.run([sys.executable, "-m", "training.train", "debug=tiny", "eval.every=0",
                          f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback" not in res.stdout + res.stderr
    assert (res.stdout + res.stderr).strip().splitlines() == [
        "error: bad config: eval.every=0 is outside its allowed range: an integer in [1, 10,000,000,000]"]
    assert not (tmp_path / "run").exists()


def test_huge_sizes_in_a_stored_config_are_refused_on_resume_and_evaluate(tmp_path, tiny_cfg, old_run):
    from training.evaluate import load_agent
    from training.train import run

    for key, value in (("num_envs", 10 ** 12), ("batch_size", 10 ** 15)):
        run_dir = _run_dir(tmp_path, {**tiny_cfg, key: value}, TINY, f"resume-{key}")
        with pytest.raises(ValueError, match=rf"{key}={value} is outside its allowed range"):
            run(OmegaConf.create(tiny_cfg), str(run_dir), [])
    state = torch.load(old_run / "checkpoint.pt", weights_only=True)
    ckpt = tmp_path / "eval"
    ckpt.mkdir()
    torch.save({**state, "config": {**tiny_cfg, "eval": {**tiny_cfg["eval"], "num_envs": 10 ** 12}}},
               ckpt / "checkpoint.pt")
    with pytest.raises(CheckpointError, match=r"eval/checkpoint.pt \(its stored config\): .*eval.num_envs="
                                              r"1000000000000 is outside its allowed range"):
        load_agent(ckpt)


def test_deep_configs_are_refused_without_a_recursion_error(tmp_path):
    from analysis.stored import check_arguments
    from training.run_dir import stored_config

    deep = "[" * 5000 + "]" * 5000
    with pytest.raises(SystemExit, match=r"error: \+env.x: a value nested 5000 brackets deep; at most 64"):
        check_arguments(["debug=tiny", f"+env.x={deep}"])
    check_arguments(["data.paths=[a,[b,c]]"])
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("a: " + deep + "\n")
    with pytest.raises(RunDirError, match=r"config.yaml: nested too deeply"):
        stored_config(run)


# ---------------------------------------------------------------------------------------------- run store
def test_run_store_copies_only_regular_files_inside_the_run(tmp_path, capsys):
    import json

    from study.run_store import export

    secret = tmp_path / "home" / "secret.txt"
    secret.parent.mkdir()
    secret.write_text("private")
    (tmp_path / "home" / "config.yaml").write_text("private")
    run = tmp_path / "sweep" / "experiment=tdmpc2,seed=0"
    run.mkdir(parents=True)
    (run / "eval.csv").write_text("step\n1\n")
    (run / "train.csv").symlink_to(secret)                    # a linked file
    (run / "extra.traj.pt").symlink_to(tmp_path / "nowhere")  # a dangling link
    (run / ".hydra").symlink_to(secret.parent)                # a linked folder
    (run / "summary.json").write_text(json.dumps({"finished": True}))
    dest = export(run, tmp_path / "store")
    assert sorted(str(p.relative_to(dest)) for p in dest.rglob("*")) == ["eval.csv", "summary.json"]
    err = capsys.readouterr().err
    for name in ("train.csv", "extra.traj.pt", ".hydra/config.yaml"):
        assert f"store: skipped {run / name}: a link" in err


# ----------------------------------------------------------------------------------------------- the API key
MARKER = "sk-marker-PROBE-7f3a9c2e"


@pytest.mark.parametrize("arg", [
    f"backend.api_key={MARKER}",                              # the documented refusal
    f"+backend.api_key={MARKER}",
    f"++backend.api_key={MARKER}",
    f"+backend.apikey={MARKER}",                              # other spellings
    f"+backend.API_KEY={MARKER}",
    f"+backend.Api-Key={MARKER}",
    f"+backend.openai_api_key={MARKER}",
    f"backend={{kind:openai,api_key:{MARKER}}}",             # inside a value
    f"backend={{kind:openai,opts:{{apiKey:'{MARKER}'}}}}",
    f"backend.api_key_env={MARKER}",                          # the key pasted in place of the variable's name
    "backend.api_key_env=sk_live_abc123",
    f"+hydra.job.env_set.OPENAI_API_KEY={MARKER}",            # Hydra would write it into .hydra/hydra.yaml
    f"hydra.job.env_set.OPENAI_API_KEY={MARKER}",
    f"+hydra.job.env_set={{OPENAI_API_KEY:{MARKER}}}",
    f"+hydra.job.env_set.MY_TOKEN={MARKER}",
    f"backend.model={MARKER}",                                # the key's value under any other option
    f"backend.base_url=http://127.0.0.1:9/?key={MARKER}",
    "backend.model=${oc.env:OPENAI_API_KEY}",                 # an interpolation that would read it
    "+backend.x=${oc.env:MY_LLM_KEY}",
])
def test_every_way_of_giving_the_key_on_the_command_line_is_refused(arg, monkeypatch, capsys):
    from llm_agent.scrub import refuse_key_on_command_line

    monkeypatch.setenv("OPENAI_API_KEY", MARKER)
    monkeypatch.setenv("MY_LLM_KEY", MARKER)
    with pytest.raises(SystemExit) as stop:
        refuse_key_on_command_line(["backend=openai", arg])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert "export OPENAI_API_KEY=<key>" in err and "backend.api_key_env=MY_VAR" in err   # how to pass it
    assert MARKER not in err and "7f3a9c2e" not in err


def test_naming_the_keys_variable_and_setting_other_variables_pass(monkeypatch):
    from llm_agent.scrub import refuse_key_on_command_line

    monkeypatch.setenv("OPENAI_API_KEY", MARKER)
    refuse_key_on_command_line(["backend=openai", "backend.api_key_env=MY_LLM_KEY", "backend={api_key_env:MY_KEY}",
                                "+hydra.job.env_set.OMP_NUM_THREADS=1", "backend.model=gpt-4o", "seed=3"])


def test_the_app_refuses_the_key_before_hydra_writes_anything(tmp_path):
    import os
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("OPENAI_API_KEY", None)
    res = subprocess.run([sys.executable, "-m", "llm_agent", "backend=fake", f"+hydra.job.env_set.OPENAI_API_KEY="
                          f"{MARKER}", f"hydra.run.dir={tmp_path / 'run'}"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env=env)
    assert res.returncode == 2 and "export OPENAI_API_KEY=<key>" in res.stderr, res.stderr[-2000:]
    assert MARKER not in res.stdout + res.stderr and not (tmp_path / "run").exists()


def test_a_composed_config_holding_a_key_is_refused_before_any_file(tmp_path):
    from llm_agent.run import run

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        base = compose(config_name="llm_agent", overrides=["backend=fake", "episodes=1", "env.max_steps=2",
                                                          "gif=false", "progress=false"])
    for key, value in (("api_key", MARKER), ("API_KEY", MARKER), ("api_key_env", MARKER)):
        cfg = OmegaConf.create(OmegaConf.to_container(base))     # untyped: a caller's own config
        cfg.backend[key] = value
        with pytest.raises(ValueError, match=rf"the llm_agent config: backend\.{key} .*export OPENAI_API_KEY") as e:
            run(cfg, tmp_path / key)
        assert MARKER not in str(e.value) and not (tmp_path / key).exists()


def test_scrub_files_masks_text_removes_binaries_and_follows_no_link(tmp_path):
    from llm_agent.scrub import Scrubber, scrub_files

    outside = tmp_path / "elsewhere.yaml"
    outside.write_text(f"key: {MARKER}\n")
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "hydra.yaml").write_text(f"env_set:\n  OPENAI_API_KEY: {MARKER}\n")
    (run / "steps.csv").write_text("reply\nclean\n")
    (run / "rollouts.traj.pt").write_bytes(b"PK\x03\x04" + MARKER.encode() + b"\x00")
    (run / "linked.yaml").symlink_to(outside)
    changed = scrub_files([run, tmp_path / "absent.yaml"], Scrubber([MARKER]))
    assert changed == [f"{run / '.hydra' / 'hydra.yaml'}: held the API key; masked",
                       f"{run / 'rollouts.traj.pt'}: held the API key; removed"]
    assert (run / ".hydra" / "hydra.yaml").read_text() == "env_set:\n  OPENAI_API_KEY: ***\n"
    assert not (run / "rollouts.traj.pt").exists() and (run / "steps.csv").read_text() == "reply\nclean\n"
    assert MARKER in outside.read_text()                      # not the run's file: untouched
    assert scrub_files([run], Scrubber([])) == []


def test_a_key_that_slips_past_the_checks_is_masked_before_the_run_ends(tmp_path):
    """The last word: even a launch that skips the command-line check (so Hydra writes the key into
    ``.hydra/hydra.yaml``) ends with no file holding it, and says so (exit 1)."""
    import os
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("OPENAI_API_KEY", None)
    argv = ["llm_agent", "backend=fake", f"+hydra.job.env_set.OPENAI_API_KEY={MARKER}", "episodes=1",
            "env.max_steps=2", "gif=false", "progress=false", "num_threads=1", f"hydra.run.dir={tmp_path / 'run'}"]
    code = (f"import runpy, sys; sys.argv = {argv!r}; import llm_agent.scrub as s; "
            "s.refuse_key_on_command_line = lambda argv=None: None; "   # the check skipped: Hydra gets the key
            "runpy.run_module('llm_agent.run', run_name='__main__', alter_sys=True)")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    files = [p for p in (tmp_path / "run").rglob("*") if p.is_file()]
    assert {"steps.csv", "summary.json", "hydra.yaml", "overrides.yaml"} <= {p.name for p in files}
    assert [str(p) for p in files if MARKER.encode() in p.read_bytes()] == []
    assert res.returncode == 1 and MARKER not in res.stdout + res.stderr
    hydra_yaml = tmp_path / "run" / ".hydra" / "hydra.yaml"         # its env_set and its list of overrides
    assert f"error: {hydra_yaml}: held the API key; masked" in res.stderr, res.stderr[-2000:]
    assert "OPENAI_API_KEY: ***" in hydra_yaml.read_text() and "OPENAI_API_KEY=***" in hydra_yaml.read_text()


# ----------------------------------------------------------------------------------------- a huge LLM reply
def test_an_8_mb_reply_is_captioned_in_three_lines(tmp_path):
    """The captioned GIF reads a bounded prefix of the thoughts: an 8 MB reply (one 8 MB "word", or 1.6 M short
    ones) is drawn as three lines ending in "..." (before: Pillow's "too many characters in string" after the
    results were saved)."""
    import json

    from PIL import Image, ImageDraw

    from llm_agent.run import CAPTION_CHARS, caption_lines, run
    from llm_agent.scene import _font

    font, d = _font(12), ImageDraw.Draw(Image.new("RGB", (512, 80)))
    for text in ("x" * 8_000_000, "word " * 1_600_000):
        lines = caption_lines(d, text, font, 496)
        assert len(lines) == 3 and lines[-1].endswith("...") and all(d.textlength(ln, font=font) <= 496
                                                                      for ln in lines)
    assert caption_lines(d, "short thoughts", font, 496) == ["short thoughts"]
    assert sum(map(len, caption_lines(d, "y" * (CAPTION_CHARS + 1), font, 10_000))) == CAPTION_CHARS
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="llm_agent", overrides=["backend=fake", "episodes=1", "env.max_steps=2",
                                                         "progress=false"])
    cfg.backend.replies = [json.dumps({"move": [{"x": 0.1, "y": 0.5}], "thoughts": "x" * 8_000_000})]
    run(cfg, tmp_path)
    assert Image.open(tmp_path / "llm_view.gif").n_frames == 3


# ------------------------------------------------------------------------------------- mouse file memory
def _episode_file(path, n: int) -> pathlib.Path:
    """An Episode JSON of ``n`` prey and ``n`` robot samples shaped as the lab's (the ``data`` string included)."""
    import json

    samples = [{"time_stamp": 0.011 * i, "agent_name": a, "frame": i, "location": {"x": 0.5 + 1e-6 * i, "y": 0.5},
                "rotation": 149.938, "data": '{"capture":false,"human_intervention":false,"best_camera":3}'}
               for i in range(n) for a in ("prey", "predator")]
    path.write_text(json.dumps({"trajectories": samples, "captures": []}))
    return path


def _peak_bytes(fn) -> int:
    import gc
    import tracemalloc

    gc.collect()
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_mouse_file_memory_stays_within_the_estimate_checked_before_parsing(tmp_path):
    """Loading takes at most :func:`parse_cost` of the file (measured: the shipped episodes' shape, and the worst
    shape, ``[{},{},...]``, ~26x its size), and a file whose estimate exceeds the limit is refused before it is
    parsed, naming the file (before: a 494 MiB file under the 512 MiB limit needed 3.9 GB; a bare MemoryError)."""
    from cellworld.mouse import MAX_FILE_BYTES, MAX_PARSE_BYTES, parse_cost

    real = _episode_file(tmp_path / "real.json", 3000)
    worst = tmp_path / "worst.json"
    worst.write_text("[" + ",".join(["{}"] * 200_000) + "]")
    load_mouse([_episode_file(tmp_path / "warm.json", 5)])       # the world's tables: built once per process
    for path, fn in ((real, lambda: load_mouse([real])), (worst, lambda: read_json(worst))):
        data = path.read_bytes()
        assert _peak_bytes(fn) <= parse_cost(data), path.name
    assert parse_cost(real.read_bytes()) <= 16 * real.stat().st_size                 # a small multiple for real files
    assert MAX_PARSE_BYTES <= 8 * MAX_FILE_BYTES                                     # a cap the default limits honour
    for path in (real, worst):
        cost = parse_cost(path.read_bytes())
        with pytest.raises(MouseDataError, match=rf"{path}: parsing its \d+ bytes would take up to \d+ MiB of "
                                                 rf"memory, more than the \d+ MiB allowed"):
            read_json(path, max_parse_bytes=cost - 1)
    with pytest.raises(MouseDataError, match=rf"{real}: larger than 1000 bytes"):
        read_json(real, max_bytes=1000)


def test_running_out_of_memory_on_a_mouse_file_names_it(tmp_path, monkeypatch):
    import cellworld.mouse as mouse

    real = _episode_file(tmp_path / "real.json", 50)

    def exhausted(*a, **k):
        raise MemoryError

    with monkeypatch.context() as m:
        m.setattr(mouse.json, "loads", exhausted)
        with pytest.raises(MouseDataError, match=rf"{real}: out of memory parsing it \(\d+ bytes\); lower "
                                                 r"cellworld.mouse.MAX_PARSE_BYTES"):
            load_mouse([real])
    monkeypatch.setattr(mouse, "convert_episode", exhausted)
    with pytest.raises(MouseDataError, match=rf"{real}: out of memory converting its samples"):
        load_mouse([real])


# ------------------------------------------------------------------------------------------ a clean clone
def test_scratch_studies_and_debug_settings_report_under_the_sweep_directory(tmp_path):
    from study.reproduce import ROOT as REPO, load_study, results_dir, results_root

    smoke, ablation, sweep = load_study("smoke"), load_study("ablation"), tmp_path / "sweep"
    assert smoke["scratch"] is True and not ablation.get("scratch")
    assert results_root(None, smoke, [], sweep) == sweep / "results"
    assert results_root(None, ablation, ["debug=tiny"], sweep) == sweep / "results"   # seconds-long runs
    assert results_root(None, ablation, ["num_threads=1"], sweep) == REPO / "results"
    assert results_root(str(tmp_path / "mine"), smoke, ["debug=tiny"], sweep) == tmp_path / "mine"
    assert results_dir(sweep / "results", smoke, "cpu debug=tiny", sweep, False) == sweep / "results" / "smoke"


def test_the_readme_smoke_command_leaves_the_clone_clean(tmp_path):
    """``python -m study.reproduce smoke debug=tiny`` (here its report step) writes nothing the tree tracks or
    would show as untracked (before: an untracked ``results/smoke/``)."""
    import shutil
    import subprocess

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")

    def status():
        return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT, check=True,
                              capture_output=True, text=True).stdout

    before = status()
    res = subprocess.run([sys.executable, "-m", "study.reproduce", "smoke", "debug=tiny", "--analyze-only",
                          f"--sweep-dir={tmp_path / 'sweep'}"], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "sweep" / "results" / "smoke" / "summary.json").exists()
    assert status() == before
