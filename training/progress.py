"""The training run's console progress: a bar over env steps whose rate and ETA are those of the current phase,
and one bar per evaluation (a validation pass, the reported evaluation) so that it never looks frozen.

tqdm's own rate mixes the phases: the random-action steps run 10–100x faster than the update steps, and a
validation pass (minutes on a CPU) stops the step count, so its ETA read 43 min during the random actions and 58 h
right after a pass. Here the rate is env steps per second of training wall-clock since the current phase began
(random actions, then updates: the validation time is left out), and the ETA adds the remaining validation passes
at the mean length of those done so far.
"""
from __future__ import annotations

import math

from tqdm import tqdm

FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]"


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class TrainingProgress:
    """The step bar of :class:`training.trainer.Trainer`'s loop (``disable``: no output at all)."""

    #: a phase's rate is shown once it has run this long (s of training wall-clock)
    min_phase_s = 2.0

    def __init__(self, total: int, initial: int, desc: str, unit: str, every_eval: int, disable: bool):
        self.total, self.every_eval, self.disable = int(total), int(every_eval), bool(disable)
        self.bar = tqdm(total=self.total, initial=int(initial), desc=desc, unit=unit, disable=self.disable,
                        mininterval=2.0, dynamic_ncols=True, bar_format=FORMAT)
        self.phase: str | None = None
        self.start: tuple[int, float] = (int(initial), 0.0)   # (step, training wall-clock s) where the phase was first seen
        self.eval_s: list[float] = []
        self.stats: dict[str, str] = {}
        self.head: dict[str, str] = {}                          # phase, rate, ETA as last shown

    def eta_s(self, step: int, wall_s: float) -> float | None:
        """Seconds to the last step: the remaining steps at the current phase's rate plus the remaining validation
        passes at their mean length; None while the phase is too young to have a rate."""
        s0, w0 = self.start
        if wall_s - w0 < self.min_phase_s or step <= s0:
            return None
        rate = (step - s0) / (wall_s - w0)
        passes = math.ceil((self.total - step) / self.every_eval) if step < self.total else 0
        mean_eval = sum(self.eval_s) / len(self.eval_s) if self.eval_s else 0.0
        return (self.total - step) / rate + passes * mean_eval

    def update(self, n: int, step: int, wall_s: float, phase: str) -> None:
        """After ``n`` more steps (``step`` in all, ``wall_s`` of training), in ``phase``."""
        if phase != self.phase:           # the rate is measured from the phase's first step boundary seen here
            self.phase, self.start = phase, (int(step), float(wall_s))
        if self.disable:
            return
        s0, w0 = self.start
        eta = self.eta_s(step, wall_s)
        self.head = {"phase": phase}
        if eta is not None:
            self.head.update(rate=f"{(step - s0) / (wall_s - w0):.1f}/s", eta=_clock(eta))
        self.bar.set_postfix({**self.head, **self.stats}, refresh=False)
        self.bar.update(n)

    def validated(self, seconds: float, **stats: str) -> None:
        """A validation pass took ``seconds``; ``stats`` are shown beside the bar until the next one."""
        self.eval_s.append(float(seconds))
        self.stats = stats
        if not self.disable:                  # shown now, not at the next step (the last pass has none)
            self.bar.set_postfix({**self.head, **stats})

    def close(self) -> None:
        self.bar.close()


class EvaluationProgress:
    """A bar over an evaluation's batched env steps (at most ``max_steps`` per round of ``num_envs`` episodes);
    ``step()`` is the ``on_step`` of :func:`cellworld.trajectory.record_episodes`. It disappears when done."""

    def __init__(self, desc: str, episodes: int, num_envs: int, max_steps: int, disable: bool):
        rounds = math.ceil(int(episodes) / max(1, min(int(num_envs), int(episodes))))
        self.bar = tqdm(total=rounds * int(max_steps), desc=f"{desc} ({episodes} episodes)", unit="step",
                        leave=False, disable=bool(disable), mininterval=1.0, dynamic_ncols=True)

    def step(self) -> None:
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()
