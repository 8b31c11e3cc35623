"""TD-MPC2 speed: our update and planner side by side with torchrl's built-in ``TdMpc2Loss`` / ``TdMpc2Planner``.

    python benchmarks/tdmpc2_speed.py                                  # tiny, small, paper; 1 thread
    python benchmarks/tdmpc2_speed.py --presets tiny small --repeats 5 --json out.json
    python benchmarks/tdmpc2_speed.py --presets paper --repeats 2 --vp-presets none
    python benchmarks/tdmpc2_speed.py --skip-torchrl                   # ours only
    python benchmarks/tdmpc2_speed.py --presets tiny small --vp-only --vp-before --clock process \
        --repeats 3 --warmup 1 --min-time 0 --skip-torchrl                # VP cost only, CPU seconds, with "before"

Prints one markdown table (and ``--json PATH`` writes the rows plus the run's context):

* **updates/s** — one full learner step on a [B, H] window batch (B = ``--batch``, H = 3, obs 10, action 3):
  ours = ``TDMPC2Agent.update(batch)``; torchrl = ``TdMpc2OptimizationStepper.step`` (its model step, then its
  actor step on the detached latents, gradient clipping at 20 and its own target-Q Polyak update), with the
  optimisers its ``TdMpc2Trainer`` factory builds (Adam, encoder lr × 0.3, actor eps 1e-5).
* **plans/s** — env-steps planned per second by ``MPPIPlanner`` (all N envs in one tensor program) and
  ``TdMpc2Planner`` (a Python loop over the N envs), at 512 samples, 6 iterations, 64 elites, 24 π-trajectories,
  H 3 (``--samples/--iterations/--elites/--pi-trajs``), warm-started (is_init False after the first call), with
  exploration noise on both sides.
* **VP cost** — our update with ``value=variance_penalized`` at ``grid_size`` 20 (the paper's exact target: 400
  actions), ``grid_size`` 5 (a deterministic 5 × 5 grid) and ``actions=sample`` with 25 random actions, relative to
  ``value=td``. torchrl has no VP target, so these rows are ours only. What the cheaper options change:
  grid 5 is still deterministic but evaluates the variance on a coarser 25-point lattice of the same [0, 1]² box
  (corners included), so it is a *different* (biased) estimate of the 400-point quantity; ``sample`` estimates the
  variance under a uniform (x, y) distribution with 25 fresh draws per update: unbiased for the continuous box,
  not equal to the 20 × 20 grid, and it adds Monte-Carlo noise to every TD target. Both keep wait = 1, joint
  variance, α = 0.2 and the clamp at 1000. (The paper preset at grid 20 needs ≈ 4.8 × 10¹¹ multiply-adds per
  update, about a minute on one CPU core; it is opt-in with ``--vp-presets ... paper``.)
  ``--vp-before`` adds the exact target as computed before the head-by-head ``QEnsemble.forward_grid`` (all heads
  batched over 32768-row chunks) for a before/after in one run, and notes the largest difference of the two
  penalties.

Timing: after ``--warmup`` calls, each repeat times ``inner`` back-to-back calls (``inner`` is calibrated so a repeat
lasts about ``--min-time`` s); the table reports the best repeat (best-of-k). Ours and torchrl's repeats are
interleaved (A B A B …) so background load hits both alike. ``--clock process`` times this process's CPU seconds
instead of elapsed time (on oversubscribed cores elapsed time mostly measures the scheduler). The context line
records threads, torch/torchrl versions and ``/proc/pressure/cpu`` (avg10) before and after.

**Equal settings and the differences that remain** (both sides use the preset's latent/encoder/MLP widths,
``num_q``, bins, vmin/vmax, SimNorm groups, dropout, horizon, batch, discount 0.9833, ρ 0.5, loss coefficients
(20, 0.1, 0.1), entropy 1e-4, scale τ 0.01, lr 3e-4, encoder lr scale 0.3, grad clip 20, target τ 0.01):

* activation: torchrl's builders hard-code ``nn.Mish``; our ``mish`` is the same function computed as
  x·tanh(softplus(x)) (faster on CPU: part of what is measured). For presets with another activation (``tiny`` uses SiLU)
  the script replaces every ``nn.Mish`` module in torchrl's built networks (and its Q-ensemble templates) by that
  activation; the table's ``note`` column says ``activation patched``.
* dropout: both apply it after the first linear layer of each Q head only (Linear → Dropout → LayerNorm → act);
  torchrl keeps a ``Dropout(p=0)`` module in the second layer (a no-op).
* init: both use truncated-normal(0.02) weights, zero biases and zero last layers for reward and Q heads; our
  policy prior has the same init; torchrl's Q ensemble is a ``vmap`` over ``from_modules`` of K MLPs, ours a
  batched matmul over stacked weights.
* update order: torchrl's stepper takes the model step, *then* evaluates the actor loss (Q heads after the model
  step) and takes the actor step — two backwards; ours takes one backward of the summed losses (the actor sees
  the Q heads of before the step, see ``losses/tdmpc2.py``). torchrl's stepper also computes each group's grad
  norm once more before clipping. Both are each implementation's own design and are timed as shipped.
* action layout: our batch holds env-box actions in [0, 1] (converted inside our loss); torchrl's batch gets the
  same actions already mapped to [−1, 1], the layout its loss and planner expect.
* planner: torchrl plans each env separately (loop over N); its ``_inference_components`` and our planner both
  switch the model to eval (no dropout) while planning.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import platform
import sys
import time
import types

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

OBS_DIM, ACTION_DIM, HORIZON, DISCOUNT = 10, 3, 3, 0.9833
VP_VARIANTS = {  # label -> value-estimator options (None: the plain td target)
    "td": None,
    "vp grid 20 (exact)": {"grid_size": 20, "actions": "grid"},
    "vp grid 5": {"grid_size": 5, "actions": "grid"},
    "vp sample 25": {"grid_size": 5, "actions": "sample"},
}


def _pressure() -> str:
    try:
        with open("/proc/pressure/cpu") as f:
            line = f.readline()
        return next(f for f in line.split() if f.startswith("avg10="))
    except (OSError, StopIteration):
        return "n/a"


def _load_yaml(path: pathlib.Path) -> dict:
    """A ``conf/<group>/<option>.yaml`` node with its schema's defaults (the signature's: the file sets only what
    differs), as the training app composes it."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    import training  # noqa: F401  (registers the schemas)

    group, option = path.parent.name, path.stem
    with initialize_config_dir(config_dir=str(path.parents[1]), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"{group}={option}"])
    node = cfg if group == "agent" else cfg[group]   # agent files are global (they set training keys too)
    return OmegaConf.to_container(node["agent"] if group == "agent" else node, resolve=True, enum_to_str=True)


