"""``StackedTDMPC2``: the updates of M TD-MPC2 members (one config, M seeds) as one vmapped update.

The members' parameters and buffers are stacked along a leading dimension M (``torch.func.stack_module_state``);
one update runs member 0's loss module with each member's slice (``torch.func.functional_call``) under
``torch.func.vmap``, sums the M losses, and takes one backward, one per-member gradient-norm clip and one step of
each of two fused Adams over the stacked parameters. Adam is elementwise and every member steps together, so
this is each member's own Adam; the members' losses share no parameter, so each slice of the gradient is the
member's own. The result equals M separate :meth:`TDMPC2Agent.update` calls to float rounding
(tests/test_members.py: 1e-5).

Randomness: the loss draws from the member's own generator (policy samples, random Q heads) and dropout from
torch's global generator. Those draws are made before the vmapped call, member by member from the member's own
generators (:mod:`modules.draws`: a tape of the draws, recorded once on dummies), so member m draws exactly what
its separate run would.

The members' own agents (:class:`TDMPC2Agent`, one per member: planner, generators, optimisers) stay the ones
that act, evaluate and checkpoint: after each update the stacked weights are copied into them, and
:meth:`sync_members` writes the stacked Adam state into their optimisers before a checkpoint, so a member's
checkpoint is a single run's. :meth:`restack` reads everything back after the members were loaded (resume).

Limits: plain TD targets only (``value=td``: the variance penalty's de-duplication has data-dependent shapes),
fp32 and eager (``agent.compile=false``).
"""
from __future__ import annotations

import copy
import warnings

import torch
from tensordict import TensorDict
from torch.func import functional_call, stack_module_state, vmap

from losses import LatentTDTarget
from modules import draws

from .tdmpc2 import TDMPC2Agent

#: the loss outputs a member's metrics are made of (TDMPC2Agent.update's)
MODEL_TERMS = ("loss_consistency", "loss_reward", "loss_value")


