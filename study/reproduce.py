"""``python -m study.reproduce``: the paper's comparison in one command — sweep, then the study's report.

    python -m study.reproduce ablation tisb_sweep                 # CPU preset, 2 local joblib workers
    python -m study.reproduce ablation --preset paper --launcher slurm hydra.launcher.partition=gpu device=cuda
    python -m study.reproduce ablation --analyze-only             # re-make results/ablation from finished runs
    python -m study.reproduce ablation --remake                   # re-make it from its committed summary.json
                                                                     # into outputs/remake/ablation (results/ kept)
    python -m study.reproduce paper_regime                        # its own preset (regime); continues the study
    python -m study.reproduce paper_regime --launcher slurm --seeds-per-launch 0   # on a cluster: 3 multiruns
    python -m study.reproduce paper_regime --status               # every run: stored, in progress, CPU-h left

A **study** (``conf/study/<name>.yaml``) names its conditions (each a list of overrides), seeds and contrasts.
For each study this command

1. launches the runs through Hydra multirun (``python -m training.train -m``), one multirun per group of
   conditions that differ in one override, all seeds at once, into one sweep directory per preset
   (``outputs/reproduce/<preset>``). Every run directory is named by its overrides, so a run shared by two
   studies (e.g. TISB at f = 0.5 in the ablation and the fraction sweep) runs once, finished runs are skipped
   (printed, not launched) and interrupted ones resume: re-running the command after an interruption continues
   where it stopped;
2. writes ``results/<study>/`` with :func:`analysis.study.write_study`: ``summary.json`` (per-seed values, seed-level
   means and t-intervals, contrasts with exact permutation tests and verdicts, the competence gate, the controls,
   the mouse reference, the power table), ``report.html`` and ``README.md`` with the same tables, figures, and the
   command, commit, machine, wall-clock and CPU load.

A study marked ``scratch: true`` (the smoke study) and a setting with a ``debug=`` override write their report
under the sweep directory (``outputs/reproduce/<preset>/results/<study>/``), not ``results/``: a first try leaves
the clone clean (``--results DIR`` chooses).

A study may name its own ``preset`` (the default of ``--preset``) and set ``store: true``: then every finished run's
light outputs are committed with the study, in ``results/<study>/runs/<run id>/`` (:mod:`study.run_store`;
``--store DIR`` elsewhere, ``--no-store`` off). Before launching, every (condition, seed) whose stored run
finished is skipped (printed, not launched) and only the rest is trained; each run is copied into the store when
its job ends (a Hydra callback in the job's process), and the report reads a run from the store where the sweep
directory lacks it. So a fresh clone continues the study where the committed runs stop, and re-makes its report
from them (``--analyze-only``).

Runs still training when the machine may be lost are packed into the repository with ``--pack-inflight``
(:mod:`study.inflight`: ``results/<study>/inflight/<run id>/``, exact, 3-5 MB a run at ``preset=regime``); before
launching, the command restores every packed run that the sweep directory lacks, and the launch continues it.

A committed ``results/<study>/`` is never overwritten by a run of another setting: when its ``summary.json`` names a
different preset (the preset plus the extra overrides, e.g. ``cpu debug=tiny``), or the study names its own preset
and this is another setting, the report (and the store) go to ``outputs/reproduce/<preset>/results/<study>/``
instead, unless ``--overwrite-results`` is given.

Extra ``key=value`` arguments are passed to every training run (and become part of the run directories' names).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import shlex
import shutil
import subprocess
import sys
import time

import yaml

import training  # noqa: F401  importing it registers the config schemas that conf/ extends (training.configs)

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: where ``--remake`` writes a re-made study (``--overwrite-results``: in results/ itself)
REMAKE_DIR = ROOT / "outputs" / "remake"
STUDIES = ROOT / "conf" / "study"


def preset_value_overrides(preset: str) -> list[str]:
    """The overrides a preset gives variance-penalised runs, from
    ``conf/preset/value/<preset>_variance_penalized.yaml`` (which ``conf/train.yaml`` merges itself too): named in
    the runs' overrides, so their run directories keep their names (``...,value.grid_size=4``)."""
    path = ROOT / "conf" / "preset" / "value" / f"{preset}_variance_penalized.yaml"
    node = (yaml.safe_load(path.read_text()) or {}) if path.exists() else {}
    return [f"value.{k}={v}" for k, v in node.items()]