def make_batch(b: int, h: int, seed: int = 0):
    """A [B, H] window batch in the layout of ``losses/tdmpc2.py`` (env-box actions in [0, 1])."""
    import torch
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(b, h + 1, OBS_DIM, generator=g)
    reward = torch.randn(b, h, 1, generator=g)
    reward[reward < -1.5] = -10.0  # a few puff-like negative rewards, as TISB batches have
    return TensorDict({
        "observation": obs[:, :-1],
        "action": torch.rand(b, h, ACTION_DIM, generator=g),
        "next": {"observation": obs[:, 1:], "reward": reward,
                 "terminated": torch.zeros(b, h, 1, dtype=torch.bool)},
    }, batch_size=[b, h])


def to_torchrl_batch(batch):
    out = batch.clone()
    out["action"] = batch["action"] * 2 - 1  # torchrl works in [-1, 1]
    return out


# ---------------------------------------------------------------------------------------------- builders
def build_ours(model: dict, agent: dict, value: dict | None, seed: int = 0):
    """Our agent from a ``conf/model`` and a ``conf/agent`` node, as the training app builds it; ``value``: the
    variance-penalty options (``None``: the plain TD target)."""
    from types import SimpleNamespace

    import torch
    from torchrl.data import Bounded, Composite, Unbounded

    from functools import partial

    from losses import VariancePenalizedTarget
    from training.agents.base import RunContext
    from training.intrinsic import NoIntrinsic
    from training.setup import build

    env = SimpleNamespace(observation_spec=Composite(observation=Unbounded((OBS_DIM,))),
                          action_spec=Bounded(torch.zeros(ACTION_DIM), torch.ones(ACTION_DIM), (ACTION_DIM,)))
    run = RunContext(discount=DISCOUNT, seed=seed, device=torch.device("cpu"), total_steps=0,
                     value=None if value is None else partial(VariancePenalizedTarget, **value),
                     intrinsic=NoIntrinsic(), model=build(model, "model", _partial_=True))
    return build(agent, "agent", env=env, run=run)