class StackedTDMPC2:
    """M :class:`TDMPC2Agent` s of one config whose updates run as one (see the module docstring).

    Args:
        agents: the members' agents, built from one config but for their seeds.
    """

    def __init__(self, agents: list[TDMPC2Agent]):
        first = agents[0]
        for a in agents:
            if not isinstance(a, TDMPC2Agent):
                raise ValueError(f"members=M stacks TD-MPC2 agents; got {type(a).__name__}")
            if a.compile or a.precision != "fp32":
                raise ValueError("members=M runs the eager fp32 loss: use agent.compile=false and agent.precision=fp32")
            if type(a.loss.value_estimator) is not LatentTDTarget:
                raise ValueError(f"members=M takes the plain TD target (value=td); {type(a.loss.value_estimator).__name__} "
                                 "has data-dependent shapes that vmap cannot stack: train its seeds as separate runs")
        self.agents, self.m = agents, len(agents)
        self.template = first.loss          # whose modules run every member's slice
        self.params, self.buffers = stack_module_state([a.loss for a in agents])
        names = {id(p): n for n, p in first.loss.named_parameters()}
        groups = first.world_model.model_parameters()
        stacked = lambda ps: [self.params[names[id(p)]] for p in ps]   # noqa: E731
        self.optim = torch.optim.Adam([{"params": stacked(groups["encoder"]), "lr": first.lr * first.enc_lr_scale},
                                       {"params": stacked(groups["model"]), "lr": first.lr}], lr=first.lr, fused=True)
        self.pi_optim = torch.optim.Adam(stacked(groups["policy"]), lr=first.lr, eps=1e-5, fused=True)
        self._model_params = stacked(groups["encoder"] + groups["model"])
        self._pi_params = stacked(groups["policy"])
        target = {id(p): n for n, p in first.loss.named_parameters() if n.split(".")[1] == "target_qs"}
        online = dict(first.loss.named_parameters())
        self._target = [self.params[n] for n in target.values()]
        self._online = [self.params[n.replace("target_qs", "qs.module.net", 1)] for n in target.values()]
        assert all(n.replace("target_qs", "qs.module.net", 1) in online for n in target.values())
        self._tapes: dict = {}
        self.restack()

    # ------------------------------------------------------------------ members <-> stack
    def _member_tensors(self, a: TDMPC2Agent) -> list[torch.Tensor]:
        own = {**dict(a.loss.named_parameters()), **dict(a.loss.named_buffers())}
        return [own[n] for n in [*self.params, *self.buffers]]

    @torch.no_grad()
    def restack(self) -> None:
        """Read the members' weights, buffers and Adam states into the stack (after loading their checkpoints)."""
        stacked = [*self.params.values(), *self.buffers.values()]
        for m, a in enumerate(self.agents):
            torch._foreach_copy_([s[m] for s in stacked], self._member_tensors(a))
        for mine, theirs in ((self.optim, [a.optim for a in self.agents]),
                             (self.pi_optim, [a.pi_optim for a in self.agents])):
            states = [o.state_dict()["state"] for o in theirs]
            if not states[0]:
                mine.state.clear()
                continue
            own = mine.state_dict()
            own["state"] = {i: {"step": states[0][i]["step"].clone(),
                                **{k: torch.stack([s[i][k] for s in states]) for k in ("exp_avg", "exp_avg_sq")}}
                            for i in states[0]}
            mine.load_state_dict(own)

    @torch.no_grad()
    def _write_weights(self) -> None:
        """The stacked weights and buffers into every member's modules (they act and evaluate with them)."""
        stacked = [*self.params.values(), *self.buffers.values()]
        dst, src = [], []
        for m, a in enumerate(self.agents):
            dst += self._member_tensors(a)
            src += [s[m] for s in stacked]
        torch._foreach_copy_(dst, src)

    @torch.no_grad()
    def sync_members(self) -> None:
        """The stacked Adam states into the members' optimisers (before a member's state_dict is saved)."""
        for mine, theirs in ((self.optim, [a.optim for a in self.agents]),
                             (self.pi_optim, [a.pi_optim for a in self.agents])):
            state = mine.state_dict()["state"]
            for m, o in enumerate(theirs):
                own = o.state_dict()
                own["state"] = {i: {"step": s["step"].clone(), "exp_avg": s["exp_avg"][m].clone(),
                                    "exp_avg_sq": s["exp_avg_sq"][m].clone()} for i, s in state.items()}
                o.load_state_dict(own)

    # ------------------------------------------------------------------ update
    def _tape(self, batch) -> draws.Tape:
        """The draws one loss call makes on a batch of this shape (recorded once, on a copy of member 0)."""
        key = (tuple(batch.shape), tuple(sorted(map(str, batch.keys(True, True)))))
        if key not in self._tapes:
            probe = copy.deepcopy(self.agents[0].loss)
            with torch.no_grad(), draws.recording() as tape:
                probe(batch.clone())
            gen = {id(probe.generator): 0}
            tape.requests = [(k, s, None if g is None else gen[id(g)], p) for k, s, g, p in tape.requests]
            self._tapes[key] = tape
        return self._tapes[key]

    def _draws(self, batch, rngs) -> list[torch.Tensor]:
        """Each member's draws [M, ...], from its own loss generator and (dropout) its global generator state."""
        tape = self._tape(batch)
        per_member = []
        for a, rng in zip(self.agents, rngs):
            with rng:
                per_member.append(tape.draw({0: a.loss.generator}, a.device))
        return [torch.stack(ts) for ts in zip(*per_member)] if per_member[0] else []

    def _member_loss(self, params, buffers, batch: dict, shape, taken: list[torch.Tensor]):
        td = TensorDict(batch, batch_size=shape)
        with draws.replaying(taken):
            out = functional_call(self.template, (params, buffers), (td,), tie_weights=False)
        terms = {k: out[k] for k in out.keys()}
        return terms, td.get(self.template.tensor_keys.priority)

    def update(self, batches: list, rngs: list) -> list[tuple[dict[str, float], torch.Tensor]]:
        """One gradient step of every member on its own [B, H] batch → per member (metrics, |TD error| [B]), as
        :meth:`TDMPC2Agent.update` returns them (and, like it, the TD error left in each batch under ``td_error``). ``rngs``: per member a context manager that puts its global
        generator state in place (its dropout masks are drawn from it)."""
        if len(batches) != self.m:
            raise ValueError(f"{self.m} members need {self.m} batches, got {len(batches)}")
        for a in self.agents:
            a.world_model.train()
        self.template.world_model.train()
        stacked = torch.stack(batches)
        taken = self._draws(batches[0], rngs)
        fn = vmap(self._member_loss, in_dims=(0, 0, 0, None, 0))
        with warnings.catch_warnings():   # the two-hot scatter, the Q-scale quantile and lerp_ loop over M inside
            warnings.filterwarnings("ignore", message="There is a performance drop", category=UserWarning)
            out, priority = fn(self.params, self.buffers, stacked.to_dict(), batches[0].shape, taken)
        model_loss = sum(out[k] for k in MODEL_TERMS)                                # [M]
        self.optim.zero_grad(set_to_none=True)
        self.pi_optim.zero_grad(set_to_none=True)
        (model_loss + out["loss_pi"]).sum().backward()
        grad_norm = clip_per_member(self._model_params, self.agents[0].grad_clip)
        clip_per_member(self._pi_params, self.agents[0].grad_clip)
        self.optim.step()
        self.pi_optim.step()
        with torch.no_grad():
            torch._foreach_lerp_(self._target, self._online, self.agents[0].tau)
        self._write_weights()
        results = []
        for m, batch in enumerate(batches):
            metrics = {k: float(v[m].detach()) for k, v in out.items()}
            metrics["loss_model"] = float(model_loss[m].detach())
            metrics["grad_norm"] = float(grad_norm[m])
            batch.set(self.template.tensor_keys.priority, priority[m])   # as the loss writes it in a single run
            results.append((metrics, priority[m][:, 0, 0]))
        return results


@torch.no_grad()
def clip_per_member(params: list[torch.Tensor], max_norm: float) -> torch.Tensor:
    """``clip_grad_norm_`` for each member's slice of stacked parameters [M, ...] → the members' norms [M]
    before clipping (the same formula: coefficient max_norm / (norm + 1e-6), at most 1)."""
    grads = [p.grad for p in params if p.grad is not None]
    norms = torch.stack([g.flatten(1).norm(dim=1) for g in grads], 1).norm(dim=1)   # [M]
    coef = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(coef.view(-1, *[1] * (g.dim() - 1)))
    return norms

