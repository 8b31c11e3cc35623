"""Replay for the TD-MPC2 milestone: episode-window sampling, TISB, PER and SMiRL.

Rows are single transitions in TorchRL's TED layout, appended **episode by episode** when an episode ends (an
episode's rows are consecutive in storage, except where the circular storage wraps):

=============================  ==========  ==================================================================
key                            shape/type  meaning
=============================  ==========  ==================================================================
``"observation"``              [D] f32     o_t
``"action"``                   [A] f32     a_t
``"episode"``                  int64       episode id, unique and increasing
``("next","observation")``     [D] f32     o_{t+1}
``("next","reward")``          [1] f32     r_t (raw env reward; TISB amplifies only sampled copies)
``("next","terminated")``      [1] bool    goal reached / capture
``("next","truncated")``       [1] bool    time limit
``("next","done")``            [1] bool    terminated | truncated
=============================  ==========  ==================================================================

A batch is B windows of H consecutive transitions (H+1 observations) of one episode, returned flat as [B·H],
window by window, with ``"index"`` (storage rows) and, for PER, ``"priority_weight"``
(IS weight, constant per window: the key torchrl's losses read).
"""
from .buffers import WindowReplayBuffer, keeps_priorities, sampled_reward_keys, window_buffer
from .per import PrioritizedWindowSampler
from .slice_sampler import WindowIndex, WindowSampler
from .smirl import AddIntrinsicReward, SMiRLTransform
from .tisb import NegativeRewardAmplifier, TISBSampler

__all__ = [
    "AddIntrinsicReward",
    "NegativeRewardAmplifier",
    "PrioritizedWindowSampler",
    "SMiRLTransform",
    "TISBSampler",
    "WindowIndex",
    "WindowSampler",
    "WindowReplayBuffer",
    "keeps_priorities",
    "sampled_reward_keys",
    "window_buffer",
]