def _swap_activation(module, new_cls) -> int:
    from torch import nn

    n = 0
    for name, child in module.named_children():
        if isinstance(child, nn.Mish):
            setattr(module, name, new_cls())
            n += 1
        else:
            n += _swap_activation(child, new_cls)
    return n


def build_torchrl(model: dict, agent: dict, seed: int = 0):
    """torchrl 0.15's TD-MPC2 from its own config builders → (loss, stepper, trainer stub, note)."""
    import torch
    from hydra.utils import instantiate
    from torchrl.objectives import TdMpc2Loss
    from torchrl.trainers.algorithms import TdMpc2OptimizationStepper
    from torchrl.trainers.algorithms.configs.modules import (
        TdMpc2PolicyPriorConfig,
        TdMpc2QEnsembleConfig,
        TdMpc2WorldModelConfig,
    )

    from modules.layers import ACTIVATIONS

    torch.manual_seed(seed)
    wm = instantiate(TdMpc2WorldModelConfig(
        observation_dim=OBS_DIM, action_dim=ACTION_DIM, latent_dim=model["latent_dim"], encoder_dim=model["enc_dim"],
        encoder_depth=model["num_enc_layers"] - 1, mlp_dim=model["mlp_dim"], simnorm_dim=model["simnorm_dim"],
        num_bins=model["num_bins"]))
    q = instantiate(TdMpc2QEnsembleConfig(
        latent_dim=model["latent_dim"], action_dim=ACTION_DIM, mlp_dim=model["mlp_dim"], num_q=model["num_q"],
        num_bins=model["num_bins"], vmin=model["vmin"], vmax=model["vmax"], dropout=model["dropout"]))
    pi = instantiate(TdMpc2PolicyPriorConfig(latent_dim=model["latent_dim"], action_dim=ACTION_DIM,
                                             mlp_dim=model["mlp_dim"]))
    note = ""
    if model["activation"] != "mish":
        new = ACTIVATIONS[model["activation"]]
        for m in (wm, pi, q._q_template, q._target_q_template):
            _swap_activation(m, new)
        note = "activation patched"
    lc = agent["loss"]
    loss = TdMpc2Loss(wm, pi, q, horizon=HORIZON, discount=DISCOUNT, rho=lc["rho"],
                      consistency_coef=lc["consistency_coef"], reward_coef=lc["reward_coef"],
                      value_coef=lc["value_coef"], entropy_coef=lc["entropy_coef"], scale_tau=lc["scale_tau"])
    lr, scale = float(agent["lr"]), float(agent["enc_lr_scale"])
    # the optimisers exactly as torchrl's TdMpc2Trainer factory builds them
    opt_model = torch.optim.Adam([
        {"params": list(wm.encoder.parameters()), "lr": lr * scale},
        {"params": [*wm.dynamics.parameters(), *wm.reward_head.parameters(), *q.q_params.parameters()], "lr": lr},
    ], lr=lr)
    opt_actor = torch.optim.Adam(pi.parameters(), lr=lr, eps=1e-5)
    stepper = TdMpc2OptimizationStepper(loss, opt_model, opt_actor, target_tau=float(agent["tau"]))
    trainer = types.SimpleNamespace(loss_module=loss, clip_norm=float(agent["grad_clip_norm"]), clip_grad_norm=True,
                                    process_group=None, target_net_updater=None)
    return loss, stepper, trainer, note


# ---------------------------------------------------------------------------------------------- timing
CLOCKS = {"wall": time.perf_counter, "process": time.process_time}  # process: this process's CPU seconds


def _timed(fn, warmup: int, repeats: int, min_time: float, clock=time.perf_counter) -> list:
    """Warm up, calibrate ``inner``; return a generator-like list of callables timing one repeat each."""
    t0 = clock()
    for _ in range(max(1, warmup)):
        fn()
    per = (clock() - t0) / max(1, warmup)
    inner = max(1, math.ceil(min_time / max(per, 1e-9))) if min_time > 0 else 1

    def one():
        t = clock()
        for _ in range(inner):
            fn()
        return (clock() - t) / inner
    return [one] * repeats


