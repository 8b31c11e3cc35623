"""``python -m analysis.analyze``: the behaviour report from rollout files (and the mouse data).

Inputs are rollout files written by :meth:`cellworld.trajectory.Trajectories.save` (``*.traj.pt``) or folders,
searched recursively (a Hydra multirun folder works as is; a training run directory holds two evaluations of the
same episodes, ``rollouts.traj.pt`` of the last agent and ``rollouts_best.traj.pt`` of the best checkpoint, and a
folder search takes one of them per run: ``checkpoint=last``, the default, or ``best``); files are grouped into conditions (``group_by``) and
the episodes of a condition's files are pooled, each file's seed being its statistical unit. With no inputs the
scripted policies of :mod:`cellworld.demo` (random, straight, cautious) are rolled out first (saved under
``<out>/rollouts/``). The mouse episodes (the shipped fixture by default) are added as the reference condition.
Writes ``metrics.json``, ``metrics.csv``, ``figures/`` and ``report.html`` (see :mod:`analysis.report`); where the
inputs hold training run directories (``eval.csv``), also ``figures/learning_curves.png``, their validation passes
and reported evaluations (:mod:`analysis.learning_curve`), shown in the report.
"""
from __future__ import annotations

import pathlib
import sys
from collections import OrderedDict

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from cellworld.trajectory import SUFFIX, Trajectories

from cellworld.listing import describe_dir
from cellworld.mouse import load_mouse
from . import stored  # registers the launch_id resolver of the output directory; reads stored overrides
from .learning_curve import learning_curve_figure, run_dirs_under
from .report import write_report

_SEED_KEYS = ("seed", "env.seed", "eval.seed", "train.seed")


#: a training run's two reported evaluations (analysis.study reads them the same way)
LAST, BEST = f"rollouts{SUFFIX}", f"rollouts_best{SUFFIX}"


def _one_per_run(found: list[pathlib.Path], checkpoint: str) -> list[pathlib.Path]:
    """Of a run directory's ``rollouts.traj.pt`` and ``rollouts_best.traj.pt`` (the same evaluation episodes of
    two checkpoints) keep one, so no episode is counted twice: the last agent's, or the best checkpoint's where
    the run has one."""
    if checkpoint not in ("last", "best"):
        raise ValueError(f"checkpoint must be last or best, got {checkpoint!r}")
    names = {(f.parent, f.name) for f in found}
    if checkpoint == "last":
        return [f for f in found if not (f.name == BEST and (f.parent, LAST) in names)]
    return [f for f in found if not (f.name == LAST and (f.parent, BEST) in names)]


def find_rollouts(inputs, checkpoint: str = "last") -> list[pathlib.Path]:
    """Rollout files (``*.traj.pt``) named in ``inputs`` or found recursively under its folders, sorted; of a run
    directory's last and best evaluations only ``checkpoint``'s (see :func:`_one_per_run`; a file named in
    ``inputs`` is always kept)."""
    files = []
    for p in inputs:
        p = pathlib.Path(p)
        if p.is_dir():
            files += _one_per_run(sorted(p.rglob(f"*{SUFFIX}")), checkpoint)
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(f"input {p} does not exist")
    if inputs and not files:
        raise FileNotFoundError(f"no {SUFFIX} files under {list(map(str, inputs))}")
    return sorted(dict.fromkeys(files))


def _overrides_name(path: pathlib.Path) -> str | None:
    for parent in list(path.parents)[:4]:
        f = parent / ".hydra" / "overrides.yaml"
        if f.is_file():
            items = [x for x in stored.load_overrides(f) if x.split("=")[0].lstrip("+~") not in _SEED_KEYS]
            return ",".join(items) or parent.name
    return None


def condition_name(path: pathlib.Path, traj: Trajectories, group_by: str) -> str:
    """The condition a rollout file belongs to (see ``group_by`` in conf/analyze.yaml)."""
    if group_by == "condition":
        return traj.condition
    if group_by == "folder":
        return path.parent.name
    if group_by == "file":
        return path.name[: -len(SUFFIX)] if path.name.endswith(SUFFIX) else path.stem
    if group_by == "overrides":
        return _overrides_name(path) or traj.condition
    raise ValueError(f"group_by must be condition, folder, overrides or file, got {group_by!r}")


def load_conditions(files, group_by: str = "condition", progress: bool = False) -> OrderedDict[str, Trajectories]:
    """Load rollout files and pool them per condition. Statistical unit of a file's episodes: its ``meta["seed"]``
    when that is one non-negative int (the run's seed, e.g. the training seed that ``training.evaluate`` stores),
    else each episode's own unit, else (unknown seed) the file itself."""
    groups: OrderedDict[str, list[Trajectories]] = OrderedDict()
    it = files
    if progress and len(files) > 1:
        from tqdm import tqdm
        it = tqdm(files, desc="loading rollouts", unit="file")
    for f in it:
        tr = Trajectories.load(f)
        run_seed = tr.meta.get("seed")
        for info in tr.meta["episodes"]:
            if isinstance(run_seed, int) and not isinstance(run_seed, bool) and run_seed >= 0:
                info["unit"] = str(run_seed)  # the run's seed (e.g. the training seed set by evaluate)
            elif str(info.get("unit", "-1")) == "-1":
                info["unit"] = str(f)
        groups.setdefault(condition_name(pathlib.Path(f), tr, group_by), []).append(tr)
    out = OrderedDict()
    for name, items in groups.items():
        tr = Trajectories.cat(items) if len(items) > 1 else items[0]
        tr.meta["condition"] = name
        out[name] = tr
    return out