#: per preset: overrides of every run, extra overrides of variance-penalised runs, default launcher
PRESETS = {
    "cpu": {"overrides": ["preset=cpu"], "vp": preset_value_overrides("cpu"), "launcher": "local"},
    "regime": {"overrides": ["preset=regime"], "vp": preset_value_overrides("regime"), "launcher": "local"},  # on a CPU
    "paper": {"overrides": ["preset=paper"], "vp": preset_value_overrides("paper"), "launcher": "slurm"},   # the text's
    "paper_release": {"overrides": ["preset=paper_release"], "vp": preset_value_overrides("paper_release"),
                      "launcher": "slurm"},   # the code's
}


def eval_setup(overrides: list[str]) -> tuple[dict, dict]:
    """(env config, eval config) of a condition's runs, composed from ``conf/``: the study's controls are
    evaluated on the same episodes (:func:`analysis.study.control_rollouts`)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(config_name="train", overrides=list(overrides)), resolve=True,
                                     enum_to_str=True)
    return cfg["env"], cfg["eval"]


def remake_eval_setup(study: dict, old: dict) -> tuple[dict, dict]:
    """The evaluation set-up of a committed summary's runs: :func:`eval_setup` of its first condition's stored
    overrides; where those no longer compose (a key renamed since, e.g. ``buffer.options.amplification``), of the
    study's current overrides of that condition at the summary's preset (the env and eval nodes depend on the preset
    only)."""
    from hydra.errors import ConfigCompositionException

    name, cond = next(iter(old["conditions"].items()))
    try:
        return eval_setup(cond["overrides"])
    except ConfigCompositionException as err:
        words = str(old.get("preset") or "cpu").split()
        print(f"{study['name']}: stored overrides of {name} no longer compose ({err}); using the study's current "
              f"ones at preset {words[0]}", flush=True)
        return eval_setup(condition_overrides(study, words[0], words[1:])[name])


def load_study(name: str) -> dict:
    """``conf/study/<name>.yaml``, or a study file given by its path (``path/to/<name>.yaml``: study ``<name>``)."""
    path = pathlib.Path(name) if name.endswith((".yaml", ".yml")) else STUDIES / f"{name}.yaml"
    name = path.stem
    if not path.exists():
        known = ", ".join(sorted(p.stem for p in STUDIES.glob("*.yaml")))
        raise SystemExit(f"unknown study {name!r} (known: {known})")
    study = yaml.safe_load(path.read_text())
    for key in ("conditions", "seeds"):
        if not study.get(key):
            raise SystemExit(f"{path}: needs a non-empty {key!r}")
    # a condition is a list of overrides, or {overrides: [...], seeds: [...], members: M}: its own seeds (a negative
    # control) and/or its seeds trained M to a process (training.members)
    study["seeds_of"], study["members_of"] = {}, {}
    for cond, spec in list(study["conditions"].items()):
        if isinstance(spec, dict):
            if not spec.get("overrides") or not (spec.get("seeds") or "members" in spec):
                raise SystemExit(f"{path}: condition {cond!r} needs 'overrides' and 'seeds' (or 'members')")
            study["conditions"][cond] = spec["overrides"]
            if spec.get("seeds"):
                study["seeds_of"][cond] = [int(x) for x in spec["seeds"]]
            m = spec.get("members", 1)
            if not (isinstance(m, int) and not isinstance(m, bool) and m >= 1):
                raise SystemExit(f"{path}: condition {cond!r}: members must be a positive integer, got {m!r}")
            study["members_of"][cond] = m
    pair = study.get("negative_control")
    if pair and (len(pair) != 2 or not set(pair) <= set(study["conditions"])):
        raise SystemExit(f"{path}: negative_control must name two of its conditions, got {pair!r}")
    for cond, seeds in (study.get("pilot") or {}).items():   # a treatment's first seeds, judged before the rest
        own = study["seeds_of"].get(cond, [int(x) for x in study["seeds"]])
        if cond not in study["conditions"] or not set(int(x) for x in seeds) <= set(own):
            raise SystemExit(f"{path}: pilot must map a condition to some of its seeds, got {cond!r}: {seeds!r}")
    for cond, note in (study.get("hardware_not_recorded") or {}).items():   # a note, or seed -> note
        if cond not in study["conditions"]:
            raise SystemExit(f"{path}: hardware_not_recorded names an unknown condition {cond!r}")
        if isinstance(note, dict) and not set(note) <= set(study["seeds_of"].get(cond, study["seeds"])):
            raise SystemExit(f"{path}: hardware_not_recorded of {cond!r} names seeds it does not have: {note!r}")
    chunk = study.get("seeds_per_launch")
    if chunk is not None and not (isinstance(chunk, int) and chunk >= 1):
        raise SystemExit(f"{path}: seeds_per_launch must be a positive integer, got {chunk!r}")
    for flag in ("store", "scratch"):
        if not isinstance(study.get(flag, False), bool):
            raise SystemExit(f"{path}: {flag} must be true or false, got {study[flag]!r}")
    if study.get("preset") is not None and study["preset"] not in PRESETS:
        raise SystemExit(f"{path}: unknown preset {study['preset']!r} (known: {', '.join(sorted(PRESETS))})")
    study["name"] = name
    return study


def condition_seeds(study: dict) -> dict[str, list[int]]:
    """condition → its seeds (its own, else the study's)."""
    return {n: study["seeds_of"].get(n, [int(x) for x in study["seeds"]]) for n in study["conditions"]}


def _split(override: str) -> tuple[str, str]:
    key, _, value = override.partition("=")
    return key, value


def is_variance_penalized(overrides: list[str]) -> bool:
    """Whether a condition's runs use the variance-penalised target (its experiment or its value group)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        value = compose(config_name="train", overrides=list(overrides)).value
        return value is not None and value.get("_target_") == "losses.VariancePenalizedTarget"


def condition_overrides(study: dict, preset: str, extra: list[str]) -> dict[str, list[str]]:
    """condition → the full override list of its runs (seed excluded)."""
    p = PRESETS[preset]
    out = {}
    for name, ovr in study["conditions"].items():
        ovr = [str(o) for o in ovr]
        vp = p["vp"] if is_variance_penalized(ovr) else []
        out[name] = [*p["overrides"], *ovr, *vp, *extra]
    return out


def member_chunks(seeds: list[int], members: int) -> list[list[int]]:
    """``seeds`` in the processes of ``members=M`` (:mod:`training.members`): runs of consecutive seeds, each cut
    into chunks of at most M (a process trains seeds s .. s + k - 1)."""
    chunks: list[list[int]] = []
    for s in sorted(seeds):
        if chunks and s == chunks[-1][-1] + 1 and len(chunks[-1]) < members:
            chunks[-1].append(s)
        else:
            chunks.append([s])
    return chunks


def sweep_commands(conditions: dict[str, list[str]], seeds, sweep_dir, launcher: str,
                   store: pathlib.Path | None = None, seeds_per_launch: int | None = None,
                   members: dict[str, int] | None = None) -> list[list[str]]:
    """Multirun command lines covering every (condition, seed): conditions with the same seeds whose overrides
    differ in the value of one key are joined into one sweep (``key=a,b,c``), the others get one each. ``seeds``:
    one list, or condition → its seeds. ``store``: every job copies its light outputs there when it ends
    (:class:`study.run_store.StoreRuns`). ``seeds_per_launch``: each multirun takes that many of its group's
    seeds, and the launches go seed-chunk by seed-chunk through the groups, so that a study stopped half-way has
    every condition at about the same number of seeds (None: one multirun per group, all its seeds). ``members``:
    condition → M: its seeds trained M to a process (:func:`member_chunks`; ``members=k seed=<first seeds>``, one
    multirun per chunk size), each member still a run directory of its own seed."""
    callback = [] if store is None else ["++hydra.callbacks.store_runs._target_=study.run_store.StoreRuns",
                                         f"++hydra.callbacks.store_runs.dir={store}"]
    groups: dict[tuple, list[list[str]]] = {}
    for name, ovr in conditions.items():
        own = tuple(seeds[name] if isinstance(seeds, dict) else seeds)
        m = int((members or {}).get(name, 1))
        groups.setdefault((own, tuple(_split(o)[0] for o in ovr), m), []).append(ovr)
    launches = []   # (seed chunk, overrides, seeds)
    for (group_seeds, keys, m), members_ in groups.items():
        fixed, varying = [], []
        for i, key in enumerate(keys):
            values = list(dict.fromkeys(o[i].partition("=")[2] for o in members_))
            (fixed if len(values) == 1 else varying).append((key, values))
        if len(varying) > 1:   # not a one-key sweep: one multirun per condition
            batches = [[(k, [_split(o)[1]]) for k, o in zip(keys, ovr)] for ovr in members_]
        else:
            batches = [fixed + varying]
        step = seeds_per_launch or len(group_seeds)
        for batch in batches:
            args = [f"{k}={','.join(v)}" for k, v in batch]
            if m == 1:
                launches += [(i // step, args, group_seeds[i:i + step]) for i in range(0, len(group_seeds), step)]
                continue
            by_size: dict[int, list[int]] = {}   # chunk size -> the chunks' first seeds
            for chunk in member_chunks(list(group_seeds), m):
                by_size.setdefault(len(chunk), []).append(chunk[0])
            for size, firsts in by_size.items():
                extra = [f"members={size}"] if size > 1 else []
                launches += [(group_seeds.index(firsts[0]) // step, args + extra, firsts)]
    launches.sort(key=lambda x: x[0])   # stable: within a seed chunk, the groups in order
    return [[sys.executable, "-m", "training.train", "-m", f"hydra/launcher={launcher}", *args,
             f"seed={','.join(str(s) for s in chunk)}", "progress=false", f"hydra.sweep.dir={sweep_dir}", *callback]
            for _, args, chunk in launches]


def launch(cmds: list[list[str]], log_path: pathlib.Path, dry_run: bool = False) -> list[int]:
    """Run the multirun commands one after another (each runs its jobs in parallel), output appended to
    ``log_path``. Returns their exit codes."""
    codes = []
    log_path.parent.mkdir(parents=True, exist_ok=True)
    for cmd in cmds:
        line = shlex.join(cmd[1:])
        print(f"$ python {line}", flush=True)
        if dry_run:
            continue
        with log_path.open("a") as log:
            log.write(f"\n$ python {line}\n")
            log.flush()
            t0 = time.time()
            code = subprocess.call(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
            log.write(f"# exit {code} after {time.time() - t0:.0f} s\n")
        codes.append(code)
        if code != 0:
            print(f"  exit code {code}: see {log_path}", flush=True)
    return codes


def results_root(results: str | None, study: dict, extra: list[str], sweep_dir: pathlib.Path) -> pathlib.Path:
    """The folder that receives ``<study>/``: ``results`` (``--results``) if given; else the sweep directory's
    ``results/`` for a study marked ``scratch: true`` (the smoke study) or a setting with a ``debug=`` override
    (seconds-long runs, nothing to commit), so that such a command leaves the clone as it was; else the
    repository's ``results/``."""
    if results is not None:
        return pathlib.Path(results)
    from training.run_dir import override_key

    if study.get("scratch") or any(override_key(o) == "debug" for o in extra):
        return sweep_dir / "results"
    return ROOT / "results"


def results_dir(results: pathlib.Path, study: dict, label: str, sweep_dir: pathlib.Path,
                overwrite: bool) -> pathlib.Path:
    """``results/<study>``, unless it holds a summary of another setting than ``label`` or the study names its own
    preset and ``label`` is not it: then the sweep directory's ``results/<study>``, with a message (``overwrite``:
    ``results/<study>`` always)."""
    out, alt = results / study["name"], sweep_dir / "results" / study["name"]
    own = study.get("preset")
    if overwrite or out == alt:
        return out
    if own is not None and label != own:
        print(f"{study['name']} is a study of preset {own!r}, not {label!r}: its report (and store) go to {alt} "
              "(--overwrite-results for results/)", flush=True)
        return alt
    summary = out / "summary.json"
    if not summary.exists():
        return out
    committed = json.loads(summary.read_text()).get("preset")
    if committed == label:
        return out
    print(f"{out} holds results of preset {committed!r}, not {label!r}: writing to {alt} instead "
          "(--overwrite-results to replace them)", flush=True)
    return alt


def store_dir(study: dict, out: pathlib.Path, store: str | None, no_store: bool) -> pathlib.Path | None:
    """The study's committed-run store: ``store`` if given, else ``<out>/runs`` where the study sets ``store:
    true`` (``out``: its results directory, :func:`results_dir`); None without one or with ``no_store``."""
    if no_store:
        return None
    if store is not None:
        return pathlib.Path(store).resolve()
    return out.resolve() / "runs" if study.get("store") else None


def to_train(conditions: dict[str, list[str]], seeds: dict[str, list[int]], sweep_dir: pathlib.Path,
             store: pathlib.Path | None = None) -> tuple[dict[str, list[int]], list[str], list[str]]:
    """condition → its seeds whose run has finished neither in ``store`` nor in ``sweep_dir`` (a relaunched study
    starts no process for them), conditions with none left dropped; and one line per (condition, seed) skipped as
    committed in the store, and one per seed skipped as finished in the sweep directory."""
    from analysis.study import find_runs, finished

    stored = find_runs(conditions, seeds, store) if store is not None else {}
    todo, committed, done = {}, [], []
    for name, by_seed in find_runs(conditions, seeds, sweep_dir).items():
        for s, run in by_seed.items():
            if finished(stored.get(name, {}).get(s)):
                committed.append(f"  skipped, committed in the store: {name} seed {s} ({stored[name][s].name})")
            elif finished(run):
                done.append(f"  skipped, finished in the sweep directory: {name} seed {s} ({run.name})")
            else:
                todo.setdefault(name, []).append(s)
    return todo, committed, done


def only(todo: dict[str, list[int]], picks: list[str], conditions) -> dict[str, list[int]]:
    """``todo`` restricted to ``picks`` (``CONDITION`` or ``CONDITION:S1,S2``), in the order of ``todo``."""
    keep: dict[str, set[int] | None] = {}
    for pick in picks:
        name, _, seeds = pick.partition(":")
        if name not in conditions:
            raise SystemExit(f"--only: unknown condition {name!r} (known: {', '.join(conditions)})")
        try:
            keep[name] = None if not seeds else {int(x) for x in seeds.split(",")}
        except ValueError:
            raise SystemExit(f"--only: seeds must be integers separated by commas, got {pick!r}") from None
    out = {n: [s for s in ss if keep[n] is None or s in keep[n]] for n, ss in todo.items() if n in keep}
    return {n: ss for n, ss in out.items() if ss}


def store_finished(conditions: dict[str, list[str]], seeds: dict[str, list[int]], sweep_dir: pathlib.Path,
                   store: pathlib.Path) -> list[pathlib.Path]:
    """Export every finished run of the sweep directory that the store lacks (runs finished before the store
    existed, or whose copy at their end failed); returns the new store directories."""
    from analysis.study import find_runs, finished

    from .run_store import export

    stored = find_runs(conditions, seeds, store)
    return [export(run, store) for name, by_seed in find_runs(conditions, seeds, sweep_dir).items()
            for s, run in by_seed.items() if finished(run) and not finished(stored[name][s])]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("studies", nargs="+", metavar="study|key=value",
                    help=f"study names ({', '.join(sorted(p.stem for p in STUDIES.glob('*.yaml')))}) or study "
                         "files (path/to/<name>.yaml), and overrides passed to every run")
    ap.add_argument("--preset", default=None, choices=sorted(PRESETS),
                    help="default: the studies' own (their 'preset' key), else cpu")
    ap.add_argument("--launcher", default=None, help="hydra/launcher: local (joblib), slurm (submitit), basic "
                                                     "(one run at a time); default: the preset's")
    ap.add_argument("--sweep-dir", default=None, help="where the runs live (default outputs/reproduce/<preset>)")
    ap.add_argument("--results", default=None, help="where <study>/ is written (default: results/, or the sweep "
                                                     "directory's results/ for a scratch study or a debug= setting)")
    ap.add_argument("--store", default=None, help="the committed-run store: skip runs finished there, copy each run "
                                                  "there as it ends (default: results/<study>/runs for a study "
                                                  "with store: true)")
    ap.add_argument("--no-store", action="store_true", help="no store, even for a study with store: true")
    ap.add_argument("--analyze-only", action="store_true", help="skip training; report on the finished runs")
    ap.add_argument("--pack-inflight", action="store_true",
                    help="write every run in progress (a checkpoint, not finished) into results/<study>/inflight/"
                         "<run id>/, compact and exact (study.inflight), and stop: commit it at the end of a "
                         "job after which the machine may be lost; the study command continues from it")
    ap.add_argument("--no-analyze", action="store_true", help="train only")
    ap.add_argument("--dry-run", action="store_true", help="print the multirun commands and stop")
    ap.add_argument("--status", action="store_true", help="list every run (stored, in progress, not started) and "
                                                          "the CPU time left, then stop (study.status)")
    ap.add_argument("--seeds-per-launch", type=int, default=None,
                    help="seeds per multirun, replacing the study's seeds_per_launch; 0: every seed of a group in "
                         "one multirun (a cluster, where a multirun's jobs all run at once)")
    ap.add_argument("--only", nargs="+", default=None, metavar="CONDITION[:SEEDS]",
                    help="train only these conditions, optionally only these seeds (vp_tdmpc2:0,1: a pilot); the "
                         "report still covers every run of the study")
    ap.add_argument("--runs-commit", default=None, help="the commit the runs were trained at (for the README; "
                                                        "default: this checkout's)")
    ap.add_argument("--remake", action="store_true", help="no runs needed: re-make results/<study>/ from its "
                                                      "committed summary.json (per-seed values) with today's "
                                                      "statistics, controls and mouse reference, into "
                                                      "outputs/remake/<study>/ (--overwrite-results: in place)")
    ap.add_argument("--overwrite-results", action="store_true",
                    help="write results/<study>/ even when its committed summary.json names another preset; with "
                         "--remake, re-make results/<study>/ in place")
    ap.add_argument("--mice-paths", nargs="+", default=None,
                    help="mouse Episode JSON files or folders for the reference (as data.paths); default: the "
                         "shipped episodes")
    ap.add_argument("--load-log", nargs="+", default=None, help="files of 'unix-time load1 load5 load15' lines "
                                                                "sampled while the runs trained (e.g. one per "
                                                                "sitting; for the README's CPU load)")
    args, unknown = ap.parse_known_intermixed_args(argv)   # overrides may follow the options
    if unknown:
        ap.error(f"unrecognised arguments {unknown}")
    names = [s for s in args.studies if "=" not in s]       # study names; key=value arguments are overrides
    extra = [s for s in args.studies if "=" in s]
    if not names:
        ap.error("name at least one study")
    studies = [load_study(n) for n in names]
    if args.seeds_per_launch is not None and args.seeds_per_launch < 0:
        ap.error(f"--seeds-per-launch must be >= 0, got {args.seeds_per_launch}")
    own = {s["preset"] for s in studies if s.get("preset")}
    if args.preset is None and len(own) > 1:
        ap.error(f"the studies name different presets ({', '.join(sorted(own))}): choose one with --preset")
    preset = args.preset or (own.pop() if own else "cpu")
    launcher = args.launcher or PRESETS[preset]["launcher"]
    sweep_dir = pathlib.Path(args.sweep_dir or ROOT / "outputs" / "reproduce" / preset).resolve()
    command = shlex.join(["python", "-m", "study.reproduce", *(sys.argv[1:] if argv is None else argv)])
    t0 = time.time()
    failed = []
    if args.remake:
        from analysis.study import remake_study

        for study in studies:
            committed = pathlib.Path(args.results or ROOT / "results") / study["name"]
            old = json.loads((committed / "summary.json").read_text())
            out = committed if args.overwrite_results else REMAKE_DIR / study["name"]
            if out != committed:     # a copy to re-make (its README and figures are read): results/ stays as it is
                shutil.copytree(committed, out, ignore=shutil.ignore_patterns("runs"), dirs_exist_ok=True)
            remake_study(study, old, out, remake_eval_setup(study, old), command=command, mice_paths=args.mice_paths)
            print(f"{study['name']}: re-made {out} from {committed / 'summary.json'}"
                  f"{' (in place: --overwrite-results)' if out == committed else ''}", flush=True)
        return 0
    from training.run_dir import RUNTIME_KEYS, override_key

    # the setting a report describes: the preset and the overrides that change what is trained (not num_threads)
    label = " ".join([preset, *(o for o in extra if override_key(o) not in RUNTIME_KEYS)])
    outs = {s["name"]: results_dir(results_root(args.results, s, extra, sweep_dir), s, label, sweep_dir,
                                   args.overwrite_results)
            for s in studies}
    stores = {s["name"]: store_dir(s, outs[s["name"]], args.store, args.no_store) for s in studies}
    if args.status:
        from .inflight import INFLIGHT
        from .status import format_status, study_status

        for study in studies:
            rows = study_status(condition_overrides(study, preset, extra), condition_seeds(study), sweep_dir,
                                stores[study["name"]], outs[study["name"]] / INFLIGHT)
            print(format_status(study["name"], rows), flush=True)
        return 0
    if args.pack_inflight:
        from .inflight import pack_study

        for study in studies:
            conds, seeds = condition_overrides(study, preset, extra), condition_seeds(study)
            lines = pack_study(conds, seeds, sweep_dir, outs[study["name"]])
            print(f"{study['name']}: {len(lines)} run(s) in progress packed", flush=True)
            for line in lines:
                print(line, flush=True)
        return 0
    if not args.analyze_only:
        for study in studies:
            conds, seeds = condition_overrides(study, preset, extra), condition_seeds(study)
            store = stores[study["name"]]
            if not args.dry_run:
                from .inflight import restore_study

                for line in restore_study(conds, seeds, sweep_dir, outs[study["name"]]):
                    print(line, flush=True)
            todo, committed, done = to_train(conds, seeds, sweep_dir, store)
            if args.only is not None:
                todo = only(todo, args.only, conds)
            n_all, n_todo = sum(map(len, seeds.values())), sum(map(len, todo.values()))
            print(f"{study['name']}: {len(conds)} conditions, {n_all} runs in {sweep_dir}"
                  + (f"; store {store}: {len(committed)} committed" if store else "")
                  + (f"; {len(done)} finished in the sweep directory" if done else "") + f"; {n_todo} to train",
                  flush=True)
            for line in committed + done:
                print(line, flush=True)
            chunk = study.get("seeds_per_launch") if args.seeds_per_launch is None else args.seeds_per_launch
            cmds = sweep_commands({n: conds[n] for n in todo}, todo, sweep_dir, launcher, store, chunk or None,
                                  study["members_of"])
            codes = launch(cmds, sweep_dir / "reproduce.log", dry_run=args.dry_run)
            failed += [c for c in codes if c != 0]
            if store is not None and not args.dry_run:
                for dest in store_finished(conds, seeds, sweep_dir, store):
                    print(f"  stored {dest}", flush=True)
    if args.dry_run or args.no_analyze:
        return 0
    from analysis.study import write_study

    for study in studies:
        conds = condition_overrides(study, preset, extra)
        out = outs[study["name"]]
        res = write_study(study, conds, sweep_dir, out, command=command, preset=label, store=stores[study["name"]],
                          wall_s=None if args.analyze_only else time.time() - t0,
                          runs_commit=args.runs_commit, load_log=args.load_log, mice_paths=args.mice_paths,
                          eval_cfgs=eval_setup(next(iter(conds.values()))))
        print(f"{study['name']}: {res['complete']}/{res['expected']} runs finished -> {out}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    os.environ.setdefault("RL_WARNINGS", "0")
    sys.exit(main())