def best_of(fns: dict, warmup: int, repeats: int, min_time: float, clock=time.perf_counter) -> dict:
    """Interleaved best-of-k seconds per call for each named callable."""
    runs = {k: _timed(f, warmup, repeats, min_time, clock) for k, f in fns.items()}
    best = {k: float("inf") for k in fns}
    for i in range(repeats):
        for k, r in runs.items():
            best[k] = min(best[k], r[i]())
    return best


def _row(section, preset, setting, impl, per_s, unit, note="", ref=None):
    return {"section": section, "preset": preset, "setting": setting, "impl": impl, "rate": per_s, "unit": unit,
            "vs_torchrl": None if ref in (None, 0) or per_s is None else per_s / ref, "note": note}


def bench_preset(name: str, args, agent_cfg: dict) -> list:
    import torch

    model = {**_load_yaml(ROOT / "conf" / "model" / f"{name}.yaml"), **args.override}
    reps = min(args.repeats, args.paper_repeats) if name == "paper" else args.repeats
    rows = []
    batch = make_batch(args.batch, HORIZON, seed=0)
    tr_batch = to_torchrl_batch(batch)
    planner_opts = {"num_samples": args.samples, "iterations": args.iterations, "num_elites": args.elites,
                    "num_pi_trajs": args.pi_trajs}
    agent_cfg = {**agent_cfg, "planner": {**agent_cfg["planner"], **planner_opts}}
    if args.vp_only:
        return bench_vp(name, model, agent_cfg, args, batch, reps) if name in args.vp_presets else []

    ours = build_ours(model, agent_cfg, None)
    tr, tr_err = None, ""
    if not args.skip_torchrl:
        try:
            tr = build_torchrl(model, agent_cfg)
        except Exception as e:  # noqa: BLE001 -- report, never fake a number
            tr_err = f"torchrl build failed: {type(e).__name__}: {e}"[:200]

    # ---- updates/s
    fns = {"ours": lambda: ours.update(batch)}
    if tr is not None:
        _, stepper, trainer, _ = tr
        fns["torchrl"] = lambda: stepper.step(trainer, tr_batch)
    try:
        best = best_of(fns, args.warmup, reps, args.min_time, CLOCKS[args.clock])
    except Exception as e:
        if "torchrl" not in fns:
            raise
        tr_err, tr = f"torchrl update failed: {type(e).__name__}: {e}"[:200], None
        best = best_of({"ours": fns["ours"]}, args.warmup, reps, args.min_time, CLOCKS[args.clock])
    setting = f"B={args.batch} H={HORIZON}"
    ref = 1 / best["torchrl"] if "torchrl" in best else None
    rows.append(_row("updates/s", name, setting, "ours", 1 / best["ours"], "updates/s", ref=ref))
    if ref is not None:
        rows.append(_row("updates/s", name, setting, "torchrl", ref, "updates/s", tr[3]))
    elif not args.skip_torchrl:
        rows.append(_row("updates/s", name, setting, "torchrl", None, "updates/s", tr_err))

    # ---- plans/s
    from tensordict import TensorDict
    from torchrl.modules import TdMpc2Planner

    g = torch.Generator().manual_seed(1)
    tr_planner = None
    if tr is not None:
        try:
            loss = tr[0]
            tr_planner = TdMpc2Planner(loss.world_model, loss.policy_prior, loss.q_ensemble, horizon=HORIZON,
                                       discount=DISCOUNT, min_std=agent_cfg["planner"]["min_std"],
                                       max_std=agent_cfg["planner"]["max_std"],
                                       temperature=agent_cfg["planner"]["temperature"], **planner_opts)
            tr_planner.train()  # exploration noise, as our planner's exploration=True
        except Exception as e:  # noqa: BLE001
            tr_err = f"torchrl planner failed: {type(e).__name__}: {e}"[:200]
    p = ours.planner
    p.exploration = True
    for n in args.envs:
        obs = torch.randn(n, OBS_DIM, generator=g)
        p.reset()
        p.act(obs, torch.ones(n, dtype=torch.bool))  # first step; then warm-started
        not_init = torch.zeros(n, dtype=torch.bool)
        fns = {"ours": lambda obs=obs, not_init=not_init: p.act(obs, not_init)}
        if tr_planner is not None:
            td = TensorDict({"observation": obs, "is_init": torch.ones(n, 1, dtype=torch.bool)}, batch_size=[n])
            tr_planner(td)
            td = TensorDict({"observation": obs, "is_init": torch.zeros(n, 1, dtype=torch.bool),
                             "_tdmpc2_prev_mean": td["next", "_tdmpc2_prev_mean"]}, batch_size=[n])

            def tr_plan(td=td):
                out = tr_planner(td)
                td.set("_tdmpc2_prev_mean", out.get(("next", "_tdmpc2_prev_mean")))
            fns["torchrl"] = tr_plan
        best = best_of(fns, args.warmup, reps, args.min_time, CLOCKS[args.clock])
        setting = (f"N={n} S={args.samples} it={args.iterations} E={args.elites} P={args.pi_trajs}")
        ref = n / best["torchrl"] if "torchrl" in best else None
        rows.append(_row("plans/s", name, setting, "ours", n / best["ours"], "env-steps/s", ref=ref))
        if ref is not None:
            rows.append(_row("plans/s", name, setting, "torchrl", ref, "env-steps/s", tr[3]))
        elif not args.skip_torchrl:
            rows.append(_row("plans/s", name, setting, "torchrl", None, "env-steps/s", tr_err))

    if name in args.vp_presets:
        rows.extend(bench_vp(name, model, agent_cfg, args, batch, reps, ours))
    return rows