def scripted_rollouts(cfg: DictConfig, out_dir: pathlib.Path, progress: bool = False) -> OrderedDict[str, Trajectories]:
    """Roll out the scripted policies of :mod:`cellworld.demo` (one file per policy and seed under
    ``out_dir/rollouts``) and return them pooled per policy."""
    from cellworld import BotEvadeEnv
    from cellworld.demo import make_policy, policy_node
    from cellworld.trajectory import record_episodes

    env_opts = OmegaConf.to_container(cfg.env, resolve=True) or {}
    out = OrderedDict()
    for name in cfg.policies:
        node = policy_node(name)  # conf/policy/<name>.yaml, typed by its builder's signature
        if "danger" in node:
            node.danger = float(cfg.danger)
        runs = []
        for seed in cfg.seeds:
            env = BotEvadeEnv(num_envs=int(cfg.num_envs), **env_opts)
            act = make_policy(node, env.num_envs, torch.Generator().manual_seed(int(seed)))

            def policy(td, act=act):
                td.set("action", act(td.get("observation")))
                return td
            tr = record_episodes(env, policy, int(cfg.episodes_per_seed), seed=int(seed), condition=str(name),
                                 source="scripted", notes=f"cellworld.demo policy {name}", progress=progress)
            tr.save(out_dir / "rollouts" / f"{name}_seed{seed}{SUFFIX}")
            runs.append(tr)
        out[str(name)] = Trajectories.cat(runs)
    return out


def run(cfg: DictConfig, out_dir) -> dict:
    """The whole job (also callable from tests): returns :func:`analysis.report.write_report`'s result."""
    torch.set_num_threads(int(cfg.num_threads))
    out_dir = pathlib.Path(out_dir)
    progress = bool(cfg.progress)
    inputs = list(cfg.inputs or [])
    described: dict[str, str] = {}
    if inputs:
        files = find_rollouts(inputs, str(cfg.checkpoint))
        conditions = load_conditions(files, str(cfg.group_by), progress)
        for n, tr in conditions.items():
            described[n] = f"{len(tr)} episodes from {len({i.get('unit') for i in tr.meta['episodes']})} unit(s); " \
                           f"source {tr.meta.get('source')}; inputs {', '.join(map(str, inputs))}"
    else:
        conditions = scripted_rollouts(cfg.default_rollouts, out_dir, progress)
        for n, tr in conditions.items():
            described[n] = (f"scripted policy '{n}' of cellworld.demo, {len(tr)} episodes, seeds "
                            f"{list(cfg.default_rollouts.seeds)}, {int(cfg.default_rollouts.num_envs)} envs; "
                            f"files under {out_dir / 'rollouts'}")
    if cfg.mouse.enabled:
        m = cfg.mouse
        paths = None if m.paths is None else list(m.paths) if not isinstance(m.paths, str) else [m.paths]
        mice = load_mouse(paths, world=str(m.world), condition=str(m.condition), clean=bool(m.clean),
                          predator_match=str(m.predator_match), cooldown=str(m.cooldown),
                          allow_missing_predator=bool(m.allow_missing_predator))
        if m.condition in conditions:
            raise ValueError(f"condition name {m.condition!r} is used by both rollouts and mouse data")
        conditions[str(m.condition)] = mice
        subjects = sorted({i["subject"] for i in mice.meta["episodes"]})
        described[str(m.condition)] = (f"{len(mice)} real mouse episode(s) of {', '.join(subjects)} "
                                       f"({'shipped fixture cellworld/data/mice' if paths is None else ', '.join(paths)})"
                                       ", resampled to 0.25 s")
    if not conditions:
        raise ValueError("nothing to analyse: no inputs and mouse.enabled=false")
    curves = None
    if inputs:       # the training runs among the inputs: their learning curves, one figure
        runs = run_dirs_under(inputs)
        names = [d.name for d in runs]
        curves = learning_curve_figure({(d.name if names.count(d.name) == 1 else str(d)): d for d in runs},
                                       out_dir / "figures" / "learning_curves.png")
    return write_report(conditions, out_dir, reference=str(cfg.reference) if cfg.reference else None,
                        seed=int(cfg.seed), inputs=described,
                        title=str(cfg.title), progress=progress, learning_curves=curves)


@hydra.main(version_base="1.3", config_path="../conf", config_name="analyze")
def main(cfg: DictConfig) -> None:
    out_dir = cfg.out_dir or hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    res = run(cfg, out_dir)
    meta = res["metrics"]["_meta"]
    print(f"report of {len(meta['order'])} conditions ({', '.join(meta['order'])}): {res['paths']['html']}")
    print(describe_dir(out_dir))


if __name__ == "__main__":
    from .stored import check_arguments

    check_arguments(sys.argv[1:])   # before Hydra parses them
    main()
