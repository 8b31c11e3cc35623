"""``Schedule``: when the training loop logs, validates and checkpoints, and when it stops.

Read by both loops (:class:`training.trainer.Trainer` and :class:`training.members.Members`), so a single run and a
stacked member follow the same calendar. Steps are env steps (updates for offline agents); a resumed run picks up
each period's next due step from its checkpoint's step.
"""
from __future__ import annotations


class Schedule:
    """The periods ``log_every``, ``eval.every`` and ``checkpoint.every`` of the run's config ``cfg``, the next due
    step of each after ``step``, ``total_steps`` and ``time_limit_s`` (seconds of wall-clock training, or none)."""

    def __init__(self, cfg: dict, step: int):
        self.total = int(cfg["total_steps"])
        self.time_limit_s = cfg.get("time_limit_s")
        self.every = {"log": int(cfg["log_every"]), "eval": int(cfg["eval"]["every"]),
                      "checkpoint": int(cfg["checkpoint"]["every"])}
        self._next = {k: (step // e + 1) * e for k, e in self.every.items()}

    def running(self, step: int, wall_s: float) -> bool:
        """Whether to train on: steps left and (with a time limit) wall-clock left; after it, the final evaluation
        and checkpoint."""
        return step < self.total and (self.time_limit_s is None or wall_s < float(self.time_limit_s))

    def due(self, what: str, step: int) -> bool:
        """Whether ``what`` (``"log"``, ``"eval"``, ``"checkpoint"``) is due at ``step``; evaluation and checkpoint
        are also due at the last step. A due period moves on by one period."""
        if step >= self._next[what] or (what != "log" and step >= self.total):
            self._next[what] += self.every[what]
            return True
        return False
