"""``BCAgent``: behaviour cloning (torchrl ``BCLoss``, negative log-likelihood of the data's cell actions).

Defaults (``conf/agent/bc.yaml``) follow the authors' Cellworld_Offline script (docs/PAPER.md §Offline RL): an MLP
11 → 512 → 256 → 128 → 64 → 295 trained with cross-entropy on the discrete cell actions.

torchrl 0.15's ``BCLoss`` takes integer expert actions as class targets against the actor's *sampled* action, so
the actor is a one-hot categorical (``BCLoss`` then uses ``−log π(a|s)``, i.e. cross-entropy on the logits): the
agent one-hot encodes the batch's cell indices before the loss and turns the actor's one-hot action back into a
cell index when acting.
"""
from __future__ import annotations

import warnings

import torch
from tensordict import TensorDictBase
from torchrl.objectives import BCLoss

from modules.model_free import categorical_actor
from replay import TISBSampler

from .base import RunContext, check_env, check_parts, no_value
from .offline import OfflineAgent


class BCAgent(OfflineAgent):
    writes_td_error = False

    def __init__(self, env, run: RunContext, *, hidden, lr: float, grad_clip_norm: float | None):
        check_env(self, env)
        check_parts(self, run)
        no_value(self, run, "behaviour cloning has no TD target")
        obs_dim, num_actions, device = env.observation_spec["observation"].shape[-1], env.action_spec.n, run.device
        self.num_actions = int(num_actions)
        actor = categorical_actor(obs_dim, num_actions, hidden, one_hot=True, device=device)
        with warnings.catch_warnings():  # torchrl 0.15 warns about its own unannotated target attribute
            warnings.filterwarnings("ignore", message="The name target_actor_network_params")
            loss = BCLoss(actor)
        super().__init__(loss, actor, lr, grad_clip_norm, None, device)

    def check_buffer(self, rb) -> None:
        """BC has no TD error for PER and no reward for TISB to balance or amplify."""
        super().check_buffer(rb)
        if isinstance(rb.sampler, TISBSampler) or len(rb.transform):
            raise ValueError("behaviour cloning reads no reward: TISB's rebalancing and amplification would change "
                             "nothing it learns (use buffer=uniform)")

    def to_env_action(self, action: torch.Tensor) -> torch.Tensor:
        return action.argmax(-1)

    def update(self, batch: TensorDictBase):
        batch.set("action", torch.nn.functional.one_hot(batch.get("action"), self.num_actions).float())
        return super().update(batch)