def before_vp_target(agent):
    """The exact VP target as computed before the head-by-head ``forward_grid`` (timing reference only): all K
    heads batched in one ``baddbmm`` per layer over chunks of 32768 (state, action) rows, logits of a whole chunk
    materialised, then decoded. Same values: ``bench_vp`` reports the largest difference in its note."""
    import torch

    from losses import VariancePenalizedTarget
    from losses.value_estimators import variance_over

    class BeforeVP(VariancePenalizedTarget):
        def penalty(self, next_z):
            wm, qe = self.world_model, self.world_model.q_ensemble
            was_training = qe.training
            qe.eval()
            try:
                flat, actions = next_z.reshape(-1, next_z.shape[-1]), self.action_set()
                params, zdim = qe._params(None, False), flat.shape[-1]
                w, step, values = params[0][0], max(1, 32768 // actions.shape[0]), []
                for i in range(0, flat.shape[0], step):
                    hz = torch.matmul(flat[i:i + step].unsqueeze(0), w[:, :zdim])               # [K, b, h]
                    ha = torch.matmul(actions.unsqueeze(0), w[:, zdim:]) + params[1][0]       # [K, G, h]
                    h = hz.unsqueeze(2) + ha.unsqueeze(1)
                    k, b, g, hid = h.shape
                    logits = qe._layers(h.reshape(k, b * g, hid), params).reshape(k, b, g, -1)
                    values.append(wm.twohot.decode(logits))
            finally:
                qe.train(was_training)
            var = variance_over(torch.cat(values, 1), self.variance).clamp(0.0, self.max_variance)
            return self.alpha * var.reshape(*next_z.shape[:-1], 1)

    target = BeforeVP(agent.world_model, gamma=agent.loss.discount, generator=agent.loss.generator,
                      **VP_VARIANTS["vp grid 20 (exact)"])   # the other options: the class's defaults
    agent.loss.make_value_estimator(target)
    return agent


def bench_vp(name: str, model: dict, agent_cfg: dict, args, batch, reps: int, td_agent=None) -> list:
    """VP-cost rows: update time of each VP variant relative to the plain td target (interleaved)."""
    variants = dict(VP_VARIANTS)
    agents = {label: ((td_agent or build_ours(model, agent_cfg, None)) if opts is None
                      else build_ours(model, agent_cfg, opts)) for label, opts in variants.items()}
    if args.vp_before:
        label = "vp grid 20 (exact), before"
        variants[label] = VP_VARIANTS["vp grid 20 (exact)"]
        agents[label] = before_vp_target(build_ours(model, agent_cfg, variants[label]))
    best = best_of({k: (lambda a=a: a.update(batch)) for k, a in agents.items()},
                   args.warmup, reps, args.min_time, CLOCKS[args.clock])
    note = ""
    if args.vp_before:  # after the timed updates the Q heads are no longer zero: compare the two penalties
        import torch

        exact, before = agents["vp grid 20 (exact)"], agents["vp grid 20 (exact), before"]
        with torch.no_grad():
            z = exact.world_model.encode(batch["next", "observation"])
            new = exact.loss.value_estimator.penalty(z)
            old = before.loss.value_estimator.__class__.penalty(exact.loss.value_estimator, z)
        note = (f"max abs diff new vs before {(new - old).abs().max().item():.1e} "
                f"(penalty mean {old.mean().item():.2e})")
    rows = []
    for label in variants:
        r = _row("VP cost", name, f"B={args.batch} H={HORIZON}", f"ours {label}", 1 / best[label], "updates/s",
                 note if label.startswith("vp grid 20") else "")
        r["vs_td_time"] = best[label] / best["td"]
        rows.append(r)
    return rows


def format_table(rows: list, context: dict) -> str:
    head = (f"threads={context['threads']} torch={context['torch']} torchrl={context['torchrl']} "
            f"cpu_pressure_before={context['pressure_before']} cpu_pressure_after={context['pressure_after']} "
            f"best-of-k (k={context['repeats']}, paper k={context['paper_repeats']})")
    lines = [head,
             *[f"- {n}: " + " ".join(f"{k}={m[k]}" for k in ("latent_dim", "enc_dim", "mlp_dim", "num_q", "num_bins",
                                                              "activation", "dropout")) for n, m in context["models"].items()],
             "",
             "| section | preset | setting | impl | rate | unit | ratio | note |",
             "|---|---|---|---|---:|---|---:|---|"]
    for r in rows:
        rate = "n/a" if r["rate"] is None else f"{r['rate']:.2f}"
        if "vs_td_time" in r:
            ratio = f"{r['vs_td_time']:.2f}× td time"
        elif r["vs_torchrl"] is not None:
            ratio = f"{r['vs_torchrl']:.2f}× torchrl"
        else:
            ratio = ""
        lines.append(f"| {r['section']} | {r['preset']} | {r['setting']} | {r['impl']} | {rate} | {r['unit']} | "
                     f"{ratio} | {r['note']} |")
    return "\n".join(lines)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--presets", nargs="+", default=["tiny", "small", "paper"])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=5, help="k of best-of-k")
    ap.add_argument("--paper-repeats", type=int, default=2, help="cap on k for the slow paper preset")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--min-time", type=float, default=0.3, help="target seconds per timed repeat")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--skip-torchrl", action="store_true")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--samples", type=int, default=512)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--elites", type=int, default=64)
    ap.add_argument("--pi-trajs", type=int, default=24)
    ap.add_argument("--vp-presets", nargs="+", default=["tiny", "small"],
                    help="presets that get the VP-cost rows ('none' for none; paper at grid 20 is slow)")
    ap.add_argument("--vp-only", action="store_true", help="only the VP-cost rows (no updates/s, plans/s)")
    ap.add_argument("--vp-before", action="store_true",
                    help="also time the exact VP target as computed before the head-by-head forward_grid (slow)")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                    help="wall: elapsed seconds; process: this process's CPU seconds (not inflated by other "
                         "processes sharing the cores)")
    ap.add_argument("--override", nargs="+", default=[], metavar="KEY=VALUE",
                    help="model options applied to every preset (both sides), e.g. activation=mish dropout=0.01")
    ap.add_argument("--json", type=str, default=None)
    args = ap.parse_args(argv)
    import yaml

    args.override = {k: yaml.safe_load(v) for k, v in (o.split("=", 1) for o in args.override)}
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    import torchrl

    agent_cfg = _load_yaml(ROOT / "conf" / "agent" / "tdmpc2.yaml")
    context = {"threads": torch.get_num_threads(), "torch": torch.__version__, "torchrl": torchrl.__version__,
               "python": platform.python_version(), "machine": platform.processor() or platform.machine(),
               "pressure_before": _pressure(), "repeats": args.repeats, "paper_repeats": args.paper_repeats,
               "argv": sys.argv[1:] if argv is None else list(argv)}
    rows, context["models"] = [], {}
    for name in args.presets:
        context["models"][name] = {**_load_yaml(ROOT / "conf" / "model" / f"{name}.yaml"), **args.override}
        rows.extend(bench_preset(name, args, agent_cfg))
    context["pressure_after"] = _pressure()
    table = format_table(rows, context)
    print(table)
    result = {"context": context, "rows": rows, "table": table}
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
